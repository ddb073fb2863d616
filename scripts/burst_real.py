"""The burst restore on the real iPhone video, scored leave-one-out, and a 12 MP burst through the CLI (issue 30).

**Leave-one-out on ``../shared/data/realshake_iphone_billiards``** (no ground truth): for each of
10 reference frames ``k``, the burst restore from frames ``k - 1, k, k + 1``
(:func:`torchdeblur.restore_burst`) and the single-frame restore of ``k`` (:func:`torchdeblur.restore`,
the photo path), both with the camera :func:`torchdeblur.calibrate` fits on frames 4-59 (stamps taken
as mid-exposure), each scored by :func:`torchdeblur.consistency` on frame ``k + 2`` (``k - 2`` where
``k + 2`` is past the video), a frame neither used: the restoration carried to it and blurred by its
motion must predict it, on the pixels the frames say the rotation model predicts.

**12 MP through the command line**: three 3024 x 4032 frames rendered from a linear mosaic scene with
real shake (``_real_bursts``; 60-120 px of blur, 20 ms, 25 ms readout, noise, JPEG 90) written as
JPEGs, restored by ``torchdeblur deblur F1 F2 F3 --frame-times FILE --reference F2`` in a fresh
process; its wall time and peak resident memory (``getrusage`` of the child).

Writes ``scripts/results/burst_real.md``.

    flock /tmp/torchdeblur-bench.lock python scripts/burst_real.py
"""

from __future__ import annotations

import argparse
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import torchdeblur as td  # noqa: E402
from torchdeblur.evaluation.consistency import ConsistencyScorer  # noqa: E402

import _billiards as B  # noqa: E402
import _real_bursts as rb  # noqa: E402
from _scenes import write_results  # noqa: E402

REFERENCES = (16, 19, 21, 24, 28, 32, 37, 42, 48, 56)


def leave_one_out(refs) -> tuple:
    log, stamps, exposure, _, paths, cal, _ = B.calibrated(Path("/tmp/torchdeblur-burst-real"))
    cam = cal.camera
    rows = []
    for k in refs:
        held = k + 2 if k + 2 < len(paths) else k - 2
        idx = [k - 1, k, k + 1]
        t0 = time.perf_counter()
        burst = td.restore_burst([paths[j] for j in idx], log, cam, frame_times=stamps[idx], exposure_time=exposure,
                                 reference=1, frame_times_at="middle")
        t_burst = time.perf_counter() - t0
        image, info = td.read_image(paths[k])
        start = float(stamps[k]) - 0.5 * exposure
        t0 = time.perf_counter()
        single = td.restore(image, log, cam, (start, start + exposure), info=info)
        t_single = time.perf_counter() - t0
        single_image = single.image[0] if single.image.ndim == 4 else single.image
        pair = [paths[k], paths[held]]
        scorer = ConsistencyScorer(pair, log, cam, stamps[[k, held]], exposure, reference=0, frame_times_at="middle")
        scores = {name: scorer.score(x) for name, x in (("blurred", image), ("single", single_image),
                                                        ("burst", burst.image))}
        rows.append((k, held, single.plan.blur_px, scores, t_single, t_burst, burst))
        print(k, {n: round(s.psnr_db, 2) for n, s in scores.items()}, flush=True)
    return rows, cal


