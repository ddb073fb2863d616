"""The house (DESIGN section 4): one folder per stage, no module past 600 lines, no import circle,
the public names of section 5 from ``torchdeblur``, and the flat layout's module paths still importing."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

import torchdeblur as td

PACKAGE = Path(td.__file__).resolve().parent
LONGEST = 600
STAGES = ("imu", "motion", "calibration", "psf", "forward", "deconv", "photo", "pipeline", "data", "evaluation")


def modules() -> dict:
    """Every module of the package: dotted name -> path."""
    out = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


def import_graph() -> dict:
    """Module -> the package's modules it imports when it is imported (top-level statements only:
    an import inside a function runs later, when everything is loaded)."""
    mods = modules()
    graph = {}
    for name, path in mods.items():
        is_package = path.name == "__init__.py"
        here = name.split(".") if is_package else name.split(".")[:-1]
        edges = set()
        for node in ast.parse(path.read_text()).body:
            if isinstance(node, ast.ImportFrom):
                base = here[: len(here) - (node.level - 1)] if node.level else []
                target = ".".join(base + ([node.module] if node.module else [])) if node.level else node.module
                for alias in node.names:  # `from . import x` imports the module x
                    if f"{target}.{alias.name}" in mods:
                        edges.add(f"{target}.{alias.name}")
                if node.module is not None and target in mods:  # `from . import x`: the package is the parent, loading
                    edges.add(target)
            elif isinstance(node, ast.Import):
                edges.update(a.name for a in node.names if a.name in mods)
        graph[name] = edges - {name}
    return graph


def cycles(graph: dict) -> list:
    """The import circles of ``graph`` (each as the list of its modules), by depth-first search."""
    found, state = [], {}

    def visit(node, stack):
        state[node] = "open"
        stack.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == "open":
                found.append(stack[stack.index(nxt):] + [nxt])
            elif nxt not in state:
                visit(nxt, stack)
        stack.pop()
        state[node] = "done"

    for node in sorted(graph):
        if node not in state:
            visit(node, [])
    return found


def test_one_folder_per_stage_and_no_module_past_600_lines():
    assert all((PACKAGE / stage / "__init__.py").is_file() for stage in STAGES)
    long = {name: n for name, path in modules().items() if (n := len(path.read_text().splitlines())) > LONGEST}
    assert long == {}, f"modules past {LONGEST} lines: {long}"


def test_no_import_circle():
    assert cycles(import_graph()) == []


def test_the_circle_check_finds_a_circle():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c", "a"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


SECTION_5 = ["ImuLog", "read_imu", "Camera", "psf_field", "PSFField", "homographies", "spatially_variant_blur",
             "projective_blur", "deblur", "SpatiallyVariantBlur", "Deblur", "calibrate", "DegradationDataset"]


@pytest.mark.parametrize("name", SECTION_5)
def test_every_public_name_of_section_5_imports_from_torchdeblur(name):
    assert name in td.__all__ and getattr(td, name) is not None


OLD_PATHS = {  # the flat layout's module -> a name users import from it, and where it lives now
    "torchdeblur.blur": ("spatially_variant_blur", "torchdeblur.forward.blur"),
    "torchdeblur.camera": ("Camera", "torchdeblur.motion.camera"),
    "torchdeblur.rotation": ("rotvec_to_matrix", "torchdeblur.motion.rotation"),
    "torchdeblur.motion": ("Motion", "torchdeblur.motion.motion"),
    "torchdeblur.psf": ("psf_field", "torchdeblur.psf.paths"),
    "torchdeblur.field": ("PSFField", "torchdeblur.psf.field"),
    "torchdeblur.engine": ("deconvolve_regions", "torchdeblur.forward.regions"),
    "torchdeblur.projective": ("projective_blur", "torchdeblur.forward.projective"),
    "torchdeblur.windows": ("partition_windows", "torchdeblur.forward.windows"),
    "torchdeblur.io": ("read_image", "torchdeblur.photo.io"),
    "torchdeblur.color": ("srgb_to_linear", "torchdeblur.photo.color"),
    "torchdeblur.noise": ("add_noise", "torchdeblur.photo.noise"),
    "torchdeblur.regularisation": ("effective_noise", "torchdeblur.photo.regularisation"),
    "torchdeblur.plan": ("make_plan", "torchdeblur.pipeline.plan"),
    "torchdeblur.cost": ("speeds", "torchdeblur.pipeline.cost"),
    "torchdeblur.pipeline": ("restore", "torchdeblur.pipeline.restoration"),
    "torchdeblur.data": ("degrade", "torchdeblur.data.degradation"),
    "torchdeblur.dataset": ("generate", "torchdeblur.data.writer"),
    "torchdeblur.metrics": ("psnr", "torchdeblur.evaluation.metrics"),
    "torchdeblur.evaluate": ("evaluate", "torchdeblur.evaluation.evaluate"),
    "torchdeblur.bench": ("bench", "torchdeblur.evaluation.bench"),
    "torchdeblur.calibration": ("calibrate", "torchdeblur.calibration"),
    "torchdeblur.exif": ("camera_for_photo", "torchdeblur.calibration.exif"),
    "torchdeblur.imu": ("read_imu", "torchdeblur.imu.detect"),
    "torchdeblur.deconv.spatial": ("wiener_tiling", "torchdeblur.deconv.wiener_regions"),
    "torchdeblur.deconv.hyper_laplacian": ("beta_schedule", "torchdeblur.deconv.half_quadratic"),
}


def test_the_old_module_paths_still_import_the_same_objects():
    """In a fresh interpreter (here other tests have imported the new paths already)."""
    code = "\n".join([
        "import importlib",
        f"cases = {OLD_PATHS!r}",
        "for old, (name, new) in cases.items():",
        "    a = getattr(importlib.import_module(old), name)",
        "    b = getattr(importlib.import_module(new), name)",
        "    assert a is b, (old, name, new)",
        "import torchdeblur.engine, torchdeblur.forward.engine as engine",
        "from torchdeblur.blur import SpatiallyVariantBlur",
        "import torchdeblur.blur as blur",
        "assert blur is importlib.import_module('torchdeblur.forward.blur') and blur.__spec__.name == 'torchdeblur.forward.blur'",
        "print('ok', len(cases))",
    ])
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0 and out.stdout.split() == ["ok", str(len(OLD_PATHS))], out.stderr
