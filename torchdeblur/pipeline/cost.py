"""What a deconvolution will cost before it runs: seconds and memory.

The plan (:func:`~torchdeblur.plan.make_plan`) weighs each candidate representation of a field
(its grid, and for the hyper-Laplacian its solver) by :func:`deconvolution_cost` and keeps the
most accurate one within a budget. The model counts what a method does, from the exact tile
geometry of :class:`~torchdeblur.engine.FieldOperator` and
:func:`~torchdeblur.engine.deconvolve_regions` (the windows and the kernels' predicted
support, one-sided where the paths are): operator applications or per-region FFT pairs, in
pixels of tile transform, gradient shrinkages and element-wise passes, in elements, and the
full-size arrays that a process returning its freed memory gets fresh from the system. It turns
them into seconds with this machine's speed for each, measured once per machine and kept in a
cache file (:func:`speeds`), so that the same inputs get the same plan in every process, the
``torchdeblur`` command's included. Richardson-Lucy's multiscale start is counted level by
level. Memory counts the full-size arrays a solver holds, the cached kernel spectra and one
chunk of tiles. These are estimates (calibrated by :data:`OVERHEAD` and :data:`OPERATOR_SPEED`,
within a factor of about 1.5-2 where measured); their use is to tell a 5-second choice from a
5-minute one before either runs.
"""

from __future__ import annotations

import functools
import json
import math
import os
import platform
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Dict, Optional, Tuple

import torch

from ..allocator import freed_memory_kept
from ..deconv import METHODS
from ..deconv.boundary import UNPADDED
from ..deconv.wiener_regions import BLOCK_BORDERS, context_margin
from ..deconv.half_quadratic import MASK_REFRESHES, beta_schedule
from ..deconv.hyper_laplacian import LONG_PSF, SCHEDULES
from ..deconv.richardson_lucy import COARSE_ACCELERATE, multiscale_schedule
from ..deconv.shrinkage import _shrink
from ..forward.engine import CHUNK_BYTES, FieldOperator
from ..forward.regions import REGION_WORK, filter_margin, filter_work, region_length, region_margin, region_work
from ..forward.tiles import choose_tiling, spectra_size, transform_work
from ..errors import InputValueError
from ..photo.io import _atomic_write

__all__ = ["Cost", "available_memory", "deconvolution_cost", "operator_area", "region_area", "speeds", "speeds_cache"]

OPERATOR_SPEED = {"blocks": 0.8, "windows": 1.0}
"""Measured time of the field operator over :func:`~torchdeblur.engine.transform_work` at the speed
:func:`speeds` measures, by tiling (issue 32: the plan counted Richardson-Lucy's operator 3-6 times
too long on long blur, most of it for the kernels' ``2 radius + 1`` box where their support is a
streak, which :func:`operator_area` now takes from the paths). A forward and an adjoint application,
RGB, 1 thread, the long-blur study's kernels (20-220 px of support): at 270 x 480 to 1080 x 1920,
grids 1 x 1 to 24 x 32, blocks took 0.46-1.48 of the work (median 0.8; the most blocks the least),
windows 0.68-1.35 (median 1.0); at 12 MP blocks 0.93-2.25 (the 1 x 1 field's transforms are
full-size arrays, fresh memory each: :data:`FRESH_ARRAY_BYTES`). Measured while other work loaded
the 2 cores (load 3-5): :func:`speeds` itself read 1.6e-8 to 5e-8 s per pixel within minutes, and
the ratios moved with it; Richardson-Lucy's whole estimate, multiscale levels included, came within
0.7-2x of the measured time (``scripts/results/long_blur_study.md``)."""

