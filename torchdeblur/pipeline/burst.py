"""One sharp photo from a burst: joint deconvolution of several blurred frames on one gyro log.

The latent image ``x`` of the reference frame ``k`` (its viewpoint, its rows' times) makes every
frame ``j`` as ``y_j ~ g_j A_j x`` (:class:`~torchdeblur.forward.views.BurstViews`: the warp to
frame ``j``, exact per pixel, then frame ``j``'s own PSF field; ``g_j`` a gain per channel, for
exposure and white balance). ``x`` reaches beyond the reference's pixels as far as its kernels
read (``extended`` views: the single photo's masked border, light from beyond the frame's edge
estimated, not guessed: on the burst study's 300 px pan the frame-sized ``x``, its edge
replicated, peaked at 18.80 dB at 10 iterations and fell after; extended it reaches 19.28 at 40
and 19.80 at 120). Each frame's blur has zeros where another's need not, and the noise of the
frames is independent: what one frame lost, another may hold. :func:`restore_burst`
maximises the joint Poisson likelihood with a total-variation prior by a multi-frame
Richardson-Lucy,

``x <- x . sum_j g_j A_j^T(w_j y_j / (g_j A_j x)) / (sum_j g_j A_j^T w_j - lambda div(grad x / |grad x|))``,

in linear light, with clipped pixels as lower bounds
(Whyte et al. 2014). The weights ``w_j`` are 0 where frame ``j`` does not see the reference's
view and robust elsewhere (Cauchy, from each frame's residual against its own effective noise, the
reference's kept at 1): a frame whose time stamp is off or that shows a moving object loses
weight where it disagrees. The prior's weight is the single photo's (from the effective noise, the
measured noise with the PSFs' uncertainty, :mod:`~torchdeblur.photo.regularisation`); more frames
mean more data against the same prior. ``accelerate`` extrapolates the iterates (Biggs and Andrews
1997, as :func:`~torchdeblur.deconv.richardson_lucy.richardson_lucy`, the total-variation
step's chatter damped).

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
from ..deconv.differences import total_variation_curvature
from ..deconv.richardson_lucy import ACCELERATE_TV_DAMPING, COARSE_ITER, COARSEST_ITER, _extrapolated, auto_levels
from ..deconv.saturation import saturation_mask
from ..errors import InputValueError, ShapeError, TorchDeblurWarning
from ..forward.views import BurstViews, _affine_alignment as _align, _check_reference
from ..photo.color import linear_to_srgb, resolve_linear, srgb_to_linear
from ..photo.io import read_burst
from ..photo.regularisation import PSF_UNCERTAINTY, REGULARISERS, effective_noise
from .plan import Decision

__all__ = ["BURST_ITERATIONS", "ROBUST_SCALE", "BurstRestoration", "restore_burst"]

BURST_ITERATIONS = 30
"""Multi-frame Richardson-Lucy iterations by default, not extrapolated (``accelerate=False``).
Extrapolated, the burst study's 1080 x 1920 bursts (``scripts/burst_study.py``'s setting, the
noise-only prior) pass the plain update's PSNR at 120 iterations in 40 on a steady pan (3 frames,
300 px of blur alike: 20.04 dB at 40, plain 19.29 at 40 and 19.81 at 120) but overshoot where the
frames' blurs differ (3-frame hand shake: 23.44 dB at 10, 22.61 at 20, 20.71 at 40)."""
ROBUST_SCALE = 6.0
"""Residual (its RMS over the channels), in multiples of a frame's own effective noise (its measured noise and the
PSFs' uncertainty), at which its Cauchy weight is one half."""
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
                  weight: Optional[float] = None, psf_uncertainty: float = PSF_UNCERTAINTY,
                  max_frames: Optional[int] = None, time_budget: Optional[float] = None, robust: bool = True,
                  grid=(3, 4), levels="auto", accelerate: bool = False, callback=None) -> BurstRestoration:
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
            reference's effective noise (its measured noise and ``psf_uncertainty``,
            :func:`~torchdeblur.photo.regularisation.effective_noise`;
            :data:`~torchdeblur.photo.regularisation.REGULARISERS`).
        psf_uncertainty: the fraction by which the PSFs' length may be off (the photo's default:
            calibrated gyros are commonly 20% off); ``0``: the measured noise alone (true PSFs).
            A real phone's processed frames can measure no noise at all (the iPhone video's
            read 0.00/255, which gave no prior).
        max_frames: use at most this many frames, the nearest in time to the reference first.
        time_budget: seconds for the iterations by the estimate of the first one; frames beyond
            it (the farthest first) are left out, with a decision saying so. ``None``: no limit.
        robust: Cauchy weights per pixel (a frame that disagrees loses weight where it
            disagrees); ``False``: every visible pixel weighs 1.
        grid: ``(gh, gw)`` of each frame's PSF field.
        accelerate: extrapolate the iterates (Biggs and Andrews 1997; see :data:`BURST_ITERATIONS`
            for where it pays: blurs alike, few distinct zeros, slow convergence).
        levels: coarser levels the solve starts from (each half the size of the next: the long
            blur's low frequencies converge there for a fraction of the cost); ``"auto"``: from
            the kernels' support (the single photo's rule,
            :func:`~torchdeblur.deconv.richardson_lucy.auto_levels`), ``0``: none.
        callback: ``callback(iteration, x)`` with a copy of the linear estimate ``(1, C, H, W)``.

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
    psf_uncertainty = check_positive(psf_uncertainty, "psf_uncertainty", strict=False)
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
                       frames=used_frames, extended=True)
    y = stack.to(torch.float32)
    del stack
    if linearise:  # frame by frame (each full-size copy of a burst is 0.15 GB a frame at 12 MP), in place where decoded here
        out = y if infos is not None else torch.empty_like(y)
        for j in range(n):
            out[j] = srgb_to_linear(y[j])
        y = out
    trusted = {j: _trusted(y[j:j + 1]) for j in used_frames}
    seconds["views"] = time.perf_counter() - t0
    support = max(views.view(j).field.kernel_size for j in used_frames)
    if levels == "auto":
        levels = auto_levels((support, support))
    else:
        levels = check_int(levels, "levels", minimum=0)
    known = {}  # the reference's effective noise at full size, where the prior's rule measured it
    if weight is None:
        mask = trusted[reference]
        eff, noise, psf = effective_noise(y[reference:reference + 1], views.view(reference).field, psf_uncertainty,
                                          "off" if mask is None else mask, blur=lambda z: views.blur(z, reference))
        weight = REGULARISERS["richardson_lucy"](float(eff.max()))["weight"]
        known[reference] = float(eff.max())
        decisions.append(Decision("prior", f"TV {weight:.4f}", (
            f"the single photo's rule from the reference's effective noise {float(eff.max()) * 255:.2f}/255 (fine-band "
            f"noise {float(noise.max()) * 255:.2f}/255, PSF uncertainty {psf_uncertainty:.0%} -> "
            f"{float(psf.max()) * 255:.2f}/255), against {len(order) + 1} frames' data")))
    else:
        weight = check_positive(weight, "weight", strict=False)
        decisions.append(Decision("prior", f"TV {weight:.4f}", "given"))
    t1 = time.perf_counter()
    init = last = None
    h, w = camera.image_size
    for level in range(levels, 0, -1):  # a coarse start: the long blur's low frequencies for a fraction of the cost
        size = (max(1, round(h / 2 ** level)), max(1, round(w / 2 ** level)))
        coarse = BurstViews(log, camera.resized(size), frame_times, exposure_time, reference, frame_times_at=frame_times_at,
                            grid=grid, frames=used_frames, extended=True)
        yl = F.interpolate(y, size=size, mode="area")
        tl = {j: _trusted(yl[j:j + 1]) for j in used_frames}
        start = None if init is None else _resampled(init, last, coarse)
        count = COARSEST_ITER if level == levels else COARSE_ITER
        init = _iterate(coarse, yl, tl, reference, order, weight, count, robust, psf_uncertainty, None,
                        [], None, init=start)[0]
        last = coarse
    if levels:
        decisions.append(Decision("levels", levels, (
            f"kernels up to {support} px: started from {levels} coarser level(s) (1/{2 ** levels} to 1/2 size, "
            f"{COARSEST_ITER} iterations at the coarsest, {COARSE_ITER} at the others)")))
        init = _resampled(init, last, views)
        del coarse, last, yl, tl  # the coarse levels' spectra, warps and frames (0.3 GB at 12 MP) are not used again
    x, used, wmeans, gains = _iterate(views, y, trusted, reference, order, weight, num_iter, robust, psf_uncertainty,
                                      time_budget,
                                      decisions, callback, init=init, accelerate=accelerate, noise=known)
    seconds["deconvolution"] = time.perf_counter() - t1
    for j in order:
        if j not in used:
            reasons[j] = "over the time budget"
    decisions.append(Decision("frames", ", ".join(map(str, used)), (
        f"{len(used)} of {n}: " + ", ".join(f"frame {j} weight {wmeans[j]:.2f}" for j in used)
        + (f"; left out: {', '.join(f'{j} ({r})' for j, r in sorted(reasons.items()))}" if reasons else ""))))
    x = views.crop(x)
    image = (linear_to_srgb(x.clamp(0, 1)) if linearise else x)[0]
    return BurstRestoration(image=image, reference=reference, frames=used, weights=wmeans, gains=gains,
                            decisions=decisions, seconds=seconds, left_out=dict(sorted(reasons.items())))


