"""Timing of the main stages against the FFT floor, with peak memory: what ``torchdeblur bench`` prints.

Every time is the median of ``repeats`` runs after one warm-up, beside the *floor* measured in
the same run: one ``torch.fft.rfft2`` + ``irfft2`` of the whole image, what a single spatially
invariant FFT blur costs at least. Peak memory is the largest resident set (CPU; sampled every
2 ms) or allocated device memory (CUDA) above what the process held before the stage.

Scenes (:data:`SCENES`):

- ``"global"``: the iPhone 13 wide camera at ``size``, 0.1 s of the synthetic hand shake
  (``hand_shake(seed=0)``, 0.4-0.5 s), global shutter, a 3 x 4 field (k = 65 at 12 MP).
- ``"rolling"``: the same camera with a 25 ms rolling-shutter readout and 0.02 s of fast shake
  (RMS 3 rad/s about x and y, 1 about z), a 24 x 32 field (k = 279 at 1200 x 1600).
- ``"quick"``: the CI-sized scene of ``torchdeblur bench --quick`` (:data:`QUICK`): 96 x 128,
  50 ms of shake at RMS 1 rad/s about x and y, 0.3 about z, a 2 x 2 field (k = 15), Wiener and
  the main job only; 3.4 s on 2 cores the first time on a machine (0.7 s of it the plan measuring its speeds,
  :func:`~torchdeblur.cost.speeds`), 2.8 s once they are cached (2026-12-23).

The image is scikit-image's astronaut resized to ``size`` (RGB); the deconvolvers and the main
job restore it from its blur by the scene's field (the forward model,
:func:`~torchdeblur.blur.spatially_variant_blur`, no noise), and each of their stages reports
the PSNR of its result (clipped to [0, 1]) against the sharp image over the interior (``k`` px
from every border), beside the blurred input's: the error of ``scripts/error_vs_runtime.py``
at CI size.
"""

from __future__ import annotations

import os
import threading
import time
from dataclasses import asdict, dataclass
from typing import Callable, Dict, List, Optional, Sequence, Tuple

import torch

from ..forward.blur import spatially_variant_blur, spatially_variant_blur_adjoint
from ..motion.camera import Camera
from ..data.degradation import hand_shake
from ..errors import InputValueError
from ..pipeline.restoration import deblur, restore as restore_fn
from ..psf.paths import psf_field

__all__ = ["QUICK", "SCENES", "Stage", "bench", "format_table", "parse_method", "peak_memory", "scene_inputs"]

SCENES: Dict[str, dict] = {
    "global": dict(rms=(0.08, 0.08, 0.03), exposure=(0.4, 0.5), readout_time=0.0, grid=(3, 4)),
    "rolling": dict(rms=(3.0, 3.0, 1.0), exposure=(0.4, 0.42), readout_time=0.025, grid=(24, 32)),
    "quick": dict(rms=(1.0, 1.0, 0.3), exposure=(0.4, 0.45), readout_time=0.0, grid=(2, 2)),
}
"""Bench scenes: hand-shake RMS rates (rad/s), exposure window (s), readout time (s), field grid."""

QUICK: Dict[str, object] = dict(size=(96, 128), scene="quick", repeats=3, methods=("wiener",))
"""The arguments of :func:`bench` that ``torchdeblur bench --quick`` uses."""


@dataclass
class Stage:
    """One row of the bench: ``seconds`` (median), ``floor_ratio`` (seconds / floor), ``peak_mb``,
    and for a restoring stage the interior ``psnr`` (dB) of its result against the sharp image."""

    name: str
    seconds: float
    floor_ratio: float
    peak_mb: float
    note: str = ""
    psnr: Optional[float] = None


def _rss_bytes() -> int:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