OVERHEAD = {"operator": 1.0, "regions": 1.5, "blocks": 1.3}
"""Measured time over modelled time of the solver families (the element-wise work the model
does not count: forward differences, divisions by transfer functions, the Liu-Jia extension's
sine transforms and each tile's transfer functions), 2 CPU threads, nothing else running:
``deblur_field`` on :func:`torchdeblur.bench`'s astronaut blurred by its "global" scene's field,
against :func:`deconvolution_cost` divided by this factor:

- per region, 768 x 1024 RGB, 3 x 4 field: hyper-Laplacian 0.70 (k = 19) and 0.91 (k = 63),
  Wiener 1.11 and 1.26; 12 MP RGB: hyper-Laplacian on one region 1.58 (k = 49), Wiener on
  3 x 4 regions 1.41 (k = 65). 1.5 is the 12 MP value, high for small images, where the
  seconds are few. Measured while edge tiles were cut to their own support (since reverted):
  one region is the same either way; the 12 MP Wiener's stretched tiles are 1.4x the area
  and took 8.4 s against 4.6 s, about 1.8. Since the hyper-Laplacian's loop reuses its arrays
  it measures 0.77-1.09 at 12 MP (1 x 1 to 12 x 16 fields, one process whose :func:`speeds`
  read 1.49e-8 s a pixel) and 0.43-0.84 at 768 x 1024; it keeps 1.5 because the calibration
  moves more than the 12 MP solves do: from 1.5e-8 to 2.4e-8 between processes, and 2x faster
  in a process that reuses freed memory, where the 12 MP solve gains 1.37x. With 1.0 the
  12 MP default restore took 3 x 4 for 33.1 s, and with reused memory 12 x 16 for 48.5 s,
  against its 30 s budget (``scripts/bench_allocator.py``).
- operator, 768 x 1024 RGB, 3 x 4 field of 63 px kernels: Richardson-Lucy 0.47, hyper-Laplacian
  0.52; not measured at 12 MP, where the per-region ratio is 1.7-2x its 1 MP value: 1.0.
  Measured with window tiles, before the operator's blocks; the work is now counted in the
  tiling the operator chooses.
- blocks (the Wiener filter on :func:`~torchdeblur.engine.filter_regions`), random kernels:
  12 MP, 3 x 4 cells, k = 65: 0.93; 768 x 1024, 3 x 4, k = 55: 1.27; 6 x 8, k = 19: 1.61;
  1200 x 1600, 6 x 8, k = 101: 1.41: 1.3."""

RL_PASSES, RL_TV_PASSES = 3, 6
"""Richardson-Lucy's element-wise work per iteration beside its two operator applications, in
units of the measured shrinkage speed: the ratio, the bound of the clipped pixels, the update (and
its setup once); the total-variation term's curvature on top (its loop works in place since issue
32: four full-size arrays an iteration for the curvature where it made twelve)."""

RL_FRESH, RL_TV_FRESH = 1, 4
"""Full-size arrays Richardson-Lucy makes per iteration beside its operator's (the clipped ratio's
bound; the curvature's four): counted at :func:`speeds`' fresh-memory speed where they exceed
:data:`FRESH_ARRAY_BYTES` (a 12 MP photo). The operator's own are in its measured speed
(:data:`OPERATOR_SPEED`)."""

RL_ARRAYS = 10
"""Full-size domain arrays Richardson-Lucy holds at its peak (the photo, the estimate, ``A^T 1`` and
its half, the ratio, the step, the operator's canvas, the curvature's four)."""

RL_DAMPING_PASSES, RL_DAMPING_FRESH = 2, 1
"""What the damped total-variation step (``tv_damping``) adds per iteration: the mean with the last
curvature and its copy (passes, as :data:`RL_PASSES`), the copy (fresh arrays, as :data:`RL_FRESH`),
and that copy held (one more of :data:`RL_ARRAYS`)."""

RL_ACCELERATE_PASSES, RL_ACCELERATE_FRESH = 14, 3
"""What an extrapolated iteration (``accelerate``, and each coarse level of the multiscale start where
:data:`~torchdeblur.deconv.richardson_lucy.COARSE_ACCELERATE`) adds, counted in its code: the
extrapolation's sign mask, its two sums, the step and its bound (13 passes; two arrays and a mask),
the change it keeps (1 and 1), and the damped curvature where the total-variation term is on
(:data:`RL_DAMPING_PASSES`, :data:`RL_DAMPING_FRESH`); the last estimate and change held (two more
of :data:`RL_ARRAYS`)."""

_SPEEDS: Dict[str, Tuple[float, float, float]] = {}

CACHE_ENV = "TORCHDEBLUR_CACHE_DIR"
"""The environment variable naming the folder of :func:`speeds`' cache file; empty: no file."""


