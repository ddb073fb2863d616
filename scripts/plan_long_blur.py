"""The plan's grid on long real-like blur, before and after issue 32: its worst path error and its time.

The photos of ``scripts/_long_blur.py`` (the real billiards frame, 60 ms of real hand shake with
a 30 ms rolling-shutter readout, lamps, ISO 200 noise, JPEG 90), restored by
:func:`torchdeblur.restore` with the default pipeline and ``info=PhotoInfo()`` (a photo: the
photo method, its 30 s time budget): *before* by the library at commit ``BEFORE`` (extracted
with ``git archive`` into a temporary folder and run in a child process), *after* by this
working tree. For each: the grid the plan chose, its RMS and worst path error over the plan's
9 x 9 probe (the worst sits at the image's corners), the plan's estimate, the measured
deconvolution time and the PSNR of the result (interior, encoded, clipped) against the sharp
frame. 1 torch thread in both.

Then, for the 1080p photos, what each grid gives the new default photo method (Richardson-Lucy
with its multiscale start, the weight and the saturation mask as :func:`torchdeblur.restore`
sets them): PSNR and time per grid, beside its worst path error as a fraction of the blur (the
evidence for :data:`~torchdeblur.plan.ACCURACY_FRACTION`).

Writes ``scripts/results/plan_long_blur.md``.

    flock /tmp/torchdeblur-bench.lock python scripts/plan_long_blur.py [--scenes ...]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tarfile
import tempfile
import time
from io import BytesIO
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import _long_blur as lb  # noqa: E402
from _scenes import write_results  # noqa: E402

BEFORE = "cb36914fa1c1ca946bd52d6dacf4fb25cc249d8c"
"""The library before issue 32 (its plan: 2 x 2 with 73.5 px worst path error on the 1080p photo)."""

CHILD = r"""
import json, sys, time, torch
torch.set_num_threads(1)
import torchdeblur as td
from torchdeblur.io import PhotoInfo
from torchdeblur.metrics import psnr
from torchdeblur.pipeline.cost import speeds
data = torch.load(sys.argv[1], weights_only=False)
log = td.ImuLog(time=data["time"], gyro=data["gyro"])
cam = td.Camera(focal_length_mm=data["focal_mm"], pixel_size_mm=0.0017, image_size=tuple(data["size"]),
                readout_time=data["readout"])
t0 = time.perf_counter()
result = td.restore(data["photo"], log, cam, tuple(data["exposure"]), info=PhotoInfo())
seconds = time.perf_counter() - t0
grid = next(d for d in result.plan.decisions if d.name == "grid")
print(json.dumps(dict(grid=list(result.plan.grid), rms=grid.error_px, reason=grid.reason,
                      estimate=result.plan.cost.seconds, seconds=seconds, deconvolution=result.seconds["deconvolution"],
                      psnr=float(psnr(result.image.clamp(0, 1), data["sharp"], crop=data["crop"])),
                      method=next((d.choice for d in result.plan.decisions if d.name == "method"), None),
                      speeds=list(speeds()))))
"""


def library_at(commit: str, folder: Path) -> Path:
    """The package at ``commit``, extracted into ``folder`` (``git archive``: the repository is left as it is)."""
    data = subprocess.run(["git", "-C", str(ROOT), "archive", commit, "torchdeblur", "configs", "pyproject.toml"],
                          capture_output=True, check=True).stdout
    with tarfile.open(fileobj=BytesIO(data)) as tar:
        tar.extractall(folder)
    return folder


def worst_of(log, cam, grid) -> float:
    """The worst path error of ``grid`` over the plan's probe (the same measurement before and after)."""
    import torchdeblur as td

    plan = td.make_plan(log, cam, lb.EXPOSURE, grids=[tuple(grid)], method="richardson_lucy")
    reason = next(d for d in plan.decisions if d.name == "grid").reason
    return float(reason.split(" px at worst")[0].split("(")[-1])


