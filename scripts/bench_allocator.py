"""glibc's default allocation against reuse_freed_memory, at 12 MP: the same stages in fresh processes.

Each run is a fresh process on the 12 MP RGB scene of ``scripts/bench_engine.py`` (the
``"global"`` scene of :func:`torchdeblur.bench.bench`: 3024 x 4032, 0.1 s of the synthetic hand
shake, a 3 x 4 field). It measures:

- the FFT floor (one ``rfft2`` + ``irfft2``, median of 5);
- the per-region hyper-Laplacian on a 2 x 2 field (the field the plan took in
  ``bench_engine.md``);
- the default Wiener on the 3 x 4 field;
- ``td.restore`` with the default pipeline (the plan's own grid), and its deconvolution's
  seconds beside the pipeline's time budget (which the plan's estimate is to keep);
- the process's peak resident memory.

A run either leaves glibc's ``malloc`` as it is (``default``) or first calls
:func:`torchdeblur.reuse_freed_memory` (``reuse``, what the ``torchdeblur`` command does). The
two modes alternate, ``--repeats`` times each, so that other load on the machine hits both.
Writes ``scripts/results/bench_allocator.md``.

    flock /tmp/torchdeblur-bench.lock python scripts/bench_allocator.py [--repeats 2]
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from _scenes import child_json, repeats_and_out, write_results  # noqa: E402
from torchdeblur.pipeline import PipelineConfig  # noqa: E402

SIZE = (3024, 4032)


def run(mode: str) -> dict:
    """One fresh process in ``mode``; its measurements."""
    code = f"""
import json, resource, sys, time
import torch
sys.path.insert(0, {str(ROOT)!r})
import torchdeblur as td
applied = td.reuse_freed_memory() if {mode!r} == "reuse" else False
from torchdeblur.bench import SCENES, scene_inputs
from torchdeblur.deconv import deblur_field
h, w = {SIZE}
spec = SCENES["global"]
cam, log, field, image, blurred = scene_inputs((h, w), "global")

def timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out

floors = sorted(timed(lambda: torch.fft.irfft2(torch.fft.rfft2(image), s=(h, w)))[0] for _ in range(5))
two = td.psf_field(log, cam, spec["exposure"], grid=(2, 2))
hl, _ = timed(lambda: deblur_field(blurred, two, "hyper_laplacian", solver="regions"))
wiener, _ = timed(lambda: deblur_field(blurred, field, "wiener"))
main, r = timed(lambda: td.restore(blurred, log, cam, spec["exposure"]))
print(json.dumps(dict(applied=applied, floor=floors[2], hl=hl, wiener=wiener, restore=main,
                      deconvolution=r.seconds["deconvolution"], grid="x".join(map(str, r.field.grid)),
                      psnr=float(td.psnr(r.image.clamp(0, 1), image, crop=field.kernel_size)[0]),
                      peak_gb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20)))
"""
    return child_json(code)


def main(argv=None) -> int:
    args = repeats_and_out(argv, __doc__, 2, "bench_allocator")
    start = time.perf_counter()
    rows = []
    for i in range(args.repeats):
        for mode in ("default", "reuse"):
            print(f"run {i + 1} {mode} ...", file=sys.stderr, flush=True)
            rows.append((mode, run(mode)))
    lines = ["# Freed memory reused or given back: 12 MP stages in fresh processes", "",
             f"`python scripts/bench_allocator.py --repeats {args.repeats}`, {time.strftime('%Y-%m-%d')}, runs in "
             "the order listed. Seconds, and as a multiple of the FFT floor measured in the same process; "
             "peak = the process's peak resident memory. `reuse` = `td.reuse_freed_memory()` first (the "
             "`torchdeblur` command's default).", "",
             f"| mode | floor s | HL per region, 2x2 | Wiener, 3x4 | td.restore (plan grid, PSNR) | its deconvolution "
             f"(budget {PipelineConfig.load('default').time_budget:g} s) | peak GB |",
             "|---|---:|---:|---:|---:|---:|---:|"]
    for mode, m in rows:
        f = m["floor"]
        lines.append(f"| {mode}{'' if m['applied'] or mode == 'default' else ' (not applied)'} | {f:.3f} | "
                     f"{m['hl']:.1f} s ({m['hl'] / f:.0f}x) | {m['wiener']:.2f} s ({m['wiener'] / f:.1f}x) | "
                     f"{m['restore']:.1f} s ({m['restore'] / f:.0f}x; {m['grid']}, {m['psnr']:.2f} dB) | "
                     f"{m['deconvolution']:.1f} s | {m['peak_gb']:.2f} |")
        print(lines[-1], flush=True)
    lines.append("")
    for name in ("floor", "hl", "wiener", "restore"):
        ratio = [d[name] / r[name] for (_, d), (_, r) in zip(rows[0::2], rows[1::2])]
        lines.append(f"- {name}: default / reuse, run by run: " + ", ".join(f"{x:.2f}" for x in ratio))
    lines += ["", f"Whole run: {time.perf_counter() - start:.0f} s.", ""]
    write_results(args.out, "\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
