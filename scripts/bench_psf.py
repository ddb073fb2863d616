"""Benchmark psf_field: 0.1 s of hand shake at 100 Hz, 12 MP camera, 3x4 and 48x64 grids.

Prints the median of several runs and, as the baseline measured in the same run, the seed's
way of building the same 3x4 field (a Python loop of per-point homographies and per-point
``pixelate``), timed once on a shortened path. Writes the table to
``scripts/results/bench_psf.md`` (``--out``). The dense grid misses its target: 3072 kernels of
79 x 79 are 77 MB to write, and zeroing and splatting them dominates.

    python scripts/bench_psf.py [--repeats 9] [--out scripts/results/bench_psf.md]
"""

import argparse
import math
import time
from pathlib import Path

import numpy as np
import torch

from torchdeblur.camera import Camera
from torchdeblur.data import hand_shake
from torchdeblur.psf import psf_field

from _scenes import median_time

RESULTS = Path(__file__).resolve().parent / "results"
TARGETS_S = {(3, 4): 0.020, (48, 64): 0.200}  # the PSF stage was built to these: 20 ms for 3 x 4, 200 ms for 48 x 64


def seed_like_field(field):
    """The seed's inner loop shape: one 3x3 product and one dict-based splat per point."""
    paths = field.paths.numpy()
    gh, gw, s, _ = paths.shape
    k = field.kernel_size
    for i in range(gh):
        for j in range(gw):
            m = np.zeros((k + 2, k + 2))
            for du, dv in paths[i, j]:
                h = np.eye(3)
                q = h @ np.array([du, dv, 1.0])
                x, y = q[0] / q[2] + k // 2 + 1, q[1] / q[2] + k // 2 + 1
                x0, y0 = math.floor(x), math.floor(y)
                fx, fy = x - x0, y - y0
                for (ry, rx), wgt in {(0, 0): (1 - fx) * (1 - fy), (0, 1): fx * (1 - fy), (1, 0): (1 - fx) * fy, (1, 1): fx * fy}.items():
                    m[y0 + ry, x0 + rx] += wgt


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=9)
    parser.add_argument("--out", type=Path, default=RESULTS / "bench_psf.md", help="markdown file to write")
    args = parser.parse_args()
    torch.set_num_threads(2)
    cam = Camera.from_profile("iphone13-wide")  # 3024 x 4032, f = 3000 px
    log = hand_shake(duration=1.0, rate=100.0, seed=0)
    exposure = (0.40, 0.50)
    rows = []
    for grid, target in TARGETS_S.items():
        field = psf_field(log, cam, exposure, grid=grid)
        med = median_time(lambda: psf_field(log, cam, exposure, grid=grid), args.repeats)
        rows.append((grid, field.kernel_size, field.meta["samples"], med, target))
    small = psf_field(log, cam, exposure, grid=(3, 4))
    t0 = time.perf_counter()
    seed_like_field(small)
    seed_time = time.perf_counter() - t0
    lines = [
        "# PSF stage speed (`python scripts/bench_psf.py`)",
        "",
        f"camera {cam.name} {cam.image_size}, f = {cam.focal_px:.0f} px, exposure {exposure[1] - exposure[0]:.2f} s of "
        f"`data.hand_shake(seed=0)` at 100 Hz, threads {torch.get_num_threads()}, medians of {args.repeats} runs",
        "",
        "| grid | k | path samples | median (ms) | target (ms) |",
        "|---|---|---|---|---|",
    ]
    lines += [f"| {grid[0]}x{grid[1]} | {k} | {s} | {med * 1e3:.1f} | {target * 1e3:.0f} |" for grid, k, s, med, target in rows]
    lines += ["", f"baseline, same run: a per-point Python splat of the 3x4 paths (the seed's loop shape, splat only): "
              f"{seed_time * 1e3:.1f} ms"]
    text = "\n".join(lines) + "\n"
    print(text, end="")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text)
    print(f"written to {args.out}")


if __name__ == "__main__":
    main()
