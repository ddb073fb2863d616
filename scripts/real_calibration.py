"""The real iPhone video: calibration from its blurred frames against calibration from its ARKit poses.

Usage (from the repository root): ``python scripts/real_calibration.py [--data DIR]
[--out scripts/results/real_calibration.md]``.

``../shared/data/realshake_iphone_billiards`` read as its owner would (``scripts/_billiards.py``):
the log on its own clock (absolute, about 6.6e5 s), the published K as a profile in pixels with
the publishing code's ``cam_R_imu``, frame ``rgb/k`` at ``opencv_poses.csv`` row ``k``'s stamp,
taken as the middle of the first row's exposure (``frame_times_at="middle"``), 10 ms exposures.
``td.calibrate(frames=...)`` fits time offset, readout and gyro scale from the nominal camera
(offset 0, readout 0, scale 1; time-offset search +-60 ms: the log starts 12 ms after frame 0's
stamp, and a frame is used where the log covers it at every offset tried), default settings
otherwise; ``td.calibrate(poses=...)`` fits time offset and gyro scale to ARKit's orientations of
the same frames (its windows of 0.2-0.5 s need 17 poses: a subset shorter than that takes the
poses of the frames either side too, 19 in all, inside the log). The frames' instant that a pose is compared with is the
middle of the middle row's exposure, ``time_offset + readout_time / 2`` after the stamp. Target:
the two within 3 ms and 3 %. Then the whole video with the rotation-only residual, and the
per-pair table of the whole video.
"""

from __future__ import annotations

import tempfile
import time
import warnings
from pathlib import Path

import numpy as np
import torch

import torchdeblur as td
import _billiards as B
from _scenes import write_results

SUBSETS = ((4, 59), (4, 15), (15, 25), (25, 35), (35, 45), (45, 59))
"""Frame ranges (``rgb/k``, both ends included)."""
SEARCH = 0.06
MIN_POSES = 17
TARGET = (3e-3, 0.03)


def frames_fit(log, cam, stamps, exposure, a, b, **kwargs):
    paths = [str(p) for p in B.frame_paths()[a:b + 1]]
    t0 = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        cal = td.calibrate(log, cam, frames=paths, frame_times=stamps[a:b + 1], exposure_time=exposure, search=SEARCH,
                           frame_times_at="middle", **kwargs)
    notes = [str(w.message) for w in caught if issubclass(w.category, td.errors.TorchDeblurWarning)]
    return cal, time.perf_counter() - t0, notes


