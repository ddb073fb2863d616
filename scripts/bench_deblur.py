"""Deconvolution speed at 12 MP: ours against the FFT floor and against scikit-image, in one run.

- Spatially variant, 12 MP RGB ``(1, 3, 3024, 4032)``, a 3 x 4 field of hand-shake PSFs
  (:func:`torchdeblur.data.hand_shake`, ``f = 3000 px``, 0.1 s): per-region Wiener
  (``deblur_field(..., "wiener")``) and one Richardson-Lucy iteration with the field operator
  (forward + adjoint), against the *FFT floor* measured in the same run: one ``rfft2`` +
  ``irfft2`` of the whole image at a fast size (the inverse by
  :func:`torchdeblur.deconv._fourier.irfft2`, as in the deconvolvers). Several window overlaps (the cost of the
  windows grows as ``(1 + overlap)^2``).
- Single PSF, 12 MP grey ``(3024, 4032)``: scikit-image's ``wiener``, ``richardson_lucy`` (30
  iterations) and ``unsupervised_wiener`` against ours on the same image and PSF.

Medians of ``--repeat`` runs (scikit-image's slow calls run once), float32 and float64, on the
threads torch is given (``OMP_NUM_THREADS``). Writes ``scripts/results/bench_deblur.md`` (``--out``).

    flock /tmp/torchdeblur-bench.lock python scripts/bench_deblur.py [--repeat 3] [--skip-skimage]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from torchdeblur.data import hand_shake  # noqa: E402
from torchdeblur.deconv import FieldOperator, deblur_field, richardson_lucy, unsupervised_wiener, wiener  # noqa: E402
from torchdeblur.deconv.spatial import wiener_tiling  # noqa: E402
from torchdeblur._fft import fast_size, irfft2  # noqa: E402
from torchdeblur.field import PSFField  # noqa: E402

from _scenes import field_from_homographies, median_time, rotation_homographies, write_results  # noqa: E402

H, W = 3024, 4032
GRID = (3, 4)


def field(seed: int = 0) -> PSFField:
    log = hand_shake(duration=0.1, rate=2000.0, seed=seed)
    return field_from_homographies(rotation_homographies(log, 3000.0, (H, W)), (H, W), GRID)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--skip-skimage", action="store_true")
    ap.add_argument("--dtypes", default="float32,float64")
    ap.add_argument("--overlaps", default="1.0,0.25")
    ap.add_argument("--out", default=str(ROOT / "scripts" / "results" / "bench_deblur.md"))
    args = ap.parse_args(argv)
    f64 = field()
    k = f64.kernel_size
    lines = [f"# Deconvolution speed, 12 MP ({H} x {W}), 3 x 4 field, k = {k}, {torch.get_num_threads()} threads", "",
             f"`python scripts/bench_deblur.py {' '.join(argv if argv is not None else sys.argv[1:])}`, "
             f"torch {torch.__version__}, {time.strftime('%Y-%m-%d')}; medians of {args.repeat} runs (scikit-image's "
             "slow calls and the Richardson-Lucy iterations: one); the Wiener rows name the tiling "
             "`wiener_field`'s default took.", ""]
    print(lines[0], flush=True)
    gen = torch.Generator().manual_seed(0)
    overlaps = [float(o) for o in args.overlaps.split(",")]

    lines += ["## Spatially variant, RGB, against the FFT floor", "",
              "| dtype | FFT floor (s) | method | overlap | median (s) | / floor |", "|---|---:|---|---:|---:|---:|"]
    for name in args.dtypes.split(","):
        dtype = getattr(torch, name)
        x = torch.rand(1, 3, H, W, generator=gen, dtype=torch.float32).to(dtype)
        fl = f64.to(dtype)
        size = (fast_size(H), fast_size(W))
        # the floor takes the faster inverse transform the deconvolvers use (irfft2: scipy's on the CPU)
        floor = median_time(lambda: irfft2(torch.fft.rfft2(x, s=size), size), args.repeat, warmup=False)
        torch_only = median_time(lambda: torch.fft.irfft2(torch.fft.rfft2(x, s=size), s=size), args.repeat, warmup=False)
        native = median_time(lambda: irfft2(torch.fft.rfft2(x), (H, W)), args.repeat, warmup=False)
        print(f"{name}: floor {floor:.3f} s at {size} (torch's own inverse: {torch_only:.3f} s; native {H}x{W}: "
              f"{native:.3f} s)", flush=True)

        def row(label, overlap, seconds):
            lines.append(f"| {name} | {floor:.3f} | {label} | {overlap} | {seconds:.3f} | {seconds / floor:.2f} |")
            print(f"  {label:45s} overlap {overlap}: {seconds:.3f} s = {seconds / floor:.2f} x floor", flush=True)

        for overlap in overlaps:
            row(f"wiener (per region, liu_jia, {wiener_tiling(fl, (H, W), overlap=overlap)[0]})", overlap,
                median_time(lambda: deblur_field(x, fl, "wiener", overlap=overlap), args.repeat, warmup=False))
            op = FieldOperator(fl.kernels[None], (H, W), overlap=overlap, dtype=dtype)
            xd = op.pad(x)
            row("field operator forward", overlap, median_time(lambda op=op, xd=xd: op.forward(xd), args.repeat, warmup=False))
            row("field operator adjoint", overlap, median_time(lambda op=op: op.adjoint(x), args.repeat, warmup=False))
            t1 = median_time(lambda: deblur_field(x, fl, "richardson_lucy", num_iter=1, overlap=overlap), 1, warmup=False)
            t4 = median_time(lambda: deblur_field(x, fl, "richardson_lucy", num_iter=4, overlap=overlap), 1, warmup=False)
            row("richardson_lucy, per iteration", overlap, (t4 - t1) / 3)
            del op, xd

    if not args.skip_skimage:
        import skimage.restoration as skr

        lines += ["", "## Single PSF, 12 MP grey, against scikit-image (same image, same PSF)", "",
                  "| method | scikit-image (s) | ours float32 (s) | ours float64 (s) | speed-up (float32) |",
                  "|---|---:|---:|---:|---:|"]
        psf = f64.kernels[1, 1].clone()
        img = torch.rand(H, W, generator=gen, dtype=torch.float64)
        y = torch.fft.irfft2(torch.fft.rfft2(img) * torch.fft.rfft2(torch.roll(torch.nn.functional.pad(psf, (0, W - k, 0, H - k)), (-(k // 2), -(k // 2)), (0, 1))), s=(H, W))
        y = (y + 0.004 * torch.randn(H, W, generator=gen, dtype=torch.float64)).clamp(0, 1)
        yn, pn = y.numpy(), psf.numpy()
        cases = [
            ("wiener, circular (as scikit-image)", lambda: skr.wiener(yn, pn, 1e-3, clip=False),
             lambda a, p: wiener(a, p, 1e-3, border="circular")),
            ("wiener, liu_jia border", None, lambda a, p: wiener(a, p, 1e-3, border="liu_jia")),
            ("wiener, masked border (default, 30 CG it.)", None, lambda a, p: wiener(a, p, 1e-3)),
            ("richardson_lucy 30 it. (scikit-image: zero border; ours: extended)",
             lambda: skr.richardson_lucy(yn, pn, num_iter=30, clip=False), lambda a, p: richardson_lucy(a, p, num_iter=30)),
            ("unsupervised_wiener (defaults, circular)", lambda: skr.unsupervised_wiener(yn, pn, clip=False, rng=0),
             lambda a, p: unsupervised_wiener(a, p, border="circular", generator=0)),
        ]
        for label, sk, ours in cases:
            t_sk = None
            if sk is not None:
                t0 = time.perf_counter()
                sk()
                t_sk = time.perf_counter() - t0
            t32 = median_time(lambda: ours(y.float(), psf.float()), 1 if "unsupervised" in label else args.repeat, warmup=False)
            t64 = median_time(lambda: ours(y, psf), 1 if "unsupervised" in label else args.repeat, warmup=False)
            ratio = f"{t_sk / t32:.1f}x" if t_sk else "-"
            lines.append(f"| {label} | {t_sk:.2f} | {t32:.2f} | {t64:.2f} | {ratio} |" if t_sk else
                         f"| {label} | - | {t32:.2f} | {t64:.2f} | - |")
            print(lines[-1], flush=True)
    write_results(args.out, "\n".join(lines) + "\n", echo=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
