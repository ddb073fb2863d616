"""Print the numbers behind tests/test_oracles.py: gyro integration against real orientation references.

Usage (from the repository root): ``python scripts/orientation_oracles.py [path/to/shared/data] [--out FILE]``;
writes what it prints to ``scripts/results/orientation_oracles.md`` (``--out``).

iPhone: Motion("so3") vs Core Motion's Orientation.csv (and a raw Euler step, the "seed" integrator,
left multiplication). Android D1: time shift (speed correlation, then refined), the IMU-to-camera
rotation X for each reading of the pose quaternions, the shift and X refined by ``td.calibrate(poses=...)``
(which also fits a gyro scale), and the error of gyro vs visual relative
rotation over 1/30 s ... 1 s windows, with and without the shift and X. The helpers live in the test
module so the script and the asserted numbers cannot drift apart.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import List

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "tests")]

import test_oracles as T  # noqa: E402
from torchdeblur.rotation import matrix_to_rotvec, rotation_angle  # noqa: E402
from torchdeblur.motion import Motion  # noqa: E402
import torchdeblur as td  # noqa: E402


RESULTS = ROOT / "scripts" / "results"
LINES: List[str] = []


def say(*parts: object) -> None:
    """Print a line and keep it for the results file."""
    line = " ".join(str(p) for p in parts)
    print(line)
    LINES.append(line)


def stats(err: np.ndarray) -> str:
    return f"median {np.median(err):6.3f}  p95 {np.percentile(err, 95):6.3f}  max {err.max():6.3f} deg"


def iphone(data: Path) -> None:
    t, w, oracle = T.load_iphone(data / T.IPHONE)
    say(f"== iPhone {T.IPHONE}: {len(t)} samples, {t[-1]:.2f} s, "
          f"total rotation up to {np.degrees(rotation_angle(oracle)).max():.1f} deg, "
          f"|w| up to {np.linalg.norm(w, axis=1).max():.1f} rad/s")
    motion = Motion(T.make_log(t, w), T.make_camera(), (t[0], t[-1]))
    t0 = time.perf_counter()
    so3 = motion.trajectory(t, integrator="so3").rotations
    say(f"  so3 trajectory: {1e3 * (time.perf_counter() - t0):.1f} ms")
    say("  Motion so3        :", stats(T.relative_error_deg(oracle, so3)))
    say("  raw Euler (w_k dt):", stats(T.relative_error_deg(oracle, T.euler_raw(t, w))))
    say("  Motion seed       :", stats(T.relative_error_deg(oracle, motion.trajectory(t, integrator="seed").rotations)))


def android(data: Path) -> None:
    d = T.load_android(data / T.ANDROID)
    tg, tp = d["t_gyro"], d["t_pose"]
    say(f"\n== Android {T.ANDROID}: gyro {len(tg)} samples [{tg[0]:.3f}, {tg[-1]:.3f}] s, "
          f"poses {len(tp)} [{tp[0]:.3f}, {tp[-1]:.3f}] s, pose dt {np.diff(tp).min()*1e3:.1f}-{np.diff(tp).max()*1e3:.1f} ms")
    coarse, corr = T.speed_shift(d, np.arange(-0.3, 0.3, 0.002))
    say(f"  angular-speed correlation: gyro_time = pose_time + {coarse:.3f} s (r = {corr:.3f})")
    say("  axis fit at that shift, per reading of the quaternions (rms rotation-vector residual, 0.2-0.5 s windows):")
    for name in T.POSE_CONVENTIONS:
        x, res = T.fit_axis_rotation(d, coarse, name)
        say(f"    {name:42s} rms {res:6.3f} deg   X = {np.round(x, 2).tolist()}")
    cal = td.calibrate(td.ImuLog(time=tg, gyro=d["gyro"]), T.make_camera(),
                       poses=np.swapaxes(d["pose_R"], 1, 2), pose_times=tp, search=0.3)  # the file's poses: world-to-camera
    shift, x = cal.camera.time_offset, cal.camera.cam_R_imu
    perm = np.round(x)
    say("  td.calibrate(poses=...) (time offset, gyro scale, cam_R_imu; robust fit over the same windows):")
    for line in cal.summary().splitlines():
        say(f"    {line}")
    say(f"  refined: gyro_time = pose_time + {shift:.4f} s")
    say(f"  X (cam_R_imu) =\n{np.array2string(np.round(x, 4), prefix='    ')}")
    say(f"  nearest signed permutation {perm.astype(int).tolist()} (det {np.linalg.det(perm):+.0f}), "
          f"{np.degrees(rotation_angle(perm.T @ x)):.2f} deg from X")
    say("  gyro vs visual relative rotation, every window start (deg):")
    keep, _ = T.gyro_rotations(d, shift, x)
    r_vis = d["pose_R"][keep]
    for k in T.WINDOW_FRAMES:
        i, j = T.window_pairs(len(r_vis), k)
        size = np.degrees(rotation_angle(T.POSE_CONVENTIONS[T.WORLD_TO_CAMERA](r_vis[i], r_vis[j])))
        say(f"    {k:2d}/30 s (n={len(i)}, median visual rotation {np.median(size):5.2f} deg)")
        say("      shift + X      :", stats(T.window_errors(d, shift, x, k)))
        say("      shift + perm   :", stats(T.window_errors(d, shift, perm, k)))
        say("      no shift + X   :", stats(T.window_errors(d, 0.0, x, k)))
        say("      shift, identity:", stats(T.window_errors(d, shift, None, k)))
    say("    7/30 s, one Motion per window (span = window):", stats(T.short_span_errors(d, shift, x, 7)))
    # The slow growth with window length: a constant gyro bias fits most of it.
    keep, r_imu = T.gyro_rotations(d, shift)
    r_vis = d["pose_R"][keep]
    i, j = T.window_pairs(len(r_vis), 30)
    a = matrix_to_rotvec(np.swapaxes(r_imu[i], 1, 2) @ r_imu[j])
    b = matrix_to_rotvec(T.POSE_CONVENTIONS[T.WORLD_TO_CAMERA](r_vis[i], r_vis[j])) @ x  # in the IMU frame
    dur = (tp[keep][j] - tp[keep][i])[:, None]
    bias = ((a - b) * dur).sum(0) / (dur * dur).sum()
    say(f"  least-squares gyro bias from 1 s windows: {np.round(bias, 4).tolist()} rad/s (|b| = {np.linalg.norm(bias):.4f})")
    tg0, tg1 = tg[0], tg[-1]
    m = Motion(T.make_log(tg, d["gyro"]), T.make_camera(x), (tg0, tg1), gyro_bias=bias)
    tq = tp[keep] + shift
    rb = m.trajectory(tq).rotations
    vis = T.POSE_CONVENTIONS[T.WORLD_TO_CAMERA](r_vis[i], r_vis[j])
    say("    1 s windows with that bias removed (fitted on the same data):",
          stats(T.relative_error_deg(vis, np.swapaxes(rb[i], 1, 2) @ rb[j])))


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("data", nargs="?", type=Path, default=ROOT.parent / "shared" / "data",
                        help="the folder holding iphone_sensorlogger/ and handheld_android/")
    parser.add_argument("--out", type=Path, default=RESULTS / "orientation_oracles.md", help="markdown file to write")
    args = parser.parse_args(argv)
    iphone(args.data)
    android(args.data)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text("# Orientation against independent references (`python scripts/orientation_oracles.py`)\n\n"
                        "```text\n" + "\n".join(LINES) + "\n```\n")
    print(f"written to {args.out}")


if __name__ == "__main__":
    main()
