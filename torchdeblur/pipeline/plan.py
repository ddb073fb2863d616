"""What a scene needs: decide before any work, and say what was left out and why.

Every decision carries its estimated error (pixels of PSF displacement left unmodelled) and
the work it saves. The field's representation (its grid, and the hyper-Laplacian's solver) is
also weighed by its estimated cost (:func:`~torchdeblur.cost.deconvolution_cost`): the most
accurate one within the time and memory budget is kept, and the plan says what it gave up.
DESIGN section 7.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np
import torch

from .._check import as_float64_array, check_positive
from .cost import Cost, available_memory, deconvolution_cost
from ..deconv import DEFAULT_METHOD
from ..deconv.richardson_lucy import auto_levels
from ..errors import BudgetError, InputValueError
from ..psf.field import cell_centres
from ..imu import STANDARD_GRAVITY
from ..motion.motion import Motion, homography_matrices
from ..psf.paths import _sample_times, displacements

DEFAULT_GRIDS: Tuple[Tuple[int, int], ...] = ((1, 1), (2, 2), (3, 4), (6, 8), (12, 16), (24, 32))


@dataclass(frozen=True)
class Decision:
    """One choice of the plan.

    Attributes:
        name: what was decided (``"translation"``, ``"grid"``, ...).
        choice: the value chosen.
        reason: why, in words, with the numbers.
        error_px: estimated PSF displacement error the choice leaves, pixels (0 = exact).
        saved: the work it saves, in words.
    """

    name: str
    choice: object
    reason: str
    error_px: float = 0.0
    saved: str = ""


@dataclass(frozen=True)
class Plan:
    """The decisions for one photo: what to compute and what to leave out.

    Attributes:
        translation: model camera translation (read the accelerometer).
        distance: scene distance to use, metres, or ``None`` (rotation only).
        grid: ``(gh, gw)`` of the PSF field; ``(1, 1)`` = one PSF for the whole image.
        deconvolve: whether the blur is large enough to deconvolve.
        rolling_shutter: whether rows get their own exposure windows.
        gravity: ``"channel"``, ``"estimated"`` or ``"unused"``.
        blur_px: largest displacement of any image point during the exposure, pixels.
        decisions: the list of :class:`Decision` with reasons and error estimates.
        seconds: time spent planning.
        method_options: the deconvolver's options to run with (the caller's, plus the solver
            the budget chose).
        cost: the estimated cost of the chosen deconvolution (``None`` without one).
        motion: the :class:`~torchdeblur.motion.motion.Motion` the plan integrated (the splines
            of the log over the exposure), for :func:`~torchdeblur.psf_field` to reuse.
    """

    translation: bool
    distance: Optional[float]
    grid: Tuple[int, int]
    deconvolve: bool
    rolling_shutter: bool
    gravity: str
    blur_px: float
    decisions: List[Decision] = field(default_factory=list)
    seconds: float = 0.0
    method_options: Dict[str, object] = field(default_factory=dict)
    cost: Optional[Cost] = None
    motion: Optional[Motion] = field(default=None, compare=False, repr=False)

    def __str__(self) -> str:
        lines = [f"plan ({self.seconds * 1e3:.1f} ms): largest blur {self.blur_px:.2f} px"]
        width = max(len(d.name) for d in self.decisions) if self.decisions else 0
        for d in self.decisions:
            extra = f"; est. error {d.error_px:.3g} px" if d.error_px else ""
            saved = f"; saves {d.saved}" if d.saved else ""
            lines.append(f"  {d.name:<{width}}  {d.choice!s:<10} {d.reason}{extra}{saved}")
        return "\n".join(lines)

    def to_dict(self) -> dict:
        """A JSON-friendly summary."""
        return {
            "translation": self.translation,
            "distance": self.distance,
            "grid": list(self.grid),
            "deconvolve": self.deconvolve,
            "rolling_shutter": self.rolling_shutter,
            "gravity": self.gravity,
            "blur_px": self.blur_px,
            "method_options": {k: v for k, v in self.method_options.items() if isinstance(v, (bool, int, float, str))},
            "estimated_seconds": None if self.cost is None else self.cost.seconds,
            "estimated_bytes": None if self.cost is None else self.cost.bytes,
            "decisions": [
                {"name": d.name, "choice": d.choice if isinstance(d.choice, (bool, int, float, str)) else str(d.choice),
                 "reason": d.reason, "error_px": d.error_px, "saved": d.saved}
                for d in self.decisions
            ],
        }


def _probe_points(image_size: Tuple[int, int], n: int = 9) -> torch.Tensor:
    """``(n, n, 2)`` points over the whole image including its corners, ``(u, v)``."""
    h, w = image_size
    u = torch.linspace(0.0, w - 1.0, n, dtype=torch.float64)
    v = torch.linspace(0.0, h - 1.0, n, dtype=torch.float64)
    vv, uu = torch.meshgrid(v, u, indexing="ij")
    return torch.stack([uu, vv], -1)


def _interpolate_cells(cells: torch.Tensor, points: torch.Tensor, image_size: Tuple[int, int]) -> torch.Tensor:
    """Bilinear interpolation of per-cell paths ``(gh, gw, S, 2)`` at ``points`` ``(N, 2)``.

    The hat windows of a partition of unity centred on the cell centres, flat beyond the outer
    centres: the forward model's approximation of the field between cells.
    """
    gh, gw = cells.shape[:2]
    h, w = image_size
    fj = ((points[:, 0] + 0.5) * gw / w - 0.5).clamp(0, gw - 1)
    fi = ((points[:, 1] + 0.5) * gh / h - 0.5).clamp(0, gh - 1)
    j0 = fj.floor().long().clamp(max=max(gw - 2, 0))
    i0 = fi.floor().long().clamp(max=max(gh - 2, 0))
    j1 = (j0 + 1).clamp(max=gw - 1)
    i1 = (i0 + 1).clamp(max=gh - 1)
    a = (fj - j0)[:, None, None]
    b = (fi - i0)[:, None, None]
    return (
        (1 - a) * (1 - b) * cells[i0, j0] + a * (1 - b) * cells[i0, j1] + (1 - a) * b * cells[i1, j0] + a * b * cells[i1, j1]
    )


FIELD_TOLERANCE = 0.25
"""Default ``field_tolerance``, pixels RMS. Measured (``scripts/error_vs_runtime.py``, 0.44 MP,
8-bit noise): at 0.5 the short scene (5.5 px of blur) gets one PSF (0.34 px RMS off) and
36.09 dB in 0.16 s, 1.0 dB behind per-region Wiener on the true 3 x 4 field; at 0.25 it gets
2 x 2 (0.14 px) and 37.20 dB in 0.41 s; the long scene (35 px) moves from 2 x 2 (0.31 px) to
3 x 4 (0.16 px, 31.99 dB in 3.37 s; 1 x 1: 31.18 dB). Large photos are held by the time
budget instead."""


def make_plan(
    log,
    camera,
    exposure: Tuple[float, float],
    distance: Optional[float] = None,
    *,
    translation_threshold: float = 0.1,
    field_tolerance: float = FIELD_TOLERANCE,
    blur_threshold: float = 0.5,
    grids: Sequence[Tuple[int, int]] = DEFAULT_GRIDS,
    samples: int = 64,
    method: str = DEFAULT_METHOD,
    method_options: Optional[dict] = None,
    images: int = 1,
    channels: int = 3,
    time_budget: Optional[float] = None,
    memory_budget: Optional[int] = None,
    device: str = "cpu",
) -> Plan:
    """Decide what a photo needs before any work is done (DESIGN section 7).

    * **translation**: with a scene distance and an accelerometer, the camera translation is
      integrated once and dropped where it moves the image by less than
      ``translation_threshold`` pixels (the accelerometer path is then not used again); without
      a distance or an accelerometer it is never computed.
    * **grid**: the coarsest of ``grids`` whose bilinear interpolation of the cell-centre paths
      (the forward model's blend, flat beyond the outer centres) reproduces the paths of a
      9 x 9 probe of the image (corners included) within ``field_tolerance`` pixels RMS over
      the probe and the exposure (the worst point is reported too: it sits at the image's
      corners, where the outer cells' PSFs are extended); ``(1, 1)`` (one PSF) where the field
      varies less than that.
    * **deconvolve**: skipped where no image point moves by ``blur_threshold`` pixels or more.
    * **rolling shutter** and **gravity**: used only where the inputs have them.
    * **budget**: each grid is costed for ``method`` (:func:`~torchdeblur.cost.deconvolution_cost`,
      with the kernels' support predicted from the paths, :func:`support_margins`); the
      coarsest grid within tolerance is kept if it fits ``time_budget`` and ``memory_budget``,
      else (for the hyper-Laplacian without a fixed ``solver``) the same with the per-region
      solver, else the most accurate grid that fits, *if* its worst path error is within
      :func:`accuracy_limit` (10% of the largest blur), saying what the budget cost in path
      error. Accuracy comes before time: where every grid within the time budget is further off
      than that, the budget is grown (within memory) to the fastest grid that is not, and the
      plan says to how long and what the budget would have cost. Memory is never grown.

    Args:
        log: :class:`~torchdeblur.imu.ImuLog`.
        camera: :class:`~torchdeblur.camera.Camera`.
        exposure: ``(t_start, t_end)`` camera time, seconds.
        distance: scene distance, metres; ``None`` = far.
        translation_threshold, field_tolerance, blur_threshold: pixels (``blur_threshold`` 0:
            always deconvolve).
        grids: candidate ``(gh, gw)``, coarsest first.
        samples: path samples per probe point (the plan's estimates, not the PSF's).
        method, method_options: the deconvolution to cost (its options are passed on in
            :attr:`Plan.method_options`).
        images, channels: the batch to cost.
        time_budget: seconds, or ``None`` for no limit.
        memory_budget: bytes; ``None`` = half the memory available now.
        device: where the deconvolution runs (sets the measured speeds).

    Returns:
        :class:`Plan`.

    Raises:
        ExposureError: the log does not cover the exposure.
        BudgetError: no candidate grid fits the budget (the message names the budget, the
            smallest candidate's estimate and what to change).
    """
    start = time.perf_counter()
    window = as_float64_array(exposure, "exposure", ndim=1)
    if window.shape != (2,) or window[1] < window[0]:
        raise InputValueError(f"`exposure` must be (t_start, t_end) with t_end >= t_start, got {exposure!r}")
    ts, te = float(window[0]), float(window[1])
    for name, value in (("translation_threshold", translation_threshold), ("field_tolerance", field_tolerance)):
        check_positive(value, name)
    check_positive(blur_threshold, "blur_threshold", strict=False)  # 0: always deconvolve (the seed's way)
    if distance is not None:
        distance = check_positive(distance, "distance", finite=False)
        distance = None if math.isinf(distance) else distance
    if not grids:
        raise InputValueError("`grids` must name at least one (gh, gw) candidate")
    decisions: List[Decision] = []
    h, w = camera.image_size
    rolling = camera.readout_time > 0
    probe = _probe_points((h, w))
    offset = camera.time_offset
    max_delay = float(camera.row_delay(h - 1))
    wants_translation = distance is not None and log.accel is not None
    motion = Motion(log, camera, (ts + offset, te + offset + max_delay), translation=wants_translation)
    K = camera.K

    def paths(points: torch.Tensor, translation: bool) -> torch.Tensor:
        """``(..., S, 2)`` paths of ``points`` ``(..., 2)``, each row of points with its own window."""
        flat = points.reshape(-1, 2)
        delays = camera.row_delay(flat[:, 1].numpy())
        out = torch.empty(flat.shape[0], samples, 2, dtype=torch.float64)
        for delay in np.unique(delays):
            t, _ = _sample_times(ts + offset + delay, te + offset + delay, samples)
            traj = motion.trajectory(t, translation=translation)
            hs = torch.from_numpy(homography_matrices(K, traj, distance if translation else None))
            sel = torch.from_numpy(delays == delay)
            out[sel] = displacements(hs, flat[sel])
        return out.reshape(*points.shape[:-1], samples, 2)

    rotation_paths = paths(probe, translation=False)
    use_translation = False
    if distance is None:
        decisions.append(Decision("translation", False, "no scene distance given: far scene, rotation only", saved="the accelerometer is not read"))
    elif log.accel is None:
        decisions.append(Decision("translation", False, "the log has no accelerometer", saved="no translation work"))
    else:
        full = paths(probe, translation=True)
        shift = float((full - rotation_paths).norm(dim=-1).max())
        use_translation = shift >= translation_threshold
        reason = f"translation moves the image by {shift:.3g} px at {distance:g} m (threshold {translation_threshold:g} px)"
        decisions.append(
            Decision("translation", use_translation, reason, error_px=0.0 if use_translation else shift,
                     saved="" if use_translation else "the accelerometer path in every PSF")
        )
    probe_paths = paths(probe, translation=True) if use_translation else rotation_paths
    blur = float(probe_paths.norm(dim=-1).max())

    deconvolve = blur >= blur_threshold
    decisions.append(
        Decision("deconvolve", deconvolve, f"largest blur {blur:.3g} px (threshold {blur_threshold:g} px)",
                 error_px=0.0 if deconvolve else blur, saved="" if deconvolve else "all deconvolution: the input is returned")
    )

    flat_probe = probe.reshape(-1, 2)
    flat_paths = probe_paths.reshape(-1, samples, 2)
    measured = []  # (grid, RMS, worst), coarsest first
    for candidate in grids:
        cells = paths(cell_centres((h, w), tuple(candidate)), translation=use_translation)
        miss = (_interpolate_cells(cells, flat_probe, (h, w)) - flat_paths).norm(dim=-1)
        measured.append((tuple(candidate), float(miss.pow(2).mean().sqrt()), float(miss.max())))
        if measured[-1][1] <= field_tolerance:
            break
    options = dict(method_options or {})
    cost = None
    why = None
    if deconvolve:
        radius = int(math.floor(float(probe_paths.abs().max()))) + 1  # the bilinear splat's reach
        grid, grid_error, worst, options, cost, why, budget_note = _within_budget(
            measured, field_tolerance, method, options, (h, w), radius, images, channels, time_budget,
            available_memory() // 2 if memory_budget is None else int(memory_budget), device,
            support_margins(probe_paths), accuracy_limit(blur, field_tolerance))
    else:
        grid, grid_error, worst = measured[-1]
        budget_note = ""
    cells = grid[0] * grid[1]
    densest = max(g[0] * g[1] for g in grids)
    if why is not None:
        reason = why
    elif grid == (1, 1) and grid_error <= field_tolerance:
        reason = f"one PSF: the field varies by {grid_error:.3g} px RMS ({worst:.3g} px at worst) across the image"
    elif grid_error <= field_tolerance:
        reason = f"coarsest grid whose paths stay within {field_tolerance:g} px RMS of the exact ones ({worst:.3g} px at worst)"
    else:
        reason = f"no candidate reaches {field_tolerance:g} px RMS; the most accurate is used ({worst:.3g} px at worst)"
    decisions.append(Decision("grid", f"{grid[0]}x{grid[1]}", reason + budget_note, error_px=grid_error,
                              saved=f"{densest // cells}x fewer regions than {densest} cells" if cells < densest else ""))
    if cost is not None:
        decisions.append(Decision("budget", f"{cost.seconds:.3g} s", f"estimated {cost.seconds:.3g} s and "
                                  f"{cost.bytes / 2**30:.2f} GiB ({cost.detail})"))
    decisions.append(
        Decision("rolling shutter", rolling,
                 f"readout {camera.readout_time * 1e3:.3g} ms: each row of cells gets its own window" if rolling else "global shutter (readout_time = 0)",
                 saved="" if rolling else "per-row windows")
    )
    if not use_translation:
        gravity = "unused"
        decisions.append(Decision("gravity", gravity, "no translation: gravity is not needed", saved="gravity removal"))
    elif log.gravity is not None:
        gravity = "channel"
        decisions.append(Decision("gravity", gravity, f"removed with the log's gravity channel (a - {STANDARD_GRAVITY} g)"))
    else:
        gravity = "estimated"
        decisions.append(Decision("gravity", gravity, "no gravity channel: taken as the window mean of the rotated acceleration"))
    return Plan(
        translation=use_translation,
        distance=distance if use_translation else None,
        grid=grid,
        deconvolve=deconvolve,
        rolling_shutter=rolling,
        gravity=gravity,
        blur_px=blur,
        decisions=decisions,
        seconds=time.perf_counter() - start,
        method_options=options,
        cost=cost,
        motion=motion,
    )


ACCURACY_FRACTION = 0.1
"""The worst path error (over the plan's 9 x 9 probe and the exposure) a field may leave, as a
fraction of the largest blur, before the time budget may buy speed with it (issue 32): a grid
whose paths are a sizeable fraction of the blur off is not a faster answer but a wrong one. 10%
is half of what a gyro calibration may be off (:data:`~torchdeblur.regularisation.PSF_UNCERTAINTY`).
The worst point sits at the image's corners, where the outer cells' PSFs are extended: on
``scripts/long_blur_study.py``'s 1080 x 1920 photo (218 px of blur) 2 x 2 is 73.5 px off at worst
(34%), 3 x 4 45.9 px, 6 x 8 24.2 px (11%), 12 x 16 12.4 px (5.7%), 24 x 32 6.2 px."""


def accuracy_limit(blur_px: float, field_tolerance: float) -> float:
    """The worst path error (px) a grid may leave to fit the time budget: :data:`ACCURACY_FRACTION` of the
    largest blur, and never below ``4 field_tolerance`` (a short blur's own tolerance rules there).


    Example:
        >>> accuracy_limit(218.0, 0.25), accuracy_limit(5.0, 0.25)
        (21.8, 1.0)
    """
    return max(ACCURACY_FRACTION * blur_px, 4.0 * field_tolerance)


def support_margins(paths: torch.Tensor) -> Tuple[int, int, int, int]:
    """``(top, bottom, left, right)``: how far the kernels of ``paths`` ``(..., S, 2)`` (``(u, v)``
    displacements, px) reach from their centre, as :attr:`~torchdeblur.engine.FieldOperator.margins`
    measures them from the kernels (the bilinear splat's reach included): the operator's domain and
    tiles, for the cost."""
    du, dv = paths[..., 0], paths[..., 1]

    def reach(values: torch.Tensor) -> int:
        return max(0, int(math.ceil(float(values.max()) - 1e-9)))

    return reach(dv), reach(-dv), reach(du), reach(-du)


RL_SCHEDULES = ((1, 10), (2, 5), (2, 2))
"""``(least coarse levels, full-resolution iterations)``: the cheaper schedules of the default photo
method (Richardson-Lucy with ``levels="auto"`` and ``num_iter="auto"``) that the plan tries, in
this order, where its own does not fit the time budget on a grid accurate enough: the multiscale
start converges the low frequencies at a fraction of the cost, the full-resolution iterations
add the detail (issue 32's prototype, 1080 x 1920, 156 px support: 29.01 dB after 20, 28.76
after 10, against 28.02 for 30 plain iterations)."""


def _variants(method: str, options: dict, margins) -> list:
    """The options the budget may choose between, the preferred first: the hyper-Laplacian's solver,
    Richardson-Lucy's schedule (only where the caller left both to the method, ``"auto"``)."""
    variants = [options]
    if method == "hyper_laplacian" and "solver" not in options:
        variants.append({**options, "solver": "regions"})
    if method == "richardson_lucy" and options.get("levels") == "auto" and options.get("num_iter") == "auto" \
            and margins is not None:
        levels = auto_levels((margins[0] + margins[1] + 1, margins[2] + margins[3] + 1))
        for least, fine in RL_SCHEDULES:
            variants.append({**options, "levels": max(levels, least), "num_iter": fine})
    return variants


def _variant_label(opts: dict) -> str:
    """What sets a variant apart, for the plan's text."""
    if opts.get("solver") == "regions":
        return " per region"
    if isinstance(opts.get("num_iter"), int) and isinstance(opts.get("levels"), int):
        return f" with {opts['num_iter']} iterations after {opts['levels']} coarse level(s)"
    return ""


def _within_budget(measured, tolerance, method, options, image_size, radius, images, channels, time_budget,
                   memory_budget, device, margins=None, accuracy=float("inf")):
    """Choose ``(grid, RMS, worst, options, cost, why, over)``, accuracy before time (``why``: the grid
    decision's reason where it is not the plain one, ``over``: the candidates over the budget):

    1. the coarsest grid within ``tolerance`` (px RMS) that fits the budget, trying the per-region
       hyper-Laplacian where the operator does not fit;
    2. else, variant by variant (:func:`_variants`: the method's own options, then the per-region
       hyper-Laplacian or Richardson-Lucy's cheaper schedules, :data:`RL_SCHEDULES`), the most
       accurate grid that fits, if its worst path error is within ``accuracy`` px
       (:func:`accuracy_limit`), the note saying what the budget cost in path error and iterations;
    3. else, the time budget grown (an estimate, and a soft limit): the fastest candidate within
       ``accuracy`` that fits the memory, the note saying how long it is estimated to take and how far
       off the grids within the time budget would have been; where none is within ``accuracy``, the
       most accurate that fits the memory;
    4. else :class:`BudgetError` (memory is a hard limit: never the out-of-memory killer).
    """
    variants = _variants(method, options, margins)
    k = 2 * radius + 1

    def costed(grid, opts):
        c = deconvolution_cost(method, opts, image_size, grid, radius, images=images, channels=channels, device=device,
                               margins=margins)
        kernels = grid[0] * grid[1] * k * k * 4  # the field itself
        return Cost(c.seconds, c.bytes + kernels, c.detail)

    def label(grid, rms, worst, opts, c) -> str:
        return (f"{grid[0]}x{grid[1]}{_variant_label(opts)} ({rms:.3g} px RMS, {worst:.3g} px at worst, "
                f"est. {c.seconds:.3g} s, {c.bytes / 2**30:.2f} GiB)")

    limits = f"{memory_budget / 2**30:.2f} GiB" + ("" if time_budget is None else f", {time_budget:g} s")
    candidates = [(grid, rms, worst, opts, costed(grid, opts)) for opts in variants for grid, rms, worst in measured]
    in_memory = [c for c in candidates if c[4].bytes <= memory_budget]
    if not in_memory:
        grid, _, _, _, c = min(candidates, key=lambda c: c[4].bytes)
        raise BudgetError(
            f"no PSF field fits the memory budget ({limits}): the smallest, {grid[0]}x{grid[1]} with {method}, is "
            f"estimated at {c.bytes / 2**30:.2f} GiB and {c.seconds:.3g} s ({c.detail}); raise "
            "`memory_budget`, choose a lighter method (e.g. wiener), or deblur a smaller image")
    in_time = [c for c in in_memory if time_budget is None or c[4].seconds <= time_budget]
    first = [c for c in in_time if c[3] is variants[0] or c[3].get("solver") == "regions"]
    given_up = [label(*c) for c in candidates if c not in in_time and (c[3] is variants[0] or len(variants) < 3)]
    over = f"; over the budget ({limits}): {', '.join(given_up)}" if given_up else ""
    for c in first:  # coarsest first, the method's own options first
        if c[1] <= tolerance:
            return (*c, None, over)
    if time_budget is None:  # nothing within tolerance, no time limit: the most accurate in memory
        return (*min([c for c in in_memory if c[3] is variants[0]], key=lambda c: c[1]), None, over)
    exact = next((c for c in in_memory if c[1] <= tolerance and c[3] is variants[0]), None)
    for opts in variants:
        fitting = [c for c in in_time if c[3] is opts]
        best = min(fitting, key=lambda c: c[1]) if fitting else None
        if best is not None and best[2] <= accuracy:
            why = f"the most accurate grid within the budget ({best[2]:.3g} px at worst, limit {accuracy:.3g} px)"
            if opts is not variants[0]:
                why += f", the method's cheaper schedule{_variant_label(opts)}"
            if exact is not None:
                why += (f"; the budget costs {best[2]:.3g} px of path error at worst ({best[1]:.3g} px RMS) against "
                        f"{exact[0][0]}x{exact[0][1]} (within {tolerance:g} px RMS, est. {exact[4].seconds:.3g} s)")
            return (*best, why, over)
    best = min(in_time, key=lambda c: c[1]) if in_time else None
    within = ("no candidate fits it" if best is None else
              f"the most accurate grid within it, {best[0][0]}x{best[0][1]}, is {best[2]:.3g} px off at worst")
    accurate = [c for c in in_memory if c[2] <= accuracy]
    if accurate:
        chosen = min(accurate, key=lambda c: c[4].seconds)
        why = (f"time budget grown from {time_budget:g} s to est. {chosen[4].seconds:.3g} s to keep the paths within "
               f"{accuracy:.3g} px at worst ({chosen[2]:.3g} px{_variant_label(chosen[3])}): {within}")
    else:
        chosen = min(in_memory, key=lambda c: (c[1], c[4].seconds))
        why = (f"no grid within the memory budget keeps the paths within {accuracy:.3g} px at worst: the most accurate "
               f"({chosen[2]:.3g} px at worst, est. {chosen[4].seconds:.3g} s; time budget {time_budget:g} s: {within})")
    return (*chosen, why, over)
