"""Error against run time: every stage's settings on the same axes, with the plan's choices and the anchors.

Scenes (``SCENES``): scikit-image's ``camera()`` photo resized to 576 x 768 (0.44 MP, grey), a
pinhole camera of ``f = 3000 px`` (the iPhone 13 wide camera's 5.1 mm / 1.7 um) with the
principal point at the centre, and a 200 Hz gyro log of synthetic hand shake
(:func:`torchdeblur.data.hand_shake`, seed 3): ``short`` (RMS 0.08 / 0.08 / 0.03 rad/s, 50 ms:
PSFs of about 11 px) and ``long`` (RMS 0.2 / 0.2 / 0.07 rad/s, 100 ms: about 60 px). The
blurred image is the exact projective blur (:func:`torchdeblur.projective_blur`, the
time-weighted average of warps by ``H(t)``, sampled so that no cell centre of a 12 x 16 grid
moves more than 0.2 px per step) plus the thesis' 8-bit noise. Rows:

- (a) IMU -> PSF: :func:`torchdeblur.psf_field` on a 3 x 4 grid with the SO(3) or the seed's
  integrator, path sampling ``max_step``, float32 or float64 kernels; error = PSF L1
  (``sum |k - k_ref|`` per kernel, mean over cells; 2 = disjoint) and the largest centroid
  error (px) against a dense float64 reference (``max_step = 0.02``);
- (b) forward model: :func:`torchdeblur.spatially_variant_blur` with the fields of (a) at
  several grids, window shapes, direct or FFT convolution; error = interior PSNR against the
  noise-free exact blur;
- (c) deconvolution of the noisy exact blur with the 3 x 4 field of (a): every method at
  several settings (few where a setting costs minutes at three runs: Richardson-Lucy at 5 / 10
  iterations on the short scene, 10 / 30 on the long one; total variation at 2 re-weightings;
  the Gibbs sampler at most 30 iterations), per-region and operator solvers, and the seed's way (scikit-image's
  unsupervised Wiener-Hunt on the whole image once per PSF, periodic, hard stitch); error =
  interior PSNR / SSIM against the sharp image;
- (d) anchors: scikit-image ``wiener``, ``richardson_lucy`` and ``unsupervised_wiener`` on the
  whole image with the centre cell's PSF, as a user of scikit-image would;
- (e) the whole pipeline (:func:`torchdeblur.restore` from the IMU log: plan, field,
  deconvolution) with the shipped configs, and the plan's "leave out" decisions as points:
  deconvolution skipped (the blurred input, at the plan's cost), a coarser (where there is
  one) and a denser grid than the plan's, and, for the long scene, two more scenes rendered
  exactly with what may be left out: translation (a scene plane at 0.3 m and a synthetic
  accelerometer) and rolling shutter (30 ms readout, 16 row bands in the exact render);
- (f) anchors at 1 MP: the same photo, log and shake at ``SIZE_1MP`` (864 x 1152, 1.0 MP) with
  the focal length scaled with the size (``f = 4500 px``: every blur 1.5 x as long in px, the
  same scene at a finer resolution), the exact projective blur (cached in the git-ignored
  ``results/cache/``, not a result) and the same noise; scikit-image ``wiener``,
  ``richardson_lucy`` (30 it.) and ``unsupervised_wiener`` as (d), the seed pipeline as
  printed (``td.restore(..., config="seed")``, one run: 20 s or more) and ``td.restore``
  default and fast, with the FFT floor of that size;
- (g) timed at 12 MP: the photo at ``SIZE_12MP`` (3024 x 4032, a phone's full resolution) with
  the scene's camera unchanged (``f = 3000 px`` is the iPhone 13 wide camera at its own 12 MP,
  so the blur in px is that of (a)-(e)), blurred by the forward model
  (:func:`torchdeblur.spatially_variant_blur` with the 3 x 4 field of that size: the exact blur
  takes too long there) plus the same noise; the anchors of (f), ``td.restore`` default and
  fast, one run each, with time and peak memory; the seed pipeline only where its estimate
  (the larger of its 1 MP time x the ratio of pixels, both sizes using 3 x 4 PSFs, and 12 x the
  scikit-image ``unsupervised_wiener`` row of (g), which it runs once per PSF) is under
  ``--seed-limit`` seconds, else a row with the estimate and no error. Its PSNR (no SSIM: 12 s
  a row at 12 MP) is of a forward-model blur, not comparable with (a)-(f).

Interior = ``k`` px from every border (``k`` the 3 x 4 field's kernel size); outputs clipped to
[0, 1]. Every time is the median of ``--repeats`` runs (the first run included; runs under
0.5 s get one untimed warm-up first), with the FFT floor (one ``rfft2`` + ``irfft2`` of the
image, at the size of the part) measured in the same run; the machine is named in the results.
The Pareto fronts and whether the default pipeline lies on its front are computed here, not
written by hand.

CSV columns (one row per setting and scene): ``scene`` (``short`` / ``long``); ``part`` (a-g
above); ``family`` (a curve of the plot: one method or decision swept); ``label`` (the setting);
``default`` (``True`` for the shipped default settings); ``seconds`` (median wall time of the
runs; 0 for the blurred input; in (g) the estimate where the seed pipeline was not run);
``floor_ratio`` (``seconds`` over the FFT floor of the same part); ``psnr`` (dB) and ``ssim``
(interior, against the sharp image, or in (b) against the noise-free exact blur); ``psf_l1`` and
``centroid_px`` (part a: the PSF errors above); ``note`` (what the row needs said); ``runs``
(timed runs behind the median, warm-ups not counted; 0 = not run); ``peak_mib`` (parts f and g:
the resident memory the first run added above what was resident before it, MiB, sampled every
2 ms by :func:`torchdeblur.bench.peak_memory`, the C heap's free pages returned to the system
first so that memory reused from earlier rows counts). Empty = not measured.

Writes ``scripts/results/error_vs_runtime.md``, ``.csv`` and ``.png`` (``--out`` stem; ``--quick``,
a smoke test of about a minute, writes under the git-ignored ``results/``: the short scene, few
settings, and (f) / (g) at a quarter of their sizes with three rows each).

    flock /tmp/torchdeblur-bench.lock python scripts/error_vs_runtime.py [--repeats 3] [--quick] [--no-12mp]
"""

