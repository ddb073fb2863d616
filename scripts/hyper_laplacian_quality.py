"""Quality and speed of hyper-Laplacian deconvolution beside Wiener and Richardson-Lucy.

Scene: scikit-image's ``astronaut()`` resized to 768 x 1024 (H x W, or a crop with
``--crop``), RGB; 0.1 s of :func:`torchdeblur.data.hand_shake` motion (its default RMS rates,
``--seed``), an iPhone-like camera with a 3000 px focal length at 4032 px width scaled to the
image (``f = 3000 W / 4032``), rotation only. The blurred image is the exact
:func:`~torchdeblur.blur.projective_blur` through the homographies at the path samples of
:func:`~torchdeblur.psf.psf_field` (same times and weights), then the seed's 8-bit noise:
``clip(255 b + rint(N(0, 1)), 0, 255) / 255``. Every method gets the same noisy image and the
same ``(3, 4)`` PSF field (``--grid``).

Methods (all float32 unless ``--dtype float64``):

- ``hyper_laplacian_field`` (per-region, the default) over its continuation length (number
  of ``beta`` levels, ``beta_max = 2.83^(L-1)``; the default is 6 levels), and its
  ``solver="operator"`` variant (CG with the spatially-variant operator);
- :func:`~torchdeblur.deconv.spatial.richardson_lucy_field` (the field operator on an extended
  domain) over its iteration count, plain and with its total-variation term (``weight=2e-3``);
- :func:`~torchdeblur.deconv.spatial.wiener_field` (per region, Laplacian prior, Liu-Jia
  border) over its ``balance``, and the best with the masked border;
- :func:`~torchdeblur.deconv.spatial.total_variation_field` at its defaults (the default of
  :func:`~torchdeblur.deconv.spatial.deblur_field`).

PSNR and SSIM are computed on the interior (``--margin`` px from each edge, default 32), the
restored images clipped to [0, 1] for the metrics only. Times are wall-clock medians of
``--repeats`` runs on this machine (2 shared CPU cores). Writes ``scripts/results/hyper_laplacian_quality.md``
(``--out``) and beside it the plot ``hyper_laplacian_quality.png`` (PSNR against run time).

``--tune`` instead measures the best data weight ``lam = c / sigma^2`` (sigma estimated from
the image, as the default does) for uniform and spatially-variant blurs of three photos at
four noise levels, fits a power law ``lam = a sigma^-p`` to the best values, says how much
each rule loses against each case's best, and writes ``hyper_laplacian_tune.md`` beside ``--out``.

    flock /tmp/torchdeblur-bench.lock python scripts/hyper_laplacian_quality.py [--quick]
    flock /tmp/torchdeblur-bench.lock python scripts/hyper_laplacian_quality.py --tune
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
from pathlib import Path
from typing import Callable, Dict, List, Tuple

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from torchdeblur.blur import projective_blur, spatially_variant_blur  # noqa: E402
from torchdeblur.data import hand_shake  # noqa: E402
from torchdeblur.deconv.hyper_laplacian import (  # noqa: E402
    LAMBDA_POWER,
    LAMBDA_SCALE,
    default_lambda,
    estimate_noise,
    hyper_laplacian,
    hyper_laplacian_field,
)
from torchdeblur.deconv.spatial import richardson_lucy_field, total_variation_field, wiener_field  # noqa: E402
from torchdeblur.field import PSFField  # noqa: E402
from torchdeblur.psf import homographies, psf_field  # noqa: E402

from _scenes import camera, photo  # noqa: E402

RATE = 2.0 * math.sqrt(2.0)


# ----------------------------------------------------------------------------------------------
# scene
# ----------------------------------------------------------------------------------------------


def render(sharp: torch.Tensor, seed: int, grid, exposure: float = 0.1, start: float = 0.4, uniform: bool = False):
    """Blur ``sharp`` (1, 3, H, W) float64 by hand shake; returns (blurred float64, field)."""
    h, w = sharp.shape[-2:]
    focal_px = 3000.0 * w / 4032.0
    cam = camera((h, w), focal_px)
    log = hand_shake(duration=1.0, rate=200.0, seed=seed)
    field = psf_field(log, cam, exposure=(start, start + exposure), grid=grid, dtype=torch.float64)
    if uniform:
        gh, gw = field.grid
        centre = field.kernels[gh // 2, gw // 2]
        field = PSFField(kernels=centre[None, None].clone(), image_size=(h, w))
        return spatially_variant_blur(sharp, field), field
    hom = homographies(log, cam, field.times[0, 0].numpy())
    return projective_blur(sharp, hom, field.weights[0, 0]), field


def eight_bit_noise(blurred: torch.Tensor, seed: int, sigma_levels: float = 1.0) -> torch.Tensor:
    """The seed's noise: ``clip(255 b + rint(sigma_levels N(0, 1)), 0, 255) / 255``."""
    rng = np.random.default_rng(seed + 1000)
    n = np.rint(sigma_levels * rng.normal(0.0, 1.0, blurred.shape))
    return torch.from_numpy(np.clip(blurred.numpy() * 255.0 + n, 0, 255) / 255.0)


