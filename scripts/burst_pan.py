"""What holds the steady pan's burst back: the noise, or the PSF field? (issue 30)

``burst_study.py``'s steady pan (seed 0: 3 frames of 298-310 px of blur, the reference in the
middle) gains +0.20 dB over its single frame, where the issue asks +1 and the linear oracle of
``burst_bound.py`` holds +1.40 (+0.83 of it from averaging the noise alone). Two tests, each
against the study's own single frame and burst (``burst_study.single`` and ``burst_study.burst``,
the true camera, the weight from the noise alone):

- **the noise**: the same pan rendered with 3 times the photons (and the read noise over
  ``sqrt 3``), the noise a 3-frame average of these nearly equal blurs would have, restored
  alone. If the single frame were held back by its noise, this is what the burst's averaging
  could buy;
- **the field**: single frame and burst on a 12 x 16 field instead of the study's 4 x 6 (on
  these rotations the streak grows about 1.5 times from the centre to the left and right edges,
  which 4 x 6 cells blend coarsely); both extrapolated (``accelerate=True``, the study's best
  burst variant), 80 iterations.

Times are wall seconds on 2 threads up to each count, scoring left out; PSNR / SSIM over the
interior as in the study.

Writes ``scripts/results/burst_pan.md``; about 25 minutes.

    flock /tmp/torchdeblur-bench.lock python scripts/burst_pan.py
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import _real_bursts as rb  # noqa: E402
import burst_study as bs  # noqa: E402
from _scenes import write_results  # noqa: E402

FINE_GRID = (12, 16)
EXTRAPOLATED = ((bs.SINGLE_MULTISCALE, {"levels": "auto", "accelerate": True}, "+acc"),)
"""The single frame's runs on the fine grid: the study's extrapolated multiscale schedule."""
BURST_COUNTS = (10, 20, 40, 80)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=ROOT.parent / "shared" / "data")
    ap.add_argument("--out", type=Path, default=ROOT / "scripts" / "results" / "burst_pan.md")
    args = ap.parse_args(argv)
    torch.set_num_threads(2)
    start = time.perf_counter()
    _, panned, t0, _, _ = rb.study_motion(args.data / "phone_shake_gyro" / "gyro_train.txt", 0)
    pan = rb.render(panned, 3, start=t0, seed=10, truth_of=[1])
    quiet = rb.render(panned, 3, start=t0, seed=10, truth_of=[1], photons=3 * rb.PHOTONS,
                      read_sigma=rb.READ_SIGMA / 3**0.5)
    k, frames = 1, [0, 1, 2]
    single_counts = list(bs.SINGLE_ITERATIONS) + [f"{n}{x}" for x in ("+ms", "+acc") for n in bs.SINGLE_MULTISCALE]
    acc_counts = [f"{n}+acc" for n in bs.SINGLE_MULTISCALE]
    runs = [
        ("single frame", bs.GRID, "x1", bs.single(pan, k), single_counts),
        ("single frame", bs.GRID, "x3", bs.single(quiet, k), single_counts),
        ("burst, extrapolated", bs.GRID, "x1", bs.burst(pan, k, frames, counts=BURST_COUNTS, accelerate=True), BURST_COUNTS),
        ("single frame, extrapolated", FINE_GRID, "x1", bs.single(pan, k, EXTRAPOLATED, FINE_GRID), acc_counts),
        ("burst, extrapolated", FINE_GRID, "x1", bs.burst(pan, k, frames, counts=BURST_COUNTS, grid=FINE_GRID,
                                                           accelerate=True), BURST_COUNTS),
    ]
    lines = ["| restore | grid | photons | best: dB / SSIM (count, s) | dB (s) at each count |", "|---|---|---|---|---|"]
    best = {}
    for name, grid, photons, res, counts in runs:
        b = res["runs"][res["best"]]
        best[(name, grid, photons)] = b
        lines.append(f"| {name} | {grid[0]} x {grid[1]} | {photons} | {b[0]:.2f} / {b[1]:.3f} ({res['best']} it., "
                     f"{b[2]:.0f} s) | {bs.counts_cell(res['runs'], counts)} |")
        print(lines[-1], flush=True)
    coarse, fine = bs.GRID, FINE_GRID
    quiet_gain = best[("single frame", coarse, "x3")][0] - best[("single frame", coarse, "x1")][0]
    coarse_gain = best[("burst, extrapolated", coarse, "x1")][0] - best[("single frame", coarse, "x1")][0]
    fine_gain = best[("burst, extrapolated", fine, "x1")][0] - best[("single frame, extrapolated", fine, "x1")][0]
    text = "\n".join([
        "# The steady pan: noise or field? (`python scripts/burst_pan.py`)", "",
        " ".join(__doc__.split("\n\n")[1].split()), "",
        f"Pan of ``burst_study.py``, seed 0, blur {', '.join(f'{v:.0f}' for v in pan.blur_px)} px; "
        f"{time.strftime('%Y-%m-%d')}, 2 threads, {time.perf_counter() - start:.0f} s in all.", "",
        *lines, "",
        f"- Three times the photons give the single frame {quiet_gain:+.2f} dB: its restore is not held back by its noise, "
        "so averaging the noise of nearly equal blurs has little to give it.",
        f"- The burst over the single frame: {coarse_gain:+.2f} dB on {coarse[0]} x {coarse[1]} cells, {fine_gain:+.2f} dB on "
        f"{fine[0]} x {fine[1]} (the best of each's extrapolated counts); the finer field raises both.", "",
    ])
    write_results(args.out, text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
