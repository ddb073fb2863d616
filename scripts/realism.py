"""Real photos are not synthetic ones: linear light, clipped highlights, JPEG, phone noise, PSF errors.

Scene: scikit-image's ``astronaut`` (``--scene``: another) resized to 576 x 768 (H x W), taken as
sRGB-encoded and linearised (IEC 61966-2-1); six lamps (discs of radius 3-6 px) at 2, 4, 8,
12, 16 and 20 times white are painted into the linear scene. 0.1 s of smooth hand shake
(:func:`torchdeblur.data.hand_shake`, 4-12 Hz, RMS 0.15 / 0.15 / 0.05 rad/s), camera of
``f = 2250 px`` (the 26 mm-equivalent field of view of a phone at this size); the blurred image
is the exact ``projective_blur`` of the *linear* scene (light adds), then Poisson-Gaussian noise
at two phone ISO levels (:data:`ISO`), clipped at white (the sensor saturates), sRGB-encoded,
8-bit and JPEG-compressed by Pillow at quality 85 and 95 (4:2:0, its default).

Every method is given the photo's encoded values and an IMU log with an error: gyro scale 0.8,
1.0, 1.2 (calibrations are ~20% off) and time offset 0, +5, -5 ms (:data:`PSF_ERRORS`).
``default`` and ``fast`` are :func:`torchdeblur.restore` with those pipelines and
``info=PhotoInfo()`` (what :func:`torchdeblur.io.read_image` returns for a JPEG: ``linear="auto"``
linearises; the default deconvolves a photo with its ``photo_method``, Richardson-Lucy with the
saturation mask and a total-variation weight from the effective noise); ``by hand`` is today's best by hand, the baseline to beat: the photo linearised by
hand, :func:`torchdeblur.deblur` with Richardson-Lucy (30 iterations, no saturation mask) on
the 3 x 4 field of :func:`torchdeblur.psf_field`, re-encoded. With the exact PSF, also the
default's photo deconvolver without linearisation (``linear=False``) and without the saturation mask
(``saturation="off"``).

PSNR and SSIM against the sharp image (encoded, lamps clipped at white) over the interior (the
largest kernel size from the border), outputs clipped to [0, 1]; "gain" is the PSNR above the
blurred input's. Times are wall seconds of the whole call (plan, PSFs, deconvolution), CPU.

Writes ``scripts/results/realism.md`` and the figure ``scripts/results/realism.png`` (``--out``:
that file and the figure beside it; ``--scene``: another scikit-image photo, ``--seed``: another
shake, as checks that the rules are not fitted to one image). The exact blurred images are
cached in the git-ignored ``results/cache/``.

    flock /tmp/torchdeblur-bench.lock python scripts/realism.py [--quick]
"""

from __future__ import annotations

import argparse
import io
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import torchdeblur as td  # noqa: E402
from torchdeblur.color import linear_to_srgb, srgb_to_linear  # noqa: E402
from torchdeblur.data import hand_shake  # noqa: E402
from torchdeblur.imu import ImuLog  # noqa: E402
from torchdeblur.io import PhotoInfo  # noqa: E402
from torchdeblur.metrics import psnr, ssim  # noqa: E402
from torchdeblur.noise import poisson_gaussian_noise  # noqa: E402

from _scenes import camera, photo, rotation_homographies, write_results  # noqa: E402

SIZE = (576, 768)
FOCAL = 2250.0
EXPOSURE = (0.02, 0.12)
LOG_SPAN = 0.14
SHAKE = (0.15, 0.15, 0.05)
"""RMS angular velocity about x, y, z, rad/s."""
LAMPS = [((120, 150), 4, 2.0), ((90, 620), 3, 4.0), ((300, 400), 5, 8.0), ((470, 200), 6, 12.0),
         ((420, 650), 4, 16.0), ((200, 330), 3, 20.0)]
