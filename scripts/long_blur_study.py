"""Long blur: PSNR against time for each photo method and iteration count, 1080p and 12 MP (issue 32).

The scenes of ``scripts/_long_blur.py``: frame 8 of the real billiards video (1080 x 1920, and
upscaled to 3024 x 4032), six lamps at 2-20 x white, 60 ms of the real hand shake of
``phone_shake_gyro/gyro_train.txt`` with a 30 ms rolling-shutter readout (about 130-300 px of
largest displacement), blurred by the library's forward model of a dense 24 x 32 field,
Poisson-Gaussian noise (ISO 200), clipped, sRGB, JPEG 90. Every method gets what
:func:`torchdeblur.restore` gives the photo method: the JPEG linearised, the saturation mask and
the effective noise measured once (:func:`~torchdeblur.regularisation.effective_noise`, 20% PSF
uncertainty) and each method's weight from it (:data:`~torchdeblur.regularisation.REGULARISERS`),
on the field of the grid the plan picks for the default photo method (the same field for every
method), re-encoded.

Methods: Richardson-Lucy with its total-variation term as it was the default (``levels=0``,
checkpoints to 300 iterations: today's default is its 30), the new default (``levels="auto"``:
the multiscale start, then full-resolution iterations; its 20 is the default), Biggs-Andrews
extrapolation (``accelerate=True``) alone and after the multiscale start, the hyper-Laplacian
and Wiener with their photo weights, and the whole default :func:`torchdeblur.restore`. Times are
wall seconds of the deconvolution call (operator build, coarse levels, iterations), checkpoint
evaluation excluded; 1 torch thread (``--threads``). Today's 30 iterations and the new default
are also timed back to back (``--repeats``), the ratio of their medians being the comparison
that the machine's load moves least. PSNR over the interior (32 px in at 1080p, 64 at 12 MP),
encoded, outputs clipped to [0, 1], against the sharp frame with its lamps clipped.

Writes ``scripts/results/long_blur_study.md`` and ``long_blur_study.png``.

    flock /tmp/torchdeblur-bench.lock python scripts/long_blur_study.py [--scenes 1080p-long ...] [--quick]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import torchdeblur as td  # noqa: E402
from torchdeblur.color import linear_to_srgb, srgb_to_linear  # noqa: E402
from torchdeblur.deconv.richardson_lucy import FINE_ITER  # noqa: E402
from torchdeblur.deconv.saturation import saturation_mask  # noqa: E402
from torchdeblur.io import PhotoInfo  # noqa: E402
from torchdeblur.metrics import psnr  # noqa: E402
from torchdeblur.pipeline.cost import speeds as cost_speeds  # noqa: E402
from torchdeblur.regularisation import REGULARISERS, effective_noise  # noqa: E402

import _long_blur as lb  # noqa: E402
from _scenes import write_results  # noqa: E402

RL_CHECKPOINTS = (10, 20, 30, 50, 100, 200, 300)
MULTI_CHECKPOINTS = (5, 10, 20, 30, 50)
ACCEL_CHECKPOINTS = (10, 20, 30, 50)


def crop_of(size) -> int:
    return 32 if size[0] <= 1200 else 64


class Checkpoints:
    """A callback that scores the estimate at the given full-resolution iterations, its own time left out."""

    def __init__(self, name, steps, sharp, crop, rows, scene):
        self.name, self.steps, self.sharp, self.crop, self.rows, self.scene = name, set(steps), sharp, crop, rows, scene
        self.start = time.perf_counter()
        self.spent = 0.0

    def __call__(self, it: int, x: torch.Tensor) -> None:
        if it + 1 not in self.steps:
            return
        t0 = time.perf_counter()
        p = float(psnr(linear_to_srgb(x.clamp(0, 1)), self.sharp, crop=self.crop))
        self.rows.append(dict(scene=self.scene, method=self.name, iterations=it + 1,
                              seconds=t0 - self.start - self.spent, psnr=p, load=os.getloadavg()[0]))
        print(f"  {self.name:34s} {it + 1:4d} it.  {t0 - self.start - self.spent:7.1f} s  {p:6.2f} dB  "
              f"(load {os.getloadavg()[0]:.1f})", flush=True)
        self.spent += time.perf_counter() - t0


def timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t0


def run_scene(name: str, quick: bool, repeats: int, rows: list, summary: dict) -> None:
    spec = lb.SCENES[name]
    y, sharp, log, cam = lb.scene(spec)
    crop = crop_of(spec.size)
    base = float(psnr(y, sharp, crop=crop))
    cfg = td.pipeline.PipelineConfig.load("default")
    lin = srgb_to_linear(y)
    trusted = saturation_mask(lin, "auto")
    plan = td.make_plan(log, cam, lb.EXPOSURE, method="richardson_lucy",
                        method_options={**cfg.photo_method_options, "weight": 1e-3, "saturation": "auto"},
                        time_budget=cfg.time_budget)
    field = td.psf_field(log, cam, lb.EXPOSURE, plan.grid, max_step=cfg.max_step)
    eff, noise, _ = effective_noise(lin, field, cfg.psf_uncertainty, trusted)
    sigma = float(eff.max())
    grid_note = next(d for d in plan.decisions if d.name == "grid")
    summary[name] = dict(size=list(spec.size), input=base, grid=list(plan.grid), blur=plan.blur_px,
                         grid_reason=grid_note.reason, estimate=plan.cost.seconds, sigma=sigma,
                         kernel=field.kernel_size)
    print(f"{name}: {spec.size}, blur {plan.blur_px:.0f} px, grid {plan.grid}, k = {field.kernel_size}, input "
          f"{base:.2f} dB, effective noise {sigma * 255:.2f}/255", flush=True)
    rl_weight = REGULARISERS["richardson_lucy"](sigma, cfg.psf_uncertainty)["weight"]

    def rl(label, steps, **options):
        cb = Checkpoints(label, steps, sharp, crop, rows, name)
        td.deconv.richardson_lucy_field(lin, field, rl_weight, saturation=trusted, callback=cb,
                                        num_iter=max(steps), **options)

    top = 100 if quick else max(RL_CHECKPOINTS)
    rl("RL-TV, plain (was the default: 30)", [s for s in RL_CHECKPOINTS if s <= top])
    rl(f"RL-TV, multiscale (default: {FINE_ITER})", MULTI_CHECKPOINTS, levels="auto")
    rl("RL-TV, extrapolated", ACCEL_CHECKPOINTS, accelerate=True)
    rl("RL-TV, multiscale + extrapolated", (5, 10, 20), levels="auto", accelerate=True)
    for method in ("hyper_laplacian", "wiener"):
        options = {**REGULARISERS[method](sigma, cfg.psf_uncertainty), "saturation": trusted} if method != "wiener" \
            else REGULARISERS[method](sigma, cfg.psf_uncertainty)
        out, seconds = timed(lambda: td.deconv.deblur_field(lin, field, method, **options))
        p = float(psnr(linear_to_srgb(out.clamp(0, 1)), sharp, crop=crop))
        rows.append(dict(scene=name, method=method, iterations=None, seconds=seconds, psnr=p, load=os.getloadavg()[0]))
        print(f"  {method:34s}          {seconds:7.1f} s  {p:6.2f} dB", flush=True)
    result, seconds = timed(lambda: td.restore(y, log, cam, lb.EXPOSURE, info=PhotoInfo()))
    p = float(psnr(result.image.clamp(0, 1), sharp, crop=crop))
    rows.append(dict(scene=name, method="td.restore (default pipeline)", iterations=None, seconds=seconds, psnr=p,
                     load=os.getloadavg()[0], grid=list(result.plan.grid), deconvolution=result.seconds["deconvolution"]))
    print(f"  td.restore: grid {result.plan.grid}, {seconds:.1f} s ({result.seconds}), {p:.2f} dB", flush=True)
    # today's 30 iterations against the new default, back to back
    pairs = []
    for _ in range(repeats):
        _, today = timed(lambda: td.deconv.richardson_lucy_field(lin, field, rl_weight, saturation=trusted, num_iter=30))
        _, new = timed(lambda: td.deconv.richardson_lucy_field(lin, field, rl_weight, saturation=trusted,
                                                               **cfg.photo_method_options))
        pairs.append((today, new))
        print(f"  back to back: today's 30 it. {today:.1f} s, the default {new:.1f} s (load {os.getloadavg()[0]:.1f})",
              flush=True)
    summary[name]["pairs"] = pairs


def figure(rows, summary, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scenes = list(summary)
    fig, axes = plt.subplots(1, len(scenes), figsize=(6.5 * len(scenes), 4.8), squeeze=False)
    for ax, scene in zip(axes[0], scenes):
        by = {}
        for r in rows:
            if r["scene"] == scene:
                by.setdefault(r["method"], []).append(r)
        for method, rs in by.items():
            rs = sorted(rs, key=lambda r: r["seconds"])
            marker = "o-" if rs[0]["iterations"] is not None else "*"
            ax.plot([r["seconds"] for r in rs], [r["psnr"] for r in rs], marker, label=method, markersize=7 if marker == "*" else 4)
            for r in rs:
                if r["iterations"] is not None:
                    ax.annotate(str(r["iterations"]), (r["seconds"], r["psnr"]), fontsize=6, textcoords="offset points",
                                xytext=(2, 2))
        s = summary[scene]
        ax.axhline(s["input"], color="grey", lw=0.8, ls=":")
        ax.set_xscale("log")
        ax.set_xlabel(f"seconds ({torch.get_num_threads()} thread{'s' if torch.get_num_threads() > 1 else ''})")
        ax.set_ylabel("PSNR (dB)")
        ax.set_title(f"{scene}: {s['size'][0]}x{s['size'][1]}, {s['blur']:.0f} px blur, {s['grid'][0]}x{s['grid'][1]} field",
                     fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    print(f"written {path}")


def tables(rows, summary) -> str:
    out = []
    for scene, s in summary.items():
        mine = [r for r in rows if r["scene"] == scene]

        def at(method, it):
            return next((r for r in mine if r["method"] == method and r["iterations"] == it), None)

        plain = "RL-TV, plain (was the default: 30)"
        multi = f"RL-TV, multiscale (default: {FINE_ITER})"
        today, new = at(plain, 30), at(multi, FINE_ITER)
        ref = at(plain, 300) or at(plain, 100)
        best = max((r for r in mine if r["method"] == plain), key=lambda r: r["psnr"])
        pairs = s["pairs"]
        ratio = sorted(n / t for t, n in pairs)[len(pairs) // 2] if pairs else float("nan")
        out.append(f"### {scene}: {s['size'][0]} x {s['size'][1]}, {s['blur']:.0f} px of largest blur, "
                   f"the plan's {s['grid'][0]} x {s['grid'][1]} field (k = {s['kernel']})\n")
        out.append(f"Input {s['input']:.2f} dB; effective noise {s['sigma'] * 255:.2f}/255. Plan: {s['grid_reason']}\n")
        out.append("| target | measured | met |\n|---|---|---|")
        if today and new and ref:
            out.append(f"| the default within 0.3 dB of {ref['iterations']}-iteration RL-TV | {new['psnr']:.2f} against "
                       f"{ref['psnr']:.2f} dB ({new['psnr'] - ref['psnr']:+.2f}); RL-TV's best {best['psnr']:.2f} at "
                       f"{best['iterations']} it. | {'yes' if new['psnr'] >= ref['psnr'] - 0.3 else '**no**'} |")
            out.append(f"| ... at no more than the time of today's 30 iterations | median of {len(pairs)} back-to-back "
                       f"pairs: {ratio:.2f} x ({', '.join(f'{t:.1f} / {n:.1f} s' for t, n in pairs)}); in the runs "
                       f"above {new['seconds']:.1f} s against {today['seconds']:.1f} s | "
                       f"{'yes' if ratio <= 1.0 else '**no**'} |")
            out.append(f"| better than today's default | {new['psnr']:.2f} against {today['psnr']:.2f} dB "
                       f"({new['psnr'] - today['psnr']:+.2f}) | {'yes' if new['psnr'] >= today['psnr'] else '**no**'} |")
        out.append("\n| method | iterations | seconds | PSNR (dB) | gain over input (dB) | load |\n|---|---:|---:|---:|---:|---:|")
        for r in mine:
            it = "" if r["iterations"] is None else r["iterations"]
            extra = f" (grid {r['grid'][0]}x{r['grid'][1]}, deconvolution {r['deconvolution']:.1f} s)" if "grid" in r else ""
            out.append(f"| {r['method']}{extra} | {it} | {r['seconds']:.1f} | {r['psnr']:.2f} | {r['psnr'] - s['input']:+.2f} "
                       f"| {r['load']:.1f} |")
        out.append("")
    return "\n".join(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", nargs="*", default=list(lb.SCENES))
    ap.add_argument("--quick", action="store_true", help="plain RL-TV to 100 iterations only")
    ap.add_argument("--repeats", type=int, default=3, help="back-to-back pairs of today's 30 and the default")
    ap.add_argument("--out", default=str(ROOT / "scripts" / "results" / "long_blur_study.md"))
    ap.add_argument("--threads", type=int, default=1, help="torch threads (the 12 MP scene takes about an hour at 1)")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    t0 = time.perf_counter()
    rows, summary = [], {}
    load0 = os.getloadavg()
    for name in args.scenes:
        run_scene(name, args.quick, args.repeats if "12mp" not in name else 1, rows, summary)
    out = Path(args.out)
    figure(rows, summary, out.with_suffix(".png"))
    out.with_suffix(".jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    Path(str(out.with_suffix("")) + "_summary.json").write_text(json.dumps(summary, indent=1))
    speeds = cost_speeds()
    head = (f"# Long blur: PSNR against time, 1080p and 12 MP\n\n{' '.join(__doc__.split(chr(10) + chr(10))[1].split())}\n\n"
            f"{' '.join(__doc__.split(chr(10) + chr(10))[2].split())}\n\n"
            f"torch {torch.__version__}, {args.threads} thread{'s' if args.threads > 1 else ''}, {os.cpu_count()} cores shared with other sessions' work: load "
            f"{load0[0]:.1f} at the start, {os.getloadavg()[0]:.1f} at the end (per row below); the plan's speeds "
            f"{speeds[0]:.3g} s/px, {speeds[1]:.3g} s/element, {speeds[2]:.3g} s/byte; total "
            f"{time.perf_counter() - t0:.0f} s.\n\n![PSNR against time]({out.with_suffix('.png').name})\n\n")
    write_results(out, head + tables(rows, summary))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
