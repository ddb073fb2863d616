"""One sharp photo from a burst, against the best single-frame restore of the same frame (issue 30).

Bursts of 1080 x 1920 frames (``_real_bursts``: a linear mosaic scene, real shake from
``phone_shake_gyro/gyro_train.txt`` scaled to 100-250 px of blur per frame, 20 ms exposures at 30
fps, 25 ms rolling-shutter readout, Poisson-Gaussian noise (2000 photons, read noise 0.002),
sRGB, 8 bits, JPEG 90). Two kinds of motion:

- **hand shake**: the shake as logged, whose direction changes from frame to frame (3, 5 and 7
  frames around the middle one);
- **steady pan**: a steady rotation of 6 rad/s about the vertical axis plus the shake at a tenth,
  so the frames' blurs are nearly alike (3 frames).

The reference is the middle frame. **Single frame**: :func:`torchdeblur.deblur` with the true PSF
field (4 x 6 cells), Richardson-Lucy with the photo's total-variation weight (from the measured
noise) at 30, 50, 80, 120, 200 and 300 plain iterations and at 10, 20, 40 and 80 after the
multiscale start of the photo default (``levels="auto"``, "+ms"), and the same extrapolated
(Biggs and Andrews, ``accelerate=True``, "+acc"), in linear light; the best of these is its row.
**Burst**: :func:`torchdeblur.restore_burst` with the true camera and its defaults (the coarse
start, the extended reference image), the prior's weight from the noise alone as for the single
frame (``psf_uncertainty=0``: the PSFs are true), at 10, 20, 40, 80 and 120 full-size
iterations; the best count is its row (on the pan also extrapolated, ``accelerate=True``). Each
method at its best iteration count (a plain Richardson-Lucy degrades past its peak, so same-count
comparisons would flatter the burst); the issue's targets are read at the burst's best count within
4x the single frame's best time (:data:`TIME_LIMIT`, :data:`TARGETS`), listed met or missed. Every
count of a schedule is read from one run by its ``callback`` (the iterations do not depend on how
many follow); its time is the run's wall time up to that iteration, the scoring left out.
Robustness, on the 5-frame hand-shake burst: one neighbour's time stamp 10 ms off, and a moving
object (a 200 px patch of another image pasted into one neighbour's scene where the others show
the mosaic).

PSNR and SSIM against the truth (the scene as the reference's rows saw it, encoded), over the
interior (150 px from every border left out); times are wall seconds on 2 cores with nothing else
of this project running, except where the results file says.

Writes ``scripts/results/burst_study.md`` and ``scripts/results/burst_study.png`` (crops: truth,
blurred, single-frame best, burst).

    flock /tmp/torchdeblur-bench.lock python scripts/burst_study.py
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Tuple

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import torchdeblur as td  # noqa: E402
from torchdeblur.deconv.weights import noise_level  # noqa: E402
from torchdeblur.photo.color import linear_to_srgb, srgb_to_linear  # noqa: E402
from torchdeblur.photo.regularisation import REGULARISERS  # noqa: E402

import _real_bursts as rb  # noqa: E402
from _scenes import write_results  # noqa: E402

SINGLE_ITERATIONS = (30, 50, 80, 120, 200, 300)
SINGLE_MULTISCALE = (10, 20, 40, 80)
"""Full-size iterations of the single frame's multiscale start (``levels="auto"``, the photo default's
schedule; issue 32), plain and extrapolated, beside the plain counts: the single frame's best is the best of all."""
BURST_ITERATIONS = (10, 20, 40, 80, 120)
TIME_LIMIT = 4.0
"""The issue's time target: the burst within this many times the single frame's best restore."""
TARGETS = (("hand shake", 3, 2.0), ("hand shake", 5, 3.0), ("steady pan", 3, 1.0))
"""``(burst, frames, dB)``: the gain over the single frame's best that the issue asks of each burst,
within :data:`TIME_LIMIT`; the robustness rows (a wrong stamp, a moving object) at most
:data:`ROBUST_LOSS` dB below it."""
ROBUST_LOSS = 0.3
CROP = 150
GRID = (4, 6)


def score(x: torch.Tensor, truth: torch.Tensor) -> tuple:
    x = x.clamp(0, 1)[None].float()
    t = truth[None].float()
    return float(td.psnr(x, t, crop=CROP)), float(td.ssim(x, t, crop=CROP))