"""``((row, col), radius px, brightness x white)`` of the lamps."""
ISO = {"ISO 200": (2000.0, 0.0015), "ISO 1600": (250.0, 0.004)}
"""Phone noise levels: ``(photo-electrons at white, read noise in units of white)``."""
QUALITIES = (85, 95)
PSF_ERRORS = [("exact", 1.0, 0.0), ("gyro x0.8", 0.8, 0.0), ("gyro x1.2", 1.2, 0.0), ("+5 ms", 1.0, 0.005),
              ("-5 ms", 1.0, -0.005)]
"""``(label, gyro scale, time offset s)`` of the log the deconvolvers are given."""


def scene(name: str):
    """The sharp linear scene ``(1, 3, H, W)`` with its lamps, and the sharp encoded target."""
    lin = srgb_to_linear(photo(SIZE, name))
    rows, cols = torch.meshgrid(torch.arange(SIZE[0]), torch.arange(SIZE[1]), indexing="ij")
    for (r, c), rad, level in LAMPS:
        lin[..., (rows - r) ** 2 + (cols - c) ** 2 <= rad**2] = level
    return lin, linear_to_srgb(lin.clamp(0, 1))


def jpeg(encoded: torch.Tensor, quality: int) -> torch.Tensor:
    """8-bit JPEG round trip through Pillow, ``(1, 3, H, W)`` in [0, 1]."""
    from PIL import Image

    arr = (encoded[0].permute(1, 2, 0).clamp(0, 1).numpy() * 255).round().astype(np.uint8)
    buf = io.BytesIO()
    Image.fromarray(arr).save(buf, format="JPEG", quality=quality)
    out = np.asarray(Image.open(io.BytesIO(buf.getvalue())).convert("RGB"), dtype=np.float32) / 255.0
    return torch.from_numpy(out).permute(2, 0, 1)[None]


def blurred_linear(lin: torch.Tensor, seed: int, cache: Path, name: str = "astronaut") -> torch.Tensor:
    """The exact projective blur of the linear scene ``name`` over the exposure (cached)."""
    path = cache / f"realism_{name}_{seed}_{SIZE[0]}x{SIZE[1]}_{SHAKE[0]}_{SHAKE[2]}_{len(LAMPS)}.pt"
    if path.is_file():
        return torch.load(path)
    fine = hand_shake(duration=LOG_SPAN, rate=8000.0, rms=SHAKE, band=(4.0, 12.0), seed=seed)
    keep = (fine.time >= EXPOSURE[0]) & (fine.time <= EXPOSURE[1])
    hom = rotation_homographies(ImuLog(time=fine.time[keep], gyro=fine.gyro[keep]), FOCAL, SIZE)
    out = td.projective_blur(lin.to(torch.float32), hom).to(torch.float32)
    cache.mkdir(parents=True, exist_ok=True)
    torch.save(out, path)
    return out


def by_hand(photo_enc, log, cam):
    """Today's best by hand: linearise, Richardson-Lucy 30 it. on the 3 x 4 field, re-encode."""
    field = td.psf_field(log, cam, EXPOSURE, grid=(3, 4), dtype=photo_enc.dtype)
    out = td.deblur(srgb_to_linear(photo_enc), field, "richardson_lucy", options={"num_iter": 30, "saturation": "off", "weight": 0.0})
    return linear_to_srgb(out)


def _notes(result) -> str:
    """The restore's noise and safeguard decisions, for the table."""
    return "; ".join(f"{d.name}: {d.choice}" for d in result.plan.decisions if d.name in ("noise", "safeguard"))


def default_without(option: dict, linear):
    """The default's photo deconvolver with ``option`` added, and ``linear``."""
    cfg = td.pipeline.PipelineConfig.load("default")
    cfg = replace(cfg, method=cfg.photo_method or cfg.method, photo_method=None,
                  method_options={**(cfg.photo_method_options if cfg.photo_method else cfg.method_options), **option},
                  name="default-ablation")
    return lambda y, log, cam: td.restore(y, log, cam, EXPOSURE, config=cfg, info=PhotoInfo(), linear=linear)


