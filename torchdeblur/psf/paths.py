"""From camera motion to PSFs: homographies, paths of the cell centres, rasterization.

Convention:
    The PSF of a region is the path ``d(t) = proj(H(t) p) - p`` of its centre ``p`` (pixels,
    ``(u, v)`` = column, row), ``H(t)`` mapping ``t0`` pixels to ``t`` pixels. The kernel holds
    the time weight ``w_s`` of each path point at ``(k // 2 + dv_s, k // 2 + du_s)``, split
    bilinearly over the four nearest pixels (the thesis' "Algorithm 2"), so zero displacement
    sits on the centre pixel and blurring is true convolution, ``b(x) = sum_s w_s I(x - d_s)``.
    A positive rate about the camera's y axis pans the camera right; the scene moves towards
    ``-u`` and the PSF's mass lies left of the centre.
"""

from __future__ import annotations

import math
from typing import Optional, Sequence, Tuple

import numpy as np
import torch

from .._check import as_float64_array, check_choice, check_int, check_pair, check_positive, check_shape, check_type
from ..errors import InputTypeError, InputValueError, ProjectionError, ShapeError
from .field import PSFField, cell_centres
from ..motion.motion import Motion, homography_matrices

_MAX_SAMPLES = 200_000
PROBE_CELLS = 5
"""The sample count is first chosen on at most this many cells each way (the displacement field is smooth)."""
SAMPLES_PER_IMU_INTERVAL = 4
"""Path samples per IMU sample interval the adaptive sampling starts from."""
REFINEMENTS = 3
"""Most rounds of choosing the path sample count, on the probe and then on every cell."""
PROBE_ACCEPT = 0.8
"""On the probe, a count within this fraction of what the paths ask for is kept (fewer rounds)."""
MAX_KERNEL_ELEMENTS = 2**28
"""Largest ``P * k * k`` :func:`rasterize` builds (1 GiB of float32): beyond it a path reaches
thousands of pixels, which is refused with a message rather than left to exhaust memory."""


def _big(n: int) -> str:
    """An integer for a message: exact when short, else in floating-point notation."""
    return str(n) if n < 10**12 else (f"{float(n):.3g}" if n < 10**300 else "more than 1e300")


def _check_real_tensor(x: torch.Tensor, name: str) -> None:
    """Refuse complex and boolean tensors (a cast would drop the imaginary part or guess)."""
    if x.is_complex() or x.dtype == torch.bool:
        raise InputTypeError(f"`{name}` must be a real (floating-point or integer) tensor, got dtype {x.dtype}")


def project(homographies: torch.Tensor, points: torch.Tensor, name: str = "homographies") -> torch.Tensor:
    """Apply homographies to points: ``proj(H p)``.

    Args:
        homographies: ``(..., S, 3, 3)``.
        points: ``(P, 2)`` as ``(u, v)``.

    Returns:
        ``(P, S, 2)`` for ``(S, 3, 3)`` homographies, or ``(P, S, 2)`` for ``(P, S, 3, 3)``
        (one set per point).

    Raises:
        ProjectionError: a point is sent behind the camera (homogeneous ``w <= 0``).
    """
    ph = torch.cat([points, torch.ones_like(points[:, :1])], dim=-1)  # (P, 3)
    if homographies.ndim == 3:
        q = torch.einsum("sij,pj->psi", homographies, ph)
    else:
        q = torch.einsum("psij,pj->psi", homographies, ph)
    w = q[..., 2]
    tiny = torch.finfo(q.dtype).tiny ** 0.5
    if bool((w <= tiny).any()):
        bad = int((w <= tiny).sum())
        raise ProjectionError(
            f"`{name}` send {bad} point(s) behind the camera (homogeneous w <= 0): the rotation during "
            "the exposure is too large for this field of view, or the scene plane is behind the camera"
        )
    return q[..., :2] / w[..., None]


