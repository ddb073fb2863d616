"""The engine at real size: forward blur, adjoint, deconvolvers and the main job against the FFT floor.

Runs :func:`torchdeblur.bench.bench` (what ``torchdeblur bench`` prints) on three scenes and
writes the tables, with peak memory, to ``scripts/results/bench_engine.md``:

- 12 MP RGB (3024 x 4032), 0.1 s of the synthetic hand shake, a 3 x 4 field (k = 65): the
  forward blur and its adjoint, Wiener (its default tiling, window tiles and blocks) and the
  per-region hyper-Laplacian on that field, and
  ``td.restore`` with the default pipeline and the plan's own grid (its 60 s time budget);
- 768 x 1024 RGB, the same scene: every deconvolver's default on the 3 x 4 field;
- 1200 x 1600 RGB, a 25 ms rolling-shutter readout and 0.02 s of fast shake: the dense 24 x 32
  field of 279 px kernels (blur, adjoint), and the default restore.

Each time is the median of ``--repeats`` runs (one run for the deconvolvers and the restore),
with the floor (one ``rfft2`` + ``irfft2`` of the image) measured in the same run.

    flock /tmp/torchdeblur-bench.lock python scripts/bench_engine.py [--repeats 3] [--quick]
"""

from __future__ import annotations

import argparse
import platform
import sys
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from _scenes import write_results  # noqa: E402
from torchdeblur.bench import bench, format_table  # noqa: E402

RUNS = [  # (title, size, scene, methods, restore)
    ("12 MP RGB, 3 x 4 field", (3024, 4032), "global", ["wiener", "wiener:blocks=false", "wiener:blocks=true", "hyper_laplacian:solver=regions"], True),
    ("768 x 1024 RGB, 3 x 4 field", (768, 1024), "global",
     ["wiener", "richardson_lucy", "total_variation", "hyper_laplacian"], True),
    ("1200 x 1600 RGB, rolling shutter, dense 24 x 32 field", (1200, 1600), "rolling", [], True),
]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--quick", action="store_true", help="the 768 x 1024 scene only")
    ap.add_argument("--out", default=str(ROOT / "scripts" / "results" / "bench_engine.md"))
    args = ap.parse_args(argv)
    lines = ["# The engine at real size", "",
             f"`python scripts/bench_engine.py --repeats {args.repeats}` on {platform.machine()}, "
             f"{torch.get_num_threads()} threads, torch {torch.__version__}, {time.strftime('%Y-%m-%d')}. "
             "Times in ms and as a multiple of the FFT floor measured in the same run; peak = resident "
             "memory above what the process held before the stage.", ""]
    start = time.perf_counter()
    for title, size, scene, methods, restore in RUNS:
        if args.quick and size != (768, 1024):
            continue
        print(f"{title} ...", file=sys.stderr, flush=True)
        report = bench(size, scene=scene, methods=methods, restore=restore, repeats=args.repeats,
                       progress=lambda name: print(f"  {name}", file=sys.stderr, flush=True))
        table = format_table(report)
        print(table, flush=True)
        lines += [f"## {title}", "", "```", table, "```", ""]
    lines.append(f"Whole run: {time.perf_counter() - start:.0f} s.")
    write_results(args.out, "\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