def _iterate(views: BurstViews, y: torch.Tensor, trusted: dict, k: int, order: List[int], weight: float, num_iter: int,
             robust: bool, psf_uncertainty: float, time_budget: Optional[float], decisions: list, callback,
             init: Optional[torch.Tensor] = None, accelerate: bool = False, noise: Optional[Dict[int, float]] = None):
    """The multi-frame Richardson-Lucy loop from ``init`` (on ``views.domain``, taken over: the first
    iterate, not a copy; default: the reference frame, its edge replicated); ``trusted``: each
    frame's unclipped pixels (:func:`_trusted`); ``noise``: frames' effective noise measured already
    (the others' measured here); returns ``(x on views.domain, frames used, mean weights, gains)``."""
    eps = torch.finfo(y.dtype).eps
    frames = [k] + list(order)
    data = {j: y[j:j + 1] for j in frames}
    see = {j: views.visible(j, torch.bool) for j in frames}  # the views' own masks, 1 byte a pixel
    w = dict(see)  # one channel: the visible pixels, then (but the reference's) the robust weights
    own = set()  # the frames whose weights are their own array
    gain = {j: torch.ones(1, y.shape[1], 1, 1, dtype=y.dtype) for j in frames}
    x = (views.pad(data[k]) if init is None else init).clamp_min_(eps)  # the caller's init becomes the estimate
    noise = {j: max(noise[j] if noise and j in noise else
                    float(effective_noise(data[j], views.view(j).field, psf_uncertainty,
                                          "off" if trusted.get(j) is None else trusted[j],
                                          blur=lambda z, j=j: views.blur(z, j))[0].max()), 1e-4) for j in frames}

    def norm_of(fs, total):  # into the last one's array where there is one
        total = torch.zeros_like(x) if total is None else total.zero_()
        for j in fs:
            total.addcmul_(views.adjoint(w[j].to(y.dtype), j), gain[j])
        return total

    norm = total = None
    x_prev = g1 = g2 = curv_prev = None
    for it in range(num_iter):
        start = time.perf_counter()
        point = _extrapolated(x, x_prev, g1, g2) if accelerate and g2 is not None else x
        refresh = robust and it >= ROBUST_FROM and (it - ROBUST_FROM) % ROBUST_EVERY == 0
        if robust and it == ROBUST_FROM:  # the warps corrected where the estimate's prediction says so (parallax)
            views = _realigned(views, point, data, see, trusted, k, frames[1:])
            see = {j: views.visible(j, torch.bool) for j in frames}
        step = torch.zeros_like(x)
        for j in frames:
            pred = views.forward(point, j)
            if refresh:  # the gains and the robust weights from the current prediction
                m = see[j]
                if j != k:
                    if j not in own:  # its own array from here on, refreshed in place
                        w[j] = torch.empty_like(m, dtype=y.dtype)
                        own.add(j)
                    gain[j] = _robust(pred, data[j], m, ROBUST_SCALE * noise[j], eps, w[j])
                norm = None
            # in place on this frame's own temporaries (each 0.15 GB at 12 MP)
            ratio = torch.div(data[j], pred.mul_(gain[j]).clamp_min_(eps), out=pred)
            if trusted.get(j) is not None:  # a clipped observation is a lower bound (in place, a channel at a time)
                for c in range(ratio.shape[1]):
                    r = ratio[:, c:c + 1]
                    torch.where(trusted[j], r, r.clamp_min(1.0), out=r)
            step.addcmul_(views.adjoint(ratio.mul_(w[j]), j), gain[j])
            del pred, ratio
        if norm is None:
            norm = total = norm_of(frames, total)
            norm.masked_fill_(norm <= eps ** 0.5 * norm.amax(dim=(-2, -1), keepdim=True), 1.0)  # pixels no frame sees
        step.clamp_min_(0.0)
        if weight > 0:
            curv = total_variation_curvature(point)
            if accelerate and curv_prev is not None:  # the explicit TV step's period-2 chatter averaged away
                curv = torch.lerp(curv, curv_prev, ACCELERATE_TV_DAMPING)
            curv_prev = curv.clone() if accelerate else None
            denom = curv.mul_(-weight).div_(norm).clamp_min_(-0.5).add_(1.0).mul_(norm)  # max(norm - weight curv, norm / 2)
            del curv
        else:
            denom = norm
        if accelerate:
            new = step.mul_(point).div_(denom)
            g2, g1, x_prev = g1, new - point, x
        else:  # into the estimate's own array (the caller's init is that array: no second image kept)
            new = point.mul_(step).div_(denom)
        del step, denom
        x = new
        if callback is not None:
            callback(it, views.crop(x).clone())
        if it == 0 and time_budget is not None:
            per_frame = (time.perf_counter() - start) / len(frames)
            fit = max(1, int(time_budget / max(per_frame * num_iter, 1e-9)))
            if fit < len(frames):
                decisions.append(Decision("budget", f"{fit} frames", (
                    f"one iteration costs {per_frame:.2f} s per frame: {num_iter} iterations of {len(frames)} frames "
                    f"would take about {per_frame * num_iter * len(frames):.0f} s > {time_budget:g} s; the farthest in time left out")))
                frames = frames[:fit]
                norm = None
    means = {j: float((w[j] * see[j]).sum() / see[j].sum().clamp_min(1)) for j in frames}
    return x, frames, means, {j: gain[j].flatten().tolist() for j in frames}


