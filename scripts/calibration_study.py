"""Calibration from synthetic bursts: does td.calibrate recover time offset, readout and gyro scale?

Usage (from the repository root): ``python scripts/calibration_study.py [--preset real|small]
[--cases N] [--seed S] [--data ../shared/data] [--out scripts/results/calibration_study.md]``.

``--preset real`` (default, 10 cases): bursts of 5-7 frames of 1920 x 1080 at 30 fps, 20 ms
exposures, rolling-shutter readout 25 ms, from random stretches of the real shake log
``phone_shake_gyro/gyro_train.txt`` (210 Hz) with its rates scaled up so that the median blur at
the frame centre is 100-250 px (a hand shaken hard, as the real iPhone video); time offset
uniform in [-40, 40] ms, gyro scale uniform in [0.9, 1.1], and three cases set apart: a gyro 20 %
short (true gyro_scale 1.25), a low-texture scene (a photo smoothed and at a third of its
contrast), and a log that misses the first and the last frame (those are left out with a
warning). Frames rendered as ``projective_blur`` per band of 4 rows (grey, float32 warps, one
homography per pixel of blur, only the frame's pixels of a canvas 1000 px wider on every side), Gaussian noise of 2/255, 8 bits, JPEG quality 90. ``td.calibrate``
starts from the nominal camera (offset 0, readout 0, scale 1), default settings; each burst is
also fitted with ``residual="epipolar"`` (the parallax-free residual forced: the rendered camera
only turns, so ``"auto"`` keeps the rotation-only fit). Targets: time offset and readout within
2 ms, scale within 2 %, in at least 9 of 10 cases.

``--preset small`` (20 cases): the former study, 6-8 frames of 360 x 480, exposures 10, 20 or
30 ms, readout 0, 10 or 30 ms, scale in [0.8, 1.25], the log's rates as recorded; targets 1 ms,
1 ms, 1 %; frame 0 also deblurred with the nominal, fitted and true cameras.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import replace

import numpy as np
import torch

import torchdeblur as td
from torchdeblur.rotation import rotation_angle
from _bursts import render_burst, study_setup
from _scenes import photo, write_results

FPS, NOISE, JPEG = 30.0, 2.0 / 255, 90
SCENES = ("astronaut", "coffee", "rocket", "chelsea")
GRID = (6, 8)
PRESETS = {
    "real": dict(size=(1080, 1920), margin=1000, cases=10, seed=29, target={"time_offset": 2e-3, "readout_time": 2e-3,
                                                                          "gyro_scale": 0.02}, psnr_cases=0),
    "small": dict(size=(360, 480), margin=40, cases=20, seed=12, target={"time_offset": 1e-3, "readout_time": 1e-3,
                                                                        "gyro_scale": 0.01}, psnr_cases=4),
}
REAL = dict(exposure=0.02, readout=0.025, blur=(100.0, 250.0), focal_px=3000.0 * 1920 / 4032, short_gyro=2,
            low_texture=5, cropped_log=7)
"""The real-size preset: the iPhone 13 wide camera's focal length at 1920 px wide; which cases are
the 20 %-short gyro, the low-texture scene and the log without the first and last frame."""
MAX_TURN = 0.35
"""Largest rotation, radians, from the first frame's pose over a burst: the scene is a photo on the
plane that frame sees, 1000 px wider on every side, and a turn of 20 degrees reaches its edge
(beyond it the warps read the photo's reflection, whose repeated copies match falsely)."""


def small_case(rng, log, index):
    n = int(rng.integers(6, 9))
    exposure = float(rng.choice([0.01, 0.02, 0.03]))
    true = dict(time_offset=float(rng.uniform(-0.05, 0.05)), readout_time=float(rng.choice([0.0, 0.01, 0.03])),
                gyro_scale=float(rng.uniform(0.8, 1.25)))
    start = float(rng.uniform(log.time[0] + 5.0, log.time[0] + 170.0))
    return dict(index=index, frames=n, exposure=exposure, start=start, scene=SCENES[index % len(SCENES)], gain=1.0,
                note="", **true)


def centre_blur(log, cam, start, n, exposure):
    """Median over the frames of the gyro's blur length at the image centre, pixels (rates as logged)."""
    blur = []
    for k in range(n):
        t = start + k / FPS + np.linspace(0.0, exposure, 41)
        w = np.stack([np.interp(t, log.time, log.gyro[:, a]) for a in range(3)], axis=1)
        blur.append(cam.focal_px * float(np.mean(np.linalg.norm(w[:, :2], axis=1))) * exposure)
    return float(np.median(blur))


def scaled_log(log, gain):
    """``log`` with its rates times ``gain`` (the warning that rates above 35 rad/s look like deg/s is
    expected of a hand shaken this hard: the real iPhone video reaches 20 rad/s)."""
    if gain == 1.0:
        return log
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="`gyro` reaches", category=td.errors.TorchDeblurWarning)
        return td.ImuLog(time=log.time, gyro=log.gyro * gain)


