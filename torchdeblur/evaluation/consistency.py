"""A quality score that needs no ground truth: does the restoration of one frame predict the others?

Real photos come without their sharp scene. A burst (or consecutive video frames) on one gyro log
gives another check: the restoration ``x`` of the reference frame ``k``, carried to frame ``j``'s
viewpoint and blurred with frame ``j``'s own motion (:class:`~torchdeblur.forward.views.BurstViews`:
rotation per row band, rolling-shutter row times, in linear light), must predict frame ``j``. A
restoration that is too sharp (ringing), too soft (under-deconvolved) or made with the wrong PSFs
predicts it worse. Per neighbour ``j`` the score is

- the PSNR of the prediction against frame ``j`` (sRGB-encoded values, dB) after one gain per
  channel (exposure and white balance change between frames), and
- the correlation of their gradients,

both on a mask of the pixels the rotation model can predict, found **from the frames alone**
(never from the restoration, so that every candidate restoration is scored on the same pixels):
inside the reference's view, not clipped in either frame, and where the two frames agree with each
other once each is blurred by the other's PSF (the cross-blur test): parallax, moving objects and
occlusions fail it. Before that test the warps are corrected by an affine map fitted to the
cross-blurred frames (:meth:`~torchdeblur.forward.views.BurstViews.aligned`), which takes the
parallax of the camera's translation out where the scene is roughly one plane.

:class:`ConsistencyScorer` does the data's work once (views, alignment, masks) and scores any
number of candidates; :func:`consistency` scores one.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, List, Optional, Sequence

import torch
import torch.nn.functional as F

from ..deconv.saturation import SATURATION_LEVEL, dilate
from ..errors import InputValueError, ShapeError, TorchDeblurWarning
from .._check import as_float64_array, check_increasing
from ..forward.views import BurstViews, _check_reference
from ..photo.color import linear_to_srgb, resolve_linear, srgb_to_linear
from ..photo.io import read_burst
from ..viz import save_figure

__all__ = ["WORKING_SIDE", "Consistency", "ConsistencyScorer", "consistency"]

WORKING_SIDE = 1024
"""Longest side, pixels, at which the score is computed (frames and restoration resampled by area):
the cross-frame prediction is a low-frequency check, and a 1920 x 1440 frame costs a quarter."""
CROSS_WINDOW = 9
"""Side, working pixels, of the window over which the cross-blur disagreement is averaged."""
CROSS_FACTOR = 3.0
"""A window whose mean cross-blur disagreement exceeds this many times the median window's is
left out (the rotation model does not predict it)."""
MASK_DILATION = 4
"""Working pixels around a left-out pixel that are left out with it."""


@dataclass(frozen=True)
class Consistency:
    """How well a restoration of the reference frame predicts the other frames.

    Attributes:
        reference: the reference frame's index.
        frames: one dict per neighbour: ``index``, ``psnr_db``, ``gradient_correlation``,
            ``used`` (share of its pixels in the mask), ``gain`` (per channel), ``blur_px`` and
            ``motion_px`` (from the reference).
        psnr_db: the mean of the neighbours' PSNR.
        gradient_correlation: the mean of their gradient correlations.
        scale: the working scale (frames resampled by it).
        left_out: frames not scored, index -> why.
        images: per neighbour, ``(predicted, observed, mask)`` at the working scale (encoded
            ``(C, h, w)``, ``(h, w)`` bool), for figures.
    """

    reference: int
    frames: List[dict]
    psnr_db: float
    gradient_correlation: float
    scale: float
    left_out: Dict[int, str] = field(default_factory=dict)
    images: Dict[int, tuple] = field(default_factory=dict, repr=False, compare=False)

    def summary(self) -> str:
        """One line: the means and how many neighbours."""
        return (f"consistency of frame {self.reference}'s restoration with {len(self.frames)} other frame(s): "
                f"{self.psnr_db:.2f} dB, gradient correlation {self.gradient_correlation:.3f}")

    def table(self) -> str:
        """The per-neighbour table, markdown."""
        rows = ["| frame | blur px | motion px | pixels used | PSNR dB | gradient corr. |", "|---:|---:|---:|---:|---:|---:|"]
        for r in self.frames:
            rows.append(f"| {r['index']} | {r['blur_px']:.0f} | {r['motion_px']:.0f} | {r['used']:.0%} | "
                        f"{r['psnr_db']:.2f} | {r['gradient_correlation']:.3f} |")
        return "\n".join(rows)

    def plot(self, path, frame: Optional[int] = None) -> Path:
        """Draw one neighbour: predicted, observed and the mask (grey where left out).

        Args:
            path: image file to write (format from its suffix).
            frame: the neighbour (default: the first).
        """
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        j = self.frames[0]["index"] if frame is None else frame
        pred, obs, mask = self.images[j]
        fig, axes = plt.subplots(1, 3, figsize=(12, 3.6))
        for ax, img, title in zip(axes, (pred, obs), (f"frame {j} predicted from frame {self.reference}'s restoration",
                                                     f"frame {j} observed")):
            ax.imshow(img.permute(1, 2, 0).clamp(0, 1).numpy() if img.shape[0] == 3 else img[0].numpy(), cmap="gray")
            ax.set_title(title, fontsize=9)
        shown = obs.mean(0) * (0.35 + 0.65 * mask.to(obs.dtype))
        axes[2].imshow(shown.numpy(), cmap="gray", vmin=0, vmax=1)
        row = next(r for r in self.frames if r["index"] == j)
        axes[2].set_title(f"mask ({row['used']:.0%} used): {row['psnr_db']:.2f} dB", fontsize=9)
        for ax in axes:
            ax.axis("off")
        return save_figure(fig, path, dpi=110)


def _resample(x: torch.Tensor, size) -> torch.Tensor:
    """``(N, C, h, w)`` by area (or bilinearly up, for a frame already smaller)."""
    if tuple(x.shape[-2:]) == tuple(size):
        return x
    return F.interpolate(x, size=size, mode="area") if size[0] <= x.shape[-2] else F.interpolate(
        x, size=size, mode="bilinear", align_corners=False)


def _dilate_out(keep: torch.Tensor, radius: int) -> torch.Tensor:
    """``keep`` ``(1, 1, h, w)`` bool with every left-out pixel grown by ``radius``."""
    return ~dilate(~keep, radius)


class ConsistencyScorer:
    """The data's part of :func:`consistency`, done once: views of the burst, their alignment, the masks.

    Args: as :func:`consistency`, without ``restored``.

    Example:
        >>> import numpy as np
        >>> from torchdeblur.imu import ImuLog
        >>> from torchdeblur.motion.camera import Camera
        >>> t = np.arange(101) * 0.01
        >>> log = ImuLog(time=t, gyro=np.tile([0.0, 0.3, 0.1], (101, 1)))
        >>> cam = Camera(focal_length_px=200.0, image_size=(48, 64))
        >>> frames = torch.rand(3, 1, 48, 64, generator=torch.Generator().manual_seed(0))
        >>> scorer = ConsistencyScorer(frames, log, cam, [0.2, 0.25, 0.3], 0.01, reference=1)
        >>> sorted(r["index"] for r in scorer.score(frames[1]).frames)
        [0, 2]
    """

    def __init__(self, frames, log, camera, frame_times, exposure_time: float, reference: int, *,
                 linear="auto", frame_times_at: str = "start", neighbours: Optional[Sequence[int]] = None,
                 scale: Optional[float] = None, grid=(4, 6)):
        stack, infos = read_burst(frames)
        n = stack.shape[0]
        if n < 2:
            raise InputValueError(f"`frames` must hold at least two frames (the reference and a neighbour), got {n}")
        if tuple(stack.shape[-2:]) != tuple(camera.image_size):
            raise ShapeError(f"`frames` are {tuple(stack.shape[-2:])} (H, W) but the camera is for {camera.image_size}")
        t = as_float64_array(frame_times, "frame_times", ndim=1)
        if t.shape != (n,):
            raise ShapeError(f"`frame_times` must have shape (N,) = ({n},), one per frame, got {t.shape}")
        check_increasing(t, "frame_times", " (the frames must be given in time order)")
        reference = _check_reference(reference, n)
        self.linear = resolve_linear(linear, None if infos is None else infos[reference])
        self.full_shape = tuple(stack.shape[1:])
        covered, reasons = BurstViews.covered(log, camera, t, exposure_time, frame_times_at)
        if reference not in covered:
            raise InputValueError(f"`reference` frame {reference} lies outside the IMU log: {reasons[reference]}")
        wanted = [j for j in (range(n) if neighbours is None else neighbours) if j != reference]
        self.left_out = {j: reasons[j] for j in wanted if j in reasons}
        wanted = [j for j in wanted if j not in reasons]
        if self.left_out:
            warnings.warn(f"frame(s) {', '.join(map(str, self.left_out))} are not scored: they lie outside the IMU log "
                          f"(first: {next(iter(self.left_out.values()))})", TorchDeblurWarning, stacklevel=3)
        h, w = camera.image_size
        self.scale = min(1.0, WORKING_SIDE / max(h, w)) if scale is None else float(scale)
        size = (max(1, round(h * self.scale)), max(1, round(w * self.scale)))
        self.size = size
        cam = camera.resized(size) if size != (h, w) else camera
        if not wanted:
            raise InputValueError("no neighbour of the reference frame lies inside the IMU log: nothing to score against")
        self.views = BurstViews(log, cam, t, exposure_time, reference, frame_times_at=frame_times_at, grid=grid,
                                frames=wanted)
        self.reference, self.neighbours = reference, wanted
        encoded = _resample(stack.to(torch.float32), size)
        self.observed = encoded
        lin = srgb_to_linear(encoded) if self.linear else encoded
        clipped = (lin >= SATURATION_LEVEL).any(dim=1, keepdim=True)
        trusted = (~clipped).to(torch.float32)
        self.views = self.views.aligned(lin, trusted)
        self.masks = {j: self._mask(lin, trusted, j) for j in wanted}

    def _mask(self, lin: torch.Tensor, trusted: torch.Tensor, j: int) -> torch.Tensor:
        """``(1, 1, h, w)`` bool: frame ``j``'s pixels the rotation model predicts (from the frames only)."""
        v, k = self.views, self.reference
        keep = v.visible(j) > 0.5
        keep &= trusted[j:j + 1] > 0.5
        keep &= v.forward(1 - trusted[k:k + 1], j) < 1e-3 * v.blur(torch.ones_like(trusted[k:k + 1]), j)  # no clipped reference pixel blurs in
        a = v.forward(lin[k:k + 1], j)  # frame k carried to j and blurred by j's PSF
        b = v.blur(lin[j:j + 1], k)  # frame j blurred by k's PSF (on j's pixels)
        gain = (a * b * keep).sum(dim=(2, 3), keepdim=True) / (a * a * keep).sum(dim=(2, 3), keepdim=True).clamp_min(1e-12)
        diff = ((gain * a - b).abs().mean(dim=1, keepdim=True) * keep)
        window = F.avg_pool2d(diff, CROSS_WINDOW, stride=1, padding=CROSS_WINDOW // 2, count_include_pad=False)
        share = F.avg_pool2d(keep.to(torch.float32), CROSS_WINDOW, stride=1, padding=CROSS_WINDOW // 2, count_include_pad=False)
        local = window / share.clamp_min(1e-6)
        if bool(keep.any()):
            typical = float(local[keep].median())
            keep &= local <= CROSS_FACTOR * max(typical, 1e-6)
        return _dilate_out(keep, MASK_DILATION)

    def score(self, restored: torch.Tensor) -> Consistency:
        """The :class:`Consistency` of ``restored`` (``(C, H, W)`` or ``(1, C, H, W)``, the frames'
        size, channels and encoding; values are clipped to [0, 1])."""
        if not isinstance(restored, torch.Tensor):
            raise InputValueError(f"`restored` must be a tensor (C, H, W), got {type(restored).__name__}")
        x = restored.detach()
        if x.ndim == 3:
            x = x[None]
        if x.ndim != 4 or x.shape[0] != 1 or tuple(x.shape[1:]) != self.full_shape:
            raise ShapeError(f"`restored` must be one image of the frames' (C, H, W) = {self.full_shape}, got "
                             f"{tuple(restored.shape)}")
        if not x.is_floating_point():
            raise InputValueError(f"`restored` must be floating point in [0, 1], got dtype {x.dtype}")
        x = _resample(x.to(torch.float32).clamp(0, 1), self.size)
        lin = srgb_to_linear(x) if self.linear else x
        rows, images = [], {}
        for j in self.neighbours:
            pred = self.views.forward(lin, j)
            obs_enc = self.observed[j:j + 1]
            obs = srgb_to_linear(obs_enc) if self.linear else obs_enc
            m = self.masks[j].to(torch.float32)
            gain = (pred * obs * m).sum(dim=(2, 3), keepdim=True) / (pred * pred * m).sum(dim=(2, 3), keepdim=True).clamp_min(1e-12)
            pred = (gain * pred).clamp(0, 1)
            pred_enc = linear_to_srgb(pred) if self.linear else pred
            used = float(m.mean())
            mse = float(((pred_enc - obs_enc) ** 2 * m).sum() / (m.sum() * pred.shape[1]).clamp_min(1))
            rows.append({"index": j, "psnr_db": 10 * math.log10(1 / max(mse, 1e-12)),
                         "gradient_correlation": _gradient_correlation(pred_enc, obs_enc, self.masks[j]), "used": used,
                         "gain": gain.flatten().tolist(), "blur_px": self.views.view(j).blur_px,
                         "motion_px": self.views.view(j).motion_px})
            images[j] = (pred_enc[0], obs_enc[0], self.masks[j][0, 0])
        psnrs = [r["psnr_db"] for r in rows]
        corrs = [r["gradient_correlation"] for r in rows]
        return Consistency(self.reference, rows, sum(psnrs) / len(psnrs), sum(corrs) / len(corrs), self.scale,
                           dict(self.left_out), images)


def _gradient_correlation(a: torch.Tensor, b: torch.Tensor, mask: torch.Tensor) -> float:
    """Pearson correlation of the grey images' forward differences (both axes) where both pixels are masked in."""
    ga, gb = a.mean(dim=1), b.mean(dim=1)
    m = mask[:, 0]
    parts = []
    for dim in (-1, -2):
        da, db = torch.diff(ga, dim=dim), torch.diff(gb, dim=dim)
        keep = m.narrow(dim, 0, m.shape[dim] - 1) & m.narrow(dim, 1, m.shape[dim] - 1)
        parts.append((da[keep], db[keep]))
    va = torch.cat([p[0] for p in parts]).to(torch.float64)
    vb = torch.cat([p[1] for p in parts]).to(torch.float64)
    if va.numel() < 2:
        return float("nan")
    va, vb = va - va.mean(), vb - vb.mean()
    return float((va * vb).sum() / ((va * va).sum() * (vb * vb).sum()).sqrt().clamp_min(1e-30))


def consistency(restored, frames, log, camera, frame_times, exposure_time: float, reference: int, *, linear="auto",
                frame_times_at: str = "start", neighbours: Optional[Sequence[int]] = None, scale: Optional[float] = None,
                grid=(4, 6)) -> Consistency:
    """A reference-free quality score of a restored frame: how well it predicts the burst's other frames.

    Args:
        restored: the restoration of frame ``reference``, ``(C, H, W)`` or ``(1, C, H, W)``, in the
            frames' encoding (a restoration of a JPEG frame is sRGB-encoded, as
            :func:`~torchdeblur.restore` returns it).
        frames: ``(N, C, H, W)`` in [0, 1] or a list of image paths (the reference among them).
        log: :class:`~torchdeblur.imu.ImuLog` covering the frames.
        camera: :class:`~torchdeblur.motion.camera.Camera` of the frames (their size; the
            calibration in use).
        frame_times: ``(N,)`` increasing, seconds on the camera clock: each frame's first-row
            exposure start (or its middle, ``frame_times_at="middle"``).
        exposure_time: seconds.
        reference: the index of the restored frame in ``frames``.
        linear: ``"auto"`` (frames from files are sRGB-encoded and are linearised; tensors are
            taken as linear), ``True`` or ``False`` (:func:`~torchdeblur.photo.color.resolve_linear`).
        frame_times_at: ``"start"`` or ``"middle"``.
        neighbours: the frames to predict (default: every other one inside the log).
        scale: working scale (default: the longest side at :data:`WORKING_SIDE` px).
        grid: ``(gh, gw)`` of each frame's PSF field.

    Returns:
        :class:`Consistency` (per neighbour: PSNR after a gain per channel, gradient correlation,
        the mask's share; their means).

    Raises:
        ShapeError: frames of different sizes, ``restored`` not one of them in shape,
            ``frame_times`` not one per frame.
        InputValueError: ``frame_times`` not increasing (frames out of time order), ``reference``
            not an index of the frames or outside the log, no neighbour inside the log.

    Warns:
        TorchDeblurWarning: neighbours outside the IMU log are left out (named).
    """
    scorer = ConsistencyScorer(frames, log, camera, frame_times, exposure_time, reference, linear=linear,
                               frame_times_at=frame_times_at, neighbours=neighbours, scale=scale, grid=grid)
    return scorer.score(restored)