from __future__ import annotations

import argparse
import csv
import ctypes
import dataclasses
import hashlib
import platform
import sys
import textwrap
import time
from pathlib import Path
from typing import Callable, Dict, List, Optional

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import torchdeblur as td  # noqa: E402
from torchdeblur.bench import peak_memory  # noqa: E402
from torchdeblur.data import hand_shake  # noqa: E402
from torchdeblur.deconv.hyper_laplacian import LONG_PSF  # noqa: E402
from torchdeblur.forward.projective import field_projective_blur  # noqa: E402
from torchdeblur.imu import STANDARD_GRAVITY, ImuLog  # noqa: E402
from torchdeblur.noise import seed_noise  # noqa: E402
from torchdeblur.pipeline import PipelineConfig  # noqa: E402

from _scenes import camera, photo, write_results  # noqa: E402

SIZE = (576, 768)
FOCAL = 3000.0
GRID = (3, 4)
SCENES = {
    "short": dict(rms=(0.08, 0.08, 0.03), exposure=(0.4, 0.45)),
    "long": dict(rms=(0.2, 0.2, 0.07), exposure=(0.4, 0.5)),
}
"""Hand-shake RMS rates (rad/s) and exposure window (s) of each scene."""
DISTANCE = 0.3
"""Scene plane distance of the translation scene, metres."""
READOUT = 0.03
"""Rolling-shutter readout of the rolling scene, seconds."""
BANDS = 16
"""Row bands of the rolling scene's exact render."""
LEAVE_OUT_SCENE = "long"
"""The scene whose translation and rolling-shutter variants are rendered (the longer blur shows more)."""
RL_ITERATIONS = {"short": (5, 10), "long": (10, 30)}
"""Richardson-Lucy iteration counts per scene (its operator is slow for short kernels: 1 s per iteration here)."""
SIZE_1MP = (864, 1152)
"""Size of part (f), 1.0 MP: 1.5 x SIZE, with 1.5 x FOCAL."""
SIZE_12MP = (3024, 4032)
"""Size of part (g), 12.2 MP, with FOCAL: the camera's own full resolution."""
SEED_LIMIT = 300.0
"""Seconds the seed pipeline may take by its estimate at 12 MP before part (g) leaves it out."""
QUICK_SCALE = 0.25
"""``--quick`` runs parts (f) and (g) at this fraction of their sizes."""
COLUMNS = ("scene", "part", "family", "label", "default", "seconds", "floor_ratio", "psnr", "ssim", "psf_l1",
           "centroid_px", "note", "runs", "peak_mib")


@dataclasses.dataclass
class Row:
    scene: str
    part: str
    family: str
    label: str
    default: bool
    seconds: float
    floor_ratio: float = 0.0
    psnr: Optional[float] = None
    ssim: Optional[float] = None
    psf_l1: Optional[float] = None
    centroid_px: Optional[float] = None
    note: str = ""
    runs: int = 0
    peak_mib: Optional[float] = None


def timed(fn: Callable[[], object], repeats: int):
    """``(first result, median seconds of repeats runs)``; one untimed warm-up where a run is under 0.5 s."""
    times, out = [], None
    for i in range(repeats):
        t0 = time.perf_counter()
        result = fn()
        times.append(time.perf_counter() - t0)
        if i == 0:
            out = result
            if times[0] < 0.5:
                times = []
                t0 = time.perf_counter()
                fn()
                times.append(time.perf_counter() - t0)
    return out, float(np.median(times))


def machine() -> str:
    model = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    import os

    return f"{model}, {os.cpu_count()} cores, {torch.get_num_threads()} torch threads, torch {torch.__version__}"


def fft_floor(image: torch.Tensor, repeats: int) -> float:
    """Median seconds of one ``rfft2`` + ``irfft2`` of ``image`` ``(1, 1, H, W)`` (at least 5 runs)."""
    size = tuple(image.shape[-2:])
    return timed(lambda: torch.fft.irfft2(torch.fft.rfft2(image), s=size), max(repeats, 5))[1]


def release_free_memory() -> None:
    """Return the C heap's free pages to the system (glibc ``malloc_trim``; elsewhere nothing), so that
    the resident set before a run does not hold memory that the run would reuse unseen."""
    try:
        ctypes.CDLL(None).malloc_trim(0)
    except (OSError, AttributeError):
        pass