def poses_fit(log, cam, pose_times, world_R_cam, a, b):
    """``td.calibrate(poses=...)`` over poses ``a``-``b``, widened to :data:`MIN_POSES` + 2 inside the log."""
    inside = np.flatnonzero((pose_times - SEARCH >= log.time[0]) & (pose_times + SEARCH <= log.time[-1]))
    lo, hi = max(a, inside[0]), min(b, inside[-1])
    if hi - lo + 1 < MIN_POSES + 2:
        need = MIN_POSES + 2
        lo = max(min(a - (need - (b - a + 1)) // 2, inside[-1] - need + 1), inside[0])
        hi = lo + need - 1
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        cal = td.calibrate(log, cam, poses=world_R_cam[lo:hi + 1], pose_times=pose_times[lo:hi + 1],
                           fit=("time_offset", "gyro_scale"), search=SEARCH)
    return cal, (lo, hi), [str(w.message) for w in caught if issubclass(w.category, td.errors.TorchDeblurWarning)]


def main(argv=None) -> None:
    import argparse

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=B.DATA)
    parser.add_argument("--out", type=Path, default=B.ROOT / "scripts" / "results" / "real_calibration.md")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    log = B.read_log(args.data)
    with tempfile.TemporaryDirectory() as tmp:
        cam = td.Camera.from_profile(B.write_profile(Path(tmp) / "billiards.yaml", args.data))
    stamps, exposure = B.frame_stamps(args.data)
    pose_times, world_R_cam = B.poses(args.data)
    rows, notes = [], []
    for a, b in SUBSETS:
        cal, seconds, warned = frames_fit(log, cam, stamps, exposure, a, b)
        pcal, span, pwarned = poses_fit(log, cam, pose_times, world_R_cam, a, b)
        rows.append(dict(a=a, b=b, cal=cal, seconds=seconds, poses=pcal, span=span))
        notes += [f"frames {a}-{b}: {w}" for w in warned] + [f"poses {span[0]}-{span[1]}: {w}" for w in pwarned]
        print(a, b, cal.summary().replace("\n", "; "), "|", pcal.summary().replace("\n", "; "), f"{seconds:.0f} s", flush=True)
    whole = rows[0]
    rot, rot_seconds, _ = frames_fit(log, cam, stamps, exposure, *SUBSETS[0], residual="rotation")
    all_poses, all_span, _ = poses_fit(log, cam, pose_times, world_R_cam, 0, len(pose_times) - 1)
    print("rotation-only:", rot.summary().replace("\n", "; "), flush=True)
    write_results(args.out, report(rows, rot, rot_seconds, all_poses, all_span, whole, notes, log, exposure), echo=True)


def _mid(cal) -> float:
    """The frames' mid-frame instant after the stamp, seconds: first row's middle + half the readout."""
    return cal.camera.time_offset + cal.camera.readout_time / 2


def _pair_table(cal, first: int) -> str:
    rows = ["| rgb i | rgb j | inliers | measured px | predicted before px | predicted after px | epipolar residual before px | "
            "after px | prediction error after px |", "|" + "---|" * 9]
    for q in cal.pairs:
        if q["skipped"]:
            rows.append(f"| {first + q['i']} | {first + q['j']} | {q['matches']} | skipped: {q['skipped']} | | | | | |")
            continue
        rows.append(f"| {first + q['i']} | {first + q['j']} | {q['matches']} | {q['measured_px']:.1f} | {q['predicted_before_px']:.1f} | "
                    f"{q['predicted_after_px']:.1f} | {q['residual_before_px']:.2f} | {q['residual_after_px']:.2f} | "
                    f"{q['prediction_after_px']:.1f} |")
    return "\n".join(rows)


def report(rows, rot, rot_seconds, all_poses, all_span, whole, notes, log, exposure) -> str:
    ms = lambda v: f"{v * 1e3:+.2f}"  # noqa: E731
    lines = [
        "# The real iPhone video: calibration from the frames against the ARKit poses (`python scripts/real_calibration.py`)",
        "",
        "`realshake_iphone_billiards`: 60 frames of 1920 x 1440, 10 ms exposures, blur of a few px (frames 4-12) to 100-260 px, "
        "the camera also moving 5-19 cm between frames (parallax 10-20 % of the image motion). Read with `scripts/_billiards.py`; "
        f"the log spans [{log.time[0]:.6f}, {log.time[-1]:.6f}] s on its own clock. Frames: `td.calibrate(frames=paths, "
        "frame_times=stamps, exposure_time=0.01, frame_times_at=\"middle\", search=0.06)` from the nominal camera (offset 0, "
        "readout 0, scale 1), fitting time_offset, readout_time, gyro_scale; `time_offset` is then the first row's exposure "
        "middle minus the stamp, and the mid-frame instant (middle row, middle of its exposure) lies `readout_time / 2` later. "
        "Poses: `td.calibrate(poses=opencv_poses rotations, pose_times=stamps, fit=(\"time_offset\", \"gyro_scale\"))`, "
        "where `time_offset` is the pose's instant minus its stamp. Target: mid-frame instant and pose instant within "
        f"{TARGET[0] * 1e3:g} ms, scales within {TARGET[1] * 100:g} %. One thread; the wall times are of a machine shared "
        "with other work.",
        "",
        "| frames | used (pairs) | residual | time offset ms (first row's middle) | readout ms | gyro scale | mid-frame ms | "
        "residual px, rms before -> after (median after) | rotation-only prediction px, rms before -> after | fit s | "
        "poses | pose offset ms | pose scale | pose residual px | mid-frame - pose ms | scale ratio - 1 | within target |",
        "|" + "---|" * 17,
    ]
    for r in rows:
        cal, p = r["cal"], r["poses"]
        u, pu = cal.uncertainty, p.uncertainty
        used = cal.meta["frames_used"]
        npairs = sum(q["skipped"] is None for q in cal.pairs)
        d_off = _mid(cal) - p.camera.time_offset
        d_scale = cal.camera.gyro_scale / p.camera.gyro_scale - 1
        ok = abs(d_off) <= TARGET[0] and abs(d_scale) <= TARGET[1]
        lines.append(
            f"| {r['a']}-{r['b']} | {r['a'] + used[0]}-{r['a'] + used[-1]} ({npairs} of {len(cal.pairs)}) | {cal.meta['residual']} | "
            f"{ms(cal.camera.time_offset)} +- {u['time_offset'] * 1e3:.2f} | {cal.camera.readout_time * 1e3:.2f} +- "
            f"{u['readout_time'] * 1e3:.2f} | {cal.camera.gyro_scale:.4f} +- {u['gyro_scale']:.4f} | {ms(_mid(cal))} | "
            f"{cal.residual_px[0]:.2f} -> {cal.residual_px[1]:.2f} ({cal.meta['median_residual_px'][1]:.2f}) | "
            f"{cal.meta['prediction_px'][0]:.1f} -> {cal.meta['prediction_px'][1]:.1f} | {r['seconds']:.0f} | "
            f"{r['span'][0]}-{r['span'][1]} | {ms(p.camera.time_offset)} +- {pu['time_offset'] * 1e3:.2f} | "
            f"{p.camera.gyro_scale:.4f} +- {pu['gyro_scale']:.4f} | {p.residual_px[0]:.1f} -> {p.residual_px[1]:.1f} | "
            f"{d_off * 1e3:+.2f} | {d_scale * 100:+.2f} % | {'yes' if ok else '**no**'} |")
    au = all_poses.uncertainty
    lines += [
        "",
        f"All {all_span[1] - all_span[0] + 1} poses (the whole recording): offset {ms(all_poses.camera.time_offset)} +- "
        f"{au['time_offset'] * 1e3:.2f} ms, scale {all_poses.camera.gyro_scale:.4f} +- {au['gyro_scale']:.4f}, residual "
        f"{all_poses.residual_px[0]:.1f} -> {all_poses.residual_px[1]:.1f} px (rotation error over the 0.2-0.5 s windows times "
        "f: ARKit's visual corrections against the gyro).",
        "",
        f"The whole video with `residual=\"rotation\"` (parallax read as rotation): offset {ms(rot.camera.time_offset)} ms, "
        f"readout {rot.camera.readout_time * 1e3:.2f} ms, scale {rot.camera.gyro_scale:.4f} +- {rot.uncertainty['gyro_scale']:.4f} "
        f"({(rot.camera.gyro_scale / whole['poses'].camera.gyro_scale - 1) * 100:+.1f} % from the poses), prediction residual "
        f"{rot.residual_px[0]:.1f} -> {rot.residual_px[1]:.1f} px rms, median {rot.meta['median_residual_px'][1]:.1f} px after; "
        f"{rot_seconds:.0f} s. With `residual=\"auto\"` the rotation-only fit left a median error of "
        f"{whole['cal'].meta['median_errors_px'].get('rotation', float('nan')):.1f} px against the epipolar fit's "
        f"{whole['cal'].meta['median_errors_px'].get('epipolar', float('nan')):.2f} px, so the epipolar fit was kept.",
        "",
        f"Matching of the whole video: levels {whole['cal'].meta['levels']} (block-mean factors of pass 1, pass 2, the "
        f"refinement), predicted blur up to {whole['cal'].meta['blur_px']:.0f} px; matches per pair, pass 1: "
        f"{' '.join(str(v) for v in whole['cal'].meta['pass1_matches'].values())}; pass 2: "
        f"{' '.join(str(v) for v in whole['cal'].meta['pass2_matches'].values())}; inliers used: "
        f"{' '.join(str(q['matches']) for q in whole['cal'].pairs)} (pairs with >= 30: "
        f"{sum(q['matches'] >= 30 for q in whole['cal'].pairs)}, >= 12: {sum(q['skipped'] is None for q in whole['cal'].pairs)} "
        f"of {len(whole['cal'].pairs)}).",
        "",
        "Per pair, the whole video (`rgb/k` indices; `Calibration.table()` numbers the frames from the first one given; motions "
        "are medians, the predictions rotation-only, the residuals the epipolar distance, rms):",
        "",
        _pair_table(whole["cal"], whole["a"]),
    ]
    if notes:
        lines += ["", "Warnings:", ""] + [f"- {n[:300]}" for n in notes]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
