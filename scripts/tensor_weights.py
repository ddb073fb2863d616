"""Tensors get noise-aware weights: every method's default against the best of a 5-weight sweep (issue 32).

Scene: scikit-image's astronaut resized to 864 x 1152 (1 MP, RGB, linear values as given), blurred
by :func:`torchdeblur.bench`'s "global" scene (0.1 s of synthetic hand shake, the iPhone 13 wide
camera, a 3 x 4 field, the library's forward model), plus white Gaussian noise of standard
deviation 0.5, 2.6 and 8 / 255 (seeded), not clipped or quantised: a rendered tensor, true PSFs.
Each method runs through :func:`torchdeblur.deblur` on the true field: its default (``weight``
left out: ``"auto"``, the weight that follows the measured noise,
:data:`torchdeblur.deconv.weights.NOISE_WEIGHTS`), its old fixed default (the 8-bit tuned
``DEFAULT_WEIGHT``; Richardson-Lucy's 0, plain RL), and a sweep of 5 weights a factor sqrt(10)
apart, centred on the MAP scaling of the fixed default (``w0 (255 sigma)^2`` for Wiener and total
variation, ``1e-3 (255 sigma)`` for Richardson-Lucy's total-variation term, the hyper-Laplacian's
``lam = default_lambda(sigma)``), independent of the rule under test, each with the rule's other
options (Richardson-Lucy's ``tv_damping``), so that the weights are compared on the solver the
default runs. PSNR over the interior (the kernel size from the border), outputs clipped to [0, 1].

``--tune``: 9 weights a factor sqrt(10) apart, and the rule's constant fitted (the geometric mean
over the noise levels of the best weight over its scaling).

    flock /tmp/torchdeblur-bench.lock python scripts/tensor_weights.py [--tune]
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
import warnings
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import torchdeblur as td  # noqa: E402
from torchdeblur.bench import scene_inputs  # noqa: E402
from torchdeblur.deconv import weights as weights_module  # noqa: E402
from torchdeblur.deconv.total_variation import DEFAULT_WEIGHT as TV_WEIGHT  # noqa: E402
from torchdeblur.deconv.wiener import DEFAULT_WEIGHT as WIENER_WEIGHT  # noqa: E402
from torchdeblur.metrics import psnr  # noqa: E402

from _scenes import write_results  # noqa: E402

SIZE = (864, 1152)
SIGMAS = (0.5 / 255, 2.6 / 255, 8.0 / 255)
FIXED = {"wiener": WIENER_WEIGHT, "total_variation": TV_WEIGHT, "richardson_lucy": 0.0, "hyper_laplacian": None}
"""The fixed (8-bit tuned) default weights; ``None``: the hyper-Laplacian's own noise rule (it has no fixed default)."""