def peak_memory(fn: Callable[[], object], device: torch.device) -> Tuple[object, float]:
    """Run ``fn()`` and return its result and the peak memory it added, MiB.

    CUDA: ``torch.cuda.max_memory_allocated`` above the allocation before. CPU (Linux): the
    resident set sampled every 2 ms by a thread, above the resident set before; elsewhere 0.
    """
    if device.type == "cuda":
        torch.cuda.synchronize(device)
        base = torch.cuda.memory_allocated(device)
        torch.cuda.reset_peak_memory_stats(device)
        out = fn()
        torch.cuda.synchronize(device)
        return out, (torch.cuda.max_memory_allocated(device) - base) / 2**20
    if not os.path.exists("/proc/self/statm"):
        return fn(), 0.0
    base = _rss_bytes()
    peak = [base]
    done = threading.Event()

    def sample():
        while not done.is_set():
            peak[0] = max(peak[0], _rss_bytes())
            done.wait(0.002)

    thread = threading.Thread(target=sample, daemon=True)
    thread.start()
    try:
        out = fn()
    finally:
        done.set()
        thread.join()
    peak[0] = max(peak[0], _rss_bytes())
    return out, (peak[0] - base) / 2**20


def _median_time(fn: Callable[[], object], repeats: int, device: torch.device) -> Tuple[float, float]:
    """``(median seconds, peak MiB)`` of ``fn``: one run for its peak memory (and, for
    ``repeats=1``, its time), then ``repeats`` timed runs (the median)."""
    sync = (lambda: torch.cuda.synchronize(device)) if device.type == "cuda" else (lambda: None)
    t0 = time.perf_counter()
    _, peak = peak_memory(fn, device)
    if repeats <= 1:
        return time.perf_counter() - t0, peak
    times = []
    for _ in range(repeats):
        sync()
        t0 = time.perf_counter()
        fn()
        sync()
        times.append(time.perf_counter() - t0)
    return sorted(times)[len(times) // 2], peak


def bench(
    size: Tuple[int, int] = (768, 1024),
    *,
    scene: str = "global",
    methods: Sequence[str] = ("wiener", "richardson_lucy"),
    restore: bool = True,
    repeats: int = 3,
    device: str = "cpu",
    progress: Optional[Callable[[str], None]] = None,
) -> Dict[str, object]:
    """Time the stages of one scene: floor, PSF field, blur and adjoint, deconvolvers, the main job.

    Args:
        size: ``(H, W)`` of the RGB image.
        scene: a name of :data:`SCENES`.
        methods: deconvolvers of :data:`torchdeblur.deconv.METHODS`, each run once on the
            scene's field, as ``name`` (its defaults) or ``name:key=value,...`` (numbers and
            words, e.g. ``hyper_laplacian:solver=regions,cg_iterations=4``).
        restore: also time :func:`torchdeblur.restore` with the default pipeline and the
            plan's own grid (one timed run).
        repeats: runs of each fast stage (median).
        device: torch device.
        progress: called with each stage's name before it runs.

    Returns:
        ``{"size", "scene", "grid", "kernel_size", "threads", "device", "input_psnr", "stages": [Stage as dict]}``.
    """
    from .metrics import psnr

    spec = SCENES[scene]
    dev = torch.device(device)
    h, w = size
    cam, log, field, image, blurred = scene_inputs(size, scene, device)
    crop = min(field.kernel_size, (min(h, w) - 1) // 2)

    def error(restored: torch.Tensor) -> float:
        return float(psnr(restored.clamp(0, 1), image, crop=crop)[0])

    stages: List[Stage] = []

    def run(name: str, fn: Callable[[], object], n: int = repeats, note: str = "") -> None:
        if progress is not None:
            progress(name)
        result = {}
        seconds, peak = _median_time(lambda: result.setdefault("out", fn()), n, dev)
        floor = stages[0].seconds if stages else seconds
        out = result["out"]
        score = error(out) if name.startswith("deblur") else None
        stages.append(Stage(name, seconds, seconds / floor, peak, note, score))

    run("FFT floor (rfft2 + irfft2)", lambda: torch.fft.irfft2(torch.fft.rfft2(image), s=(h, w)))
    run(f"psf_field {field.grid[0]}x{field.grid[1]}", lambda: psf_field(log, cam, spec["exposure"], grid=spec["grid"], device=dev))
    run("spatially_variant_blur", lambda: spatially_variant_blur(image, field))
    run("spatially_variant_blur_adjoint", lambda: spatially_variant_blur_adjoint(image, field))
    for method in methods:
        name, options = parse_method(method)
        run(f"deblur {method}", lambda m=name, o=options: deblur(blurred, field, m, options=o), n=1)
    if restore:
        result = {}

        def main_job():
            result["r"] = restore_fn(blurred, log, cam, spec["exposure"])
            return result["r"].image

        run("restore (default pipeline)", main_job, n=1)
        r = result["r"]
        grid = "none" if r.field is None else f"{r.field.grid[0]}x{r.field.grid[1]}, k = {r.field.kernel_size}"
        stages[-1].note = f"plan grid {grid}; " + ", ".join(f"{k} {v:.1f} s" for k, v in r.seconds.items())
        stages[-1].psnr = error(r.image)
    return {
        "size": [h, w],
        "scene": scene,
        "grid": list(field.grid),
        "kernel_size": field.kernel_size,
        "threads": torch.get_num_threads(),
        "device": str(dev) if dev.type != "cuda" else torch.cuda.get_device_name(dev),
        "input_psnr": error(blurred),
        "stages": [asdict(s) for s in stages],
    }


def scene_inputs(size: Tuple[int, int], scene: str = "global", device: str = "cpu"):
    """The inputs :func:`bench` times: ``(camera, log, field, image, blurred)`` for a scene of
    :data:`SCENES` at ``size = (H, W)``: the iPhone 13 wide camera, 1 s of synthetic hand shake
    (seed 0), the scene's field, scikit-image's astronaut ``(1, 3, H, W)`` and its blur by the field."""
    spec = SCENES[scene]
    h, w = size
    cam = Camera.from_profile("iphone13-wide", image_size=(h, w), readout_time=spec["readout_time"])
    log = hand_shake(duration=1.0, seed=0, rms=spec["rms"])
    field = psf_field(log, cam, spec["exposure"], grid=spec["grid"], device=torch.device(device))
    image = _astronaut(h, w).to(device)
    return cam, log, field, image, spatially_variant_blur(image, field)


def _astronaut(h: int, w: int) -> torch.Tensor:
    """scikit-image's astronaut, ``(1, 3, h, w)`` float32 in [0, 1] (antialiased bilinear resize)."""
    from skimage import data

    img = torch.from_numpy(data.astronaut()).permute(2, 0, 1)[None].float() / 255.0
    return torch.nn.functional.interpolate(img, size=(h, w), mode="bilinear", antialias=True, align_corners=False).clamp(0, 1)


def parse_method(text: str) -> Tuple[str, Dict[str, object]]:
    """``"name:key=value,..."`` -> ``(name, options)``; values become int, float, bool or str.

    Example:
        >>> parse_method("hyper_laplacian:solver=regions,cg_iterations=4")
        ('hyper_laplacian', {'solver': 'regions', 'cg_iterations': 4})
    """
    name, _, rest = text.partition(":")
    options: Dict[str, object] = {}
    for item in filter(None, rest.split(",")):
        key, _, value = item.partition("=")
        if not _:
            raise InputValueError(f"method option {item!r} of {text!r} must be key=value")
        for cast in (int, float):
            try:
                options[key] = cast(value)
                break
            except ValueError:
                continue
        else:
            options[key] = {"true": True, "false": False}.get(value.lower(), value)
    return name, options


def format_table(report: Dict[str, object]) -> str:
    """The report as the lines ``torchdeblur bench`` prints."""
    h, w = report["size"]
    gh, gw = report["grid"]
    lines = [f"bench at {h}x{w} RGB, scene {report['scene']}, {gh}x{gw} grid, k = {report['kernel_size']}, "
             f"{report['threads']} threads, {report['device']}; blurred input PSNR {report['input_psnr']:.2f} dB"]
    for s in report["stages"]:
        note = f"  {s['note']}" if s["note"] else ""
        score = f"  PSNR {s['psnr']:6.2f} dB" if s.get("psnr") is not None else ""
        lines.append(f"  {s['name']:<40} {s['seconds'] * 1e3:10.1f} ms  ({s['floor_ratio']:6.1f} x floor)  "
                     f"peak {s['peak_mb']:8.0f} MiB{score}{note}")
    return "\n".join(lines)