def _trusted(frame: torch.Tensor) -> Optional[torch.Tensor]:
    """A frame's unclipped pixels, ``(1, 1, H, W)`` bool (:func:`~torchdeblur.deconv.saturation.saturation_mask`'s
    0 / 1 at a byte a pixel), or ``None`` where nothing is clipped."""
    mask = saturation_mask(frame, "auto")
    return None if mask is None else mask > 0


def _robust(pred: torch.Tensor, data: torch.Tensor, m: torch.Tensor, scale: float, eps: float,
            out: torch.Tensor) -> torch.Tensor:
    """A frame's gain per channel ``(1, C, 1, 1)`` (least squares of ``data`` on ``pred`` over the
    visible ``m``, within [0.5, 2]) and, into ``out`` ``(1, 1, H, W)``, its Cauchy weights
    ``m / (1 + |r|^2 / C)``, ``r`` the residual over ``scale`` per channel: a pixel that disagrees
    loses weight in every channel. Channel by channel, one-channel temporaries (0.05 GB at 12 MP)."""
    gains = []
    out.zero_()
    for c in range(pred.shape[1]):
        p, y = pred[:, c:c + 1], data[:, c:c + 1]
        pm = p * m
        g = min(max(float((pm * y).sum()) / max(float((pm * p).sum()), eps), 0.5), 2.0)
        gains.append(g)
        r = torch.mul(p, g).sub_(y).div_(scale)
        out.addcmul_(r, r)
    out.div_(pred.shape[1]).add_(1.0).reciprocal_().mul_(m)
    return torch.tensor(gains, dtype=pred.dtype).view(1, -1, 1, 1)