def speeds_cache() -> Optional[Path]:
    """The file in which :func:`speeds` keeps its measurements between processes, or ``None``.

    ``$TORCHDEBLUR_CACHE_DIR/speeds.json`` where that variable is set (set it empty for no
    file), else ``$XDG_CACHE_HOME/torchdeblur/speeds.json``, else ``~/.cache/torchdeblur/speeds.json``.
    """
    folder = os.environ.get(CACHE_ENV)
    if folder is None:
        folder = os.path.join(os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache"), "torchdeblur")
    return Path(folder) / "speeds.json" if folder else None


@functools.lru_cache(maxsize=None)
def _processor() -> str:
    """The CPU's model name (Linux), else what :mod:`platform` knows of it."""
    try:
        with open("/proc/cpuinfo") as f:
            names = [line.split(":", 1)[1].strip() for line in f if line.startswith("model name")]
    except OSError:
        names = []
    return names[0] if names else platform.processor() or platform.machine()


def _machine_key(dev: torch.device) -> str:
    """What a measured speed holds for: this library and torch, the host and its processor, the
    torch threads and the device. Not the allocator mode (:mod:`~torchdeblur.allocator`): the
    speeds are always those of a process that returns its freed memory (:func:`speeds`), so that
    the ``torchdeblur`` command, which keeps it, plans a photo as ``td.restore`` does (issue 32:
    with the mode in the key a 1080p photo got 6 x 8 from the command and 3 x 4 from Python)."""
    from .. import __version__  # the package's __init__ imports this module

    unit = torch.cuda.get_device_name(dev) if dev.type == "cuda" else _processor()
    return (f"torchdeblur {__version__}, torch {torch.__version__}, {platform.node()}, {unit}, {os.cpu_count()} cpus, "
            f"{torch.get_num_threads()} threads, {dev}, speeds v{SPEEDS_VERSION}")


SPEEDS_VERSION = 2
"""The layout of a kept measurement (2: three speeds, each the fastest of 5, the allocator mode out of the key)."""


def _read_cache(path: Optional[Path]) -> Dict[str, list]:
    """The cache file's entries; empty where there is none or it cannot be read."""
    if path is None:
        return {}
    try:
        entries = json.loads(path.read_text())
    except (OSError, ValueError):
        return {}
    return entries if isinstance(entries, dict) else {}


def _write_cache(path: Optional[Path], key: str, value: Tuple[float, float]) -> None:
    """Add one entry to the cache file, atomically (:func:`~torchdeblur.io._atomic_write`);
    where the folder cannot be written the speeds stay in this process only."""
    if path is None:
        return
    entries = _read_cache(path)
    entries[key] = list(value)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        _atomic_write(path, json.dumps(entries, indent=1, sort_keys=True).encode())
    except OSError:
        pass


def speeds(device: str = "cpu", *, refresh: bool = False) -> Tuple[float, float, float]:
    """``(seconds per pixel of tile transform, seconds per shrunk element, seconds per byte of fresh
    memory)`` on this machine.

    Measured once per machine (about 1 s): the fastest of 5 forward applications of a
    :class:`~torchdeblur.engine.FieldOperator` (a 2 x 2 field of 31 px kernels on a
    ``(1, 3, 1024, 1024)`` image, tiled by windows: FFTs, cutting and overlap-adding together)
    divided by its :func:`~torchdeblur.engine.transform_work` (the unit in which both the
    operator's blocks or tiles and the per-region tiles are counted), the hyper-Laplacian's
    shrinkage of ``2^22`` gradients, and the time a new 64 MiB array takes to be written over
    the time an old one does, per byte (the memory the system maps in for every array above
    :data:`FRESH_ARRAY_BYTES` a process that returns its freed memory makes: at 12 MP every
    full-size array). The measurement is kept in the process and in the cache file
    (:func:`speeds_cache`) under a key naming the library, torch, host, processor, threads and
    device, and read back from there by later processes: two measurements in fresh processes
    differ by up to 1.6x on a busy machine, which is enough to move the plan's pick between
    grids (and the result by 3 dB) at a time budget.

    The speeds are always those of a process that returns its freed memory (the library's
    default): a process that keeps it (:func:`~torchdeblur.allocator.reuse_freed_memory`, as the
    ``torchdeblur`` command does) measures them in a fresh child process, so that both plan a
    photo alike (it then runs faster than planned).

    Args:
        device: where the deconvolution runs.
        refresh: measure again, and replace what the process and the file kept.
    """
    dev = torch.device(device)
    key = _machine_key(dev)
    if refresh:
        _SPEEDS.pop(key, None)
    elif key not in _SPEEDS:
        kept = _read_cache(speeds_cache()).get(key)
        if isinstance(kept, list) and len(kept) == 3 and all(isinstance(v, float) and v >= 0 for v in kept) \
                and kept[0] > 0 and kept[1] > 0:
            _SPEEDS[key] = (kept[0], kept[1], kept[2])
    if key not in _SPEEDS:
        _SPEEDS[key] = _measure_returning(dev)
        _write_cache(speeds_cache(), key, _SPEEDS[key])
    return _SPEEDS[key]


def _measure_returning(dev: torch.device) -> Tuple[float, float, float]:
    """:func:`_measure` in a process that returns its freed memory: this one, or where this one keeps
    it, a fresh child with the same torch threads (where the child cannot run: this one)."""
    if not freed_memory_kept():
        return _measure(dev)
    package = str(Path(__file__).resolve().parents[2])
    code = ("import json, sys, torch; torch.set_num_threads(int(sys.argv[1])); "
            "from torchdeblur.pipeline.cost import _measure; print(json.dumps(_measure(torch.device(sys.argv[2]))))")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in (package, os.environ.get("PYTHONPATH")) if p))
    try:
        out = subprocess.run([sys.executable, "-c", code, str(torch.get_num_threads()), str(dev)], capture_output=True,
                             text=True, check=True, env=env, timeout=300)
        values = json.loads(out.stdout.strip().splitlines()[-1])
        return float(values[0]), float(values[1]), float(values[2])
    except (OSError, subprocess.SubprocessError, ValueError, IndexError):
        return _measure(dev)


