"""How the per-region Wiener filter cuts its regions: error and time of each tiling on one field.

:func:`torchdeblur.deconv.wiener_regions` solves each cell of a field on a tile of the blurred
image and blends the results with the forward model's windows. This script measures what the
choices of :data:`TILINGS` give and cost on the same blurred photos:

- ``auto`` (the default, ``blocks="auto"``): :func:`~torchdeblur.deconv.spatial.wiener_tiling`
  picks ``blocks`` where every probed filter keeps
  :data:`~torchdeblur.deconv.spatial.BLOCKS_CONTAINED` of its response's energy within their
  context and they do less work there, with the least such context from ``2 radius`` (the
  ``auto picks`` column, in radii; the ``share`` column is the least share over the probed
  cells within ``8 radius``), else ``windows``;
- ``windows``: one tile per window, its support (two cells wide for the hat windows,
  ``overlap = 1``) plus ``2 k`` pixels of context (``blocks=False``);
- ``overlap 0.5`` / ``overlap 0.25``: window tiles with narrower ramps between the windows, so
  shorter tiles (``(1 + overlap)`` cells wide);
- ``blocks``: :func:`~torchdeblur.engine.filter_regions`, one transform per block between
  window centres with ``8 radius`` pixels of context (``blocks=True``).

Scenes: ``scripts/error_vs_runtime.py``'s ``short`` and ``long`` hand shake on the grey
``camera`` photo with its 3 x 4 field, blurred by the forward model with 8-bit noise, at
:data:`SCALES` times its 576 x 768 size with the focal length scaled alike (the blur grows with
the photo, 9 to 185 px); then 12 MP (3024 x 4032): the ``long`` scene with the focal length
unchanged (k = 85) and ``torchdeblur bench``'s RGB scene (k = 65). PSNR over the photo less
``k`` pixels at each border; each filter's time is the median of :data:`REPEATS` runs after an
untimed first one, beside the FFT floor (one ``rfft2`` + ``irfft2`` of the photo, median of 3)
measured before it.

    flock /tmp/torchdeblur-bench.lock python scripts/wiener_tilings.py [--quick]

writes ``scripts/results/wiener_tilings.md``.
"""

from __future__ import annotations

import argparse
import platform
import statistics
import sys
import time
import warnings
from pathlib import Path
from typing import Dict, List, Tuple

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import torchdeblur as td  # noqa: E402
from torchdeblur.bench import scene_inputs  # noqa: E402
from torchdeblur.deconv.spatial import BLOCKS_CONTAINED, probe_containment, wiener_field, wiener_tiling  # noqa: E402
from torchdeblur.engine import support_radius  # noqa: E402
from torchdeblur.errors import TorchDeblurWarning  # noqa: E402

import error_vs_runtime as E  # noqa: E402
from _scenes import median_time, write_results  # noqa: E402

TILINGS: Dict[str, dict] = {
    "auto": {},
    "windows": {"blocks": False},
    "overlap 0.5": {"overlap": 0.5, "blocks": False},
    "overlap 0.25": {"overlap": 0.25, "blocks": False},
    "blocks": {"blocks": True},
}
"""The tilings compared, as options of :func:`~torchdeblur.deconv.wiener_regions` (the first is its default)."""
SCALES = (0.8, 1.0, 1.25, 1.5, 1.75, 2.0, 2.5, 3.0)
"""Sizes of the sweep, times ``error_vs_runtime.SIZE`` (576 x 768), the focal length scaled alike."""
QUICK_SCALES = (0.5, 0.75)
REPEATS = 3
"""Timed runs of each filter after its untimed first one (the median is reported)."""


def sweep_scene(name: str, scale: float):
    """``(sharp, noisy, field)`` of the ``name`` scene at ``scale`` times its size and focal length."""
    size = E.scaled(E.SIZE, scale)
    cam = E.camera(size, E.FOCAL * scale)
    sharp = E.photo(size, name="camera", grey=True, dtype=torch.float32)
    field = td.psf_field(E.scene_log(name), cam, E.SCENES[name]["exposure"], E.GRID)
    return sharp, E.seed_noise(td.spatially_variant_blur(sharp, field), generator=0, round_input=False), field


def large_scenes(size: Tuple[int, int]):
    """``[(title, sharp, noisy, field)]`` at ``size``: the long scene (focal length unchanged) and the bench's RGB scene."""
    cam = E.camera(size, E.FOCAL)
    sharp = E.photo(size, name="camera", grey=True, dtype=torch.float32)
    field = td.psf_field(E.scene_log("long"), cam, E.SCENES["long"]["exposure"], E.GRID)
    long = E.seed_noise(td.spatially_variant_blur(sharp, field), generator=0, round_input=False)
    _, _, bench_field, image, blurred = scene_inputs(size, "global")
    return [("long, grey", sharp, long, field), ("bench global, RGB", image, blurred, bench_field)]


