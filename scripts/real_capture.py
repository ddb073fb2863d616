"""A real capture set up as its owner would: the iPhone video of ``realshake_iphone_billiards``.

Reads ``imu.csv`` with ``columns`` (on its own clock, nothing renamed or re-based), writes the
camera profile from ``camera_matrix.csv`` in pixels (``focal_length_px``, ``principal_point``,
and the published ``cam_R_imu``; no EXIF in these frames), and deblurs 10 frames whose gyro
blur spans 20-200 px through the command line, one process per frame, as a user would type it::

    torchdeblur deblur rgb/000021.jpg --imu imu.csv --columns time=timestamp,gyro=alpha_x:alpha_y:alpha_z,accel=a_x:a_y:a_z \\
        --camera billiards.yaml --exposure-start S --exposure-time 0.01 -o restored.jpg

with ``S`` the frame's timestamp minus half the exposure (the stamp taken as mid-exposure; the
calibration of issue 29 fits it). Records what ``deblur`` printed before it started (the
``--explain`` lines: focal length and where it came from, the log's span against the exposure,
the blur length, the calibration in use), the plan's first line and the wall time of each
process (imports included). Then the calibration end to end (issue 29), as a user would chain it::

    torchdeblur calibrate rgb/000015.jpg ... rgb/000025.jpg --imu imu.csv --columns ... --camera billiards.yaml \
        --frame-times stamps.txt --frame-times-at middle --exposure-time 0.01 --search 0.06 -o fitted.yaml
    torchdeblur deblur rgb/000020.jpg ... --camera fitted.yaml ...

with what ``calibrate`` printed (the fit and the consistency before and after), and the frames of
the table inside 15-25 deblurred again with ``fitted.yaml``. Writes ``scripts/results/real_capture.md``
and a figure of three frames, blurred above restored (``real_capture.png``); the restored frames go
to ``--work``.

    flock /tmp/torchdeblur-bench.lock python scripts/real_capture.py
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import torchdeblur as td  # noqa: E402
from torchdeblur.exif import blur_extent  # noqa: E402

from _billiards import COLUMNS_FLAG, DATA, exposure_starts, frame_paths, frame_stamps, read_log, write_profile  # noqa: E402
from _scenes import write_results  # noqa: E402

BLUR_RANGE = (20.0, 200.0)


def pick_frames(blur: dict, count: int) -> list:
    """``count`` frames whose blur lies in :data:`BLUR_RANGE`, spread evenly over its sorted lengths."""
    inside = sorted((b, k) for k, b in blur.items() if BLUR_RANGE[0] <= b <= BLUR_RANGE[1])
    picks = np.unique(np.linspace(0, len(inside) - 1, count).round().astype(int))
    return sorted(inside[i][1] for i in picks)


def deblur_cli(frame: Path, profile: Path, start: float, exposure: float, out: Path, data: Path, config: str) -> tuple:
    argv = [sys.executable, "-m", "torchdeblur.cli", "deblur", str(frame), "--imu", str(data / "imu.csv"),
            "--columns", COLUMNS_FLAG, "--camera", str(profile), "--exposure-start", repr(start),
            "--exposure-time", repr(exposure), "--config", config, "-o", str(out), "--force"]
    t0 = time.perf_counter()
    done = subprocess.run(argv, capture_output=True, text=True)
    seconds = time.perf_counter() - t0
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(argv)} failed: {done.stderr}")
    return done.stdout.splitlines(), seconds, argv


CALIBRATION_FRAMES = range(15, 26)
"""The frames ``torchdeblur calibrate`` fits on (10 pairs of 50-350 px of motion)."""


def calibrate_cli(paths, stamps, profile: Path, work: Path, data: Path) -> tuple:
    """``torchdeblur calibrate`` on :data:`CALIBRATION_FRAMES`: ``(printed lines, seconds, fitted profile)``."""
    times = work / "stamps.txt"
    np.savetxt(times, stamps[list(CALIBRATION_FRAMES)], fmt="%.9f", header="frame stamps (mid-exposure), s")
    fitted = work / "fitted.yaml"
    argv = [sys.executable, "-m", "torchdeblur.cli", "calibrate", *[str(paths[k]) for k in CALIBRATION_FRAMES],
            "--imu", str(data / "imu.csv"), "--columns", COLUMNS_FLAG, "--camera", str(profile), "--frame-times",
            str(times), "--frame-times-at", "middle", "--exposure-time", "0.01", "--search", "0.06", "-o", str(fitted),
            "--force"]
    t0 = time.perf_counter()
    done = subprocess.run(argv, capture_output=True, text=True)
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(argv)} failed: {done.stderr}")
    return done.stdout.splitlines(), time.perf_counter() - t0, fitted


def figure(rows: list, work: Path, path: Path) -> None:
    """Three frames: blurred (top) above restored (bottom), centre crops, side by side."""
    from PIL import Image

    tiles = []
    for r in rows:
        a = Image.open(r["frame"]).convert("RGB")
        b = Image.open(r["restored"]).convert("RGB")
        box = (480, 360, 1440, 1080)
        pair = Image.new("RGB", (960, 1440))
        pair.paste(a.crop(box), (0, 0))
        pair.paste(b.crop(box), (0, 720))
        tiles.append(pair.resize((480, 720)))
    sheet = Image.new("RGB", (480 * len(tiles), 720))
    for i, t in enumerate(tiles):
        sheet.paste(t, (480 * i, 0))
    sheet.save(path)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=DATA)
    parser.add_argument("--out", type=Path, default=ROOT / "scripts" / "results" / "real_capture.md")
    parser.add_argument("--work", type=Path, default=Path("/tmp/torchdeblur-real-capture"))
    parser.add_argument("--frames", type=int, default=10)
    parser.add_argument("--config", default="default")
    args = parser.parse_args(argv)
    args.work.mkdir(parents=True, exist_ok=True)
    profile = write_profile(args.work / "billiards.yaml", args.data)
    cam = td.Camera.from_profile(profile)
    log = read_log(args.data)
    stamps, exposure = frame_stamps(args.data)
    starts = exposure_starts(stamps, exposure)
    blur = {}
    for k, s in enumerate(starts):
        try:
            blur[k] = blur_extent(log, cam, (s, s + exposure))
        except td.errors.ExposureError:
            pass  # the log starts after the first frames
    frames = pick_frames(blur, args.frames)
    paths = frame_paths(args.data)
    rows, explain, command = [], None, None
    for k in frames:
        out = args.work / f"restored_{k:06d}.jpg"
        load = os.getloadavg()[0]
        lines, seconds, argv_k = deblur_cli(paths[k], profile, float(starts[k]), exposure, out, args.data, args.config)
        setup = lines[:next(i for i, ln in enumerate(lines) if ln.startswith("plan"))]  # printed before the plan
        blur_line = next(ln for ln in lines if ln.startswith("blur:"))
        plan = next((ln for ln in lines if ln.startswith("plan")), "")
        grid = next((ln.split()[1] for ln in lines if ln.split()[:1] == ["grid"]), "?")
        wrote = next(ln for ln in lines if ln.startswith("wrote"))
        rows.append({"k": k, "stamp": stamps[k], "blur": blur[k], "blur_line": blur_line, "seconds": seconds,
                     "plan": plan, "grid": grid, "load": load, "wrote": wrote, "frame": paths[k], "restored": out})
        explain = explain or "\n".join(setup)
        command = command or argv_k
        print(f"frame {k}: blur {blur[k]:.0f} px, {seconds:.1f} s", flush=True)
    cal_lines, cal_seconds, fitted = calibrate_cli(paths, stamps, profile, args.work, args.data)
    print(f"calibrate: {cal_seconds:.0f} s", flush=True)
    again = []
    for r in rows:
        if r["k"] in CALIBRATION_FRAMES:
            out = args.work / f"restored_fitted_{r['k']:06d}.jpg"
            lines, seconds, _ = deblur_cli(paths[r["k"]], fitted, float(starts[r["k"]]), exposure, out, args.data,
                                           args.config)
            again.append((r, next(ln for ln in lines if ln.startswith("blur:")),
                          next(ln for ln in lines if ln.startswith("calibration in use")), seconds))
    fig = args.out.with_suffix(".png")
    figure([rows[i] for i in np.linspace(0, len(rows) - 1, 3).round().astype(int)], args.work, fig)
    text = [
        "# A real capture set up as its owner would (issue 28)",
        "",
        f"`python scripts/real_capture.py` on {time.strftime('%Y-%m-%d')}, 2 cores, one process per frame; "
        f"{len(log)} IMU samples read with `columns`, on the log's own clock "
        f"[{log.time[0]:.6f}, {log.time[-1]:.6f}] s; frames {min(blur)}-{len(stamps) - 1} lie inside it "
        f"({len(stamps) - len(blur)} frames before its start are left out). The frames' timestamps are taken as "
        "mid-exposure (exposure start = stamp - 5 ms), with the nominal camera (readout 0, gyro scale 1); "
        "the calibration (issue 29) fits both.",
        "",
        "The profile, written from `camera_matrix.csv` in pixels:",
        "",
        "```yaml",
        profile.read_text().strip(),
        "```",
        "",
        "The command for the first frame (each frame the same with its own start):",
        "",
        "```",
        " ".join(str(a) for a in command[1:]).replace(str(args.data), "DATA").replace(str(args.work), "WORK"),
        "```",
        "",
        "What it printed before deblurring (the `--explain` lines):",
        "",
        "```",
        explain.replace(str(args.data), "DATA").replace(str(args.work), "WORK"),
        "```",
        "",
        "Each frame's time is the whole process (Python start, imports, reading, the plan measuring nothing: its "
        "speeds are cached); the machine's 1-minute load average at each frame's start is beside it (2 cores: "
        "above about 2.5, other work shared them and the time is an upper bound). The plan's grid grows with the "
        "blur where the paths must stay accurate (issue 32), which sets most of the time.",
        "",
        "| frame | stamp, s | blur (gyro), px | plan | grid | seconds (process) | load | deblur timings |",
        "|---:|---:|---:|---|---|---:|---:|---|",
    ]
    for r in rows:
        timings = r["wrote"].split("(", 1)[-1].rstrip(")")
        text.append(f"| {r['k']} | {r['stamp']:.6f} | {r['blur']:.1f} | {r['plan'][:80]} | {r['grid']} | {r['seconds']:.1f} | {r['load']:.1f} | {timings} |")
    text += ["", f"## Calibrated end to end: `torchdeblur calibrate` on frames {CALIBRATION_FRAMES.start}-"
             f"{CALIBRATION_FRAMES.stop - 1}, then `deblur --camera fitted.yaml`", "",
             f"`calibrate` took {cal_seconds:.0f} s (the process; the fit, then the middle frame restored twice and "
             "scored against two frames either side). It printed (the per-pair table left out):", "", "```"]
    text += [ln.replace(str(args.data), "DATA").replace(str(args.work), "WORK") for ln in cal_lines if not ln.startswith("|")]
    text += ["```", "", "| frame | blur, nominal camera | blur, fitted camera | calibration in use | seconds (process) |",
             "|---:|---|---|---|---:|"]
    for r, blur_line, cal_line, seconds in again:
        text.append(f"| {r['k']} | {r['blur_line'].split(': ', 1)[-1]} | {blur_line.split(': ', 1)[-1]} | "
                    f"{cal_line.split(': ', 1)[-1]} | {seconds:.1f} |")
    text += ["", f"![blurred above restored: frames {', '.join(str(rows[i]['k']) for i in np.linspace(0, len(rows) - 1, 3).round().astype(int))}]"
             f"({fig.name})", ""]
    write_results(args.out, "\n".join(text))
    return 0


if __name__ == "__main__":
    sys.exit(main())