def _measure(dev: torch.device) -> Tuple[float, float, float]:
    """The three measurements of :func:`speeds`, in this process."""
    g = torch.Generator().manual_seed(0)
    kern = torch.rand(1, 2, 2, 31, 31, generator=g).to(dev)
    op = FieldOperator(kern / kern.sum((-2, -1), keepdim=True), (1024, 1024), device=dev, tiling="windows")
    x = torch.rand(1, 3, *op.domain, generator=g).to(dev)
    v = torch.randn(2**22, generator=g).to(dev) * 0.05
    fresh_elements = 2**24  # 64 MiB of float32: above glibc's largest mmap threshold
    old = torch.empty(fresh_elements, device=dev)

    def fastest(fn) -> float:
        # the fastest of 5, not the median: on a machine whose other cores are busy, a thread pool
        # waits for them, and small passes read 40 times slower at 2 threads (measured) where a
        # full-size solve is not
        fn()
        times = []
        for _ in range(5):
            if dev.type == "cuda":
                torch.cuda.synchronize(dev)
            t0 = time.perf_counter()
            fn()
            if dev.type == "cuda":
                torch.cuda.synchronize(dev)
            times.append(time.perf_counter() - t0)
        return min(times)

    area = transform_work(op.rows, op.cols, "windows")
    per_op = fastest(lambda: op.forward(x)) / (area * 3)
    per_shrink = fastest(lambda: _shrink(v, 8.0, 2.0 / 3.0)) / v.numel()
    fresh = fastest(lambda: torch.empty(fresh_elements, device=dev).fill_(1.0)) - fastest(lambda: old.fill_(1.0))
    return per_op, per_shrink, max(fresh, 0.0) / (4 * fresh_elements) if dev.type == "cpu" else 0.0


FRESH_ARRAY_BYTES = 32 * 2**20
"""Arrays above this size come to a process that returns its freed memory fresh from the system,
page by page, every time (glibc's mmap threshold rises with the arrays freed, to 32 MiB at most):
a 1080p RGB float32 array (25 MB) is reused, a 12 MP one (146 MB) never. Counted by
:func:`deconvolution_cost` at the speed :func:`speeds` measures (a process that keeps its freed
memory does not pay it, :mod:`~torchdeblur.allocator`)."""