def score(sharp, noisy, field) -> Tuple[float, Dict[str, Tuple[float, float]]]:
    """The floor (s) and ``{tiling: (PSNR dB, seconds)}``."""
    k = field.kernel_size
    floor = median_time(lambda: torch.fft.irfft2(torch.fft.rfft2(noisy), s=noisy.shape[-2:]), 3)
    out = {}
    for label, options in TILINGS.items():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", TorchDeblurWarning)
            restored = wiener_field(noisy, field, **options)  # also the warm-up of the timed runs
            seconds = median_time(lambda: wiener_field(noisy, field, **options), REPEATS, warmup=False)
        out[label] = (float(td.psnr(restored.clamp(0, 1), sharp, crop=k)[0]), seconds)
    return floor, out


def row(title: str, size, field, floor: float, result: Dict[str, Tuple[float, float]]) -> str:
    cells = [f"{p:.2f} dB, {t:.2f} s ({t / floor:.1f}x)" for p, t in result.values()]
    tiling, context = wiener_tiling(field, tuple(size))
    picks = f"blocks, {context / support_radius(field.kernels):.1f} r" if tiling == "blocks" else tiling
    return (f"| {title} | {size[0]} x {size[1]} | {field.kernel_size} | {float(probe_containment(field)[-1]):.4f} | "
            f"{picks} | {floor * 1e3:.1f} | " + " | ".join(cells) + " |")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="two small sizes, no 12 MP part (a smoke test)")
    ap.add_argument("--out", default=str(ROOT / "scripts" / "results" / "wiener_tilings.md"))
    args = ap.parse_args(argv)
    torch.manual_seed(0)
    start = time.perf_counter()
    header = ("| scene | size | k | share | auto picks | floor ms | " + " | ".join(TILINGS)
              + " |\n|---|---|---:|---:|---|---:|" + "---:|" * len(TILINGS))
    lines = ["# The per-region Wiener filter's tilings", "",
             f"`python scripts/wiener_tilings.py{' --quick' if args.quick else ''}` on {platform.machine()}, "
             f"{torch.get_num_threads()} threads, torch {torch.__version__}, {time.strftime('%Y-%m-%d')}. "
             f"Each cell: PSNR, the median seconds of {REPEATS} runs (after an untimed one) and its multiple of the "
             "FFT floor measured before it, on a machine shared with other jobs (PSNR is deterministic; times and the floor itself vary between "
             "runs and machines, by about 2x). The tilings and scenes are in the script's docstring; `auto` is the "
             f"default; `share`: the least share of its response's energy a probed cell's filter keeps within the "
             f"blocks' widest context, `8 r` (`auto` takes blocks from {BLOCKS_CONTAINED}, with the least context from "
             "`2 r` that keeps it, where they also do less work; `r`: the kernels' support radius).", "",
             "## The sweep: the blur grows with the photo", "", header]
    diffs: Dict[str, Dict[str, List[float]]] = {}
    for name in ("short", "long"):
        for scale in QUICK_SCALES if args.quick else SCALES:
            sharp, noisy, field = sweep_scene(name, scale)
            floor, result = score(sharp, noisy, field)
            lines.append(row(name, sharp.shape[-2:], field, floor, result))
            print(lines[-1], flush=True)
            base = result["windows"][0]
            for label, (p, _) in result.items():
                diffs.setdefault(name, {}).setdefault(label, []).append(p - base)
    lines += ["", "Mean and range of each tiling's PSNR less the window tiles' over the sweep's sizes:", "",
              "| scene | " + " | ".join(TILINGS) + " |", "|---|" + "---:|" * len(TILINGS)]
    for name, by in diffs.items():
        lines.append(f"| {name} | " + " | ".join(
            f"{statistics.mean(d):+.2f} ({min(d):+.2f} to {max(d):+.2f})" for d in by.values()) + " |")
    if not args.quick:
        lines += ["", "## 12 MP", "", header]
        for title, sharp, noisy, field in large_scenes(E.SIZE_12MP):
            floor, result = score(sharp, noisy, field)
            lines.append(row(title, sharp.shape[-2:], field, floor, result))
            print(lines[-1], flush=True)
    lines += ["", f"Whole run: {time.perf_counter() - start:.0f} s."]
    write_results(args.out, "\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