class Checkpoints:
    """A deconvolver's ``callback(iteration, x)`` (``x`` linear, ``(1, C, H, W)``) that scores the
    estimate at each of ``counts``: ``runs[key] = (PSNR, SSIM, seconds, image)``, the seconds from
    ``start()`` up to that iteration without the time spent scoring."""

    def __init__(self, counts, truth: torch.Tensor, suffix: str = ""):
        self.counts, self.truth, self.suffix = tuple(counts), truth, suffix
        self.runs, self.spent, self.t0 = {}, 0.0, None

    def start(self) -> "Checkpoints":
        self.t0, self.spent = time.perf_counter(), 0.0
        return self

    def __call__(self, it: int, x: torch.Tensor) -> None:
        now = time.perf_counter()
        if it + 1 in self.counts:
            image = linear_to_srgb(x.clamp(0, 1))[0]
            self.runs[f"{it + 1}{self.suffix}" if self.suffix else it + 1] = (
                *score(image, self.truth), now - self.t0 - self.spent, image)
        self.spent += time.perf_counter() - now


SINGLE_SCHEDULES = ((SINGLE_ITERATIONS, {}, ""), (SINGLE_MULTISCALE, {"levels": "auto"}, "+ms"),
                    (SINGLE_MULTISCALE, {"levels": "auto", "accelerate": True}, "+acc"))
"""The single frame's runs: ``(counts, options, suffix of the counts)``."""


def single(b: rb.Burst, k: int, schedules=SINGLE_SCHEDULES, grid=GRID) -> dict:
    """The reference alone, Richardson-Lucy-TV at each count of each of ``schedules`` on a ``grid``
    field: the best row and every count's PSNR."""
    y = b.frames[k]
    sigma = float(noise_level(srgb_to_linear(y[None])).max())
    weight = REGULARISERS["richardson_lucy"](sigma)["weight"]
    runs = {}
    for counts, options, suffix in schedules:
        marks = Checkpoints(counts, b.truth[k], suffix).start()
        field = td.psf_field(b.log, b.camera, (b.times[k], b.times[k] + b.exposure), grid=grid)
        td.deblur(y, field, "richardson_lucy", linear=True,
                  options={**options, "num_iter": max(counts), "weight": weight, "callback": marks})
        runs.update(marks.runs)
    best = max(runs, key=lambda n: runs[n][0])
    return {"best": best, "runs": runs}


def burst(b: rb.Burst, k: int, frames, times=None, counts=BURST_ITERATIONS, grid=GRID, **options) -> dict:
    """The burst restore at each of ``counts`` (one run on a ``grid`` field; ``options`` to
    :func:`torchdeblur.restore_burst`); ``weights``: the neighbours' mean robust weights after the last."""
    sub = b.frames[frames]
    t = b.times[frames] if times is None else times
    marks = Checkpoints(counts, b.truth[k]).start()
    res = td.restore_burst(sub, b.log, b.camera, frame_times=t, exposure_time=b.exposure, reference=frames.index(k),
                           linear=True, num_iter=max(counts), grid=grid, psf_uncertainty=0.0, callback=marks, **options)
    best = max(marks.runs, key=lambda n: marks.runs[n][0])
    return {"best": best, "runs": marks.runs, "weights": res.weights}


def within_time(s: dict, m: dict):
    """The burst's best count within :data:`TIME_LIMIT` times the single frame's best restore, or ``None``."""
    limit = TIME_LIMIT * s["runs"][s["best"]][2]
    fitting = [n for n in m["runs"] if m["runs"][n][2] <= limit]
    return max(fitting, key=lambda n: m["runs"][n][0]) if fitting else None


def counts_cell(runs: dict, counts) -> str:
    """``"dB (s) / dB (s) / ..."``: the PSNR and seconds of :class:`Checkpoints` ``runs`` at each of ``counts``."""
    return " / ".join(f"{runs[n][0]:.2f} ({runs[n][2]:.0f} s)" for n in counts)