def grid_sweep(scenes) -> str:
    """PSNR and time of the default photo method on each grid (this working tree), the worst path error beside."""
    import torchdeblur as td
    from torchdeblur.color import linear_to_srgb, srgb_to_linear
    from torchdeblur.deconv.saturation import saturation_mask
    from torchdeblur.metrics import psnr
    from torchdeblur.regularisation import REGULARISERS, effective_noise

    torch.set_num_threads(1)
    cfg = td.pipeline.PipelineConfig.load("default")
    lines = ["| photo | grid | RMS path error (px) | worst (px) | worst / blur | deconvolution (s) | PSNR (dB) | load |",
             "|---|---|---:|---:|---:|---:|---:|---:|"]
    for name in scenes:
        spec = lb.SCENES[name]
        y, sharp, log, cam = lb.scene(spec)
        lin = srgb_to_linear(y)
        trusted = saturation_mask(lin, "auto")
        blur = td.make_plan(log, cam, lb.EXPOSURE, grids=[(1, 1)]).blur_px
        weight = None
        for grid in ((2, 2), (3, 4), (6, 8), (12, 16), (24, 32)):
            field = td.psf_field(log, cam, lb.EXPOSURE, grid, max_step=cfg.max_step)
            if weight is None:  # the noise measured once, on the 2 x 2 field, as restore would on its own
                eff, _, _ = effective_noise(lin, field, cfg.psf_uncertainty, trusted)
                weight = REGULARISERS["richardson_lucy"](float(eff.max()), cfg.psf_uncertainty)["weight"]
            t0 = time.perf_counter()
            out = td.deconv.richardson_lucy_field(lin, field, weight, saturation=trusted, **cfg.photo_method_options)
            seconds = time.perf_counter() - t0
            p = float(psnr(linear_to_srgb(out.clamp(0, 1)), sharp, crop=32))
            plan = td.make_plan(log, cam, lb.EXPOSURE, grids=[grid], method="richardson_lucy")
            d = next(d for d in plan.decisions if d.name == "grid")
            worst = float(d.reason.split(" px at worst")[0].split("(")[-1])
            lines.append(f"| {name} | {grid[0]}x{grid[1]} | {d.error_px:.3g} | {worst:.3g} | {worst / blur:.1%} | "
                         f"{seconds:.1f} | {p:.2f} | {os.getloadavg()[0]:.1f} |")
            print(lines[-1], flush=True)
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", nargs="*", default=list(lb.SCENES))
    ap.add_argument("--out", default=str(ROOT / "scripts" / "results" / "plan_long_blur.md"))
    args = ap.parse_args(argv)
    t_start = time.perf_counter()
    load0 = os.getloadavg()[0]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        before = library_at(BEFORE, Path(tmp) / "before")
        for name in args.scenes:
            spec = lb.SCENES[name]
            y, sharp, log, cam = lb.scene(spec)
            case = Path(tmp) / f"{name}.pt"
            torch.save(dict(photo=y, sharp=sharp, time=log.time, gyro=log.gyro, size=list(spec.size),
                            focal_mm=cam.focal_length_mm, readout=cam.readout_time, exposure=list(lb.EXPOSURE),
                            crop=32 if spec.size[0] <= 1200 else 64), case)
            for label, path in (("before", before), ("after", ROOT)):
                # a fresh cache per library: each plans with speeds it measured itself, in the same conditions
                env = dict(os.environ, PYTHONPATH=str(path), OMP_NUM_THREADS="1",
                           TORCHDEBLUR_CACHE_DIR=str(Path(tmp) / f"cache-{label}"))
                out = subprocess.run([sys.executable, "-c", CHILD, str(case)], capture_output=True, text=True, env=env,
                                     cwd=tmp, check=True)
                r = json.loads(out.stdout.strip().splitlines()[-1])
                r.update(scene=name, label=label, worst=worst_of(log, cam, r["grid"]), load=os.getloadavg()[0])
                rows.append(r)
                print(f"{name} {label}: grid {r['grid']}, {r['rms']:.3g} px RMS, est. {r['estimate']:.3g} s, "
                      f"deconvolution {r['deconvolution']:.1f} s, {r['psnr']:.2f} dB (load {r['load']:.1f})", flush=True)
    sweep = grid_sweep([n for n in args.scenes if "12mp" not in n])
    lines = ["| photo | library | grid | path error RMS (px) | worst (px) | plan's estimate (s) | deconvolution measured (s) "
             "| whole restore (s) | PSNR (dB) | load |", "|---|---|---|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(f"| {r['scene']} | {r['label']} | {r['grid'][0]}x{r['grid'][1]} | {r['rms']:.3g} | "
                     f"{r['worst']:.3g} | {r['estimate']:.3g} | {r['deconvolution']:.1f} | "
                     f"{r['seconds']:.1f} | {r['psnr']:.2f} | {r['load']:.1f} |")
    reasons = [f"- **{r['scene']}, {r['label']}** ({r['method'] or 'photo method'}): {r['reason']}" for r in rows]
    text = (f"# The plan's grid on long blur, before and after\n\n{' '.join(__doc__.split(chr(10) + chr(10))[1].split())}\n\n"
            f"``BEFORE`` = {BEFORE}. torch {torch.__version__}; load {load0:.1f} at the start (other sessions' work "
            f"shared the 2 cores); total {time.perf_counter() - t_start:.0f} s.\n\n" + "\n".join(lines)
            + "\n\nThe grid decisions in full:\n\n" + "\n".join(reasons)
            + "\n\n## Each grid with the new default photo method\n\n" + sweep + "\n")
    write_results(args.out, text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