def measure(rows: List[Row], scene: str, floor: float, repeats: int, part: str, family: str, label: str,
            fn: Callable[[], object], score=None, default=False, note="", memory=False):
    """Time ``fn`` (median of ``repeats`` runs), score its output, append the row and print it; returns the output.

    ``score`` maps the output to a dict of :class:`Row` metrics; ``memory`` measures the first run's peak
    resident memory (:func:`torchdeblur.bench.peak_memory`) after :func:`release_free_memory`.
    """
    if memory:
        release_free_memory()
        (out, mib), seconds = timed(lambda: peak_memory(fn, torch.device("cpu")), repeats)
    else:
        (out, mib), seconds = timed(lambda: (fn(), None), repeats)
    values = score(out) if score is not None else {}
    row = Row(scene, part, family, label, default, seconds, seconds / floor, note=note, runs=repeats, peak_mib=mib, **values)
    rows.append(row)
    shown = ", ".join(f"{k} {v:.4g}" for k, v in dataclasses.asdict(row).items()
                      if k in ("psnr", "ssim", "psf_l1", "centroid_px", "peak_mib") and v is not None)
    print(f"  {scene:5s} ({part}) {label:58s} {seconds:8.3f} s  {shown}", flush=True)
    return out


def exact_blur(sharp, log, cam, exposure, distance=None, bands=1):
    """The exact projective blur of ``sharp``: the library's (:func:`torchdeblur.forward.projective.field_projective_blur`),
    ``bands`` row bands with their own windows for a rolling shutter, path samples at most 0.2 px apart."""
    field = td.psf_field(log, cam, exposure, grid=(bands, 16), distance=distance, max_step=0.2, dtype=torch.float64)
    return field_projective_blur(sharp, field)


def cached_exact_blur(sharp, log, cam, exposure, path: Path):
    """:func:`exact_blur` of ``sharp``, read from ``path`` where an earlier run wrote it; ``(blur, seconds)``."""
    t0 = time.perf_counter()
    if path.is_file():
        return torch.load(path), time.perf_counter() - t0
    clean = exact_blur(sharp, log, cam, exposure)
    seconds = time.perf_counter() - t0
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save(clean, path)
    return clean, seconds


def psf_errors(field, ref):
    """Mean PSF L1 over the cells and the largest centroid error, px, against ``ref`` (kernels padded to one size)."""
    k = max(field.kernel_size, ref.kernel_size)

    def padded(f):
        p = (k - f.kernel_size) // 2
        return torch.nn.functional.pad(f.kernels.double(), (p, p, p, p))

    a, b = padded(field), padded(ref)
    grid = torch.arange(k, dtype=torch.float64) - k // 2

    def centroid(x):
        return torch.stack([(x.sum(-2) * grid).sum(-1), (x.sum(-1) * grid).sum(-1)], -1)

    return float((a - b).abs().sum((-2, -1)).mean()), float((centroid(a) - centroid(b)).norm(dim=-1).max())


def scored(sharp, crop):
    def score(out):
        out = out.clamp(0, 1)
        return float(td.psnr(out, sharp, crop=crop)[0]), float(td.ssim(out, sharp, crop=crop)[0])

    return score


def scene_log(name: str) -> ImuLog:
    """The gyro log of scene ``name``: 1 s at 200 Hz of hand shake of its RMS rates, seed 3."""
    return hand_shake(duration=1.0, rate=200.0, rms=SCENES[name]["rms"], seed=3)