# ----------------------------------------------------------------------------------------------
# metrics
# ----------------------------------------------------------------------------------------------


def psnr(x: torch.Tensor, ref: torch.Tensor, margin: int) -> float:
    a = x.double().clamp(0, 1)[..., margin:-margin, margin:-margin]
    b = ref.double()[..., margin:-margin, margin:-margin]
    mse = float(((a - b) ** 2).mean())
    return 10 * math.log10(1.0 / mse) if mse > 0 else float("inf")


def ssim(x: torch.Tensor, ref: torch.Tensor, margin: int) -> float:
    from skimage.metrics import structural_similarity

    a = x.double().clamp(0, 1)[0, :, margin:-margin, margin:-margin].numpy()
    b = ref.double()[0, :, margin:-margin, margin:-margin].numpy()
    return float(structural_similarity(a, b, channel_axis=0, data_range=1.0))


def timed(fn: Callable[[], torch.Tensor], repeats: int) -> Tuple[torch.Tensor, float]:
    times = []
    out = None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return out, statistics.median(times)


# ----------------------------------------------------------------------------------------------
# baselines: the deconv package's Richardson-Lucy, Wiener and total variation over a field
# ----------------------------------------------------------------------------------------------


def richardson_lucy_curve(y: torch.Tensor, field: PSFField, iterations: List[int], cb, **options) -> None:
    """:func:`richardson_lucy_field`; ``cb(n, x, elapsed)`` at each count in ``iterations``
    (the callback's own time is not counted)."""
    want = set(iterations)
    clock = {"start": time.perf_counter()}

    def callback(i, x):  # i counts from 0: after iteration i + 1
        if i + 1 in want:
            elapsed = time.perf_counter() - clock["start"]
            cb(i + 1, x, elapsed)
            clock["start"] = time.perf_counter() - elapsed

    richardson_lucy_field(y, field, num_iter=max(iterations), callback=callback, **options)


# ----------------------------------------------------------------------------------------------
# main comparison
# ----------------------------------------------------------------------------------------------