def row(name: str, b: rb.Burst, k: int, frames, s: dict, m: dict) -> Tuple[str, dict]:
    """The table row of one burst and ``{name, frames, gain, fast}``: the gain at the burst's best
    count, and within :data:`TIME_LIMIT` (``None`` where no count fits it)."""
    sb, bb = s["runs"][s["best"]], m["runs"][m["best"]]
    fast = within_time(s, m)
    fb = None if fast is None else m["runs"][fast]
    within = (f"none within {TIME_LIMIT:g}x" if fb is None else
              f"{fb[0]:.2f} / {fb[1]:.3f} ({fast} it., {fb[2] / sb[2]:.1f}x): **{fb[0] - sb[0]:+.2f}**")
    blur = ", ".join(f"{b.blur_px[j]:.0f}" for j in frames)
    curve = counts_cell(m["runs"], BURST_ITERATIONS)
    scurve = counts_cell(s["runs"], list(SINGLE_ITERATIONS) + [f"{n}{x}" for x in ("+ms", "+acc") for n in SINGLE_MULTISCALE])
    weights = ", ".join(f"{w:.2f}" for j, w in sorted(m["weights"].items()) if j != frames.index(k))
    text = (f"| {name} | {len(frames)} | {blur} | {score(b.frames[k], b.truth[k])[0]:.2f} | {sb[0]:.2f} / {sb[1]:.3f} "
            f"({s['best']} it., {sb[2]:.1f} s) | {bb[0]:.2f} / {bb[1]:.3f} ({m['best']} it., {bb[2]:.1f} s) | "
            f"**{bb[0] - sb[0]:+.2f}** | {bb[2] / sb[2]:.1f}x | {within} | {scurve} | {curve} | {weights} |")
    return text, {"name": name, "frames": len(frames), "gain": bb[0] - sb[0], "fast": None if fb is None else fb[0] - sb[0]}


def solver_variant(name: str) -> bool:
    """Whether a row named ``name`` is its burst at one of its solver variants (``"<burst>"`` or
    ``"<burst>: burst ..."``), not a robustness row of other data (a wrong stamp, a moving object)."""
    return ":" not in name or ": burst " in name


def burst_of(name: str) -> str:
    """The burst a row named ``name`` is of: ``"<burst>"`` before any ``": ..."``."""
    return name.split(":")[0]


def target_lines(results) -> list:
    """The issue's targets against :func:`row`'s dicts, within :data:`TIME_LIMIT`: each seed's burst at
    its best solver variant (rows named ``"<burst>: burst ..."``), each robustness row on its own."""
    lines = ["", f"Targets (the gain over the single frame's best, the burst within {TIME_LIMIT:g}x its time):", ""]
    for burst_name, count, gain in TARGETS:
        seeds: dict = {}
        for r in results:
            if r["name"].startswith(burst_name) and r["frames"] == count and solver_variant(r["name"]):
                seeds.setdefault(burst_of(r["name"]), []).append(r["fast"])
        for seed_name, gains in seeds.items():
            fitting = [g for g in gains if g is not None]
            best = max(fitting) if fitting else None
            shown = f"no count within {TIME_LIMIT:g}x" if best is None else f"{best:+.2f} dB"
            lines.append(f"- {seed_name}, {count} frames: {shown} against >= {gain:+g}: "
                         f"{'met' if best is not None and best >= gain else '**missed**'}")
    for r in results:
        if not solver_variant(r["name"]):
            shown = f"no count within {TIME_LIMIT:g}x" if r["fast"] is None else f"{r['fast']:+.2f} dB"
            ok = r["fast"] is not None and r["fast"] >= -ROBUST_LOSS
            lines.append(f"- {r['name']} ({r['frames']} frames): {shown} against >= -{ROBUST_LOSS:g}: "
                         f"{'met' if ok else '**missed**'}")
    return lines