def run_scene(name: str, quick: bool, repeats: int) -> List[Row]:
    exposure = SCENES[name]["exposure"]
    log = scene_log(name)
    cam = camera(SIZE, FOCAL)
    sharp = photo(SIZE, name="camera", grey=True, dtype=torch.float32)
    t0 = time.perf_counter()
    clean = exact_blur(sharp, log, cam, exposure)
    t_exact = time.perf_counter() - t0
    noisy = seed_noise(clean, generator=0, round_input=False)
    rows: List[Row] = []
    floor = fft_floor(noisy, repeats)

    def add(part, family, label, fn, default=False, note="", score=None):
        return measure(rows, name, floor, repeats, part, family, label, fn, score=score, default=default, note=note)

    # (a) IMU -> PSF
    ref = td.psf_field(log, cam, exposure, GRID, max_step=0.02, dtype=torch.float64)
    k = td.psf_field(log, cam, exposure, GRID).kernel_size
    print(f"scene {name}: {SIZE[0]}x{SIZE[1]} grey, k = {k}, exact blur {t_exact:.1f} s "
          f"({ref.meta['samples']} reference path samples), floor {floor * 1e3:.2f} ms", flush=True)

    def psf_score(f):
        l1, c = psf_errors(f, ref)
        return {"psf_l1": l1, "centroid_px": c}

    fields: Dict[str, td.PSFField] = {}
    steps = (0.25, 1.0) if quick else (0.1, 0.25, 0.5, 1.0, 2.0)
    for step in steps:
        fields[f"so3 {step}"] = add("a", "PSF: SO(3), max_step", f"psf_field so3, max_step {step} px, float32",
                                    lambda s=step: td.psf_field(log, cam, exposure, GRID, max_step=s),
                                    default=step == 0.25, score=psf_score)
    add("a", "PSF: float64", "psf_field so3, max_step 0.25 px, float64",
        lambda: td.psf_field(log, cam, exposure, GRID, dtype=torch.float64), score=psf_score)
    add("a", "PSF: seed integrator", "psf_field seed integrator, max_step 0.25 px, float32",
        lambda: td.psf_field(log, cam, exposure, GRID, integrator="seed"), score=psf_score)
    field = fields["so3 0.25"]

    # (b) forward model
    fwd_score = scored(clean, k)
    grids = ((1, 1), (3, 4), (12, 16)) if quick else ((1, 1), (2, 2), (3, 4), (6, 8), (12, 16))
    for g in grids:
        fg = field if g == GRID else td.psf_field(log, cam, exposure, g)
        add("b", "forward: grid", f"spatially_variant_blur {g[0]}x{g[1]}, hat, auto", lambda f=fg: td.spatially_variant_blur(sharp, f),
            default=g == GRID, score=lambda o: dict(zip(("psnr", "ssim"), fwd_score(o))))
    windows = () if quick else (("cosine", 1.0), ("hat", 0.5), ("hat", 0.0))
    for window, overlap in windows:
        add("b", "forward: window", f"spatially_variant_blur 3x4, {window} overlap {overlap}",
            lambda w=window, o=overlap: td.spatially_variant_blur(sharp, field, window=w, overlap=o),
            score=lambda o: dict(zip(("psnr", "ssim"), fwd_score(o))))
    for method in ("fft", "direct"):
        if method == "direct" and k > 31:
            continue  # direct convolution of 60 px kernels takes minutes
        add("b", "forward: convolution", f"spatially_variant_blur 3x4, hat, {method}",
            lambda m=method: td.spatially_variant_blur(sharp, field, method=m),
            score=lambda o: dict(zip(("psnr", "ssim"), fwd_score(o))))

    # (c) deconvolution
    score = scored(sharp, k)
    dec = lambda o: dict(zip(("psnr", "ssim"), score(o)))  # noqa: E731
    rows.append(Row(name, "c", "input", "blurred input (no deconvolution)", False, 0.0, 0.0, *score(noisy)))
    long_psf = k >= LONG_PSF
    rl = RL_ITERATIONS[name]
    configs = [  # (family, label, method, options, default)
        ("wiener (per region)", "wiener weight 1e-3", "wiener", {}, True),
        ("wiener (per region)", "wiener weight 1e-2", "wiener", {"weight": 1e-2}, False),
        *[("richardson_lucy (operator)", f"richardson_lucy {n} it.", "richardson_lucy", {"num_iter": n}, n == 30) for n in rl],
        ("hyper_laplacian", f"hyper_laplacian defaults ({'operator' if long_psf else 'per region'})", "hyper_laplacian", {}, True),
        ("hyper_laplacian", f"hyper_laplacian {'per region' if long_psf else 'operator'}", "hyper_laplacian",
         {"solver": "regions" if long_psf else "operator"}, False),
        ("total_variation (operator)", "total_variation 2 re-weightings", "total_variation", {"num_iter": 2}, False),
        ("unsupervised_wiener (per region)", "unsupervised_wiener (torch Gibbs, at most 30 it.)", "unsupervised_wiener",
         {"generator": 0, "num_iter": 30}, False),
    ]
    if quick:
        configs = [c for c in configs if c[1] in ("wiener weight 1e-3", "richardson_lucy 5 it.") or c[1].startswith("hyper_laplacian defaults")]
    for family, label, method, options, default in configs:
        add("c", family, label, lambda m=method, o=options: td.deblur(noisy, field, m, options=o), default=default, score=dec)
    if not quick:
        add("c", "seed's way", "seed: skimage unsupervised_wiener per PSF, whole image, hard stitch",
            lambda: td.deblur(noisy, field, "unsupervised_wiener_skimage", options={"border": "circular"}, spatial="seed"),
            score=dec)

    # (d) anchors: scikit-image, the centre cell's PSF on the whole image
    for label, fn in skimage_anchors(noisy, field)[: 1 if quick else 3]:
        add("d", "scikit-image (one PSF)", label, fn, score=dec)

    # (e) the pipeline from the IMU log, and the plan's choices
    def restore(cfg, log_=log, cam_=cam, blurred=noisy, distance=None):
        return lambda: td.restore(blurred, log_, cam_, exposure, distance=distance, config=cfg).image

    default = PipelineConfig.load("default")
    plan = default_plan(log, cam, exposure, default)
    grid_note = f"plan grid {plan.grid[0]}x{plan.grid[1]}"
    add("e", "pipeline", "td.restore default", restore("default"), default=True, note=grid_note, score=dec)
    for cfg in ("fast",) if quick else ("fast", "quality"):
        add("e", "pipeline", f"td.restore {cfg}", restore(cfg), score=dec)
    if not quick:
        add("e", "pipeline", "td.restore seed (the thesis as printed)", restore("seed"), score=dec)
    _, plan_s = timed(lambda: default_plan(log, cam, exposure, default), repeats)
    rows.append(Row(name, "e", "plan: leave out", "leave out deconvolution (blurred input, plan time)", False, plan_s,
                    plan_s / floor, *score(noisy), note=f"plan's choice: deconvolve = {plan.deconvolve}", runs=repeats))
    if not quick:
        gh, gw = plan.grid
        for g in ([(1, 1)] if plan.grid != (1, 1) else []) + [(2 * gh, 2 * gw)]:
            add("e", "plan: grid", f"td.restore default, grid {g[0]}x{g[1]} instead of the plan's {gh}x{gw}",
                restore(dataclasses.replace(default, grid=g)), score=dec)
        if name == LEAVE_OUT_SCENE:
            rows.extend(leave_out_scenes(name, log, cam, sharp, exposure, k, repeats, floor))
    return rows