def anchor(method: str, sigma: float) -> float:
    """The sweep's centre: the MAP scaling of the fixed default (independent of the rule under test)."""
    s = 255.0 * sigma
    if method == "wiener":
        return WIENER_WEIGHT * s**2
    if method == "total_variation":
        return TV_WEIGHT * s**2
    if method == "richardson_lucy":
        return 1e-3 * s
    return float(weights_module.default_lambda(sigma))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tune", action="store_true", help="9 weights, and the rules' constants fitted")
    ap.add_argument("--methods", nargs="*", default=["wiener", "total_variation", "hyper_laplacian", "richardson_lucy"])
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    warnings.filterwarnings("ignore", message=".*negative values.*")  # Gaussian noise below 0: RL uses 0 there, as told
    t_start = time.perf_counter()
    _, _, field, sharp, blurred = scene_inputs(SIZE, "global")
    crop = field.kernel_size
    steps = range(-4, 5) if args.tune else range(-2, 3)
    rows, tune = [], {}
    for sigma in SIGMAS:
        noisy = blurred + sigma * torch.randn(blurred.shape, generator=torch.Generator().manual_seed(int(sigma * 1e5)))
        measured = td.deconv.weights.tensor_noise(noisy)
        for method in args.methods:
            def score(**options) -> float:
                out = td.deblur(noisy, field, method, options=options)
                return float(psnr(out.clamp(0, 1), sharp, crop=crop))

            t0 = time.perf_counter()
            auto = score()
            seconds = time.perf_counter() - t0
            fixed = None if FIXED[method] is None else score(weight=FIXED[method])
            centre = anchor(method, sigma)
            # Richardson-Lucy refuses a total-variation weight of 0.25 or more: its sweep stops below
            weights = [centre * 10 ** (k / 2) for k in steps if method != "richardson_lucy" or centre * 10 ** (k / 2) < 0.25]
            rule = td.deconv.weights.noise_weights(method, noisy)
            # the sweep with the rule's other options (Richardson-Lucy's damped step): weights compared on one solver
            same = {k: v for k, v in rule.items() if k != "weight"}
            sweep = [(w, score(weight=w, **same)) for w in weights]
            best_w, best = max(sweep, key=lambda t: t[1])
            rows.append((method, sigma, measured, auto, rule, fixed, sweep, best_w, best, seconds))
            tune.setdefault(method, []).append(best_w / centre)
            print(f"{method:16s} sigma {sigma * 255:4.1f}/255 (measured {measured * 255:.2f}): auto {auto:6.2f} dB {rule}, "
                  f"fixed {fixed if fixed is None else round(fixed, 2)}, best {best:6.2f} at {best_w:.3g} "
                  f"({best_w / centre:.3g} x anchor), sweep {[round(p, 2) for _, p in sweep]}; load {os.getloadavg()[0]:.1f}",
                  flush=True)
    lines = ["| method | noise (/255) | measured (/255) | default (auto) dB | its weight | old fixed default dB | best of the sweep dB (weight) | default - best (dB) | within 0.3 dB |",
             "|---|---:|---:|---:|---|---:|---:|---:|---|"]
    for method, sigma, measured, auto, rule, fixed, sweep, best_w, best, _ in rows:
        shown = ", ".join(f"{k} = {v:.3g}" for k, v in rule.items()) or "its own (lam from each image's noise)"
        lines.append(f"| {method} | {sigma * 255:.1f} | {measured * 255:.2f} | {auto:.2f} | {shown} | "
                     f"{'-' if fixed is None else f'{fixed:.2f}'} | {best:.2f} ({best_w:.3g}) | {auto - best:+.2f} | "
                     f"{'yes' if auto >= best - 0.3 else '**no**'} |")
    sweeps = ["| method | noise (/255) | " + " | ".join(f"x{10 ** (k / 2):.3g}" for k in steps) + " |",
              "|---|---:|" + "---:|" * len(steps)]
    for method, sigma, *_, sweep, best_w, best, _ in rows:
        cells = [f"{p:.2f} ({w:.2g})" for w, p in sweep] + ["-"] * (len(steps) - len(sweep))
        sweeps.append(f"| {method} | {sigma * 255:.1f} | " + " | ".join(cells) + " |")
    fits = ["| method | best weight / MAP anchor, per noise level | geometric mean |", "|---|---|---:|"]
    for method, ratios in tune.items():
        fits.append(f"| {method} | {', '.join(f'{r:.3g}' for r in ratios)} | "
                    f"{math.exp(sum(math.log(r) for r in ratios) / len(ratios)):.3g} |")
    head = (f"# Tensors' default weights against a 5-weight sweep\n\n{' '.join(__doc__.split(chr(10) + chr(10))[1].split())}\n\n"
            f"Input PSNR {float(psnr(blurred, sharp, crop=crop)):.2f} dB without noise; field {field.grid[0]}x{field.grid[1]}, "
            f"k = {field.kernel_size}; torch {torch.__version__}, 1 thread; "
            f"{'--tune; ' if args.tune else ''}total {time.perf_counter() - t_start:.0f} s; load at the end "
            f"{os.getloadavg()[0]:.1f} (other sessions' work shared the 2 cores).\n\n")
    text = (head + "## Default against the best of the sweep\n\n" + "\n".join(lines)
            + "\n\n## The sweep (PSNR dB, weight), centred on the MAP anchor\n\n" + "\n".join(sweeps)
            + "\n\n## Best weight over the anchor\n\n" + "\n".join(fits) + "\n")
    out = Path(args.out) if args.out else ROOT / "scripts" / "results" / ("tensor_weights_tune.md" if args.tune else "tensor_weights.md")
    write_results(out, text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