def figure(b: rb.Burst, k: int, s: dict, m: dict, path: Path) -> None:
    from PIL import Image

    box = (slice(300, 660), slice(700, 1180))
    tiles = [b.truth[k], b.frames[k], s["runs"][s["best"]][3], m["runs"][m["best"]][3]]
    crops = [(t.clamp(0, 1)[:, box[0], box[1]].permute(1, 2, 0).numpy() * 255).astype(np.uint8) for t in tiles]
    Image.fromarray(np.concatenate(crops, axis=1)).save(path)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=ROOT.parent / "shared" / "data")
    ap.add_argument("--out", type=Path, default=ROOT / "scripts" / "results" / "burst_study.md")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    args = ap.parse_args(argv)
    torch.set_num_threads(2)
    start = time.perf_counter()
    logpath = args.data / "phone_shake_gyro" / "gyro_train.txt"
    rows, notes, results = [], [], []

    def add(made) -> None:
        rows.append(made[0])
        results.append(made[1])
    fig_done = False
    for seed in args.seeds:
        shake, panned, t0, t_start, gain = rb.study_motion(logpath, seed)
        print(f"seed {seed}: shake from {t_start:.1f} s of the log, rates x{gain:.1f}", flush=True)
        b = rb.render(shake, 7, start=t0, seed=seed, truth_of=[3])
        k = 3
        s = single(b, k)
        for frames in ([2, 3, 4], [1, 2, 3, 4, 5], [0, 1, 2, 3, 4, 5, 6]):
            m = burst(b, k, frames)
            add(row(f"hand shake, seed {seed}", b, k, frames, s, m))
            print(rows[-1], flush=True)
            if len(frames) == 5 and not fig_done:
                figure(b, k, s, m, args.out.with_suffix(".png"))
                fig_done = True
            if len(frames) == 5 and seed == args.seeds[0]:
                wrong = b.times[frames].copy()
                wrong[3] += 0.010
                r = burst(b, k, frames, wrong)
                add(row(f"hand shake, seed {seed}: frame 4's stamp 10 ms off", b, k, frames, s, r))
                print(rows[-1], flush=True)
        if seed == args.seeds[0]:  # a moving object: frame 4 sees another patch pasted into the scene
            scene = rb.mosaic((rb.SIZE[0] + 2 * rb.MARGIN, rb.SIZE[1] + 2 * rb.MARGIN))
            moved = scene.clone()
            moved[..., 700:900, 1100:1300] = scene[..., 100:300, 100:300].flip(-1)
            other = rb.render(shake, 7, start=t0, seed=seed + 100, scene=moved)
            b_obj = rb.Burst(b.frames.clone(), b.log, b.camera, b.times, b.exposure, b.truth, b.blur_px)
            b_obj.frames[4] = other.frames[4]
            frames = [1, 2, 3, 4, 5]
            r = burst(b_obj, k, frames)
            add(row(f"hand shake, seed {seed}: a moving object in frame 4", b_obj, k, frames, s, r))
            print(rows[-1], flush=True)
        # a steady pan: nearly the same blur in every frame
        p = rb.render(panned, 3, start=t0, seed=seed + 10, truth_of=[1])
        sp = single(p, 1)
        mp = burst(p, 1, [0, 1, 2])
        add(row(f"steady pan, seed {seed}", p, 1, [0, 1, 2], sp, mp))
        print(rows[-1], flush=True)
        if seed == args.seeds[0]:
            ma = burst(p, 1, [0, 1, 2], accelerate=True)
            add(row(f"steady pan, seed {seed}: burst extrapolated (`accelerate=True`)", p, 1, [0, 1, 2], sp, ma))
            print(rows[-1], flush=True)
    head = [
        "# One sharp photo from a burst (issue 30)",
        "",
        f"`python scripts/burst_study.py` on {time.strftime('%Y-%m-%d')}, 2 cores, {time.perf_counter() - start:.0f} s in all. "
        "The setting is the script's docstring: 1080 x 1920 frames, 20 ms exposures, 25 ms readout, real shake scaled "
        "to 100-250 px of blur, Poisson-Gaussian noise, JPEG 90; the reference is the middle frame; single frame and "
        "burst each at its best iteration count; PSNR (dB) / SSIM over the interior.",
        "",
        "| burst | frames | blur px (per frame) | input dB | single frame best | burst best | gain dB | time, burst / single |"
        f" burst best within {TIME_LIMIT:g}x the single's time (gain dB) |"
        f" single dB (s) at {'/'.join(map(str, SINGLE_ITERATIONS))} it., then {'/'.join(map(str, SINGLE_MULTISCALE))} after"
        f" coarse levels (+ms), then the same extrapolated (+acc) | burst dB (s) at {'/'.join(map(str, BURST_ITERATIONS))} it. |"
        " neighbours' mean weights (after the last count) |",
        "|---|---:|---|---:|---|---|---:|---:|---|---|---|---|",
    ]
    write_results(args.out, "\n".join(head + rows + target_lines(results) + notes + ["", "![truth, blurred, single-frame best, burst (5 frames)]"
                                                             "(burst_study.png)", ""]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
