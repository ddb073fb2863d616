"""One sharp photo from a burst: joint deconvolution of several blurred frames on one gyro log.

The latent image ``x`` of the reference frame ``k`` (its viewpoint, its rows' times) makes every
frame ``j`` as ``y_j ~ g_j A_j x`` (:class:`~torchdeblur.forward.views.BurstViews`: the warp to
frame ``j`` per row band, then frame ``j``'s own PSF field; ``g_j`` a gain per channel, for
exposure and white balance). Each frame's blur has zeros where another's need not, and the noise
of the frames is independent: what one frame lost, another may hold. :func:`restore_burst`
maximises the joint Poisson likelihood with a total-variation prior by a multi-frame
Richardson-Lucy,

``x <- x . sum_j g_j A_j^T(w_j y_j / (g_j A_j x)) / (sum_j g_j A_j^T w_j - lambda div(grad x / |grad x|))``,

in linear light, with clipped pixels as lower bounds
(Whyte et al. 2014). The weights ``w_j`` are 0 where frame ``j`` does not see the reference's
view and robust elsewhere (Cauchy, from each frame's residual against its own noise level, the
reference's kept at 1): a frame whose time stamp is off or that shows a moving object loses
weight where it disagrees. The prior's weight is the single photo's (from the measured noise,
:mod:`~torchdeblur.photo.regularisation`); more frames mean more data against the same prior.

References:
    F. Sroubek, P. Milanfar, "Robust multichannel blind
    deconvolution via fast alternating minimization", IEEE TIP 21(4), 2012 (multi-frame data
    terms). N. Dey et al., "Richardson-Lucy algorithm with total variation regularization for 3D
    confocal microscope deconvolution", Microscopy Research and Technique 69, 2006.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field
from typing import Dict, List, Optional

import torch
import torch.nn.functional as F

from .._check import check_int, check_positive
from ..deconv.richardson_lucy import COARSE_ITER, COARSEST_ITER, auto_levels, total_variation_curvature
from ..deconv.saturation import saturation_mask
from ..deconv.weights import noise_level
from ..errors import InputValueError, ShapeError, TorchDeblurWarning
from ..forward.views import BurstViews, _affine_alignment as _align, _check_reference
from ..photo.color import linear_to_srgb, resolve_linear, srgb_to_linear
from ..photo.io import read_burst
from ..photo.regularisation import REGULARISERS
from .plan import Decision

__all__ = ["BURST_ITERATIONS", "ROBUST_SCALE", "BurstRestoration", "restore_burst"]

BURST_ITERATIONS = 30
"""Multi-frame Richardson-Lucy iterations by default. Extrapolated as Biggs and Andrews (1997), the
same bursts measured 0.5 dB worse at 20-30 iterations (28.11 against 28.58 dB on a 3-frame 360 x 480
hand-shake burst): the total-variation step flips back and forth, and the extrapolation follows it."""
ROBUST_SCALE = 6.0
"""Residual, in multiples of a frame's own noise level, at which its Cauchy weight is one half."""
ROBUST_FROM = 8
"""Iterations before the robust weights are first computed (the estimate must predict something first)."""
ROBUST_EVERY = 4
"""Iterations between updates of the robust weights and the gains."""
REALIGN_GAIN = 0.05
"""A frame's warp takes the correction fitted to the estimate's prediction where that lowers its
residual by this share (on a rotation-only scene the gyro's warp stays)."""


@dataclass(frozen=True)
class BurstRestoration:
    """What :func:`restore_burst` made.

    Attributes:
        image: the restored reference frame ``(C, H, W)``, in the frames' encoding (re-encoded to
            sRGB where they were linearised; not clipped where they were not).
        reference: the reference frame's index.
        frames: the indices of the frames used (the reference among them).
        weights: per frame used, the mean robust weight over the pixels it sees of the reference.
        gains: per frame used, its gain per channel against the reference.
        decisions: the :class:`~torchdeblur.pipeline.plan.Decision` list (reference, frames, prior, ...).
        seconds: wall time per stage.
        left_out: frame index -> why it was not used.
    """

    image: torch.Tensor
    reference: int
    frames: List[int]
    weights: Dict[int, float]
    gains: Dict[int, List[float]]
    decisions: List[Decision] = field(default_factory=list)
    seconds: Dict[str, float] = field(default_factory=dict)
    left_out: Dict[int, str] = field(default_factory=dict)

    def __str__(self) -> str:
        lines = [f"burst restore of frame {self.reference} from {len(self.frames)} frame(s) "
                 f"({', '.join(f'{k} {v:.2f} s' for k, v in self.seconds.items())})"]
        width = max(len(d.name) for d in self.decisions) if self.decisions else 0
        lines += [f"  {d.name:<{width}}  {d.choice!s:<10} {d.reason}" for d in self.decisions]
        return "\n".join(lines)


