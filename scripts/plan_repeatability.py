"""Does the same photo get the same plan in every process? The 12 MP default restore's plan, in fresh processes.

Each run is a fresh process that makes the plan ``td.restore`` makes for the 12 MP RGB tensor of
``scripts/bench_engine.py`` (the ``"global"`` scene of :func:`torchdeblur.bench.bench`: 3024 x
4032, 0.1 s of the synthetic hand shake) with the default pipeline: the hyper-Laplacian, a 30 s
time budget, the plan's own grid. Nothing is deconvolved: the plan alone turns the budget into a
grid with the machine's measured speeds (:func:`torchdeblur.cost.speeds`), so the pick depends
on that measurement. The runs compare:

- ``measured``: every process measures the speeds itself (``TORCHDEBLUR_CACHE_DIR`` empty: no
  cache file, the behaviour before the cache);
- ``cached``: the processes share one cache folder, fresh at the start of the script: the first
  process measures and writes, the others read;

each in glibc's default allocation and after :func:`torchdeblur.reuse_freed_memory` (what the
``torchdeblur`` command does; its speeds are kept under another key). The kinds alternate so that
other load on the machine hits all of them. Writes ``scripts/results/plan_repeatability.md``.

    flock /tmp/torchdeblur-bench.lock python scripts/plan_repeatability.py [--repeats 5]
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from _scenes import child_json, repeats_and_out, write_results  # noqa: E402

SIZE = (3024, 4032)

CHILD = f"""
import json, sys
sys.path.insert(0, {str(ROOT)!r})
import torchdeblur as td
from torchdeblur.bench import SCENES
from torchdeblur.cost import speeds
from torchdeblur.data import hand_shake
from torchdeblur.pipeline import PipelineConfig
if sys.argv[1] == "reuse":
    td.reuse_freed_memory()
spec, cfg = SCENES["global"], PipelineConfig.load("default")
cam = td.Camera.from_profile("iphone13-wide", image_size={SIZE}, readout_time=spec["readout_time"])
log = hand_shake(duration=1.0, seed=0, rms=spec["rms"])
plan = td.make_plan(log, cam, spec["exposure"], field_tolerance=cfg.field_tolerance, method=cfg.method,
                    method_options={{**cfg.method_options, "saturation": "off"}}, channels=3, time_budget=cfg.time_budget)
solver = plan.method_options.get("solver", "")
print(json.dumps(dict(speed=speeds()[0], grid="x".join(map(str, plan.grid)) + (" " + solver if solver else ""),
                      estimate=plan.cost.seconds)))
"""


def run(mode: str, cache: str) -> dict:
    """One fresh process: ``mode`` "default" or "reuse", ``cache`` the cache folder ("" = none)."""
    env = {**os.environ, "TORCHDEBLUR_CACHE_DIR": cache}
    return child_json(CHILD, mode, env=env)


def main(argv=None) -> int:
    args = repeats_and_out(argv, __doc__, 5, "plan_repeatability")
    start = time.perf_counter()
    runs = {}
    with tempfile.TemporaryDirectory(prefix="torchdeblur-plan-cache-") as shared:
        for i in range(args.repeats):
            for mode in ("default", "reuse"):
                for kind, cache in (("measured", ""), ("cached", shared)):
                    print(f"run {i + 1} {mode} {kind} ...", file=sys.stderr, flush=True)
                    runs.setdefault((mode, kind), []).append(run(mode, cache))
    lines = ["# The same photo, the same plan? 12 MP default restore's plan in fresh processes", "",
             f"`python scripts/plan_repeatability.py --repeats {args.repeats}`, {time.strftime('%Y-%m-%d')}, "
             f"{os.cpu_count()} CPUs. Each row: {args.repeats} fresh processes, in the order run (the kinds "
             "alternating); `speed` = the measured seconds per pixel of tile transform the plan used; "
             "`estimate` = the plan's estimate of the deconvolution, against the default pipeline's 30 s budget.", "",
             "| allocator | speeds | speed, 1e-8 s/px | estimate, s | grids picked |", "|---|---|---|---|---|"]
    for (mode, kind), rs in runs.items():
        picks = Counter(r["grid"] for r in rs)
        lines.append(f"| {mode} | {kind} | " + ", ".join(f"{r['speed'] * 1e8:.2f}" for r in rs) + " | "
                     + ", ".join(f"{r['estimate']:.1f}" for r in rs) + " | "
                     + ", ".join(f"{g} x{n}" for g, n in picks.most_common()) + " |")
        print(lines[-1], flush=True)
    lines += ["", f"Whole run: {time.perf_counter() - start:.0f} s.", ""]
    write_results(args.out, "\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