def available_memory() -> int:
    """Bytes of memory available to the process now (Linux ``MemAvailable``; 8 GiB where unknown)."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return 8 * 2**30


def operator_area(image_size: Tuple[int, int], grid: Tuple[int, int], radius: int, *, window: str = "hat",
                  overlap: float = 1.0, margins: Optional[Tuple[int, int, int, int]] = None,
                  tiling: str = "auto") -> Tuple[float, int]:
    """One application of the field operator: its transform work over ``H W`` (in the tiling
    :class:`~torchdeblur.engine.FieldOperator` chooses, :func:`~torchdeblur.engine.transform_work`),
    and the number of complex values of its cached kernel spectra.

    Args:
        image_size: ``(H, W)``.
        grid: ``(gh, gw)``.
        radius: how far the kernels reach from their centre, px: their support is taken as the
            full ``2 radius + 1`` box where ``margins`` is not given (an upper bound).
        margins: ``(top, bottom, left, right)``: how far they reach upwards, downwards, left and
            right, as :attr:`~torchdeblur.engine.FieldOperator.margins` (the plan predicts them from
            the paths, :func:`~torchdeblur.plan.support_margins`; a streak reaches one way only).
        tiling: one of :data:`~torchdeblur.engine.TILINGS`.

    Example:
        >>> area, _ = operator_area((768, 1024), (1, 1), 0)   # one tile: one FFT pair, and its few operations
        >>> round(area, 2)
        1.0
    """
    _, area, spectra = _operator_geometry(image_size, grid, radius, window, overlap, margins, tiling)
    return area, spectra


def _operator_geometry(image_size, grid, radius, window, overlap, margins, tiling) -> Tuple[str, float, int]:
    """``(tiling chosen, transform work over H W, spectra values)`` of the operator (:func:`operator_area`)."""
    margins = (int(radius),) * 4 if margins is None else tuple(int(m) for m in margins)
    return _geometry(tuple(int(n) for n in image_size), tuple(int(n) for n in grid), window, float(overlap), margins, tiling)


@functools.lru_cache(maxsize=512)
def _geometry(image_size, grid, window, overlap, margins, tiling) -> Tuple[str, float, int]:
    """:func:`_operator_geometry` of hashable arguments, once each: a plan costs every grid for every
    variant of the method, and the tilings' search is the same for each (1.1 of 1.25 s at 12 MP)."""
    h, w = image_size
    extent = (margins[0] + margins[1] + 1, margins[2] + margins[3] + 1)
    name, rows, cols = choose_tiling(image_size, grid, margins, extent, window, overlap, tiling)
    return name, transform_work(rows, cols, name) / (h * w), spectra_size(rows, cols, name)


def region_area(image_size: Tuple[int, int], grid: Tuple[int, int], margin: int, pad: int, *, window: str = "hat",
                overlap: float = 1.0) -> Tuple[float, int]:
    """The tiles of :func:`~torchdeblur.engine.deconvolve_regions`: their transform area over ``H W``
    (each tile of its window's support plus ``margin``, extended by ``pad`` for the solver's
    border), and the pixels of one tile."""
    h, w = image_size
    th, tw = (region_length(size, cells, margin, window, overlap) for size, cells in ((h, grid[0]), (w, grid[1])))
    return region_work(image_size, grid, margin, pad, window=window, overlap=overlap) / (h * w), th * tw


@dataclass(frozen=True)
class Cost:
    """Estimated cost of one deconvolution: ``seconds``, peak ``bytes`` and how it was counted."""

    seconds: float
    bytes: int
    detail: str