METHODS = {
    "default": lambda y, log, cam: td.restore(y, log, cam, EXPOSURE, info=PhotoInfo()),
    "fast": lambda y, log, cam: td.restore(y, log, cam, EXPOSURE, config="fast", info=PhotoInfo()),
    "by hand (RL, linearised by hand)": by_hand,
}
ABLATIONS = {
    "default, not linearised": default_without({}, False),
    "default, no saturation mask": default_without({"saturation": "off"}, "auto"),
}


def run(names, isos, qualities, errors, seed: int, cache: Path, figure_path: Path):
    rows = []
    crop = 0
    figure = {}
    for name in names:
        lin, sharp = scene(name)
        blurred = blurred_linear(lin, seed, cache, name)
        base = hand_shake(duration=LOG_SPAN, rate=1000.0, rms=SHAKE, band=(4.0, 12.0), seed=seed)
        cam0 = camera(SIZE, FOCAL)
        crop = max(crop, td.psf_field(base, cam0, EXPOSURE, grid=(3, 4)).kernel_size)
        for iso in isos:
            photons, read = ISO[iso]
            noisy = poisson_gaussian_noise(blurred.clamp_min(0), photons, read, generator=seed).clamp(0, 1)
            encoded = linear_to_srgb(noisy)
            for q in qualities:
                y = jpeg(encoded, q)
                ref = (float(psnr(y, sharp, crop=crop)), float(ssim(y, sharp, crop=crop)))
                for label, scale, offset in errors:
                    log = ImuLog(time=base.time, gyro=base.gyro * scale)
                    cam = replace(cam0, time_offset=offset) if offset else cam0
                    methods = dict(METHODS, **(ABLATIONS if label == "exact" else {}))
                    for method, fn in methods.items():
                        t0 = time.perf_counter()
                        result = fn(y, log, cam)
                        seconds = time.perf_counter() - t0
                        notes = _notes(result) if hasattr(result, "plan") else ""
                        out = (result.image if hasattr(result, "plan") else result).clamp(0, 1)
                        p, s = float(psnr(out, sharp, crop=crop)), float(ssim(out, sharp, crop=crop))
                        rows.append((name, iso, q, label, method, p, s, ref[0], ref[1], seconds, notes))
                        print(f"{name:9s} {iso:8s} q{q} {label:9s} {method:32s} {p:6.2f} dB (input {ref[0]:.2f}, "
                              f"gain {p - ref[0]:+.2f})  SSIM {s:.3f} ({ref[1]:.3f})  {seconds:5.1f} s  {notes}", flush=True)
                        first = (name, iso, q, label) == (names[0], isos[0], qualities[0], "exact")
                        if first and method in ("default", *ABLATIONS):
                            figure[method] = out
                if (name, iso, q) == (names[0], isos[0], qualities[0]):
                    figure = {f"blurred (JPEG q{q}, {iso})": y, **figure, "sharp": sharp}
    draw(figure, figure_path)
    return rows, crop


def draw(panels: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    (r, c), _, _ = LAMPS[2]
    box = (slice(r - 110, r + 110), slice(c - 150, c + 150))
    fig, axes = plt.subplots(1, len(panels), figsize=(3.2 * len(panels), 2.8))
    for ax, (title, img) in zip(axes, panels.items()):
        ax.imshow(img[0].permute(1, 2, 0)[box].clamp(0, 1).numpy())
        ax.set_title(title, fontsize=8)
        ax.axis("off")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    print(f"written {path}")


def table(rows, crop: int) -> str:
    lines = ["| scene | noise | JPEG q | PSF given | method | PSNR (dB) | gain (dB) | SSIM | input PSNR | input SSIM | time (s) | plan notes |",
             "|---|---|---:|---|---|---:|---:|---:|---:|---:|---:|---|"]
    for name, iso, q, label, method, p, s, rp, rs, t, notes in rows:
        lines.append(f"| {name} | {iso} | {q} | {label} | {method} | {p:.2f} | {p - rp:+.2f} | {s:.3f} | {rp:.2f} | {rs:.3f} "
                     f"| {t:.1f} | {notes} |")
    return "\n".join(lines)


def read_baseline(path) -> dict:
    """``(scene, noise, JPEG q, PSF given) -> PSNR`` of the default in an earlier ``realism.md`` (its table)."""
    out = {}
    for line in Path(path).read_text().splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) >= 6 and cells[4] == "default":
            try:
                out[(cells[0], cells[1], int(cells[2]), cells[3])] = float(cells[5])
            except ValueError:
                continue
    return out