def real_case(rng, log, index, cam):
    n = int(rng.integers(5, 8))
    target = float(rng.uniform(*REAL["blur"]))
    scale = 1.25 if index == REAL["short_gyro"] else float(rng.uniform(0.9, 1.1))
    offset = float(rng.uniform(-0.04, 0.04))
    while True:  # a stretch that shakes (rates scaled at most 25x) and stays within MAX_TURN of the first frame
        start = float(rng.uniform(log.time[0] + 5.0, log.time[0] + 170.0))
        base = centre_blur(log, cam, start, n, REAL["exposure"])
        if target / base > 25.0:
            continue
        gain = target / base / scale
        scaled = scaled_log(log.slice(start - 0.3, start + 0.7), gain)
        true = replace(cam, time_offset=offset, readout_time=REAL["readout"], gyro_scale=scale)
        span = (start + offset, start + offset + (n - 1) / FPS + REAL["exposure"] + REAL["readout"])
        turn = rotation_angle(td.Motion(scaled, true, span).trajectory(np.linspace(*span, 200)).rotations).max()
        if turn <= MAX_TURN:
            break
    note = {REAL["short_gyro"]: "gyro 20 % short", REAL["low_texture"]: "low texture",
            REAL["cropped_log"]: "log misses frames 0, last"}.get(index, "")
    scene = "low texture" if index == REAL["low_texture"] else SCENES[index % len(SCENES)]
    return dict(index=index, frames=n, exposure=REAL["exposure"], start=start, scene=scene, gain=gain, blur_target=target,
                turn=float(turn), note=note, time_offset=offset, readout_time=REAL["readout"], gyro_scale=scale)


def scene_image(name, size, margin):
    canvas = (size[0] + 2 * margin, size[1] + 2 * margin)
    if name != "low texture":
        return photo(canvas, name, grey=True).float()
    from scipy.ndimage import gaussian_filter

    x = photo(canvas, "coffee", grey=True).double()[0, 0].numpy()
    x = gaussian_filter(x, 6.0)
    return torch.from_numpy(0.5 + (x - x.mean()) / 3.0).clamp(0, 1).float()[None, None]