def deconvolution_cost(
    method: str,
    options: Optional[dict],
    image_size: Tuple[int, int],
    grid: Tuple[int, int],
    radius: int,
    *,
    images: int = 1,
    channels: int = 3,
    device: str = "cpu",
    margins: Optional[Tuple[int, int, int, int]] = None,
) -> Cost:
    """Estimate the seconds and memory of ``deblur_field(image, field, method, **options)``.

    Args:
        method: a name of :data:`torchdeblur.deconv.METHODS`.
        options: the method's options (its defaults where absent).
        image_size: ``(H, W)``.
        grid: ``(gh, gw)`` of the field.
        radius: the kernels' predicted reach from their centre, pixels (``k // 2``: the per-region
            solvers' tiles are cut for the whole ``k x k`` kernel).
        images, channels: the batch.
        device: where it runs (sets the measured FFT speed).
        margins: ``(top, bottom, left, right)``: the kernels' predicted support (the field
            operator's domain and tiles, :func:`operator_area`); ``None``: the ``2 radius + 1`` box.
            Richardson-Lucy's multiscale start (``levels``) is counted level by level, its number
            of levels from this support as the method takes it
            (:func:`~torchdeblur.deconv.richardson_lucy.auto_levels`).

    Returns:
        :class:`Cost`.

    Raises:
        InputValueError: unknown ``method``.
    """
    if method not in METHODS:
        raise InputValueError(f"`method` must be one of {sorted(METHODS)}, got {method!r}")
    opts = dict(options or {})
    h, w = image_size
    pixels = images * channels * h * w
    per_op, per_shrink, per_fresh = speeds(device)
    image_bytes = pixels * 4
    window, overlap = opts.get("window", "hat"), opts.get("overlap", 1.0)
    margins = (radius,) * 4 if margins is None else tuple(int(m) for m in margins)
    domain = (h + margins[0] + margins[1]) * (w + margins[2] + margins[3]) / (h * w)
    tiling, op_area, spectra = _operator_geometry(image_size, grid, radius, window, overlap, margins, "auto")
    op_area *= OPERATOR_SPEED[tiling]
    op_bytes = spectra * 8 + CHUNK_BYTES  # cached complex64 spectra and one chunk in flight

    def fresh(arrays: float, elements: float) -> float:
        """Seconds of fresh memory for ``arrays`` full-size arrays of ``elements`` float32 each."""
        return arrays * elements * 4 * per_fresh if elements * 4 > FRESH_ARRAY_BYTES else 0.0

    def regions(margin: int, pad: int, pairs: int, shrinks: int, what: str) -> Cost:
        area, tile = region_area(image_size, grid, margin, pad, window=window, overlap=overlap)
        chunk = max(CHUNK_BYTES, images * channels * tile * 4 * REGION_WORK)
        seconds = OVERHEAD["regions"] * (pairs * per_op + shrinks * per_shrink) * area * pixels
        return Cost(seconds, 2 * image_bytes + chunk, f"{what}: {pairs} FFT pairs over region tiles of {area:.2f}x the image")

    def operator(applications: int, shrinks: int, arrays: int, what: str) -> Cost:
        seconds = OVERHEAD["operator"] * (applications * op_area * per_op + shrinks * domain * per_shrink) * pixels
        return Cost(seconds, arrays * int(image_bytes * domain) + op_bytes,
                    f"{what}: {applications} operator applications over tiles of {op_area:.2f}x the image")

    if method == "hyper_laplacian":
        solver = opts.get("solver", "auto")
        if solver == "auto":
            solver = "operator" if 2 * radius + 1 >= LONG_PSF else "regions"
        start, stop = SCHEDULES[solver]
        levels = opts.get("num_iter") or len(beta_schedule(opts.get("beta_start") or start, opts.get("beta_max") or stop))
        steps = levels * opts.get("inner_iterations", 1)
        if solver == "operator":
            cg = opts.get("cg_iterations", 8)
            # per x-step: the residual and cg products (2 applications each), cg whole-domain preconditioner solves
            return operator(steps * (2 + 2 * cg) + steps * cg, 2 * steps, 14,
                            f"hyper-Laplacian, operator, {levels} levels x {cg} CG")
        masked = opts.get("border", "masked") == "masked"
        margin = opts.get("margin") if opts.get("margin") is not None else region_margin(radius)
        # clipped pixels (a saturation mask) re-solve each x-step MASK_REFRESHES times: counted
        # whenever the option asks for a mask, an upper bound for a photo without clipped pixels
        refresh = MASK_REFRESHES if opts.get("saturation", "off") not in ("off", None) else 1
        return regions(margin, 2 * radius, steps * (2 if masked or refresh > 1 else 1) * refresh, 2 * steps,
                       f"hyper-Laplacian, regions, {levels} levels" + (f", {refresh} mask refreshes" if refresh > 1 else ""))
    if method == "wiener":
        border = opts.get("border", "liu_jia")
        # clipped pixels would make it the masked solve: not known before the run. blocks="auto"
        # (the default) is counted as window tiles: it takes blocks only where they do less work
        if opts.get("blocks") is True and border in BLOCK_BORDERS:
            context = opts.get("margin") if opts.get("margin") is not None else filter_margin(radius)
            pad = max(2 * radius + 1, 8) if border not in UNPADDED else 0
            area = filter_work(image_size, grid, context, pad, window=window, overlap=overlap) / (h * w)
            return Cost(OVERHEAD["blocks"] * area * per_op * pixels, 3 * image_bytes + CHUNK_BYTES,
                        f"Wiener on blocks, {border}: {area:.2f}x the image in FFT pairs")
        pairs = 2 * opts.get("num_iter", 30) if border == "masked" else 1
        margin = opts.get("margin") if opts.get("margin") is not None else context_margin(radius)
        return regions(margin, 2 * radius + 8, pairs, 0, f"Wiener per region, {border}")
    if method == "richardson_lucy":
        return _richardson_lucy(opts, image_size, grid, radius, margins, images * channels, (per_op, per_shrink),
                                fresh, op_bytes)
    if method == "total_variation":
        n, inner = opts.get("num_iter", 8), opts.get("inner_iterations", 10)
        return operator(2 * n * (inner + 1), 0, 8, f"total variation, {n} x {inner} CG")
    n = opts.get("num_iter", 200)
    margin = opts.get("margin") if opts.get("margin") is not None else context_margin(radius)
    return regions(margin, 2 * radius + 8, 2 * n, 0, f"{method}, at most {n} samples")


