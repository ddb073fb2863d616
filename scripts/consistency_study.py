"""The reference-free consistency score (issue 29): validated where the truth is known, then used on the real video.

**Validation.** Bursts of 5 frames at 540 x 960 (``_real_bursts``: a linear mosaic scene, real
shake from ``phone_shake_gyro`` scaled to 50-125 px of blur, 20 ms exposures at 30 fps, 25 ms
readout, Poisson-Gaussian noise, sRGB, JPEG 90), reference the middle frame. Four candidates for
its restoration, each scored by :class:`torchdeblur.evaluation.consistency.ConsistencyScorer`
against the other four frames (one mask for all, from the frames): the truth, Richardson-Lucy
(30 iterations, the photo's total-variation weight) with the true PSF field, the same with PSFs
20% short (gyro scale 0.8), and the blurred frame itself. The score must rank them in that order;
the truth's PSNR is given beside it.

**The real video** ``../shared/data/realshake_iphone_billiards`` (no ground truth): 10 frames of
20-200 px of blur, each restored by :func:`torchdeblur.restore` (the photo path) with the nominal
camera (the published K, offset 0, readout 0, scale 1, the stamp taken as mid-exposure) and with
the camera :func:`torchdeblur.calibrate` fits on frames 4-59, each scored against its two
neighbours either side; and a figure of one: predicted against the real neighbour, and the mask.

Writes ``scripts/results/consistency_study.md`` and ``consistency_study.png``.

    flock /tmp/torchdeblur-bench.lock python scripts/consistency_study.py
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import torchdeblur as td  # noqa: E402
from torchdeblur.deconv.weights import noise_level  # noqa: E402
from torchdeblur.evaluation.consistency import ConsistencyScorer  # noqa: E402
from torchdeblur.photo.color import srgb_to_linear  # noqa: E402
from torchdeblur.photo.regularisation import REGULARISERS  # noqa: E402

import _billiards as B  # noqa: E402
import _real_bursts as rb  # noqa: E402
from _scenes import write_results  # noqa: E402

SIZE = (540, 960)
FOCAL = 750.0
CANDIDATES = ("truth", "true PSFs", "PSFs 20% short", "blurred")


def validation(seeds, logpath) -> list:
    rows = []
    for seed in seeds:
        rng = np.random.default_rng(100 + seed)
        t_start = float(rng.uniform(10.0, 150.0))
        base = rb.shake_window(logpath, t_start, 1.0, 1.0)
        t0 = float(base.time[0]) + 0.2
        cam = td.Camera(focal_length_px=FOCAL, image_size=SIZE, readout_time=rb.READOUT)
        gain = rb.gain_for(base, cam, t0 + np.arange(5) / rb.FPS, rb.EXPOSURE, blur=(50.0, 125.0))
        b = rb.render(rb.shake_window(logpath, t_start, 1.0, gain), 5, start=t0, seed=seed, truth_of=[2], size=SIZE,
                      focal_px=FOCAL, margin=100)
        k = 2
        t1 = time.perf_counter()
        scorer = ConsistencyScorer(b.frames, b.log, b.camera, b.times, b.exposure, reference=k, linear=True)
        built = time.perf_counter() - t1
        exposure = (b.times[k], b.times[k] + b.exposure)
        sigma = float(noise_level(srgb_to_linear(b.frames[k:k + 1])).max())
        weight = REGULARISERS["richardson_lucy"](sigma)["weight"]
        fields = {"true PSFs": td.psf_field(b.log, b.camera, exposure, grid=(4, 6)),
                  "PSFs 20% short": td.psf_field(b.log, replace(b.camera, gyro_scale=0.8), exposure, grid=(4, 6))}
        cands = {"truth": b.truth[k], "blurred": b.frames[k]}
        for name, fld in fields.items():
            cands[name] = td.deblur(b.frames[k], fld, "richardson_lucy", linear=True,
                                    options={"num_iter": 30, "weight": weight}).clamp(0, 1)
        scores = {}
        for name in CANDIDATES:
            t1 = time.perf_counter()
            s = scorer.score(cands[name])
            scores[name] = (s, time.perf_counter() - t1, float(td.psnr(cands[name][None], b.truth[k][None], crop=60)))
        order = [scores[n][0].psnr_db for n in CANDIDATES]
        corr = [scores[n][0].gradient_correlation for n in CANDIDATES]
        ranked = order == sorted(order, reverse=True)
        rows.append((seed, b, scores, ranked, corr == sorted(corr, reverse=True), built))
        print(seed, [round(v, 2) for v in order], ranked, flush=True)
    return rows


def real(frames_to_score, figure_path) -> list:
    log, stamps, exposure, nominal, paths, cal, cal_seconds = B.calibrated(Path("/tmp/torchdeblur-consistency-study"))
    cams = {"nominal": (nominal, "middle"), "fitted": (cal.camera, "middle")}
    rows = []
    for k in frames_to_score:
        idx = [j for j in range(k - 2, k + 3) if 4 <= j < len(paths)]
        ref = idx.index(k)
        out = {}
        for name, (cam, at) in cams.items():
            scorer = ConsistencyScorer([paths[j] for j in idx], log, cam, stamps[idx], exposure, reference=ref,
                                       frame_times_at=at)
            start = float(stamps[k]) - 0.5 * exposure
            image, info = td.read_image(paths[k])
            res = td.restore(image, log, cam, (start, start + exposure), info=info)
            restored = res.image[0] if res.image.ndim == 4 else res.image
            out[name] = (scorer.score(restored), scorer.score(image), res.plan.blur_px)
            if name == "fitted" and k == frames_to_score[len(frames_to_score) // 2]:
                out[name][0].plot(figure_path, frame=out[name][0].frames[-1]["index"])
        rows.append((k, out))
        print(k, {n: round(v[0].psnr_db, 2) for n, v in out.items()}, flush=True)
    return rows, cal, cal_seconds


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=ROOT.parent / "shared" / "data")
    ap.add_argument("--out", type=Path, default=ROOT / "scripts" / "results" / "consistency_study.md")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--frames", type=int, nargs="+", default=[16, 19, 21, 24, 28, 32, 37, 42, 48, 57])
    args = ap.parse_args(argv)
    torch.set_num_threads(2)
    start = time.perf_counter()
    val = validation(args.seeds, args.data / "phone_shake_gyro" / "gyro_train.txt")
    lines = [
        "# The consistency score (issue 29)",
        "",
        f"`python scripts/consistency_study.py` on {time.strftime('%Y-%m-%d')}, 2 cores; the setting is the script's "
        "docstring.",
        "",
        "## Validation on synthetic bursts (the truth known)",
        "",
        "5 frames of 540 x 960, reference the middle one, scored against the other four on one mask. "
        "Consistency PSNR (dB) / gradient correlation; the candidate's PSNR against the truth in brackets.",
        "",
        "| burst | blur px | mask (share of each neighbour) | " + " | ".join(CANDIDATES) + " | ranked by PSNR | by gradients |",
        "|---|---|---|" + "---|" * len(CANDIDATES) + "---|---|",
    ]
    for seed, b, scores, ranked, ranked_corr, built in val:
        used = ", ".join(f"{r['used']:.0%}" for r in scores["truth"][0].frames)
        cells = " | ".join(f"{scores[n][0].psnr_db:.2f} / {scores[n][0].gradient_correlation:.3f} "
                           f"({'-' if n == 'truth' else f'{scores[n][2]:.2f}'})" for n in CANDIDATES)
        lines.append(f"| seed {seed} | {', '.join(f'{x:.0f}' for x in b.blur_px)} | {used} | {cells} | "
                     f"{'yes' if ranked else 'NO'} | {'yes' if ranked_corr else 'NO'} |")
    lines += ["", f"Building the scorer (views, alignment, masks) took {np.mean([v[5] for v in val]):.1f} s per burst; "
              f"scoring one candidate {np.mean([s[1] for v in val for s in v[2].values()]):.1f} s."]
    rows, cal, cal_seconds = real(args.frames, args.out.with_suffix(".png"))
    lines += [
        "",
        "## The real video: 10 frames restored with the nominal and the fitted camera",
        "",
        f"The fitted camera ({cal_seconds:.0f} s on frames 4-59): " + cal.summary().replace("\n", "; ") + ".",
        "Each frame restored by `td.restore` (the photo path) and scored against its neighbours k-2..k+2 "
        "(those inside the log); the blurred frame's own score beside it (the same mask).",
        "",
        "| frame | blur px (fitted) | blurred, dB | nominal camera, dB / corr. | fitted camera, dB / corr. |",
        "|---:|---:|---:|---|---|",
    ]
    for k, out in rows:
        n, f = out["nominal"], out["fitted"]
        lines.append(f"| {k} | {f[2]:.0f} | {f[1].psnr_db:.2f} | {n[0].psnr_db:.2f} / {n[0].gradient_correlation:.3f} | "
                     f"{f[0].psnr_db:.2f} / {f[0].gradient_correlation:.3f} |")
    mean = {name: np.mean([out[name][0].psnr_db for _, out in rows]) for name in ("nominal", "fitted")}
    lines += ["", f"Mean: nominal {mean['nominal']:.2f} dB, fitted {mean['fitted']:.2f} dB. "
              f"Total {time.perf_counter() - start:.0f} s.", "",
              "![a real frame: predicted from the restoration, observed, and the mask](consistency_study.png)", ""]
    write_results(args.out, "\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
