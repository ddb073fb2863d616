"""Calibration from synthetic bursts: does td.calibrate recover time offset, readout and gyro scale?

Usage (from the repository root): ``python scripts/calibration_study.py [--cases 20] [--seed 12]
[--data ../shared/data] [--out scripts/results/calibration_study.md]``.

Each case takes a random stretch of the real shake log ``phone_shake_gyro/gyro_train.txt`` (210 Hz),
a random true camera (time offset uniform in [-50, 50] ms, readout one of 0, 10, 30 ms, gyro scale
uniform in [0.8, 1.25]), and renders 6-8 frames at 30 fps of 360 x 480 (exposure 10, 20 or 30 ms)
with ``projective_blur`` per band of 4 rows, Gaussian noise of 2/255, 8-bit quantisation and a
JPEG round trip at quality 90. ``td.calibrate`` starts from the nominal camera (offset 0, readout
0, scale 1). Targets: time offset and readout within 1 ms, scale within 1 %.
Then, on a few cases, frame 0 is deblurred with the PSF field of the nominal, the fitted and the
true camera (PSNR against the same frame rendered with a zero exposure).
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np
import torch

import torchdeblur as td
from _bursts import render_burst, study_setup
from _scenes import photo, write_results

SIZE, MARGIN, FPS, NOISE, JPEG = (360, 480), 40, 30.0, 2.0 / 255, 90
SCENES = ("astronaut", "coffee", "rocket", "chelsea")
TARGET = {"time_offset": 1e-3, "readout_time": 1e-3, "gyro_scale": 0.01}
PSNR_CASES = 4
GRID = (6, 8)


def case(rng, log, index):
    n = int(rng.integers(6, 9))
    exposure = float(rng.choice([0.01, 0.02, 0.03]))
    true = dict(time_offset=float(rng.uniform(-0.05, 0.05)), readout_time=float(rng.choice([0.0, 0.01, 0.03])),
                gyro_scale=float(rng.uniform(0.8, 1.25)))
    start = float(rng.uniform(log.time[0] + 5.0, log.time[0] + 170.0))
    return dict(index=index, frames=n, exposure=exposure, start=start, scene=SCENES[index % len(SCENES)], **true)


def main(argv=None) -> None:
    args, full, nominal = study_setup(argv, __doc__.splitlines()[0], cases=20, seed=12, results="calibration_study.md", size=SIZE)
    rng = np.random.default_rng(args.seed)
    rows, psnr_rows = [], []
    t_all = time.perf_counter()
    for k in range(args.cases):
        c = case(rng, full, k)
        log = full.slice(c["start"] - 0.3, c["start"] + 0.7)
        true = replace(nominal, time_offset=c["time_offset"], readout_time=c["readout_time"], gyro_scale=c["gyro_scale"])
        times = c["start"] + np.arange(c["frames"]) / FPS
        scene = photo((SIZE[0] + 2 * MARGIN, SIZE[1] + 2 * MARGIN), c["scene"]).float()
        t0 = time.perf_counter()
        frames = render_burst(scene, log, true, times, c["exposure"], margin=MARGIN, noise_sigma=NOISE, jpeg_quality=JPEG,
                              seed=k)
        t_render = time.perf_counter() - t0
        t0 = time.perf_counter()
        try:
            cal = td.calibrate(log, nominal, frames=frames, frame_times=times, exposure_time=c["exposure"])
            err = {name: getattr(cal.camera, name) - c[name] for name in TARGET}
            row = dict(c, cal=cal, err=err, ok={n: abs(e) <= TARGET[n] for n, e in err.items()}, failure=None)
        except td.errors.TorchDeblurError as exc:
            row = dict(c, cal=None, err=None, ok={n: False for n in TARGET}, failure=f"{type(exc).__name__}: {exc}")
        row["t_render"], row["t_fit"] = t_render, time.perf_counter() - t0
        rows.append(row)
        print(k, {n: round(v * (1e3 if n != "gyro_scale" else 1), 3) for n, v in (row["err"] or {}).items()}, row["failure"],
              f"render {t_render:.1f} s, fit {row['t_fit']:.1f} s", flush=True)
        if row["cal"] is not None and len(psnr_rows) < PSNR_CASES:
            psnr_rows.append(deblur_case(scene, log, nominal, row["cal"].camera, true, times, c, frames))
    text = report(rows, psnr_rows, args, time.perf_counter() - t_all)
    write_results(args.out, text, echo=True)


def deblur_case(scene, log, nominal, fitted, true, times, c, frames) -> dict:
    """PSNR of frame 0 deblurred with the field of each camera, against its zero-exposure rendering."""
    sharp = render_burst(scene, log, true, times[:1], 0.0, margin=MARGIN)[:1].double()
    blurred = frames[:1].double()
    out = {"index": c["index"], "blurred": float(td.psnr(blurred, sharp))}
    for name, cam in (("nominal", nominal), ("fitted", fitted), ("true", true)):
        field = td.psf_field(log, cam, exposure=(times[0], times[0] + c["exposure"]), grid=GRID, dtype=torch.float64)
        restored = td.deblur(blurred, field).clamp(0, 1)
        out[name] = float(td.psnr(restored, sharp))
    return out


def report(rows, psnr_rows, args, seconds) -> str:
    ms = lambda v: f"{v * 1e3:+.2f}"  # noqa: E731
    lines = [
        "# Calibration from synthetic bursts (`python scripts/calibration_study.py`)",
        "",
        f"{len(rows)} cases (seed {args.seed}): 6-8 frames of {SIZE[0]} x {SIZE[1]} at {FPS:g} fps rendered with "
        "`projective_blur` (rolling shutter: one homography set per 4 rows) from random stretches of the real shake log "
        f"`phone_shake_gyro/gyro_train.txt`, noise {NOISE * 255:g}/255, 8 bits, JPEG quality {JPEG}; camera f = "
        f"{rows[0]['cal'].camera.focal_px if rows[0]['cal'] else float('nan'):.1f} px (iPhone 13 wide resized). "
        "`td.calibrate` starts from the nominal camera (offset 0, readout 0, scale 1) and fits time_offset, readout_time, "
        "gyro_scale. Targets: |offset error| <= 1 ms, |readout error| <= 1 ms, |scale error| <= 1 %.",
        f"Total run time {seconds:.0f} s (render + fit + the deblurring table).",
        "",
        "| case | frames | exposure ms | scene | true offset ms | true readout ms | true scale | offset err ms (+-1 sigma) | "
        "readout err ms (+-1 sigma) | scale err % (+-1 sigma) | residual px before -> after | pass | fit s |",
        "|" + "---|" * 13,
    ]
    for r in rows:
        head = (f"| {r['index']} | {r['frames']} | {r['exposure'] * 1e3:.0f} | {r['scene']} | {r['time_offset'] * 1e3:+.2f} | "
                f"{r['readout_time'] * 1e3:.0f} | {r['gyro_scale']:.3f} |")
        if r["cal"] is None:
            lines.append(head + f" failed: {r['failure']} | | | | no | {r['t_fit']:.1f} |")
            continue
        cal, e = r["cal"], r["err"]
        u = cal.uncertainty
        mark = lambda n: "" if r["ok"][n] else " **x**"  # noqa: E731
        lines.append(
            head + f" {ms(e['time_offset'])} (+-{u['time_offset'] * 1e3:.2f}){mark('time_offset')} | "
            f"{ms(e['readout_time'])} (+-{u['readout_time'] * 1e3:.2f}){mark('readout_time')} | "
            f"{e['gyro_scale'] / r['gyro_scale'] * 100:+.2f} (+-{u['gyro_scale'] / r['gyro_scale'] * 100:.2f}){mark('gyro_scale')} | "
            f"{cal.residual_px[0]:.2f} -> {cal.residual_px[1]:.2f} | {'yes' if all(r['ok'].values()) else 'no'} | {r['t_fit']:.1f} |"
        )
    n = len(rows)
    lines += ["", "Pass counts (scale error relative to the true scale):", "",
              "| target | pass | fail |", "|---|---|---|"]
    for name, tol in TARGET.items():
        ok = sum(r["ok"][name] for r in rows)
        lines.append(f"| {name} within {'1 ms' if name != 'gyro_scale' else '1 %'} | {ok} | {n - ok} |")
    ok_all = sum(all(r["ok"].values()) for r in rows)
    lines.append(f"| all three | {ok_all} | {n - ok_all} |")
    errs = [r["err"] for r in rows if r["err"] is not None]
    if errs:
        lines += ["", "Error percentiles over the cases that ran (50 / 90 / max of the absolute error):", ""]
        for name in TARGET:
            v = np.abs([e[name] / (r["gyro_scale"] if name == "gyro_scale" else 1) for e, r in zip(errs, [r for r in rows if r["err"] is not None])])
            unit, f = ("%", 100) if name == "gyro_scale" else ("ms", 1e3)
            lines.append(f"- {name}: {np.percentile(v, 50) * f:.2f} / {np.percentile(v, 90) * f:.2f} / {v.max() * f:.2f} {unit}")
    if psnr_rows:
        lines += ["", f"Deblurring frame 0 (default method, {GRID[0]} x {GRID[1]} PSF grid) with the field of each camera; "
                  "PSNR dB against frame 0 rendered with a zero exposure (each row at its own start):", "",
                  "| case | blurred | nominal camera | fitted camera | true camera |", "|---|---|---|---|---|"]
        for p in psnr_rows:
            lines.append(f"| {p['index']} | {p['blurred']:.2f} | {p['nominal']:.2f} | {p['fitted']:.2f} | {p['true']:.2f} |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