def _richardson_lucy(opts: dict, image_size, grid, radius: int, margins, batch: int, speed, fresh, op_bytes) -> Cost:
    """Richardson-Lucy's cost (:func:`deconvolution_cost`): every level of its multiscale start (the
    image and the kernels' reach halved, blocks), then the full-resolution iterations."""
    per_op, per_shrink = speed
    h, w = image_size
    window, overlap = opts.get("window", "hat"), opts.get("overlap", 1.0)
    extent = (margins[0] + margins[1] + 1, margins[2] + margins[3] + 1)
    n, coarse = multiscale_schedule(opts.get("levels", 0), opts.get("coarse_iter", "auto"), opts.get("num_iter", 30),
                                    extent)
    tv = bool(opts.get("weight", 0))
    fine_accelerated = bool(opts.get("accelerate", False))

    def damped(accelerated: bool) -> bool:
        """Whether a level's curvature is damped (``tv_damping``, or the accelerated step's own)."""
        return tv and (bool(opts.get("tv_damping", 0)) or accelerated)

    def per_iteration(accelerated: bool) -> Tuple[int, int]:
        """(passes, fresh arrays) of one iteration at a level."""
        d = damped(accelerated)
        return (RL_PASSES + (RL_TV_PASSES if tv else 0) + (RL_DAMPING_PASSES if d else 0)
                + (RL_ACCELERATE_PASSES if accelerated else 0),
                RL_FRESH + (RL_TV_FRESH if tv else 0) + (RL_DAMPING_FRESH if d else 0)
                + (RL_ACCELERATE_FRESH if accelerated else 0))

    levels = [(image_size, margins, "auto", n, fine_accelerated)]
    for iters in reversed(coarse):  # the first coarse level (half size) first
        (lh, lw), m, _, _, _ = levels[-1]
        levels.append(((math.ceil(lh / 2), math.ceil(lw / 2)), tuple(math.ceil(v / 2) for v in m), "blocks", iters,
                       COARSE_ACCELERATE))
    seconds, fine_area = 0.0, None
    for (lh, lw), m, tiling, iters, accelerated in levels:
        name, area, _ = _operator_geometry((lh, lw), grid, radius, window, overlap, m, tiling)
        area *= OPERATOR_SPEED[name]
        fine_area = area if fine_area is None else fine_area
        elements = batch * (lh + m[0] + m[1]) * (lw + m[2] + m[3])
        applications = 2 * iters + 2  # A^T 1 once, and the kernels' spectra about as much
        passes, arrays = per_iteration(accelerated)
        seconds += applications * area * per_op * batch * lh * lw
        seconds += (iters * passes + RL_PASSES) * elements * per_shrink
        seconds += fresh(iters * arrays, elements)
    domain_bytes = 4 * batch * (h + margins[0] + margins[1]) * (w + margins[2] + margins[3])
    held = damped(fine_accelerated) + 2 * fine_accelerated
    schedule = f"{n} iterations" + (f" after {len(coarse)} coarse levels ({', '.join(map(str, coarse))} it.)" if coarse else "")
    return Cost(seconds, (RL_ARRAYS + held) * domain_bytes + op_bytes,
                f"Richardson-Lucy, {schedule}, {per_iteration(fine_accelerated)[0]} full-size passes each: {2 * n + 1} "
                "operator applications "
                f"over tiles of {fine_area:.2f}x the image at full size")