def compare(args) -> int:
    dtype = getattr(torch, args.dtype)
    size = (768, 1024)
    sharp = photo(size, "astronaut")
    if args.crop:
        ch, cw = args.crop
        top, left = (size[0] - ch) // 2, (size[1] - cw) // 2
        sharp = sharp[..., top:top + ch, left:left + cw].contiguous()
    t0 = time.perf_counter()
    blurred, field = render(sharp, args.seed, tuple(args.grid))
    t_render = time.perf_counter() - t0
    noisy = eight_bit_noise(blurred, args.seed).to(dtype)
    field = field.to(dtype)
    ref = sharp
    m = args.margin
    sigma = float((estimate_noise(noisy) ** 2).mean().sqrt())
    head = [
        f"scene: astronaut {tuple(sharp.shape[-2:])} RGB, hand_shake seed {args.seed}, 0.1 s, f = {3000 * sharp.shape[-1] / 4032:.0f} px, "
        f"grid {tuple(args.grid)}, k = {field.kernel_size}, largest displacement {field.meta.get('max_displacement_px', float('nan')):.1f} px "
        f"(projective_blur + 8-bit noise, rendered in {t_render:.1f} s)",
        f"noise: estimate_noise = {sigma * 255:.3f} / 255 (the seed's rint(N(0, 1)) has about 1.04 / 255); "
        f"default lam = {LAMBDA_SCALE} sigma^-{LAMBDA_POWER} = {default_lambda(sigma):.0f}",
        f"metrics on the interior ({m} px margin), restored images clipped to [0, 1] for the metrics; dtype {args.dtype}; "
        f"times: median of {args.repeats} run(s), {torch.get_num_threads()} threads, this (shared) machine",
    ]
    for line in head:
        print(line, flush=True)

    curves: Dict[str, List[Tuple[float, float, str]]] = {}
    rows = []

    def row(name, setting, x, seconds):
        p, s = psnr(x, ref, m), ssim(x, ref, m)
        rows.append((name, setting, p, s, seconds))
        print(f"{name:38s} {setting:28s} PSNR {p:6.2f} dB  SSIM {s:.4f}  {seconds:7.2f} s", flush=True)
        return p

    row("blurred (input)", "", noisy, 0.0)

    # hyper-Laplacian, per region, over the continuation length
    levels = [1, 2, 3, 4, 5, 6, 7, 8] if not args.quick else [2, 4, 6]
    hl = {}
    for n in levels:
        beta_max = RATE ** (n - 1) * 1.0001
        x, sec = timed(lambda: hyper_laplacian_field(noisy, field, beta_max=beta_max), 1)
        p = psnr(x, ref, m)
        hl[n] = (x, sec, p)
        curves.setdefault("hyper-Laplacian (regions), levels 1..8", []).append((sec, p, str(n)))
        print(f"  hyper_laplacian_field levels={n}: {p:.2f} dB {sec:.2f} s", flush=True)
    x6, t6, _ = hl[6]
    row("hyper_laplacian_field (default)", "6 levels, beta 1..181", x6, t6)
    best_n = max(hl, key=lambda n: hl[n][2])
    if best_n != 6:
        row("hyper_laplacian_field (best length)", f"{best_n} levels", hl[best_n][0], hl[best_n][1])
    for inner in ([2] if not args.quick else []):
        x, sec = timed(lambda: hyper_laplacian_field(noisy, field, inner_iterations=inner), 1)
        row("hyper_laplacian_field", f"6 levels x {inner} inner", x, sec)
        curves.setdefault("hyper-Laplacian, other settings", []).append((sec, psnr(x, ref, m), f"{inner} inner"))
    for alpha, label in ((0.5, "alpha 1/2"), (1.0, "alpha 1 (TV)")):
        if args.quick:
            break
        x, sec = timed(lambda: hyper_laplacian_field(noisy, field, alpha=alpha), 1)
        row("hyper_laplacian_field", label, x, sec)
        curves.setdefault("hyper-Laplacian, other settings", []).append((sec, psnr(x, ref, m), label))
    for cg in ([2, 4] if not args.quick else [4]):
        x, sec = timed(lambda: hyper_laplacian_field(noisy, field, solver="operator", cg_iterations=cg), 1)
        row("hyper_laplacian_field (operator)", f"6 levels, CG {cg}", x, sec)
        curves.setdefault("hyper-Laplacian (operator, CG)", []).append((sec, psnr(x, ref, m), f"CG {cg}"))

    # Richardson-Lucy (torchdeblur.deconv.spatial.richardson_lucy_field: the field operator, extended domain)
    counts = [1, 2, 3, 5, 7, 10, 15, 20, 25, 30, 40, 50, 60] if not args.quick else [5, 10, 20, 30]
    rl = {}

    def rl_cb(n, x, elapsed, label="Richardson-Lucy (richardson_lucy_field)", store=rl):
        store[n] = (x.clone(), elapsed, psnr(x, ref, m))
        curves.setdefault(label, []).append((elapsed, store[n][2], str(n)))
        print(f"  {label} n={n}: {store[n][2]:.2f} dB {elapsed:.2f} s", flush=True)

    richardson_lucy_curve(noisy, field, counts, rl_cb)
    n_best = max(rl, key=lambda n: rl[n][2])
    # the headline pair, timed interleaved (the machine is shared: load changes over minutes)
    t_hl, t_rl = [], []
    for _ in range(args.repeats):
        x6, sec = timed(lambda: hyper_laplacian_field(noisy, field), 1)
        t_hl.append(sec)
        x, sec = timed(lambda: richardson_lucy_field(noisy, field, num_iter=n_best), 1)
        t_rl.append(sec)
    t6 = statistics.median(t_hl)
    t_rl_best = statistics.median(t_rl)
    row("hyper_laplacian_field (default), again", "timed interleaved with the next row", x6, t6)
    p_rl_best = row("richardson_lucy_field, best", f"{n_best} iterations", x, t_rl_best)
    if 30 in rl:
        row("richardson_lucy_field, default", "30 iterations", rl[30][0], rl[30][1])
    n_eq = max([n for n in rl if rl[n][1] <= t6 * 1.05] or [min(rl)])
    row("richardson_lucy_field, equal time", f"{n_eq} iterations", rl[n_eq][0], rl[n_eq][1])
    if not args.quick:  # RL with its total-variation term (Dey et al.), the value its docstring suggests
        rl_tv = {}
        richardson_lucy_curve(noisy, field, [10, 20, 30, 40, 60], lambda n, x, e: rl_cb(n, x, e, "Richardson-Lucy, weight=2e-3", rl_tv), weight=2e-3)
        n_tv = max(rl_tv, key=lambda n: rl_tv[n][2])
        row("richardson_lucy_field, weight=2e-3, best", f"{n_tv} iterations", rl_tv[n_tv][0], rl_tv[n_tv][1])

    # Wiener per region (torchdeblur.deconv.spatial.wiener_field: Laplacian prior, Liu-Jia border)
    balances = [1e-4, 3e-4, 1e-3, 3e-3, 1e-2, 3e-2] if not args.quick else [1e-4, 1e-3, 1e-2]
    wi = {}
    for bal in balances:
        x, sec = timed(lambda: wiener_field(noisy, field, bal), 1)
        wi[bal] = (x, sec, psnr(x, ref, m))
        curves.setdefault("Wiener (wiener_field), balance sweep", []).append((sec, wi[bal][2], f"{bal:g}"))
        print(f"  wiener_field balance={bal:g}: {wi[bal][2]:.2f} dB {sec:.2f} s", flush=True)
    bal_best = max(wi, key=lambda k: wi[k][2])
    x, sec = timed(lambda: wiener_field(noisy, field, bal_best), args.repeats)
    row("wiener_field, best", f"balance {bal_best:g}", x, sec)
    if 1e-3 in wi:
        row("wiener_field, default", "balance 1e-3", wi[1e-3][0], wi[1e-3][1])
    if not args.quick:
        x, sec = timed(lambda: wiener_field(noisy, field, bal_best, border="masked"), 1)
        row("wiener_field, best, masked border", f"balance {bal_best:g}", x, sec)
        curves.setdefault("other methods", []).append((sec, psnr(x, ref, m), "Wiener masked"))

    # total variation with the field operator
    x, sec = timed(lambda: total_variation_field(noisy, field), 1)
    row("total_variation_field, default", "weight 6e-4, 8 x 10 CG", x, sec)
    curves.setdefault("other methods", []).append((sec, psnr(x, ref, m), "TV default"))

    if not args.quick and dtype == torch.float32:  # the headline pair in float64, for the dtype's cost
        n64, f64 = noisy.double(), field.to(torch.float64)
        x, sec = timed(lambda: hyper_laplacian_field(n64, f64), 1)
        row("hyper_laplacian_field (default), float64", "6 levels", x, sec)
        x, sec = timed(lambda: richardson_lucy_field(n64, f64, num_iter=n_best), 1)
        row("richardson_lucy_field, float64", f"{n_best} iterations", x, sec)

    p_hl = psnr(x6, ref, m)
    verdict = (
        f"hyper_laplacian_field default: {p_hl:.2f} dB in {t6:.2f} s; best Richardson-Lucy: {p_rl_best:.2f} dB in "
        f"{t_rl_best:.2f} s -> {p_hl - p_rl_best:+.2f} dB at {t6 / t_rl_best:.2f}x its run time "
        f"(target: >= +2 dB at <= 1x; both timed interleaved, median of {args.repeats})"
    )
    print(verdict)

    table = ["| method | setting | PSNR (dB) | SSIM | time (s) |", "|---|---|---:|---:|---:|"]
    for name, setting, p, s, sec in rows:
        table.append(f"| {name} | {setting} | {p:.2f} | {s:.4f} | {sec:.2f} |")
    out_dir = Path(args.out).parent
    out_dir.mkdir(parents=True, exist_ok=True)
    text = "\n".join(
        ["# Hyper-Laplacian deconvolution: quality and run time", ""]
        + [f"- {line}" for line in head]
        + ["", *table, "", verdict, "", "## curves (time s, PSNR dB, setting)", ""]
        + [f"- {name}: " + ", ".join(f"({t:.2f}, {p:.2f}, {lab})" for t, p, lab in pts) for name, pts in curves.items()]
        + [""]
    )
    Path(args.out).write_text(text)
    print(f"written {args.out}")
    plot(curves, rows, Path(args.out).with_suffix(".png"), head[0])
    return 0


