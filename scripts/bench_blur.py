"""Benchmark of spatially_variant_blur on a 12 MP RGB photo, beside the FFT floor.

The floor is one ``torch.fft.rfft2`` + ``irfft2`` of the whole image at a fast padded size
(``H + k - 1``, ``W + k - 1`` rounded up by :func:`torchdeblur._fft.fast_size`), measured in the same
run: what a single, spatially invariant FFT blur costs at least. Medians of several runs,
float32 (and float64 once), 3 x 4 grid, kernels 31 and 61. Also: the engine's two tilings of
the FFT path (window tiles and blocks, :data:`torchdeblur.engine.TILINGS`) against their
modelled work, the direct-vs-FFT crossover that sets ``method="auto"``, and deepinv's
``SpaceVaryingBlur`` when deepinv is importable.

Prints the tables and writes them (markdown) to ``scripts/results/bench_blur.md`` (``--out``).

    flock /tmp/torchdeblur-bench.lock python scripts/bench_blur.py [--runs 3] [--quick]
"""

from __future__ import annotations

import argparse
import resource
import sys
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import torchdeblur.blur as B  # noqa: E402
from torchdeblur._fft import fast_size  # noqa: E402
from torchdeblur.engine import FFT_FROM_KERNEL_SIZE, FieldOperator, transform_work  # noqa: E402
from torchdeblur.field import PSFField  # noqa: E402

from _scenes import random_kernels, write_results  # noqa: E402