def displacements(homographies: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
    """Paths ``d(t) = proj(H(t) p) - p`` of points, pixels.

    Args:
        homographies: ``(S, 3, 3)`` or ``(P, S, 3, 3)``, float64 recommended.
        points: ``(P, 2)`` as ``(u, v)``.

    Returns:
        ``(P, S, 2)`` displacements ``(du, dv)``.

    Example:
        >>> h = torch.eye(3, dtype=torch.float64).repeat(2, 1, 1)
        >>> h[1, 0, 2] = 1.5  # second instant: the scene moved 1.5 px right
        >>> displacements(h, torch.tensor([[3.0, 4.0]], dtype=torch.float64))[0]
        tensor([[0.0000, 0.0000],
                [1.5000, 0.0000]], dtype=torch.float64)
    """
    return project(homographies, points) - points[:, None, :]


def rasterize(
    displacements: torch.Tensor,
    weights: Optional[torch.Tensor] = None,
    kernel_size: Optional[int] = None,
    dtype: Optional[torch.dtype] = None,
) -> torch.Tensor:
    """Discrete PSFs from paths: the bilinear split of the thesis' Algorithm 2, vectorised.

    Each path point ``(du, dv)`` with weight ``w`` adds ``w (1 - fx)(1 - fy)``, ``w fx (1 - fy)``,
    ``w (1 - fx) fy`` and ``w fx fy`` to the four pixels around ``(c + dv, c + du)``,
    ``c = k // 2`` (``fx``, ``fy`` the fractional parts). The thesis splits around the *nearest*
    pixel by the signs of the offsets (its ``pixelate``): the same four weights.

    Args:
        displacements: ``(P, S, 2)`` as ``(du, dv)``, pixels.
        weights: ``(S,)`` or ``(P, S)`` non-negative time weights; ``None`` = equal.
        kernel_size: odd ``k``; ``None`` = the smallest odd size that holds every path
            (``2 (floor(max |d|) + 1) + 1``).
        dtype: of the kernels; ``None`` = that of ``displacements`` (the split is computed in
            the precision of ``displacements`` either way, at least float32).

    Returns:
        ``(P, k, k)`` kernels, each summing to 1.

    Raises:
        InputValueError: ``kernel_size`` even or too small for the paths; no path point
            (``S = 0``); NaN/Inf paths or weights, negative weights or weights that sum to zero;
            kernels of more than :data:`MAX_KERNEL_ELEMENTS` elements in all.
        ShapeError: ``displacements`` not ``(P, S, 2)``, ``weights`` not ``(S,)`` or ``(P, S)``.
        InputTypeError: complex or boolean ``displacements`` or ``weights``.

    Example:
        >>> k = rasterize(torch.tensor([[[0.0, 0.0], [-1.0, 0.0]]]))
        >>> k.shape, k[0, 2, 1].item(), k[0, 2, 2].item()
        (torch.Size([1, 5, 5]), 0.5, 0.5)
    """
    check_type(displacements, torch.Tensor, "displacements")
    sizes = check_shape(displacements, ["P", "S", 2], "displacements")
    p, s = sizes["P"], sizes["S"]
    _check_real_tensor(displacements, "displacements")
    if s == 0:
        raise InputValueError(f"`displacements` must hold at least one path point (S >= 1), got shape {tuple(displacements.shape)}")
    d = displacements if displacements.is_floating_point() else displacements.to(torch.float64)
    out_dtype = d.dtype if dtype is None else dtype
    if d.dtype in (torch.float16, torch.bfloat16):  # weights of 1 / S and the split need more bits
        d = d.to(torch.float32)
    if weights is None:
        weights = torch.full((p, s), 1.0 / s, dtype=d.dtype, device=d.device)
    else:
        check_type(weights, torch.Tensor, "weights")
        _check_real_tensor(weights, "weights")
        if tuple(weights.shape) not in ((s,), (p, s)):
            raise ShapeError(f"`weights` must have shape (S,) = ({s},) or (P, S) = ({p}, {s}), got {tuple(weights.shape)}")
        weights = weights.to(d.dtype).expand(p, s)
        if not bool(torch.isfinite(weights).all()):
            raise InputValueError("`weights` must be finite, got NaN/Inf (or values too large for the paths' dtype)")
        if bool((weights < 0).any()):
            raise InputValueError("`weights` must be non-negative")
    totals = weights.sum(-1)
    if bool((totals <= 0).any()) or not bool(torch.isfinite(totals).all()):
        raise InputValueError("`weights` must have a positive, finite sum for every path")
    extent = float(d.abs().max()) if d.numel() else 0.0
    if not math.isfinite(extent):
        raise InputValueError("`displacements` must be finite")
    needed = 2 * (math.floor(extent) + 1) + 1
    if kernel_size is None:
        k = needed
    else:
        k = check_int(kernel_size, "kernel_size", minimum=1)
        if k % 2 == 0:
            raise InputValueError(f"`kernel_size` must be odd so that zero displacement is its centre, got {k}")
    if p * k * k > MAX_KERNEL_ELEMENTS:
        raise InputValueError(
            f"the kernels would have {p} x {_big(k)} x {_big(k)} = {_big(p * k * k)} elements (limit "
            f"MAX_KERNEL_ELEMENTS = {MAX_KERNEL_ELEMENTS:.3g}): the paths reach {extent:.4g} px; shorten the exposure, "
            "use fewer cells or a smaller image (the blur is larger than any image it could apply to)"
        )
    if k == 1:
        if extent > 0:
            raise InputValueError(f"`kernel_size` 1 is too small: the paths reach {extent:.2f} px (needs {needed})")
        return torch.ones(p, 1, 1, dtype=out_dtype, device=d.device)
    c = k // 2
    # The split is computed in float32 for float32 kernels (positions within k px lose nothing
    # that matters there), else in the precision of the paths.
    work = torch.float32 if out_dtype == torch.float32 else d.dtype
    x = d[..., 0].to(work) + c
    y = d[..., 1].to(work) + c
    x0 = torch.floor(x)
    y0 = torch.floor(y)
    if extent > c - 1:
        # Near the edge of the support (only with a given kernel_size): refuse mass outside it,
        # and split a point on the last row/column from the one before with fraction 1.
        outside = (x0 < 0) | (y0 < 0) | (x0 + (x > x0) > k - 1) | (y0 + (y > y0) > k - 1)
        if bool((outside & (weights > 0)).any()):
            raise InputValueError(f"`kernel_size` {k} is too small: the paths reach {extent:.2f} px (needs {needed})")
        x0 = x0.clamp(0, k - 2)
        y0 = y0.clamp(0, k - 2)
    fx = x - x0
    fy = y - y0
    base = (y0 * k + x0).long()
    w = (weights / totals[:, None]).to(work)
    left, right = w * (1 - fx), w * fx
    canvas = torch.zeros(p, k * k, dtype=out_dtype, device=d.device)
    gy = 1 - fy
    for offset, wgt in ((0, left * gy), (1, right * gy), (k, left * fy), (k + 1, right * fy)):
        canvas.scatter_add_(1, base + offset, wgt.to(out_dtype))
    return canvas.view(p, k, k)


def _sample_times(start: float, end: float, count: int) -> Tuple[np.ndarray, np.ndarray]:
    """``count`` equally spaced times over ``[start, end]`` and their trapezoid weights (sum 1)."""
    if count == 1 or end <= start:
        return np.array([start]), np.array([1.0])
    t = np.linspace(start, end, count)
    w = np.full(count, 1.0 / (count - 1))
    w[[0, -1]] *= 0.5
    return t, w


def psf_field(
    log,
    camera,
    exposure: Tuple[float, float],
    grid: Tuple[int, int] = (3, 4),
    distance: Optional[float] = None,
    *,
    kernel_size: Optional[int] = None,
    max_step: float = 0.25,
    integrator: str = "so3",
    normal: Sequence[float] = (0.0, 0.0, 1.0),
    initial_velocity: str = "zero",
    gyro_bias: Optional[Sequence[float]] = None,
    gyro_time_shift: Optional[Sequence[float]] = None,
    dtype: torch.dtype = torch.float32,
    device=None,
    motion: Optional[Motion] = None,
) -> PSFField:
    """The spatially-variant PSF of a photo from the IMU log of its exposure.

    Args:
        log: :class:`~torchdeblur.imu.ImuLog` covering the exposure.
        camera: :class:`~torchdeblur.camera.Camera` of the photo (``image_size`` = the photo's).
        exposure: ``(t_start, t_end)`` seconds in camera time (``camera.time_offset`` maps it
            onto the log's clock); the first row's exposure window.
        grid: ``(gh, gw)`` cells; one PSF per cell, from the path of the cell's centre.
        distance: scene plane distance, metres; ``None`` = far (rotation only: the
            accelerometer is not read at all).
        kernel_size: odd ``k`` shared by all cells; ``None`` = the smallest that holds every path.
        max_step: largest distance, pixels, between consecutive path points; the number of
            samples adapts to the motion (no more than needed).
        integrator: ``"so3"`` or ``"seed"`` (see :meth:`Motion.trajectory`).
        normal: scene plane normal in the ``t0`` camera frame.
        initial_velocity: ``"zero"`` or ``"zero-mean"`` (see :meth:`Motion.trajectory`).
        gyro_bias: ``(3,)`` rad/s, IMU frame, subtracted from the gyro.
        gyro_time_shift: ``(3,)`` per-axis read delays, seconds (PSF timing noise, see
            :mod:`torchdeblur.noise`).
        dtype, device: of the returned kernels (motion and paths are computed in float64).
        motion: a :class:`~torchdeblur.motion.motion.Motion` of the same ``log`` and ``camera``
            already built (the plan's, :attr:`~torchdeblur.pipeline.plan.Plan.motion`), reused
            where it covers the exposure (and the translation); ``None`` builds one.

    Returns:
        :class:`PSFField` with ``kernels`` ``(gh, gw, k, k)``, ``paths`` ``(gh, gw, S, 2)``,
        ``weights`` and ``times`` ``(gh, gw, S)`` and ``homographies`` ``(gh, S, 3, 3)`` (float64,
        the ones the paths came from, for the exact blur of the same motion). With a rolling shutter each row of cells has
        its own window, shifted by :meth:`Camera.row_delay` of its centre row, and its path is
        relative to that window's start.

    Raises:
        ExposureError: the exposure is empty, outside the log, or crosses a gap.
        ProjectionError: the motion sends a cell centre behind the camera.

    Example:
        >>> from torchdeblur.imu import ImuLog
        >>> from torchdeblur.camera import Camera
        >>> t = np.linspace(0, 1, 101)
        >>> log = ImuLog(time=t, gyro=np.tile([0.0, 0.1, 0.0], (101, 1)))
        >>> cam = Camera(focal_length_mm=5.1, pixel_size_mm=0.0017, image_size=(37, 53))
        >>> f = psf_field(log, cam, exposure=(0.2, 0.21), grid=(1, 1))
        >>> f.kernel_size, round(float(f.kernels.sum()), 6)
        (9, 1.0)
    """
    check_pair(grid, "grid")
    window = as_float64_array(exposure, "exposure", ndim=1)
    if window.shape != (2,):
        raise InputValueError(f"`exposure` must be (t_start, t_end), got {exposure!r}")
    ts, te = float(window[0]), float(window[1])
    if te < ts:
        raise InputValueError(f"`exposure` must have t_end >= t_start, got ({ts}, {te})")
    check_positive(max_step, "max_step")
    if distance is not None:
        distance = check_positive(distance, "distance", finite=False)
        if math.isinf(distance):
            distance = None
    gh, gw = grid
    h, w = camera.image_size
    centres = cell_centres((h, w), (gh, gw))  # (gh, gw, 2) float64
    row_delays = camera.row_delay(centres[:, 0, 1].numpy())  # one window per row of cells
    offset = camera.time_offset
    span = (ts + offset, te + offset + float(row_delays.max()))
    translation = distance is not None
    if motion is None or gyro_bias is not None or gyro_time_shift is not None or not motion.covers(span, translation):
        motion = Motion(
            log, camera, span, translation=translation, gyro_bias=gyro_bias, gyro_time_shift=gyro_time_shift
        )
    K = camera.K

    # Rows of cells that share a window (all of them with a global shutter) share one trajectory.
    delays, row_of = np.unique(row_delays, return_inverse=True)

    def paths_for(count: int, points: torch.Tensor):
        """``(gh', gw', S, 2)`` paths of ``points`` ``(gh', gw', 2)`` (rows of cells), times, weights."""
        rows_out = []
        for j, delay in enumerate(delays):
            t, wts = _sample_times(ts + offset + delay, te + offset + delay, count)
            traj = motion.trajectory(t, integrator=integrator, translation=translation, initial_velocity=initial_velocity)
            hs = torch.from_numpy(homography_matrices(K, traj, distance, normal))
            rows_out.append((t, wts, hs))
        paths = torch.empty(points.shape[0], points.shape[1], count, 2, dtype=torch.float64)
        for i in range(points.shape[0]):
            paths[i] = displacements(rows_out[row_index[i]][2], points[i])
        return rows_out, paths

    def largest_step(paths: torch.Tensor) -> float:
        return float((paths[..., 1:, :] - paths[..., :-1, :]).norm(dim=-1).max()) if paths.shape[-2] > 1 else 0.0

    def samples_for(step: float, count: int) -> int:
        if not math.isfinite(step):
            raise InputValueError(
                "the motion gives non-finite paths (NaN/Inf pixel positions) over the exposure: check the log's "
                "values and sample times"
            )
        wanted = 1 if step == 0 else max(2, math.ceil((count - 1) * step / max_step) + 1)
        if wanted > _MAX_SAMPLES:
            raise InputValueError(
                f"the motion moves the image by {step * (count - 1):.0f} px in the exposure; more than "
                f"{_MAX_SAMPLES} path samples would be needed for max_step={max_step}"
            )
        return wanted

    # Choose the sample count on a probe of at most PROBE_CELLS x PROBE_CELLS cells (the
    # homography's displacement field is smooth), then check it on every cell and refine if a
    # cell moves faster.
    probe_rows = np.unique(np.linspace(0, gh - 1, min(gh, PROBE_CELLS)).round().astype(int))
    probe_cols = np.unique(np.linspace(0, gw - 1, min(gw, PROBE_CELLS)).round().astype(int))
    duration = te - ts
    count = 1
    if duration > 0:
        count = max(3, math.ceil(duration / min(motion.sample_dt, duration) * SAMPLES_PER_IMU_INTERVAL) + 1)
    row_index = row_of[probe_rows]
    for _ in range(REFINEMENTS):
        _, probe = paths_for(count, centres[probe_rows][:, probe_cols])
        wanted = samples_for(largest_step(probe), count)
        if wanted <= count and wanted >= count * PROBE_ACCEPT:
            break
        count = wanted
    row_index = row_of
    for _ in range(REFINEMENTS):
        rows, paths = paths_for(count, centres)
        wanted = samples_for(largest_step(paths), count)
        if wanted <= count:
            break
        count = wanted
    s = paths.shape[2]
    times = torch.from_numpy(np.stack([rows[row_of[i]][0] for i in range(gh)]))[:, None].expand(gh, gw, s)
    weights = torch.from_numpy(np.stack([rows[row_of[i]][1] for i in range(gh)]))[:, None].expand(gh, gw, s)
    kernels = rasterize(paths.reshape(gh * gw, s, 2), weights.reshape(gh * gw, s), kernel_size, dtype=dtype)
    k = kernels.shape[-1]
    kernels = kernels.reshape(gh, gw, k, k).to(device=device)
    meta = {
        "samples": s,
        "integrator": integrator,
        "translation": translation,
        "gravity_estimated": motion.gravity_estimated,
        "max_displacement_px": float(paths.norm(dim=-1).max()),
    }
    hs = torch.stack([rows[row_of[i]][2] for i in range(gh)])  # (gh, S, 3, 3): each row of cells' window
    return PSFField(kernels=kernels, image_size=(h, w), paths=paths, weights=weights, times=times, exposure=(ts, te), meta=meta,
                    homographies=hs)


def homographies(
    log,
    camera,
    times,
    distance: Optional[float] = None,
    *,
    integrator: str = "so3",
    normal: Sequence[float] = (0.0, 0.0, 1.0),
    initial_velocity: str = "zero",
    gyro_bias: Optional[Sequence[float]] = None,
) -> torch.Tensor:
    """Homographies ``H(t) = K R(t)^T (I - c(t) n^T / d) K^-1`` from ``t0 = times[0]``.

    Args:
        log: :class:`~torchdeblur.imu.ImuLog`.
        camera: :class:`~torchdeblur.camera.Camera`.
        times: ``(S,)`` increasing camera times, seconds (``camera.time_offset`` is added).
        distance: scene plane distance, metres; ``None`` = rotation only.
        integrator, normal, initial_velocity, gyro_bias: as in :func:`psf_field`.

    Returns:
        ``(S, 3, 3)`` float64 tensor mapping ``t0`` pixels to pixels at each time.
    """
    check_choice(integrator, ("so3", "seed"), "integrator")
    t = as_float64_array(times, "times", ndim=1)
    if len(t) == 0:
        raise InputValueError("`times` must hold at least one time, got none")
    if distance is not None:
        distance = check_positive(distance, "distance", finite=False)
        distance = None if math.isinf(distance) else distance
    t = t + camera.time_offset
    motion = Motion(log, camera, (float(t.min()), float(t.max())), translation=distance is not None, gyro_bias=gyro_bias)
    traj = motion.trajectory(t, integrator=integrator, translation=distance is not None, initial_velocity=initial_velocity)
    return torch.from_numpy(homography_matrices(camera.K, traj, distance, normal))
