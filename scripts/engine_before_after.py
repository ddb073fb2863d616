"""The same calls on two trees of torchdeblur: the engine's before/after, on one machine, one run.

For each tree (``--old ROOT`` and this one) a subprocess imports that tree's package and times,
at 768 x 1024 RGB with a 3 x 4 field of the synthetic hand shake (short PSFs, k = 19, and long
ones, k = 63): the FFT floor, ``spatially_variant_blur`` and its adjoint (medians of 3), and one
run each of ``deblur_field`` with ``wiener``, ``hyper_laplacian`` (its defaults: per region
below k = 45, the field operator from there) and ``richardson_lucy`` (25 iterations). Writes
``scripts/results/engine_before_after.md``. The old tree is any checkout, e.g.

    git worktree add /tmp/oldtree d863fad
    flock /tmp/torchdeblur-bench.lock python scripts/engine_before_after.py --old /tmp/oldtree
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCENES = [("short PSFs", (0.08, 0.08, 0.03)), ("long PSFs", (0.3, 0.3, 0.1))]
CALLS = ["floor", "blur", "adjoint", "wiener", "hyper_laplacian", "richardson_lucy"]

CHILD = r'''
import json, sys, time
sys.path.insert(0, sys.argv[1])
import torch
from torchdeblur.blur import spatially_variant_blur, spatially_variant_blur_adjoint
from torchdeblur.camera import Camera
from torchdeblur.data import hand_shake
from torchdeblur.deconv import deblur_field
from torchdeblur.psf import psf_field
torch.set_num_threads(2)
def med(f, n=3):
    f(); ts = []
    for _ in range(n):
        t = time.perf_counter(); f(); ts.append(time.perf_counter() - t)
    return sorted(ts)[n // 2]
def once(f):
    t = time.perf_counter(); f(); return time.perf_counter() - t
out = []
for rms in json.loads(sys.argv[2]):
    size = (768, 1024)
    cam = Camera.from_profile("iphone13-wide", image_size=size)
    field = psf_field(hand_shake(duration=1.0, seed=0, rms=rms), cam, (0.4, 0.5), grid=(3, 4))
    x = torch.rand(1, 3, *size, generator=torch.Generator().manual_seed(0))
    row = {"k": field.kernel_size, "floor": med(lambda: torch.fft.irfft2(torch.fft.rfft2(x), s=size)),
           "blur": med(lambda: spatially_variant_blur(x, field)), "adjoint": med(lambda: spatially_variant_blur_adjoint(x, field))}
    for m, kw in [("wiener", {}), ("hyper_laplacian", {}), ("richardson_lucy", {"num_iter": 25})]:
        row[m] = once(lambda: deblur_field(x, field, m, **kw))
    out.append(row)
print(json.dumps(out))
'''


def measure(root: Path) -> list:
    rms = json.dumps([list(r) for _, r in SCENES])
    done = subprocess.run([sys.executable, "-c", CHILD, str(root), rms], check=True, capture_output=True, text=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    from _scenes import write_results

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--old", required=True, help="root of the old tree (a checkout or git worktree)")
    ap.add_argument("--out", default=str(ROOT / "scripts" / "results" / "engine_before_after.md"))
    args = ap.parse_args(argv)
    old_rev = subprocess.run(["git", "-C", args.old, "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
    new_rev = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
    start = time.perf_counter()
    before, after = measure(Path(args.old)), measure(ROOT)
    lines = ["# The engine, before and after (same machine, same run)", "",
             f"`python scripts/engine_before_after.py --old <tree at {old_rev}>` against {new_rev} (plus the working "
             f"tree), {time.strftime('%Y-%m-%d')}, 2 threads; 768 x 1024 RGB, 3 x 4 field of the synthetic hand shake. "
             "Seconds (the floor, blur and adjoint medians of 3; the deconvolvers one run each).", ""]
    for (title, _), b, a in zip(SCENES, before, after):
        lines += [f"## {title}, k = {a['k']}", "", "| call | before (s) | after (s) | after / before |", "|---|---:|---:|---:|"]
        for call in CALLS:
            lines.append(f"| {call} | {b[call]:.3f} | {a[call]:.3f} | {a[call] / b[call]:.2f} |")
        lines.append("")
    lines.append(f"Whole run: {time.perf_counter() - start:.0f} s.")
    write_results(args.out, "\n".join(lines) + "\n", echo=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