def main(argv=None) -> None:
    import argparse

    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--preset", choices=sorted(PRESETS), default="real")
    known, rest = pre.parse_known_args(argv)
    cfg = PRESETS[known.preset]
    args, full, nominal = study_setup(rest, __doc__.splitlines()[0], cases=cfg["cases"], seed=cfg["seed"],
                                      results="calibration_study.md" if known.preset == "real" else "calibration_study_small.md",
                                      size=cfg["size"] if known.preset == "small" else (360, 480))
    args.preset = known.preset
    if known.preset == "real":
        nominal = td.Camera(focal_length_px=REAL["focal_px"], image_size=cfg["size"], gyro_smoothing=0.0)
    rng = np.random.default_rng(args.seed)
    rows, psnr_rows = [], []
    t_all = time.perf_counter()
    size, margin, target = cfg["size"], cfg["margin"], cfg["target"]
    for k in range(args.cases):
        c = real_case(rng, full, k, nominal) if known.preset == "real" else small_case(rng, full, k)
        log = scaled_log(full.slice(c["start"] - 0.3, c["start"] + 0.7), c["gain"])
        true = replace(nominal, time_offset=c["time_offset"], readout_time=c["readout_time"], gyro_scale=c["gyro_scale"])
        times = c["start"] + np.arange(c["frames"]) / FPS
        scene = scene_image(c["scene"], size, margin) if known.preset == "real" else photo(
            (size[0] + 2 * margin, size[1] + 2 * margin), c["scene"]).float()
        t0 = time.perf_counter()
        real = known.preset == "real"
        frames = render_burst(scene, log, true, times, c["exposure"], margin=margin, noise_sigma=NOISE, jpeg_quality=JPEG,
                              seed=k, samples_per_pixel=1.0 if real else 3.0, dtype=torch.float32 if real else torch.float64,
                              window_only=real)
        t_render = time.perf_counter() - t0
        fit_log = log
        if k == REAL.get("cropped_log") and real:  # the log covers frames 1 .. n-2 at every offset the fit tries
            fit_log = log.slice(times[1] - 0.1 - 0.004, times[-2] + 0.1 + c["exposure"] + 0.05 + 0.004)
        row = dict(c, t_render=t_render, blur_px=None)
        for label, kwargs in (("auto", {}), ("epipolar", {"residual": "epipolar"})) if real else (("auto", {}),):
            t0 = time.perf_counter()
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                try:
                    cal = td.calibrate(fit_log, nominal, frames=frames, frame_times=times, exposure_time=c["exposure"], **kwargs)
                    err = {name: getattr(cal.camera, name) - c[name] for name in target}
                    fit = dict(cal=cal, err=err, ok={n: abs(e) <= target[n] * (c["gyro_scale"] if n == "gyro_scale" else 1)
                                                   for n, e in err.items()}, failure=None)
                except td.errors.TorchDeblurError as exc:
                    fit = dict(cal=None, err=None, ok={n: False for n in target}, failure=f"{type(exc).__name__}: {exc}")
            fit["warnings"] = [str(w.message) for w in caught if issubclass(w.category, td.errors.TorchDeblurWarning)]
            fit["t_fit"] = time.perf_counter() - t0
            row[label] = fit
            if fit["cal"] is not None:
                row["blur_px"] = fit["cal"].meta.get("blur_px")
            print(k, label, {n: round(v * (1e3 if n != "gyro_scale" else 1), 3) for n, v in (fit["err"] or {}).items()},
                  fit["failure"], f"render {t_render:.1f} s, fit {fit['t_fit']:.1f} s", flush=True)
        rows.append(row)
        if row["auto"]["cal"] is not None and len(psnr_rows) < cfg["psnr_cases"]:
            psnr_rows.append(deblur_case(scene, log, nominal, row["auto"]["cal"].camera, true, times, c, frames, margin))
    text = report(rows, psnr_rows, args, cfg, nominal, time.perf_counter() - t_all)
    write_results(args.out, text, echo=True)


def deblur_case(scene, log, nominal, fitted, true, times, c, frames, margin) -> dict:
    """PSNR of frame 0 deblurred with the field of each camera, against its zero-exposure rendering."""
    sharp = render_burst(scene, log, true, times[:1], 0.0, margin=margin)[:1].double()
    blurred = frames[:1].double()
    out = {"index": c["index"], "blurred": float(td.psnr(blurred, sharp))}
    for name, cam in (("nominal", nominal), ("fitted", fitted), ("true", true)):
        field = td.psf_field(log, cam, exposure=(times[0], times[0] + c["exposure"]), grid=GRID, dtype=torch.float64)
        restored = td.deblur(blurred, field).clamp(0, 1)
        out[name] = float(td.psnr(restored, sharp))
    return out


