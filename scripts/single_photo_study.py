"""Can one blurred photo tell its own time offset and gyro scale? A measurement, not a feature.

Usage (from the repository root): ``python scripts/single_photo_study.py [--cases 3]
[--out scripts/results/single_photo_study.md]``.

For a photo rendered as in ``scripts/calibration_study.py`` (one frame, 360 x 480, real shake log,
noise and JPEG 90), the photo is deblurred (Wiener, 6 x 8 PSF grid) with the field of a camera
whose time offset runs over the true one +- 40 ms (and, separately, whose gyro scale runs over
0.8 ... 1.25), and two no-reference scores of each result are computed: the normalised sparsity
``|grad x|_1 / |grad x|_2`` (Krishnan, Tay, Fergus, CVPR 2011; lower = sharper) and the
PSNR against the true sharp frame (the score a single-photo method would need to track).
Where the score's minimum lies far from the truth, single-photo refinement does not work.
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np
import torch

import torchdeblur as td
from _bursts import render_burst, study_setup
from _scenes import photo, write_results

SIZE, MARGIN, NOISE, JPEG, GRID = (360, 480), 40, 2.0 / 255, 90, (6, 8)
OFFSETS = np.arange(-0.04, 0.0401, 0.005)
SCALES = np.array([0.8, 0.9, 1.0, 1.1, 1.25])


def sparsity(x: torch.Tensor) -> float:
    """``|grad x|_1 / |grad x|_2`` over both directions and channels."""
    g = torch.cat([(x[..., 1:, :] - x[..., :-1, :]).flatten(), (x[..., :, 1:] - x[..., :, :-1]).flatten()])
    return float(g.abs().sum() / g.norm())


def main(argv=None) -> None:
    args, full, nominal = study_setup(argv, __doc__.splitlines()[0], cases=3, seed=7, results="single_photo_study.md", size=SIZE)
    rng = np.random.default_rng(args.seed)
    lines = ["# Single-photo refinement of time offset and gyro scale (`python scripts/single_photo_study.py`)", "",
             __doc__.split("\n\n", 2)[2].strip(), ""]
    t_all = time.perf_counter()
    for k in range(args.cases):
        start = float(rng.uniform(full.time[0] + 5, full.time[0] + 170))
        exposure = 0.03
        log = full.slice(start - 0.3, start + 0.5)
        true = replace(nominal, time_offset=float(rng.uniform(-0.03, 0.03)), readout_time=0.01, gyro_scale=float(rng.uniform(0.85, 1.2)))
        scene = photo((SIZE[0] + 2 * MARGIN, SIZE[1] + 2 * MARGIN), ("astronaut", "coffee", "rocket")[k % 3]).float()
        blurred = render_burst(scene, log, true, [start], exposure, margin=MARGIN, noise_sigma=NOISE, jpeg_quality=JPEG,
                               seed=k).double()
        sharp = render_burst(scene, log, true, [start], 0.0, margin=MARGIN).double()

        def score(cam):
            field = td.psf_field(log, cam, exposure=(start, start + exposure), grid=GRID, dtype=torch.float64)
            x = td.deblur(blurred, field, method="wiener").clamp(0, 1)
            return sparsity(x), float(td.psnr(x, sharp)), float(field.meta["max_displacement_px"])

        lines += [f"## case {k}: true offset {true.time_offset * 1e3:+.1f} ms, scale {true.gyro_scale:.3f}, readout 10 ms, "
                  f"exposure {exposure * 1e3:.0f} ms", "",
                  "| offset - true, ms | sparsity | PSNR dB | longest path px |", "|---|---|---|---|"]
        rows = [(d, *score(replace(true, time_offset=true.time_offset + d))) for d in OFFSETS]
        lines += [f"| {d * 1e3:+.0f} | {s:.4f} | {p:.2f} | {m:.1f} |" for d, s, p, m in rows]
        best_s = rows[int(np.argmin([r[1] for r in rows]))][0]
        best_p = rows[int(np.argmax([r[2] for r in rows]))][0]
        lines += ["", f"sparsity minimum at {best_s * 1e3:+.0f} ms, PSNR maximum at {best_p * 1e3:+.0f} ms from the truth", "",
                  "| gyro scale / true | sparsity | PSNR dB | longest path px |", "|---|---|---|---|"]
        rows = [(g, *score(replace(true, gyro_scale=true.gyro_scale * g))) for g in SCALES]
        lines += [f"| {g:.2f} | {s:.4f} | {p:.2f} | {m:.1f} |" for g, s, p, m in rows]
        best_s = rows[int(np.argmin([r[1] for r in rows]))][0]
        best_p = rows[int(np.argmax([r[2] for r in rows]))][0]
        lines += ["", f"sparsity minimum at scale x{best_s:.2f}, PSNR maximum at x{best_p:.2f} of the truth", ""]
        print(f"case {k} done, {time.perf_counter() - t_all:.0f} s", flush=True)
    lines.append(f"Total run time {time.perf_counter() - t_all:.0f} s.")
    write_results(args.out, "\n".join(lines) + "\n", echo=True)


if __name__ == "__main__":
    main()