def default_plan(log, cam, exposure, cfg: PipelineConfig):
    """The plan :func:`torchdeblur.restore` makes with ``cfg`` for a grey image (its thresholds, method, budget)."""
    return td.make_plan(log, cam, exposure, translation_threshold=cfg.translation_threshold,
                        field_tolerance=cfg.field_tolerance, blur_threshold=cfg.blur_threshold, method=cfg.method,
                        method_options=cfg.method_options, channels=1, time_budget=cfg.time_budget)


def skimage_anchors(noisy: torch.Tensor, field: td.PSFField):
    """``(label, fn)`` of scikit-image's deconvolvers on the whole ``noisy`` ``(1, 1, H, W)`` image with the
    centre cell's PSF, as a user of scikit-image would; each ``fn`` returns ``(1, 1, H, W)`` float32."""
    from skimage import restoration

    y = noisy[0, 0].double().numpy()
    psf = field.kernels[field.grid[0] // 2, field.grid[1] // 2].double().numpy()
    anchors = [("skimage wiener balance 1e-2", lambda: restoration.wiener(y, psf, 1e-2)),
               ("skimage richardson_lucy 30 it.", lambda: restoration.richardson_lucy(y, psf, 30, clip=False)),
               ("skimage unsupervised_wiener", lambda: restoration.unsupervised_wiener(y, psf, rng=0)[0])]
    return [(label, lambda f=fn: torch.from_numpy(f()).float()[None, None]) for label, fn in anchors]


def scaled(size, scale: float):
    """``size = (H, W)`` times ``scale``, each rounded to an even number of pixels."""
    return tuple(2 * round(n * scale / 2) for n in size)


def anchors_1mp(name: str, log: ImuLog, exposure, size, repeats: int, quick: bool, cache: Path):
    """Part (f): the scene at ``size`` with the focal length scaled alike, exactly blurred; the anchors and pipelines.

    Returns the rows and the seed pipeline's seconds (``None`` where not run: ``quick``).
    """
    cam = camera(size, FOCAL * size[0] / SIZE[0])
    sharp = photo(size, name="camera", grey=True, dtype=torch.float32)
    key = hashlib.sha1(repr((SCENES[name], size, cam.focal_px)).encode()).hexdigest()[:10]
    clean, t_exact = cached_exact_blur(sharp, log, cam, exposure, cache / f"error_vs_runtime_{name}_{size[0]}x{size[1]}_{key}.pt")
    noisy = seed_noise(clean, generator=0, round_input=False)
    field = td.psf_field(log, cam, exposure, GRID)
    k = field.kernel_size
    floor = fft_floor(noisy, repeats)
    print(f"scene {name} (f): {size[0]}x{size[1]} grey, f = {cam.focal_px:.0f} px, k = {k}, exact blur "
          f"{t_exact:.1f} s (or read), floor {floor * 1e3:.2f} ms", flush=True)
    score = scored(sharp, k)
    dec = lambda o: dict(zip(("psnr", "ssim"), score(o)))  # noqa: E731
    rows = [Row(name, "f", "input", "blurred input (no deconvolution)", False, 0.0, 0.0, *score(noisy))]
    for label, fn in skimage_anchors(noisy, field)[: 1 if quick else 3]:
        measure(rows, name, floor, repeats, "f", "scikit-image (one PSF)", label, fn, score=dec, memory=True)
    seed_s = None
    if not quick:
        measure(rows, name, floor, 1, "f", "pipeline", "td.restore seed (the thesis as printed)",
                lambda: td.restore(noisy, log, cam, exposure, config="seed").image, score=dec, note="1 run", memory=True)
        seed_s = rows[-1].seconds
    plan = default_plan(log, cam, exposure, PipelineConfig.load("default"))
    for cfg in ("default", "fast"):
        measure(rows, name, floor, repeats, "f", "pipeline", f"td.restore {cfg}",
                lambda c=cfg: td.restore(noisy, log, cam, exposure, config=c).image, score=dec, default=cfg == "default",
                note=f"plan grid {plan.grid[0]}x{plan.grid[1]}" if cfg == "default" else "", memory=True)
    return rows, seed_s


def timed_12mp(name: str, log: ImuLog, exposure, size, seed_1mp: Optional[float], size_1mp, seed_limit: float,
               quick: bool) -> List[Row]:
    """Part (g): the photo at ``size`` with the scene's camera, blurred by the forward model; one run of each.

    The seed pipeline runs only where its estimate is under ``seed_limit`` seconds: the larger of
    ``seed_1mp`` (its seconds at ``size_1mp``; ``None``: not run, no estimate) times the ratio of
    pixels and the 3 x 4 PSFs times scikit-image's ``unsupervised_wiener`` measured here (the seed
    runs that once per PSF on the whole image; its iteration count varies, so that time is not
    linear in pixels: 0.8 to 1.5 x the seed pipeline at 0.25, 1 and 3 MP here).
    """
    cam = camera(size, FOCAL)
    sharp = photo(size, name="camera", grey=True, dtype=torch.float32)
    field = td.psf_field(log, cam, exposure, GRID)
    k = field.kernel_size
    t0 = time.perf_counter()
    noisy = seed_noise(td.spatially_variant_blur(sharp, field), generator=0, round_input=False)
    t_blur = time.perf_counter() - t0
    floor = fft_floor(noisy, 5)
    print(f"scene {name} (g): {size[0]}x{size[1]} grey, f = {FOCAL:.0f} px, k = {k}, forward blur {t_blur:.1f} s, "
          f"floor {floor * 1e3:.2f} ms", flush=True)
    dec = lambda o: {"psnr": float(td.psnr(o.clamp(0, 1), sharp, crop=k)[0])}  # noqa: E731 (SSIM: 12 s a row here)
    rows = [Row(name, "g", "input", "blurred input (forward model, no deconvolution)", False, 0.0, 0.0, **dec(noisy))]
    for label, fn in skimage_anchors(noisy, field)[: 1 if quick else 3]:
        measure(rows, name, floor, 1, "g", "scikit-image (one PSF)", label, fn, score=dec, note="1 run", memory=True)
    plan = default_plan(log, cam, exposure, PipelineConfig.load("default"))
    for cfg in ("default", "fast"):
        measure(rows, name, floor, 1, "g", "pipeline", f"td.restore {cfg}",
                lambda c=cfg: td.restore(noisy, log, cam, exposure, config=c).image, score=dec, default=cfg == "default",
                note="1 run" + (f"; plan grid {plan.grid[0]}x{plan.grid[1]}" if cfg == "default" else ""), memory=True)
    label = "td.restore seed (the thesis as printed)"
    if seed_1mp is None:
        print(f"  {name:5s} (g) {label}: not run (no 1 MP run to estimate from)", flush=True)
        return rows
    ratio = size[0] * size[1] / (size_1mp[0] * size_1mp[1])
    unsupervised = [r.seconds for r in rows if r.label == "skimage unsupervised_wiener"]
    per_psf = GRID[0] * GRID[1] * unsupervised[0] if unsupervised else 0.0
    estimate = max(seed_1mp * ratio, per_psf)
    how = (f"estimated {estimate:.0f} s: the larger of {seed_1mp:.0f} s at 1 MP x {ratio:.1f} the pixels and "
           f"{GRID[0] * GRID[1]} PSFs x the skimage unsupervised_wiener row ({per_psf:.0f} s)")
    if estimate <= seed_limit:
        measure(rows, name, floor, 1, "g", "pipeline", label, lambda: td.restore(noisy, log, cam, exposure, config="seed").image,
                score=dec, note=f"1 run ({how})", memory=True)
    else:
        rows.append(Row(name, "g", "seed pipeline (estimate, not run)", f"{label}, estimated", False, estimate,
                        estimate / floor, note=f"not run: {how}, over --seed-limit {seed_limit:.0f} s"))
        print(f"  {name:5s} (g) {label}: not run, {how}, over {seed_limit:.0f} s", flush=True)
    return rows


def with_accelerometer(log: ImuLog) -> ImuLog:
    """``log`` with a synthetic accelerometer: smooth linear acceleration of about 1 m/s^2 plus gravity along IMU +y."""
    t = log.time
    lin = np.stack([0.8 * np.sin(2 * np.pi * 5 * t), 0.5 * np.cos(2 * np.pi * 4 * t), 0.3 * np.sin(2 * np.pi * 3 * t + 1)], -1)
    grav = np.tile([0.0, 1.0, 0.0], (t.size, 1))
    return ImuLog(time=t, gyro=log.gyro, accel=lin + STANDARD_GRAVITY * grav, gravity=grav)


def leave_out_scenes(name, log, cam, sharp, exposure, k, repeats, floor) -> List[Row]:
    """The translation and rolling-shutter decisions: each scene rendered exactly with what the pipeline may leave out."""
    rows = []
    score = scored(sharp, k)
    cases = []
    log_t = with_accelerometer(log)
    cases.append(("translation", exact_blur(sharp, log_t, cam, exposure, distance=DISTANCE),
                  [("kept (distance 0.3 m given)", log_t, cam, DISTANCE), ("left out (far scene assumed)", log_t, cam, None)]))
    cam_rs = dataclasses.replace(cam, readout_time=READOUT)
    cases.append(("rolling shutter", exact_blur(sharp, log, cam_rs, exposure, bands=BANDS),
                  [("modelled (30 ms readout)", log, cam_rs, None), ("left out (global shutter assumed)", log, cam, None)]))
    for what, clean, variants in cases:
        noisy = seed_noise(clean, generator=0, round_input=False)
        for label, log_, cam_, distance in variants:
            fn = lambda l=log_, c=cam_, d=distance: td.restore(noisy, l, c, exposure, distance=d).image  # noqa: E731
            out, seconds = timed(fn, repeats)
            p, s = score(out)
            plan = td.make_plan(log_, cam_, exposure, distance)
            note = f"plan: translation {plan.translation}, rolling shutter {plan.rolling_shutter}, grid {plan.grid[0]}x{plan.grid[1]}"
            rows.append(Row(name, "e", f"plan: {what}", f"{what} {label}", False, seconds, seconds / floor, p, s, note=note,
                            runs=repeats))
            print(f"  {name:5s} (e) {rows[-1].label:58s} {seconds:8.3f} s  psnr {p:.4g}", flush=True)
    return rows


OWN_SCENES = ("plan: translation", "plan: rolling shutter")
"""Families measured on their own scenes (another blur of the same sharp image): drawn, not on the front."""


def pareto(rows: List[Row], key: str, higher_better: bool) -> List[Row]:
    """The rows no other row beats in both ``key`` and seconds, fastest first (rows of :data:`OWN_SCENES` left out)."""
    sign = -1.0 if higher_better else 1.0
    pts = sorted((r for r in rows if getattr(r, key) is not None and r.seconds > 0 and r.family not in OWN_SCENES), key=lambda r: (r.seconds, sign * getattr(r, key)))
    front, best = [], float("inf")
    for r in pts:
        v = sign * getattr(r, key)
        if v < best:
            front.append(r)
            best = v
    return front


def front_words(rows: List[Row], key: str, higher_better: bool, unit: str) -> List[str]:
    """The front in words: for each error level, the fastest setting that reaches it."""
    words = "up to" if higher_better else "down to"
    name = "PSNR" if key == "psnr" else key.replace("_", " ")
    return [f"- for {name} {words} {getattr(r, key):.3g} {unit}".rstrip() + f", use {r.label} ({r.seconds:.3g} s)"
            for r in pareto(rows, key, higher_better)]


def groups(size_f, size_g):
    """``(parts, error key, higher is better, unit, title)`` of each table and plot panel; parts (f) and (g) at these sizes."""
    mp = lambda s: f"{s[0] * s[1] / 1e6:.1f} MP ({s[0]} x {s[1]})"  # noqa: E731
    return [
        (("a",), "psf_l1", False, "", "IMU -> PSF: PSF L1 against the dense float64 reference"),
        (("b",), "psnr", True, "dB", "forward model: PSNR against the exact projective blur"),
        (("c", "d", "e"), "psnr", True, "dB", "restored image: PSNR against the sharp image"),
        (("f",), "psnr", True, "dB", f"anchors at {mp(size_f)}, exact blur: PSNR against the sharp image"),
        (("g",), "psnr", True, "dB", f"timed at {mp(size_g)}, forward-model blur, one run each: PSNR against the sharp image"),
    ]


def command(args) -> str:
    """The command line that made these results."""
    flags = [f"--repeats {args.repeats}"] + ["--quick"] * args.quick + ["--no-12mp"] * args.no_12mp
    if args.seed_limit != SEED_LIMIT:
        flags.append(f"--seed-limit {args.seed_limit:g}")
    if args.scenes:
        flags.append("--scenes " + " ".join(args.scenes))
    return "python scripts/error_vs_runtime.py " + " ".join(flags)


def report(rows: List[Row], args, seconds: float, panels) -> str:
    lines = ["# Error against run time", "",
             f"`{command(args)}` on "
             f"{machine()}, {time.strftime('%Y-%m-%d')}; whole run {seconds:.0f} s. Scenes: {SIZE[0]} x {SIZE[1]} grey "
             f"({SIZE[0] * SIZE[1] / 1e6:.2f} MP), f = {FOCAL:.0f} px, the exact projective blur, 8-bit noise (see the "
             "script's docstring). Times: medians of the runs, seconds and as a multiple of the FFT floor (one "
             "rfft2 + irfft2 of the image) measured in the same run, on a machine shared with other jobs (times vary "
             "by up to several times between runs there). Parts (c) and (d) start from the 3 x 4 field of (a) (its "
             "time not included); (e) runs from the IMU log (plan, field, deconvolution). (f): the same scenes at the size its title names with the "
             "focal length scaled with the size (at 1 MP the blur 1.5 x as long in px), the exact blur; (g): the photo at "
             "the size its title names with "
             "the camera unchanged (the blur in px of (a)-(e)), blurred by the forward model with the 3 x 4 field (the "
             "exact blur is too slow there), one run each; the seed pipeline there only where its estimate from 1 MP is "
             "under the limit. Peak MiB: resident memory the first run added. **Bold** = default settings. Plot: "
             f"[{Path(args.out).name}.png]({Path(args.out).name}.png); every number: [{Path(args.out).name}.csv]({Path(args.out).name}.csv).", ""]
    for scene in dict.fromkeys(r.scene for r in rows):
        srows = [r for r in rows if r.scene == scene]
        lines += [f"## Scene {scene}", ""]
        for parts, key, higher, unit, title in panels:
            group = [r for r in srows if r.part in parts]
            if not group:
                continue
            lines += [f"### {title}", "", "| part | family | setting | seconds | x floor | runs | PSNR (dB) | SSIM | PSF L1 | "
                      "centroid (px) | peak MiB | note |", "|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---|"]
            for r in group:
                label = f"**{r.label}**" if r.default else r.label
                cell = lambda v, f: "" if v is None else format(v, f)  # noqa: E731
                lines.append(f"| {r.part} | {r.family} | {label} | {r.seconds:.3g} | {r.floor_ratio:.0f} | {r.runs} | "
                             f"{cell(r.psnr, '.2f')} | {cell(r.ssim, '.4f')} | {cell(r.psf_l1, '.4f')} | "
                             f"{cell(r.centroid_px, '.3f')} | {cell(r.peak_mib, '.0f')} | {r.note} |")
            lines += ["", "Pareto front (fastest first; each entry is the fastest setting reaching its error"
                      + ("; the translation and rolling-shutter rows restore other scenes and are left out of it" if "e" in parts else "")
                      + "):", ""]
            lines += front_words(group, key, higher, unit)
            dflts = [r for r in group if r.label == "td.restore default"]
            if dflts:
                front, dflt = pareto(group, key, higher), dflts[0]
                if dflt in front:
                    lines.append(f"\nThe default pipeline (td.restore default, {dflt.psnr:.2f} dB in {dflt.seconds:.3g} s) is on the front.")
                else:
                    better = [r for r in front if r.seconds <= dflt.seconds and r.psnr >= dflt.psnr]
                    lines.append(f"\nThe default pipeline (td.restore default, {dflt.psnr:.2f} dB in {dflt.seconds:.3g} s) is NOT on "
                                 "the front: " + "; ".join(f"{r.label} reaches {r.psnr:.2f} dB in {r.seconds:.3g} s" for r in better) + ".")
            lines.append("")
    return "\n".join(lines)


MARKERS = "os^Dvp"
POINTS_ONLY = ("pipeline", "scikit-image (one PSF)", "seed's way", "plan: leave out", "plan: grid")
"""Families of distinct settings rather than a sweep: drawn as points, not joined."""


def plot(rows: List[Row], path: Path, panels) -> None:
    """Draw each of ``panels`` (:func:`groups`) per scene: error against seconds, the front dotted, defaults starred."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    scenes = list(dict.fromkeys(r.scene for r in rows))
    fig, axes = plt.subplots(len(scenes), len(panels), figsize=(5.3 * len(panels), 5 * len(scenes)), squeeze=False)
    for i, scene in enumerate(scenes):
        for j, (parts, key, higher, unit, title) in enumerate(panels):
            ax = axes[i, j]
            group = [r for r in rows if r.scene == scene and r.part in parts and r.seconds > 0 and getattr(r, key) is not None]
            for n, family in enumerate(dict.fromkeys(r.family for r in group)):
                pts = [r for r in group if r.family == family]  # in the order of the setting swept
                style = MARKERS[n % len(MARKERS)] + ("" if family in POINTS_ONLY else "-")
                line, = ax.plot([r.seconds for r in pts], [getattr(r, key) for r in pts], style, ms=5, label=family,
                                color=f"C{n % 10}")
                for r in pts:
                    if r.default:
                        ax.plot(r.seconds, getattr(r, key), "*", ms=16, color=line.get_color(), markeredgecolor="k")
            front = pareto(group, key, higher)
            ax.step([r.seconds for r in front], [getattr(r, key) for r in front], "k:", where="post", lw=1, label="Pareto front")
            base = [r for r in rows if r.scene == scene and r.part in parts and r.family == "input"]
            if base:
                ax.axhline(base[0].psnr, color="grey", ls="--", lw=1, label="blurred input")
            floor = [r.seconds / r.floor_ratio for r in group if r.floor_ratio > 0]
            if floor:
                ax.axvline(floor[0], color="grey", ls="-.", lw=1, label="FFT floor")
            ax.set_xscale("log")
            ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
            if key == "psf_l1":
                ax.set_yscale("log")
            ax.set_xlabel("seconds (median, log)")
            ax.set_ylabel(f"{key.replace('_', ' ')} {unit}".strip() + (" (lower is better)" if not higher else ""))
            ax.set_title(textwrap.fill(f"{scene}: {title}", 70), fontsize=9)
            ax.grid(True, which="both", alpha=0.3)
            ax.legend(fontsize=6)
    fig.suptitle("Error against run time (stars: defaults)")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    print(f"written {path}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3, help="timed runs per setting (median)")
    ap.add_argument("--quick", action="store_true", help="a smoke test: few settings, the short scene only, parts (f) "
                    f"and (g) at {QUICK_SCALE} x their sizes with three rows each and no seed pipeline")
    ap.add_argument("--no-12mp", action="store_true", help="leave out part (g) (12 MP: peaks of about 1.6 GB by 4 x those at 3 MP, and 10 min)")
    ap.add_argument("--seed-limit", type=float, default=SEED_LIMIT,
                    help="seconds the seed pipeline may take at 12 MP by its estimate (see timed_12mp); over it, a row with the estimate")
    ap.add_argument("--scenes", nargs="*", default=None, help=f"of {list(SCENES)} (default: all; --quick: short)")
    ap.add_argument("--out", default=None, help="output path stem (default: scripts/results/error_vs_runtime; "
                    "--quick: the git-ignored results/error_vs_runtime_quick)")
    args = ap.parse_args(argv)
    if args.out is None:
        args.out = str(ROOT / "results" / "error_vs_runtime_quick" if args.quick else ROOT / "scripts" / "results" / "error_vs_runtime")
    scenes = args.scenes or (["short"] if args.quick else list(SCENES))
    scale = QUICK_SCALE if args.quick else 1.0
    size_f, size_g = scaled(SIZE_1MP, scale), scaled(SIZE_12MP, scale)
    start = time.perf_counter()
    rows: List[Row] = []
    for name in scenes:
        rows += run_scene(name, args.quick, args.repeats)
        log, exposure = scene_log(name), SCENES[name]["exposure"]
        rows_f, seed_s = anchors_1mp(name, log, exposure, size_f, args.repeats, args.quick, ROOT / "results" / "cache")
        rows += rows_f
        if not args.no_12mp:
            rows += timed_12mp(name, log, exposure, size_g, seed_s, size_f, args.seed_limit, args.quick)
    panels = [g for g in groups(size_f, size_g) if any(r.part in g[0] for r in rows)]
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with out.with_suffix(".csv").open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=COLUMNS)
        writer.writeheader()
        writer.writerows({k: ("" if v is None else v) for k, v in dataclasses.asdict(r).items()} for r in rows)
    plot(rows, out.with_suffix(".png"), panels)
    write_results(out.with_suffix(".md"), report(rows, args, time.perf_counter() - start, panels), echo=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
