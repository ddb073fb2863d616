"""Deconvolution quality on a spatially-variant hand-shake scene, against the seed's way.

Scene: scikit-image's ``astronaut()`` resized to 768 x 1024 (H x W), RGB, float32; 0.1 s of
smooth synthetic hand shake (:func:`torchdeblur.data.hand_shake`: band-limited angular velocity,
4-12 Hz, RMS ``--rate-xy`` about x and y and 0.3 rad/s about z, read as camera-frame rates),
integrated on SO(3); ``H(t) = K R(t)^T K^-1`` with ``f = 3000 px`` and the principal point at
the centre. The blurred image is the exact ``projective_blur(image, H(t))`` (not our forward
model), plus the seed's 8-bit noise ``clip(255 b + rint(N(0, 1)), 0, 255) / 255``. The true
PSFs: each cell centre's path through ``H(t)``, rasterised bilinearly
(:func:`torchdeblur.psf.rasterize`), on a 3 x 4 grid.

Every method gets the same noisy image and the same true field. PSNR and SSIM (Gaussian, as
scikit-image) against the sharp image over the interior (``k`` px from the border, ``k`` the
kernel size), outputs clipped to [0, 1] first. "seed" is the thesis' way: scikit-image's
``unsupervised_wiener`` on the whole image once per PSF (periodic), hard-edged regions stitched.

``--borders`` instead measures the border handling of the single-PSF Wiener filter (the table
in :func:`torchdeblur.deconv.wiener`): grey astronaut 512 x 640 blurred by full convolution of a
larger image (then cropped) with asymmetric motion PSFs, 8-bit noise, against the same crop
blurred circularly (the circular filter's ideal).

Writes ``scripts/results/deblur_quality.md`` (or ``scripts/results/deblur_borders.md``; ``--out``).
The exact blurred images are cached in the git-ignored ``results/cache/`` (not a result).

    flock /tmp/torchdeblur-bench.lock python scripts/deblur_quality.py [--scenes 5:0.3,1:0.3] [--quick]
    flock /tmp/torchdeblur-bench.lock python scripts/deblur_quality.py --borders
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from torchdeblur.blur import projective_blur  # noqa: E402
from torchdeblur.data import hand_shake  # noqa: E402
from torchdeblur.deconv import deblur_field, richardson_lucy, wiener  # noqa: E402
from torchdeblur.deconv._fourier import psf_to_otf  # noqa: E402
from torchdeblur.deconv.hyper_laplacian import deconvolve_regions  # noqa: E402
from torchdeblur.field import cell_centres  # noqa: E402
from torchdeblur.metrics import psnr, ssim  # noqa: E402
from torchdeblur.noise import seed_noise  # noqa: E402
from torchdeblur.psf import displacements  # noqa: E402

from _scenes import field_from_homographies, motion_psf, photo, rotation_homographies, write_results  # noqa: E402

H_IMG, W_IMG = 768, 1024
FOCAL = 3000.0
EXPOSURE = 0.1
GRID = (3, 4)


def homographies(seed: int, rate_xy: float, rate_z: float = 0.3, samples_per_s: float = 4000.0):
    """``(S, 3, 3)`` t0 -> t homographies of the hand shake, and the peak rates (rad/s)."""
    log = hand_shake(duration=EXPOSURE, rate=samples_per_s, rms=(rate_xy, rate_xy, rate_z), band=(4.0, 12.0), seed=seed)
    return rotation_homographies(log, FOCAL, (H_IMG, W_IMG)), np.abs(log.gyro).max(0)


def windowed_rl(y, field, num_iter=30):
    """The naive windowed Richardson-Lucy: each region on its own (30 it.), blended with the windows."""
    k = field.kernel_size
    return deconvolve_regions(y, field, lambda t, p: richardson_lucy(t, p, num_iter=num_iter), margin=k)


METHODS = [  # (label, function of (noisy, field))
    ("seed: skimage unsupervised_wiener per PSF, whole image, hard stitch",
     lambda y, f: deblur_field(y, f, "unsupervised_wiener_skimage", spatial="seed", border="circular")),
    ("windowed Richardson-Lucy (per region, 30 it.)", windowed_rl),
    ("wiener (per region, liu_jia)", lambda y, f: deblur_field(y, f, "wiener")),
    ("wiener (per region, masked)", lambda y, f: deblur_field(y, f, "wiener", border="masked", weight=3e-3)),
    ("unsupervised_wiener (torch, per region)", lambda y, f: deblur_field(y, f, "unsupervised_wiener", generator=0)),
    ("richardson_lucy (field operator, 30 it.)", lambda y, f: deblur_field(y, f, "richardson_lucy")),
    ("richardson_lucy (field operator, 40 it., tv 2e-3)", lambda y, f: deblur_field(y, f, "richardson_lucy", num_iter=40, weight=2e-3)),
    ("hyper_laplacian (per region)", lambda y, f: deblur_field(y, f, "hyper_laplacian", solver="regions")),
    ("hyper_laplacian (defaults: field operator for k >= 45)", lambda y, f: deblur_field(y, f, "hyper_laplacian")),
    ("total_variation (field operator, defaults)", lambda y, f: deblur_field(y, f, "total_variation")),
]
QUICK = {"windowed Richardson-Lucy (per region, 30 it.)", "wiener (per region, liu_jia)",
         "hyper_laplacian (defaults: field operator for k >= 45)",
         "richardson_lucy (field operator, 30 it.)", "total_variation (field operator, defaults)"}


def run_scene(seed: int, rate_xy: float, quick: bool, cache: Path):
    x = photo((H_IMG, W_IMG), dtype=torch.float32)
    probe = torch.cat([cell_centres((H_IMG, W_IMG), (12, 16)).reshape(-1, 2),
                       torch.tensor([[0.0, 0.0], [W_IMG - 1.0, 0.0], [0.0, H_IMG - 1.0], [W_IMG - 1.0, H_IMG - 1.0]],
                                    dtype=torch.float64)])
    rate = 4000.0
    while True:  # sample the exposure finely enough that no image point moves more than 0.25 px per step
        hom, peaks = homographies(seed, rate_xy, samples_per_s=rate)
        d = displacements(hom, probe)
        step = float((d[:, 1:] - d[:, :-1]).norm(dim=-1).max())
        if step <= 0.25:
            break
        rate = math.ceil(rate * step / 0.24 / 1000) * 1000.0
    field = field_from_homographies(hom, (H_IMG, W_IMG), GRID, dtype=torch.float32)
    length = float((d[:, 1:] - d[:, :-1]).norm(dim=-1).sum(1).max())
    k = field.kernel_size
    blurred_path = cache / f"deblur_quality_blurred_{seed}_{rate_xy}_{hom.shape[0]}.pt"
    t0 = time.perf_counter()
    if blurred_path.is_file():
        blurred = torch.load(blurred_path)
    else:
        blurred = projective_blur(x, hom)
        cache.mkdir(parents=True, exist_ok=True)
        torch.save(blurred, blurred_path)
    t_blur = time.perf_counter() - t0
    noisy = seed_noise(blurred, generator=seed, round_input=False)
    head = (f"scene seed {seed}: RMS rate x/y {rate_xy} rad/s, z 0.3 rad/s; peak |w| = "
            + ", ".join(f"{a}: {p:.2f}" for a, p in zip("xyz", peaks))
            + f" rad/s; S = {hom.shape[0]} samples (largest path step {step:.2f} px), longest path {length:.0f} px, "
            f"k = {k}; projective_blur {t_blur:.0f} s")
    print(head, flush=True)
    rows = []

    def score(label, out, seconds):
        out = out.clamp(0, 1)
        row = (label, float(psnr(out, x, crop=k)), float(ssim(out, x, crop=k)), seconds)
        rows.append(row)
        print(f"  {label:70s} {row[1]:6.2f} dB  SSIM {row[2]:.4f}  {seconds:7.1f} s", flush=True)

    score("input (blurred + noise)", noisy, 0.0)
    for label, fn in METHODS:
        if quick and label not in QUICK:
            continue
        t0 = time.perf_counter()
        out = fn(noisy, field)
        score(label, out, time.perf_counter() - t0)
    return head, rows


def borders(out_path: Path):
    from torchdeblur.deconv.wiener import DEFAULT_WEIGHT

    margin = 96
    big = photo((512 + 2 * margin, 640 + 2 * margin), grey=True, dtype=torch.float32).double()  # rounded to float32 first, as the table was made
    sharp = big[..., margin:-margin, margin:-margin]
    names = ["circular", "reflect", "edgetaper", "liu_jia", "masked"]
    lines = [f"grey astronaut 512 x 640, motion PSFs, weight {DEFAULT_WEIGHT}, 8-bit noise; interior PSNR (k px in), dB",
             "", "| k | " + " | ".join(names) + " | circular ideal |", "|---:|" + "---:|" * (len(names) + 1)]
    for k, seed in ((31, 0), (45, 7), (61, 3)):
        psf = motion_psf(k, seed).double()
        full = torch.nn.functional.conv2d(big, psf.flip(-1, -2)[None, None])
        m = margin - k // 2
        y = seed_noise(full[..., m:full.shape[-2] - m, m:full.shape[-1] - m], generator=seed, round_input=False)
        circ = torch.fft.irfft2(psf_to_otf(psf, sharp.shape[-2:]) * torch.fft.rfft2(sharp), s=sharp.shape[-2:])
        yc = seed_noise(circ, generator=seed, round_input=False)
        row = []
        for name in names:
            t0 = time.perf_counter()
            out = wiener(y, psf, border=name)
            row.append((float(psnr(out, sharp, crop=k)), time.perf_counter() - t0))
        ideal = float(psnr(wiener(yc, psf, border="circular"), sharp, crop=k))
        lines.append(f"| {k} | " + " | ".join(f"{p:.2f}" for p, _ in row) + f" | {ideal:.2f} |")
        print(lines[-1], "  times:", ", ".join(f"{n} {s:.2f} s" for n, (_, s) in zip(names, row)), flush=True)
    text = "# Wiener border handling\n\n" + "\n".join(lines) + "\n"
    out_path.parent.mkdir(parents=True, exist_ok=True)
    out_path.write_text(text)
    print(text)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", default="5:0.3,1:0.3,5:0.4", help="comma-separated seed:rate_xy pairs")
    ap.add_argument("--quick", action="store_true", help="the fast methods only")
    ap.add_argument("--borders", action="store_true", help="the single-PSF Wiener border table instead")
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    if args.borders:
        borders(Path(args.out or ROOT / "scripts" / "results" / "deblur_borders.md"))
        return 0
    tables = []
    for item in args.scenes.split(","):
        seed, rate = item.split(":")
        tables.append(run_scene(int(seed), float(rate), args.quick, ROOT / "results" / "cache"))
    lines = ["# Deconvolution quality: hand-shake scenes, true PSFs (3 x 4 grid)", ""]
    for head, rows in tables:
        lines += [f"- {head}", "", "| method | interior PSNR (dB) | SSIM | time (s) |", "|---|---:|---:|---:|"]
        lines += [f"| {label} | {p:.2f} | {s:.4f} | {t:.1f} |" for label, p, s, t in rows]
        lines.append("")
    text = "\n".join(lines)
    write_results(args.out or ROOT / "scripts" / "results" / "deblur_quality.md", text, echo=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
