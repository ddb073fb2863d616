"""The public contract of DESIGN section 5: names keep their signatures, subpackages are reachable.

Section 5 may be extended freely: a signature passes when the parameters the contract shows come
first, in its order, callable as it calls them, with the defaults it states, and every parameter
added after them has a default (so that no call written against section 5 breaks). The
deconvolvers, ``td.deblur`` and ``td.Deblur`` are left out: their common signature (issue 11) is
being settled.
"""

from __future__ import annotations

import inspect
import subprocess
import sys

import pytest

import torchdeblur as td

REQUIRED = inspect.Parameter.empty
ANY = object()  # section 5 passes a value but states no default
POSITIONAL = (inspect.Parameter.POSITIONAL_ONLY, inspect.Parameter.POSITIONAL_OR_KEYWORD)
NAMED = (inspect.Parameter.POSITIONAL_OR_KEYWORD, inspect.Parameter.KEYWORD_ONLY)

# name -> the parameters section 5 shows: (parameter, its default, REQUIRED or ANY; how section 5 passes it)
CONTRACT = {
    "ImuLog": (td.ImuLog, [("time", REQUIRED, "keyword"), ("gyro", REQUIRED, "keyword"),
                           ("accel", None, "keyword"), ("gravity", None, "keyword")]),
    "read_imu": (td.read_imu, [("path", REQUIRED, "position")]),
    # the focal length may come as focal_length_px instead (section 5, "Where a value comes from"): the
    # millimetres are optional, and image_size is checked in the constructor (a dataclass field after them)
    "Camera": (td.Camera, [("focal_length_mm", ANY, "keyword"), ("pixel_size_mm", ANY, "keyword"),
                           ("image_size", ANY, "keyword"), ("cam_R_imu", None, "keyword"),
                           ("principal_point", None, "keyword"), ("readout_time", 0.0, "keyword")]),
    "Camera.from_profile": (td.Camera.from_profile, [("profile", REQUIRED, "position"),
                                                     ("image_size", ANY, "keyword")]),
    "psf_field": (td.psf_field, [("log", REQUIRED, "position"), ("camera", REQUIRED, "position"),
                                 ("exposure", REQUIRED, "keyword"), ("grid", ANY, "keyword"),
                                 ("distance", None, "keyword")]),
    "PSFField.from_kernels": (td.PSFField.from_kernels, [("kernels", REQUIRED, "position"),
                                                         ("image_size", REQUIRED, "keyword")]),
    "homographies": (td.homographies, [("log", REQUIRED, "position"), ("camera", REQUIRED, "position"),
                                       ("times", REQUIRED, "position"), ("distance", None, "keyword")]),
    "spatially_variant_blur": (td.spatially_variant_blur, [("image", REQUIRED, "position"),
                                                           ("field", REQUIRED, "position")]),
    "projective_blur": (td.projective_blur, [("image", REQUIRED, "position"),
                                             ("homographies", REQUIRED, "position")]),
}


def signature_problems(fn, expected) -> list:
    """What in ``fn``'s signature breaks the calls of section 5 (``expected`` as in CONTRACT)."""
    params = list(inspect.signature(fn).parameters.values())
    names = [p.name for p in params[: len(expected)]]
    if names != [e[0] for e in expected]:
        return [f"parameters {names}, section 5 has {[e[0] for e in expected]}"]
    problems = []
    for p, (name, default, passed) in zip(params, expected):
        if p.kind not in (POSITIONAL if passed == "position" else NAMED):
            problems.append(f"{name}: {p.kind.name} cannot be passed by {passed}")
        if default is not ANY and not (p.default is default or p.default == default):
            problems.append(f"{name}: default {p.default!r}, section 5 says {default!r}")
    added = [p.name for p in params[len(expected):]
             if p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD) and p.default is REQUIRED]
    if added:
        problems.append(f"parameters added after section 5's need defaults: {added}")
    return problems


@pytest.mark.parametrize("name", sorted(CONTRACT))
def test_section_5_signatures_are_kept(name):
    fn, expected = CONTRACT[name]
    assert signature_problems(fn, expected) == []


def test_the_signature_check_catches_changes():
    def swapped(camera, log, exposure, grid=(3, 4), distance=None):
        """psf_field with log and camera swapped."""

    def no_default(log, camera, exposure, grid=(3, 4), distance=1.0, *, extra):
        """psf_field with another default and a new required argument."""

    expected = CONTRACT["psf_field"][1]
    assert signature_problems(swapped, expected)[0].startswith("parameters ['camera', 'log'")
    assert signature_problems(no_default, expected) == [
        "distance: default 1.0, section 5 says None", "parameters added after section 5's need defaults: ['extra']"]


def test_subpackages_are_reachable_after_importing_torchdeblur_alone():
    # a fresh interpreter: in this one other tests may have imported the modules already
    code = "import torchdeblur as td; print(callable(td.data.degrade), len(td.deconv.METHODS) > 0, callable(td.imu.read_imu))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["True", "True", "True"], out.stderr