def _resampled(x: torch.Tensor, src: BurstViews, dst: BurstViews) -> torch.Tensor:
    """An estimate on ``src.domain`` resampled onto ``dst.domain`` (the same frame at another size;
    each margin carried with the image, bilinear, the edge repeated beyond ``src``'s)."""
    axes = []
    for n_dst, n_src, size_dst, size_src, before_dst, before_src in (
            (dst.domain[1], src.domain[1], dst.camera.image_size[1], src.camera.image_size[1], dst.margins[2], src.margins[2]),
            (dst.domain[0], src.domain[0], dst.camera.image_size[0], src.camera.image_size[0], dst.margins[0], src.margins[0])):
        pos = (torch.arange(n_dst, dtype=torch.float64) - before_dst + 0.5) * (size_src / size_dst) - 0.5 + before_src
        axes.append(pos * (2.0 / max(n_src - 1, 1)) - 1.0)
    gy, gx = torch.meshgrid(axes[1], axes[0], indexing="ij")
    grid = torch.stack([gx, gy], dim=-1)[None].to(x.dtype).expand(x.shape[0], -1, -1, -1)
    return F.grid_sample(x, grid, mode="bilinear", padding_mode="border", align_corners=True)


def _realigned(views: BurstViews, x: torch.Tensor, data: dict, see: dict, trusted: dict, k: int,
               others: List[int]) -> BurstViews:
    """``views`` with each frame's warp corrected by the affine map that carries the estimate's
    prediction ``A_j x`` onto frame ``j`` (both blurred by frame ``j``'s own PSF: nothing is
    approximated), kept only where it lowers the frame's residual by :data:`REALIGN_GAIN`."""
    out = views
    for j in others:
        pred = views.forward(x, j)
        m = (see[j] if trusted.get(j) is None else see[j] & trusted[j]).to(data[j].dtype)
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
            views.release(j)  # the uncorrected warp is not used again (0.3 GB a frame at 12 MP)
    return out