def median_time(fn, runs: int) -> float:
    """Upper median (``sorted(times)[runs // 2]``, as :func:`med`) of ``runs`` calls after one
    warm-up; ``_scenes.median_time`` takes the mean of the two middle ones for an even ``runs``."""
    fn()  # warm-up (allocator, FFT plans)
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return sorted(times)[len(times) // 2]


def paired_times(fns, runs: int):
    """Run the callables in turn ``runs`` times (after a warm-up each), so that load from other
    processes hits all alike; return the list of times of each."""
    for fn in fns:
        fn()
    times = [[] for _ in fns]
    for _ in range(runs):
        for fn, ts in zip(fns, times):
            t0 = time.perf_counter()
            fn()
            ts.append(time.perf_counter() - t0)
    return times


def med(ts):
    return sorted(ts)[len(ts) // 2]


def tilings(x, field, overlap, runs):
    """The operator's forward blur by each tiling (built once, spectra cached): seconds, modelled work."""
    rows = []
    kern = field.kernels[None]
    for tiling in ("windows", "blocks"):
        op = FieldOperator(kern, field.image_size, overlap=overlap, tiling=tiling)
        xp = op.pad(x)
        seconds = median_time(lambda: op.forward(xp), runs)
        rows.append((tiling, seconds, transform_work(op.rows, op.cols, tiling) / (x.shape[-2] * x.shape[-1]),
                     len(op.rows) * len(op.cols)))
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--quick", action="store_true", help="a 3 MP image instead of 12 MP")
    ap.add_argument("--main-only", action="store_true", help="only the main table (no tilings, crossover, deepinv)")
    ap.add_argument("--out", default=str(ROOT / "scripts" / "results" / "bench_blur.md"))
    args = ap.parse_args(argv)
    h, w = (1512, 2016) if args.quick else (3024, 4032)
    grid = (3, 4)
    lines = [
        "# spatially_variant_blur benchmark",
        "",
        f"- image 1 x 3 x {h} x {w}, grid {grid[0]}x{grid[1]}, hat windows, border reflect, method auto (FFT at these k)",
        f"- torch {torch.__version__}, {torch.get_num_threads()} threads; medians of {args.runs} runs after one warm-up",
        "- floor: one rfft2 + irfft2 of the image at the fast size of (H + k - 1, W + k - 1), same run,",
        "  runs interleaved with the blur's (floor, blur, adjoint, floor, ...) so that other load hits both",
        "",
        "| dtype | k | overlap | floor median (min) s | FFT size | blur median (min) s | blur / floor, medians (mins) "
        "| adjoint median s |",
        "|---|---:|---:|---:|---|---:|---:|---:|",
    ]
    print("\n".join(lines), flush=True)
    configs = [(torch.float32, 31, 1.0), (torch.float32, 61, 1.0), (torch.float32, 31, 0.5), (torch.float32, 61, 0.5),
               (torch.float32, 61, 0.25), (torch.float64, 61, 1.0)]
    for dtype, k, overlap in configs:
        x = torch.rand(1, 3, h, w, generator=torch.Generator().manual_seed(1), dtype=dtype)
        field = PSFField(kernels=random_kernels(grid, k, dtype), image_size=(h, w))
        sz = (fast_size(h + k - 1), fast_size(w + k - 1))
        fns = [lambda: torch.fft.irfft2(torch.fft.rfft2(x, s=sz), s=sz),
               lambda: B.spatially_variant_blur(x, field, overlap=overlap)]
        if dtype == torch.float32 and overlap == 1.0:
            fns.append(lambda: B.spatially_variant_blur_adjoint(x, field, overlap=overlap))
        times = paired_times(fns, args.runs)
        fl, bl = times[0], times[1]
        adj = f"{med(times[2]):.2f}" if len(times) > 2 else "-"
        row = (f"| {str(dtype).replace('torch.', '')} | {k} | {overlap} | {med(fl):.2f} ({min(fl):.2f}) | {sz[0]}x{sz[1]} | "
               f"{med(bl):.2f} ({min(bl):.2f}) | {med(bl) / med(fl):.2f} ({min(bl) / min(fl):.2f}) | {adj} |")
        lines.append(row)
        print(row, flush=True)
        del x, field

    if args.main_only:
        text = "\n".join(lines + [""])
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(text)
        print(f"written {args.out}")
        return 0

    # the two tilings of the FFT path
    x = torch.rand(1, 3, h, w, generator=torch.Generator().manual_seed(1))
    field = PSFField(kernels=random_kernels(grid, 61, torch.float32), image_size=(h, w))
    breakdown = ["", "## The operator's tilings (float32, k = 61, built once, kernel spectra cached)", "",
                 "| overlap | tiling | pieces | modelled work / image pixels | forward median s | auto picks |",
                 "|---|---|---:|---:|---:|---|"]
    for overlap in (1.0, 0.5):
        picked = FieldOperator(field.kernels[None], (h, w), overlap=overlap).tiling
        for tiling, seconds, work, pieces in tilings(x, field, overlap, args.runs):
            breakdown.append(f"| {overlap} | {tiling} | {pieces} | {work:.2f} | {seconds:.2f} | {picked} |")
            print(breakdown[-1], flush=True)
    lines += breakdown

    # method crossover (sets FFT_FROM_KERNEL_SIZE)
    cross = ["", "## Direct (kornia filter2d) vs FFT, 1 x 3 x 768 x 1024, 3x4 grid (s)", "",
             "| dtype | k | direct | fft | auto picks |", "|---|---:|---:|---:|---|"]
    for dtype in (torch.float32, torch.float64):
        xs = torch.rand(1, 3, 768, 1024, generator=torch.Generator().manual_seed(2), dtype=dtype)
        for k in ((3, 5, 7, 9, 11, 13, 15, 21) if dtype == torch.float32 else (3, 5, 7, 11)):
            f = PSFField(kernels=random_kernels(grid, k, dtype), image_size=(768, 1024))
            d = median_time(lambda: B.spatially_variant_blur(xs, f, method="direct"), args.runs)
            ff = median_time(lambda: B.spatially_variant_blur(xs, f, method="fft"), args.runs)
            auto = "fft" if k >= FFT_FROM_KERNEL_SIZE[dtype] else "direct"
            row = f"| {str(dtype).replace('torch.', '')} | {k} | {d:.3f} | {ff:.3f} | {auto} |"
            cross.append(row)
            print(row, flush=True)
    lines += cross

    try:
        from deepinv.physics import SpaceVaryingBlur  # noqa: F401

        lines += ["", "deepinv is importable: comparison not implemented for its API version here."]
    except Exception as exc:  # noqa: BLE001 - optional comparison only
        lines += ["", f"deepinv's SpaceVaryingBlur: skipped (not importable: {type(exc).__name__}: {exc}). "
                  "`pip install --no-deps deepinv` installs, but it imports torchvision, whose PyPI wheels are "
                  "CUDA builds (0.28.0) or need torch 2.14 (0.29.1); the torch 2.13.0+cpu environment was left alone."]
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024 ** 2
    lines += ["", f"Peak resident memory of the process: {peak:.1f} GiB.", ""]
    text = "\n".join(lines)
    print(lines[-3])
    print(lines[-2])
    write_results(args.out, text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