def _cells(r, fit, target) -> str:
    """The error cells of one fit: offset, readout, scale (+-1 sigma), residual, residual kind, pass."""
    if fit["cal"] is None:
        return f"failed: {fit['failure'][:160]} | | | | | no |"
    cal, e, u = fit["cal"], fit["err"], fit["cal"].uncertainty
    mark = lambda n: "" if fit["ok"][n] else " **x**"  # noqa: E731
    return (f"{e['time_offset'] * 1e3:+.2f} (+-{u['time_offset'] * 1e3:.2f}){mark('time_offset')} | "
            f"{e['readout_time'] * 1e3:+.2f} (+-{u['readout_time'] * 1e3:.2f}){mark('readout_time')} | "
            f"{e['gyro_scale'] / r['gyro_scale'] * 100:+.2f} (+-{u['gyro_scale'] / r['gyro_scale'] * 100:.2f}){mark('gyro_scale')} | "
            f"{cal.residual_px[0]:.2f} -> {cal.residual_px[1]:.2f} | {cal.meta['residual']} | {'yes' if all(fit['ok'].values()) else 'no'} |")


def report(rows, psnr_rows, args, cfg, nominal, seconds) -> str:
    target = cfg["target"]
    real = args.preset == "real"
    tol = {n: (f"{v * 1e3:g} ms" if n != "gyro_scale" else f"{v * 100:g} %") for n, v in target.items()}
    if real:
        intro = (f"{len(rows)} bursts (seed {args.seed}) of 5-7 frames of {cfg['size'][1]} x {cfg['size'][0]} at {FPS:g} fps, "
                 f"{REAL['exposure'] * 1e3:g} ms exposures, rolling-shutter readout {REAL['readout'] * 1e3:g} ms, rendered with "
                 "`projective_blur`'s sum (one homography set per 4 rows, one homography per pixel of blur, grey, float32 warps, "
                 "at the frame's pixels of a canvas 1000 px wider on every side) "
                 "from random stretches of the real shake log `phone_shake_gyro/gyro_train.txt` with its rates scaled so "
                 f"that the median blur at the frame centre is {REAL['blur'][0]:g}-{REAL['blur'][1]:g} px; noise "
                 f"{NOISE * 255:g}/255, 8 bits, JPEG quality {JPEG}; f = {nominal.focal_px:.1f} px (iPhone 13 wide at 1920 px). "
                 "True time offset uniform in [-40, 40] ms, gyro scale in [0.9, 1.1]; case "
                 f"{REAL['short_gyro']}: a gyro 20 % short (true scale 1.25), case {REAL['low_texture']}: a low-texture scene "
                 f"(coffee, smoothed by 6 px, a third of its contrast), case {REAL['cropped_log']}: a log that misses the first and "
                 f"the last frame; the stretches are drawn again until the camera stays within {MAX_TURN:g} rad of the first "
                 "frame's pose (the scene is a photo on the plane that frame sees; further, the frames would show its "
                 "reflections). `td.calibrate` starts from the nominal camera (offset 0, readout 0, scale 1) with default "
                 "settings (`residual=\"auto\"`), then again with `residual=\"epipolar\"` (the parallax-free fit forced). "
                 f"Targets: |offset error| <= {tol['time_offset']}, |readout error| <= {tol['readout_time']}, "
                 f"|scale error| <= {tol['gyro_scale']} of the true scale, in at least 9 of 10 cases.")
    else:
        intro = (f"{len(rows)} cases (seed {args.seed}): 6-8 frames of {cfg['size'][0]} x {cfg['size'][1]} at {FPS:g} fps rendered "
                 "with `projective_blur` from random stretches of the real shake log `phone_shake_gyro/gyro_train.txt`, "
                 f"noise {NOISE * 255:g}/255, 8 bits, JPEG quality {JPEG}; camera f = {nominal.focal_px:.1f} px. `td.calibrate` "
                 f"starts from the nominal camera. Targets: {tol['time_offset']}, {tol['readout_time']}, {tol['gyro_scale']}.")
    lines = [f"# Calibration from synthetic bursts (`python scripts/calibration_study.py --preset {args.preset}`)", "", intro,
             f"Total run time {seconds:.0f} s (one thread; render + both fits" + ("" if real else " + the deblurring table") + ").",
             "", "| case | frames | scene | note | blur px (median centre, max) | true offset ms | true scale | fit | "
             "offset err ms (+-1 sigma) | readout err ms (+-1 sigma) | scale err % (+-1 sigma) | residual px before -> after | "
             "residual used | pass | pairs used | render s | fit s |", "|" + "---|" * 17]
    lines[-2] = lines[-2].replace("| true offset ms |", "| turn deg | true offset ms |")
    lines[-1] += "---|"
    for r in rows:
        blur = f"{r.get('blur_target', float('nan')):.0f}, {r['blur_px']:.0f}" if r["blur_px"] else "-"
        turn = f"{np.degrees(r['turn']):.0f} | " if "turn" in r else ""
        head = (f"| {r['index']} | {r['frames']} | {r['scene']} | {r['note']} | {blur} | {turn}{r['time_offset'] * 1e3:+.2f} | "
                f"{r['gyro_scale']:.3f} |")
        for label in ("auto", "epipolar") if real else ("auto",):
            fit = r[label]
            used = "-"
            if fit["cal"] is not None:
                used = f"{sum(p['skipped'] is None for p in fit['cal'].pairs)} of {r['frames'] - 1}"
                if fit["cal"].meta["frames_used"] != list(range(r["frames"])):
                    used += f" (frames {fit['cal'].meta['frames_used'][0]}-{fit['cal'].meta['frames_used'][-1]})"
            lines.append(f"{head} {label} | {_cells(r, fit, target)} {used} | {r['t_render']:.0f} | {fit['t_fit']:.1f} |")
            head = "| | | | | | | |" + (" |" if turn else "")
    for label in ("auto", "epipolar") if real else ("auto",):
        n = len(rows)
        lines += ["", f"Pass counts, `residual=\"{label}\"`" + (" (default)" if label == "auto" else "") + ":", "",
                  "| target | pass | fail |", "|---|---|---|"]
        for name in target:
            ok = sum(r[label]["ok"][name] for r in rows)
            lines.append(f"| {name} within {tol[name]} | {ok} | {n - ok} |")
        ok_all = sum(all(r[label]["ok"].values()) for r in rows)
        lines.append(f"| all three | {ok_all} | {n - ok_all} |")
        errs = [(r[label]["err"], r) for r in rows if r[label]["err"] is not None]
        if errs:
            lines += ["", "Absolute error over the cases that ran (50 / 90 % / max):", ""]
            for name in target:
                v = np.abs([e[name] / (r["gyro_scale"] if name == "gyro_scale" else 1) for e, r in errs])
                unit, f = ("%", 100) if name == "gyro_scale" else ("ms", 1e3)
                lines.append(f"- {name}: {np.percentile(v, 50) * f:.2f} / {np.percentile(v, 90) * f:.2f} / {v.max() * f:.2f} {unit}")
        times_fit = [r[label]["t_fit"] for r in rows]
        lines.append(f"- time per burst (`td.calibrate`): median {np.median(times_fit):.1f} s, max {max(times_fit):.1f} s; "
                     f"rendering median {np.median([r['t_render'] for r in rows]):.0f} s")
    notes = sorted({w[:200] for r in rows for label in ("auto", "epipolar") if label in r for w in r[label]["warnings"]})
    if notes:
        lines += ["", "Warnings raised (first 200 characters, each once):", ""] + [f"- {w}" for w in notes]
    if psnr_rows:
        lines += ["", f"Deblurring frame 0 (default method, {GRID[0]} x {GRID[1]} PSF grid) with the field of each camera; "
                  "PSNR dB against frame 0 rendered with a zero exposure (each row at its own start):", "",
                  "| case | blurred | nominal camera | fitted camera | true camera |", "|---|---|---|---|---|"]
        for p in psnr_rows:
            lines.append(f"| {p['index']} | {p['blurred']:.2f} | {p['nominal']:.2f} | {p['fitted']:.2f} | {p['true']:.2f} |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