def twelve_mp(logpath: Path) -> dict:
    size, focal = (3024, 4032), 3150.0
    rng = np.random.default_rng(7)
    t_start = float(rng.uniform(10.0, 150.0))
    base = rb.shake_window(logpath, t_start, 1.0, 1.0)
    t0 = float(base.time[0]) + 0.2
    cam = td.Camera(focal_length_px=focal, image_size=size, readout_time=rb.READOUT)
    gain = rb.gain_for(base, cam, t0 + np.arange(3) / rb.FPS, rb.EXPOSURE, blur=(60.0, 120.0))
    shake = rb.shake_window(logpath, t_start, 1.0, gain)
    b = rb.render(shake, 3, start=t0, size=size, focal_px=focal, margin=300)
    work = Path("/tmp/torchdeblur-burst-12mp")
    work.mkdir(parents=True, exist_ok=True)
    paths = []
    for j, f in enumerate(b.frames):
        from PIL import Image

        p = work / f"frame{j}.jpg"
        Image.fromarray((f.permute(1, 2, 0).numpy() * 255).round().astype(np.uint8)).save(p, quality=95)
        paths.append(str(p))
    np.savetxt(work / "times.txt", b.times, fmt="%.9f")
    shake.to_csv(work / "imu.csv")
    cam.to_profile(work / "camera.yaml")
    argv = [sys.executable, "-m", "torchdeblur.cli", "deblur", *paths, "--imu", str(work / "imu.csv"), "--camera",
            str(work / "camera.yaml"), "--frame-times", str(work / "times.txt"), "--exposure-time", str(rb.EXPOSURE),
            "--reference", paths[1], "-o", str(work / "restored.jpg"), "--force"]
    t = time.perf_counter()
    done = subprocess.run(argv, capture_output=True, text=True)
    seconds = time.perf_counter() - t
    if done.returncode != 0:
        raise RuntimeError(done.stderr)
    peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 2**20  # kB -> GiB
    return {"seconds": seconds, "peak_gib": peak, "blur": b.blur_px, "out": done.stdout.strip().splitlines()}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=ROOT.parent / "shared" / "data")
    ap.add_argument("--out", type=Path, default=ROOT / "scripts" / "results" / "burst_real.md")
    ap.add_argument("--refs", type=int, nargs="+", default=list(REFERENCES))
    args = ap.parse_args(argv)
    torch.set_num_threads(2)
    start = time.perf_counter()
    big = twelve_mp(args.data / "phone_shake_gyro" / "gyro_train.txt")
    print(big["seconds"], big["peak_gib"], flush=True)
    rows, cal = leave_one_out(args.refs)
    lines = [
        "# The burst restore on the real video, and at 12 MP (issue 30)",
        "",
        f"`python scripts/burst_real.py` on {time.strftime('%Y-%m-%d')}, 2 cores, {time.perf_counter() - start:.0f} s; "
        "the setting is the script's docstring.",
        "",
        "## Leave-one-out on the real iPhone video",
        "",
        f"The camera: `td.calibrate` on frames 4-59: {cal.summary().replace(chr(10), '; ')}.",
        "Consistency (dB / gradient correlation) of each restoration of frame k on the held-out frame, "
        "the same mask for all three; times are wall seconds.",
        "",
        "| k | held out | blur px | blurred frame | single frame | burst (k-1, k, k+1) | burst - single, dB | single s | burst s | neighbours' weights |",
        "|---:|---:|---:|---|---|---|---:|---:|---:|---|",
    ]
    for k, held, blur, scores, ts, tb, burst in rows:
        cell = lambda s: f"{s.psnr_db:.2f} / {s.gradient_correlation:.3f}"  # noqa: E731
        weights = ", ".join(f"{w:.2f}" for j, w in sorted(burst.weights.items()) if j != 1)
        lines.append(f"| {k} | {held} | {blur:.0f} | {cell(scores['blurred'])} | {cell(scores['single'])} | "
                     f"{cell(scores['burst'])} | {scores['burst'].psnr_db - scores['single'].psnr_db:+.2f} | {ts:.1f} | {tb:.1f} | "
                     f"{weights} |")
    gains = [r[3]["burst"].psnr_db - r[3]["single"].psnr_db for r in rows]
    lines += ["", f"Mean burst - single: {np.mean(gains):+.2f} dB (median {np.median(gains):+.2f}, "
              f"{sum(g > 0 for g in gains)} of {len(gains)} better).", "",
              "## 12 MP, three frames, through the command line", "",
              f"Frames of {', '.join(f'{x:.0f}' for x in big['blur'])} px of blur; `torchdeblur deblur F1 F2 F3 ...` took "
              f"**{big['seconds']:.1f} s** wall (the process: imports, decoding, the views, the solve, writing) with a "
              f"peak resident memory of **{big['peak_gib']:.2f} GiB**. What it printed:", "", "```", *big["out"], "```", ""]
    write_results(args.out, "\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