def targets(rows, baseline=None) -> str:
    """The issue's targets, each with the number measured (the worst case)."""
    def gains(method, labels=None):
        return [p - rp for _, _, _, lab, m, p, _, rp, _, _, _ in rows if m == method and (labels is None or lab in labels)]

    def versus():
        best = {}
        for name, iso, q, lab, m, p, *_ in rows:
            best.setdefault((name, iso, q, lab), {})[m] = p
        return [v["default"] - v["by hand (RL, linearised by hand)"] for v in best.values()
                if "default" in v and "by hand (RL, linearised by hand)" in v]

    checks = [
        ("default >= 6 dB above the blurred input, exact PSF", gains("default", {"exact"}), 6.0),
        ("default >= 3.5 dB above the input, gyro 20% short (x0.8)", gains("default", {"gyro x0.8"}), 3.5),
        ("default ahead of the by-hand baseline, every condition (dB ahead)", versus(), 0.0),
        ("fast >= 1 dB above the input, every condition", gains("fast"), 1.0),
    ]
    if baseline:
        ahead = [p - baseline[(name, iso, q, lab)] for name, iso, q, lab, m, p, *_ in rows
                 if m == "default" and (name, iso, q, lab) in baseline]
        checks.append(("default never below the baseline's default (issue 32: the multiscale start), every condition "
                       "(dB ahead)", ahead, 0.0))
    lines = ["| target | worst measured | met |", "|---|---:|---|"]
    for text, values, need in checks:
        if values:
            worst = min(values)
            lines.append(f"| {text} | {worst:+.2f} | {'yes' if worst >= need else '**no**'} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="one scene, ISO 1600, JPEG q85, exact and 0.8 gyro")
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--scene", default="astronaut", help="the scikit-image photo (a check on a second scene)")
    ap.add_argument("--out", default=None)
    ap.add_argument("--baseline", default=None, help="an earlier realism.md: the default compared with its default")
    args = ap.parse_args(argv)
    torch.set_num_threads(max(1, torch.get_num_threads()))
    if args.quick:
        spec = ([args.scene], ["ISO 1600"], [85], PSF_ERRORS[:2])
    else:
        spec = ([args.scene], list(ISO), list(QUALITIES), PSF_ERRORS)
    t0 = time.perf_counter()
    out = Path(args.out) if args.out else ROOT / "scripts" / "results" / ("realism_quick.md" if args.quick else "realism.md")
    figure = out.with_suffix(".png")
    rows, crop = run(*spec, args.seed, ROOT / "results" / "cache", figure)
    head = (f"# Realism: linear light, clipped lamps, phone noise, JPEG, PSF errors\n\n"
            f"{' '.join(__doc__.split(chr(10) + chr(10))[1].split())}\n\n"
            f"Scene {args.scene}, {SIZE[0]} x {SIZE[1]}, hand-shake seed {args.seed}, interior = {crop} px in; "
            f"{'--quick; ' if args.quick else ''}torch {torch.__version__}, {torch.get_num_threads()} thread(s); "
            f"total {time.perf_counter() - t0:.0f} s.\n\n![realism]({figure.name})\n\n## Targets (issues 13, 32)\n\n")
    baseline = read_baseline(args.baseline) if args.baseline else None
    note = (f"Baseline for the issue-32 row: {args.baseline} ({len(baseline)} default rows).\n\n" if baseline else "")
    text = head + note + targets(rows, baseline) + "\n\n## Every method, every condition\n\n" + table(rows, crop) + "\n"
    write_results(out, text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