def _dot(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    return (a * b).sum(dim=(-2, -1), keepdim=True)


def restore_burst(frames, log, camera, *, frame_times, exposure_time: float, reference: Optional[int] = None,
                  frame_times_at: str = "start", linear="auto", num_iter: int = BURST_ITERATIONS,
                  weight: Optional[float] = None, max_frames: Optional[int] = None, time_budget: Optional[float] = None,
                  robust: bool = True, grid=(3, 4), levels="auto", callback=None) -> BurstRestoration:
    """One sharp frame (the reference's viewpoint and row times) from N blurred frames of a burst.

    Args:
        frames: ``(N, C, H, W)`` in [0, 1] or a list of image paths (each decoded once).
        log: :class:`~torchdeblur.imu.ImuLog` covering the frames.
        camera: :class:`~torchdeblur.motion.camera.Camera` of the frames (their size; the
            calibration in use, e.g. ``td.calibrate(...).camera``).
        frame_times: ``(N,)`` increasing, seconds on the camera clock: each frame's first-row
            exposure start (or its middle, ``frame_times_at="middle"``).
        exposure_time: seconds, every frame's.
        reference: the frame to restore; ``None`` = the one whose blur is shortest (said in the
            decisions).
        frame_times_at: ``"start"`` or ``"middle"``.
        linear: ``"auto"`` (frames from files are sRGB-encoded and are linearised, tensors taken as
            linear), ``True`` or ``False``.
        num_iter: iterations of the multi-frame Richardson-Lucy.
        weight: the total-variation weight; ``None`` = the single photo's rule from the
            reference's measured noise (:data:`~torchdeblur.photo.regularisation.REGULARISERS`).
        max_frames: use at most this many frames, the nearest in time to the reference first.
        time_budget: seconds for the iterations by the estimate of the first one; frames beyond
            it (the farthest first) are left out, with a decision saying so. ``None``: no limit.
        robust: Cauchy weights per pixel (a frame that disagrees loses weight where it
            disagrees); ``False``: every visible pixel weighs 1.
        grid: ``(gh, gw)`` of each frame's PSF field.
        levels: coarser levels the solve starts from (each half the size of the next: the long
            blur's low frequencies converge there for a fraction of the cost); ``"auto"``: from
            the kernels' support (the single photo's rule,
            :func:`~torchdeblur.deconv.richardson_lucy.auto_levels`), ``0``: none.
        callback: ``callback(iteration, x)`` with the linear estimate ``(1, C, H, W)``.

    Returns:
        :class:`BurstRestoration`.

    Raises:
        ShapeError: frames of different sizes or channel counts, frames not the camera's size.
        InputValueError: one frame only, ``reference`` not one of the frames, ``frame_times`` not
            one per frame or not increasing, the reference outside the log, bad numbers (named).

    Warns:
        TorchDeblurWarning: frames outside the IMU log are left out (named).
    """
    seconds: Dict[str, float] = {}
    t0 = time.perf_counter()
    stack, infos = read_burst(frames)
    n = stack.shape[0]
    if n < 2:
        raise InputValueError(f"`frames` must hold at least two frames (a burst), got {n}; restore a single photo "
                              "with td.restore")
    if tuple(stack.shape[-2:]) != tuple(camera.image_size):
        raise ShapeError(f"`frames` are {tuple(stack.shape[-2:])} (H, W) but the camera is for {camera.image_size}")
    num_iter = check_int(num_iter, "num_iter", minimum=1)
    if max_frames is not None:
        max_frames = check_int(max_frames, "max_frames", minimum=1)
    if time_budget is not None:
        time_budget = check_positive(time_budget, "time_budget")
    decisions: List[Decision] = []
    covered, reasons = BurstViews.covered(log, camera, frame_times, exposure_time, frame_times_at)
    if reasons:
        warnings.warn(f"frame(s) {', '.join(map(str, reasons))} are left out of the burst: they lie outside the IMU log "
                      f"(first: {next(iter(reasons.values()))})", TorchDeblurWarning, stacklevel=2)
    if reference is None:
        if not covered:
            raise InputValueError(f"no frame lies inside the IMU log: {next(iter(reasons.values()))}")
        probe = BurstViews(log, camera, frame_times, exposure_time, covered[0], frame_times_at=frame_times_at, grid=(1, 1),
                           frames=covered)
        blur = {j: probe.view(j).blur_px for j in covered}
        reference = min(blur, key=blur.get)
        decisions.append(Decision("reference", reference, f"the shortest blur of the burst ({blur[reference]:.1f} px; "
                                  + ", ".join(f"frame {j} {b:.0f} px" for j, b in blur.items()) + ")"))
    else:
        reference = _check_reference(reference, n)
        if reference in reasons:
            raise InputValueError(f"`reference` frame {reference} lies outside the IMU log: {reasons[reference]}")
        decisions.append(Decision("reference", reference, "given"))
    order = sorted((j for j in covered if j != reference), key=lambda j: abs(j - reference))
    if max_frames is not None and len(order) > max_frames - 1:
        dropped = order[max_frames - 1:]
        order = order[:max_frames - 1]
        reasons.update({j: f"max_frames = {max_frames}" for j in dropped})
    if not order:
        raise InputValueError("no other frame of the burst lies inside the IMU log: restore the reference with td.restore")
    linearise = resolve_linear(linear, None if infos is None else infos[reference])
    used_frames = [reference] + order
    views = BurstViews(log, camera, frame_times, exposure_time, reference, frame_times_at=frame_times_at, grid=grid,
                       frames=used_frames)
    y = stack.to(torch.float32)
    y = srgb_to_linear(y) if linearise else y
    trusted = {j: saturation_mask(y[j:j + 1], "auto") for j in used_frames}  # None where nothing is clipped
    seconds["views"] = time.perf_counter() - t0
    sigma = float(noise_level(y[reference:reference + 1]).max())
    support = max(views.view(j).field.kernel_size for j in used_frames)
    if levels == "auto":
        levels = auto_levels((support, support))
    else:
        levels = check_int(levels, "levels", minimum=0)
    if weight is None:
        weight = REGULARISERS["richardson_lucy"](sigma)["weight"]
        decisions.append(Decision("prior", f"TV {weight:.4f}", f"the single photo's rule from the reference's noise "
                                  f"{sigma * 255:.2f}/255, against {len(order) + 1} frames' data"))
    else:
        weight = check_positive(weight, "weight", strict=False)
        decisions.append(Decision("prior", f"TV {weight:.4f}", "given"))
    t1 = time.perf_counter()
    init = None
    h, w = camera.image_size
    for level in range(levels, 0, -1):  # a coarse start: the long blur's low frequencies for a fraction of the cost
        size = (max(1, round(h / 2 ** level)), max(1, round(w / 2 ** level)))
        coarse = BurstViews(log, camera.resized(size), frame_times, exposure_time, reference, frame_times_at=frame_times_at,
                            grid=grid, frames=used_frames)
        yl = F.interpolate(y, size=size, mode="area")
        tl = {j: saturation_mask(yl[j:j + 1], "auto") for j in used_frames}
        start = None if init is None else F.interpolate(init, size=size, mode="bilinear", align_corners=False)
        count = COARSEST_ITER if level == levels else COARSE_ITER
        init = _iterate(coarse, yl, tl, reference, order, weight, count, robust, sigma, None,
                        [], None, init=start)[0]
    if levels:
        decisions.append(Decision("levels", levels, (
            f"kernels up to {support} px: started from {levels} coarser level(s) (1/{2 ** levels} to 1/2 size, "
            f"{COARSEST_ITER} iterations at the coarsest, {COARSE_ITER} at the others)")))
        init = F.interpolate(init, size=(h, w), mode="bilinear", align_corners=False)
    x, used, wmeans, gains = _iterate(views, y, trusted, reference, order, weight, num_iter, robust, sigma, time_budget,
                                      decisions, callback, init=init)
    seconds["deconvolution"] = time.perf_counter() - t1
    for j in order:
        if j not in used:
            reasons[j] = "over the time budget"
    decisions.append(Decision("frames", ", ".join(map(str, used)), (
        f"{len(used)} of {n}: " + ", ".join(f"frame {j} weight {wmeans[j]:.2f}" for j in used)
        + (f"; left out: {', '.join(f'{j} ({r})' for j, r in sorted(reasons.items()))}" if reasons else ""))))
    image = (linear_to_srgb(x.clamp(0, 1)) if linearise else x)[0]
    return BurstRestoration(image=image, reference=reference, frames=used, weights=wmeans, gains=gains,
                            decisions=decisions, seconds=seconds, left_out=dict(sorted(reasons.items())))


def _iterate(views: BurstViews, y: torch.Tensor, trusted: dict, k: int, order: List[int], weight: float, num_iter: int,
             robust: bool, sigma: float, time_budget: Optional[float], decisions: list, callback,
             init: Optional[torch.Tensor] = None):
    """The multi-frame Richardson-Lucy loop from ``init`` (default: the reference frame); returns
    ``(x, frames used, mean weights, gains)``."""
    eps = torch.finfo(y.dtype).eps
    frames = [k] + list(order)
    data = {j: y[j:j + 1] for j in frames}
    see = {j: views.visible(j) for j in frames}
    w = {j: see[j].expand_as(data[j]).clone() for j in frames}
    gain = {j: torch.ones(1, y.shape[1], 1, 1, dtype=y.dtype) for j in frames}
    x = (data[k] if init is None else init).clamp_min(eps).clone()
    noise = {j: max(float(noise_level(data[j]).max()), 1e-4) for j in frames}

    def norm_of(fs):
        total = torch.zeros_like(x)
        for j in fs:
            total += gain[j] * views.adjoint(w[j], j)
        return total

    norm = None
    for it in range(num_iter):
        start = time.perf_counter()
        point = x
        refresh = robust and it >= ROBUST_FROM and (it - ROBUST_FROM) % ROBUST_EVERY == 0
        if robust and it == ROBUST_FROM:  # the warps corrected where the estimate's prediction says so (parallax)
            views = _realigned(views, point, data, see, trusted, k, frames[1:])
            see = {j: views.visible(j) for j in frames}
        step = torch.zeros_like(x)
        for j in frames:
            pred = views.forward(point, j)
            if refresh:  # the gains and the robust weights from the current prediction
                m = see[j]
                if j != k:
                    gain[j] = (_dot(pred * m, data[j]) / _dot(pred * m, pred).clamp_min(eps)).clamp(0.5, 2.0)
                    r = (data[j] - gain[j] * pred) / (ROBUST_SCALE * noise[j])
                    w[j] = m / (1.0 + r * r)
                norm = None
            ratio = data[j] / (gain[j] * pred).clamp_min(eps)
            if trusted.get(j) is not None:  # a clipped observation is a lower bound
                ratio = torch.lerp(ratio.clamp_min(1.0), ratio, trusted[j])
            step += gain[j] * views.adjoint(w[j] * ratio, j)
        if norm is None:
            norm = norm_of(frames)
            seen = norm > eps ** 0.5 * norm.amax(dim=(-2, -1), keepdim=True)
            norm = torch.where(seen, norm, torch.ones_like(norm))
        step.clamp_min_(0.0)
        denom = norm - weight * total_variation_curvature(point) if weight > 0 else norm
        x = point * step / torch.maximum(denom, 0.5 * norm)
        if callback is not None:
            callback(it, x)
        if it == 0 and time_budget is not None:
            per_frame = (time.perf_counter() - start) / len(frames)
            fit = max(1, int(time_budget / max(per_frame * num_iter, 1e-9)))
            if fit < len(frames):
                decisions.append(Decision("budget", f"{fit} frames", (
                    f"one iteration costs {per_frame:.2f} s per frame: {num_iter} iterations of {len(frames)} frames "
                    f"would take about {per_frame * num_iter * len(frames):.0f} s > {time_budget:g} s; the farthest in time left out")))
                frames = frames[:fit]
                norm = None
    means = {j: float((w[j] * see[j]).sum() / (see[j].sum() * y.shape[1]).clamp_min(1)) for j in frames}
    return x, frames, means, {j: gain[j].flatten().tolist() for j in frames}


def _realigned(views: BurstViews, x: torch.Tensor, data: dict, see: dict, trusted: dict, k: int,
               others: List[int]) -> BurstViews:
    """``views`` with each frame's warp corrected by the affine map that carries the estimate's
    prediction ``A_j x`` onto frame ``j`` (both blurred by frame ``j``'s own PSF: nothing is
    approximated), kept only where it lowers the frame's residual by :data:`REALIGN_GAIN`."""
    out = views
    for j in others:
        pred = views.forward(x, j)
        m = see[j] * (1.0 if trusted.get(j) is None else trusted[j])
        gain = _dot(pred * m, data[j]) / _dot(pred * m, pred).clamp_min(1e-12)
        before = float((((gain * pred - data[j]) ** 2) * m).sum())
        candidate = out.corrected(j, _align(gain * pred, data[j], m))
        if candidate is None:
            continue
        pred2 = candidate.forward(x, j)
        m2 = candidate.visible(j) * m
        after = float((((gain * pred2 - data[j]) ** 2) * m2).sum()) * float(m.sum()) / max(float(m2.sum()), 1.0)
        if after < (1 - REALIGN_GAIN) * before:
            out = candidate
    return out