def plot(curves, rows, path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 5.5))
    for name, pts in curves.items():
        t = [p[0] for p in pts]
        v = [p[1] for p in pts]
        style = "o-" if ("levels" in name or "Richardson" in name or "sweep" in name) else "s"
        ax.plot(t, v, style, label=name, ms=4)
        for tt, vv, lab in pts:
            ax.annotate(lab, (tt, vv), fontsize=6, xytext=(2, 2), textcoords="offset points")
    blurred = [r for r in rows if r[0].startswith("blurred")]
    if blurred:
        ax.axhline(blurred[0][2], color="gray", ls=":", label="blurred input")
    ax.set_xscale("log")
    ax.set_xlabel("run time (s, log scale)")
    ax.set_ylabel("PSNR (dB, interior)")
    ax.set_title(title[:110], fontsize=7)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    print(f"written {path}")


# ----------------------------------------------------------------------------------------------
# lam tuning
# ----------------------------------------------------------------------------------------------


def tune(args) -> int:
    scales = [0.01, 0.02, 0.04, 0.08, 0.16, 0.32]
    sigmas = [1.0, 2.0, 4.0, 8.0]  # 8-bit levels
    photos = ["astronaut", "coffee", "rocket"]
    cases = [(0, True), (0, False), (1, False)]  # (seed, uniform blur?)
    crop = (384, 512)
    m = args.margin
    lines = ["| photo | blur | sigma (levels) | sigma est. | " + " | ".join(f"c={c:g}" for c in scales) + " | best c |",
             "|---|---|---:|---:|" + "---:|" * len(scales) + "---:|"]
    table = {}
    sigma_est = {}
    for name in photos:
        from skimage import data

        h0, w0 = getattr(data, name)().shape[:2]
        full = photo((round(1024 * h0 / w0), 1024), name)  # resized to 1024 px wide, f = 762 px as in the main scene
        top, left = (full.shape[-2] - crop[0]) // 2, (full.shape[-1] - crop[1]) // 2
        for seed, uniform in cases:
            # blur the whole photo, then crop: the crop's blur is that of a 1024 px wide photo
            blurred_full, field_full = render(full, seed, (3, 4), uniform=uniform)
            sharp = full[..., top:top + crop[0], left:left + crop[1]]
            blurred = blurred_full[..., top:top + crop[0], left:left + crop[1]]
            kern = field_full.kernels
            if uniform:
                field = PSFField(kernels=kern.to(torch.float32), image_size=crop)
            else:  # the crop's own field, one cell per 128 px as in the main scene
                h, w = full.shape[-2:]
                focal_px = 3000.0 * w / 4032.0
                cam = camera(crop, focal_px, principal_point=((w - 1) / 2 - left, (h - 1) / 2 - top))
                log = hand_shake(duration=1.0, rate=200.0, seed=seed)
                field = psf_field(log, cam, exposure=(0.4, 0.5), grid=(3, 4))
            for s in sigmas:
                noisy = eight_bit_noise(blurred, seed, s).to(torch.float32)
                est = float((estimate_noise(noisy) ** 2).mean().sqrt())
                sigma_est[(name, seed, uniform, s)] = max(est, 1 / 255)
                vals = []
                for c in scales:
                    lam = c / max(est, 1 / 255) ** 2
                    if uniform:
                        x = hyper_laplacian(noisy, field.kernels[0, 0], weight=lam)
                    else:
                        x = hyper_laplacian_field(noisy, field, weight=lam)
                    vals.append(psnr(x, sharp, m))
                best = int(np.argmax(vals))
                table[(name, seed, uniform, s)] = np.array(vals)
                lines.append(
                    f"| {name} | {'uniform' if uniform else 'projective'} seed {seed} (k={field.kernel_size}) | {s:g} | "
                    f"{est * 255:.2f} | " + " | ".join(f"{v:.2f}" for v in vals) + f" | {scales[best]:g} |"
                )
                print(lines[-1], flush=True)
    # the single c with the smallest worst-case loss against each case's best c
    losses = {c: [max(v) - v[i] for v in table.values()] for i, c in enumerate(scales)}
    summary = ["| rule | worst loss (dB) | mean loss (dB) |", "|---|---:|---:|"]
    summary += [f"| lam = {c:g} / sigma^2 | {max(l):.2f} | {statistics.mean(l):.2f} |" for c, l in losses.items()]
    # power law: the best lam of each case (parabola in log c through the best grid point and
    # its neighbours), fitted as log lam = log a - p log sigma; losses read off the PSNR(c)
    # curves by linear interpolation in log c
    log_s = np.log(scales)
    best_lam, est_sigma = [], []
    for key, vals in table.items():
        i = min(max(int(np.argmax(vals)), 1), len(scales) - 2)
        a2, a1, _ = np.polyfit(log_s[i - 1:i + 2], vals[i - 1:i + 2], 2)
        sig = sigma_est[key]
        best_lam.append(math.exp(-a1 / (2 * a2)) / sig**2)
        est_sigma.append(sig)
    slope, icpt = np.polyfit(np.log(est_sigma), np.log(best_lam), 1)

    def rule_losses(rule):
        out = []
        for key, vals in table.items():
            sig = sigma_est[key]
            out.append(max(vals) - float(np.interp(math.log(rule(sig) * sig**2), log_s, vals)))
        return out

    fitted = rule_losses(lambda sig: math.exp(icpt) * sig**slope)
    default = rule_losses(lambda sig: float(default_lambda(sig)))
    summary += [
        f"| fit: lam = {math.exp(icpt):.3g} sigma^{slope:.2f} | {max(fitted):.2f} | {statistics.mean(fitted):.2f} |",
        f"| default: lam = {LAMBDA_SCALE:g} sigma^-{LAMBDA_POWER:g} | {max(default):.2f} | {statistics.mean(default):.2f} |",
    ]
    text = "\n".join(
        ["# hyper_laplacian: data weight lam = c / sigma_est^2", "",
         f"PSNR (dB, interior {m} px margin) per c, {crop[0]}x{crop[1]} central crops of photos resized to 1024 px wide, "
         f"f = 762 px, 0.1 s of hand_shake; sigma_est from estimate_noise (8-bit levels); columns: lam = c / sigma_est^2", ""]
        + lines + ["", "Loss of one rule for all cases against each case's best c (read off by interpolation in log c):", ""] + summary + [""]
    )
    print("\n".join(summary))
    out = Path(args.out).with_name("hyper_laplacian_tune.md")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text)
    print(f"written {out}")
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--grid", type=int, nargs=2, default=(3, 4))
    ap.add_argument("--crop", type=int, nargs=2, default=None, metavar=("H", "W"), help="central crop of the 768x1024 scene")
    ap.add_argument("--margin", type=int, default=32)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--dtype", default="float32", choices=["float32", "float64"])
    ap.add_argument("--quick", action="store_true", help="fewer settings")
    ap.add_argument("--tune", action="store_true", help="measure the default lam scale instead")
    ap.add_argument("--out", default=str(ROOT / "scripts" / "results" / "hyper_laplacian_quality.md"))
    args = ap.parse_args(argv)
    return tune(args) if args.tune else compare(args)


if __name__ == "__main__":
    raise SystemExit(main())
