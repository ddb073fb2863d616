"""A burst seen from one of its frames: how the reference frame's sharp image makes every other frame.

The frames of a burst (a phone's burst or consecutive video frames) share one gyro log. The
latent image of the *reference* frame ``k`` is the scene as its rows saw it at the start of their
exposures. Frame ``j`` is that image carried to frame ``j``'s viewpoint and blurred by frame
``j``'s own PSF field. The carrying is rotation only and exact per pixel: pixel ``x`` of frame
``j``, on row ``v``, sees the ray ``R_j(v) K^-1 x`` (``R_j(v)`` the orientation at the start of
that row's exposure), and the reference saw that ray at ``K R_k(s)^T R_j(v) K^-1 x``, where ``s``
is that point's own row in the reference (:data:`ROW_ITERATIONS` fixed-point steps): a rolling
shutter on both sides.

``A_j x = blur_j(warp_j(x))``,  ``A_j^T y = warp_j^T(blur_j^T(y))``

with the engine's spatially-variant blur, the warp onto frame ``j``'s blur domain (its pixels and
the margins its kernels read beyond them), and the exact adjoint of the bilinear warp (its weights
spread back where they were read).
:class:`BurstViews` holds, per frame, each row's orientation and the field, and optionally a
small correction of the warp found from the frames themselves (:meth:`BurstViews.aligned`): the
rotation model leaves out the camera's translation, whose parallax on a near scene is a few
percent of the image motion, and a calibration's remaining error.

Convention:
    Frame times are the first row's exposure start on the camera clock (``camera.time_offset``
    maps them onto the log's); ``warp_j`` maps reference pixels to frame ``j`` pixels
    (``b(x) = x_ref(H^-1 x)``, :func:`~torchdeblur.forward.projective.projective_blur`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import List, Optional, Sequence, Tuple

import numpy as np
import torch
import torch.nn.functional as F

from .._check import as_float64_array, check_increasing, check_positive
from .._image import compute_dtype
from ..errors import ExposureError, InputValueError
from ..motion.camera import FRAME_TIMES_AT, exposure_start
from ..motion.motion import Motion
from ..psf.field import PSFField
from ..psf.paths import psf_field
from .engine import FieldOperator

__all__ = ["FRAME_TIMES_AT", "ROW_ITERATIONS", "BurstViews", "FrameView"]

ROW_ITERATIONS = 4
"""Fixed-point steps for the row (so the time) at which the other frame saw a pixel's ray, from
the pixel's own row; each shrinks the row's error by about the image's vertical speed times the
readout per row (0.2 for 250 px of blur in 20 ms and a 25 ms readout of 1080 rows). One homography
per band of rows, its reference row solved at the band's centre column, put that row 40 rows off
at the side of a 1920 x 1080 frame that rolled: 3-5 px of warp error, 21-24 dB on sharp frames."""
SOURCE_STEP = 8
"""Spacing, pixels, of the grid on which the warp's source points are computed exactly; bilinear
between them they stayed within 0.004 px of exact at 1920 x 1080 with 100-250 px of blur (the real
shake of the burst study), and a 12 MP frame's map takes 0.4 s where every pixel's took 11 s."""
ADJOINT_CHUNK = 2**20
"""Points at a time where the warp is built, sampled (its ``grid_sample`` grid made) and scattered
(its transpose): their float64 and int64 temporaries, several per point, are then tens of MB where a
12 MP frame's 13 M points at once made GBs (with them and the in-place burst loop the 12 MP 3-frame CLI restore peaked
at 5.2 GiB, 8.1 before)."""
SPECTRA_BUDGET = 2**28
"""Bytes of kernel spectra the views keep, all frames' together, the reference's built first (the
others' are made afresh per call): at 12 MP a 3 x 4 field's are about 0.1 GB a frame (the 3-frame
burst keeps two of its 103, 98 and 98 MB); at 1920 x 1080 a 4 x 6 field's are 27-64 MB, and the
burst study's 7-frame burst keeps six."""
ALIGN_LEVELS = 4
"""Pyramid levels (halvings) of the warp correction's Gauss-Newton, coarse to fine."""
ALIGN_STEPS = 12
"""Gauss-Newton steps per level."""
ALIGN_SIDE = 400
"""Longest side, pixels, of the finest level the correction is fitted at."""
ALIGN_LIMIT = 0.25
"""Largest correction accepted, as a share of the image diagonal's worth of motion: beyond it the
frames do not show the same scene (or the alignment diverged) and the warp is kept as the gyro gives it."""


@dataclass(frozen=True)
class FrameView:
    """One frame as the reference's latent image makes it.

    Attributes:
        index: the frame's index in the burst.
        orientations: ``(H, 3, 3)`` float64, the camera's orientation (camera to the burst's first
            exposure start) at the start of each row's exposure.
        field: the frame's own :class:`~torchdeblur.psf.field.PSFField` on its own pixels.
        blur_px: the longest path of that field, pixels.
        motion_px: how far the reference's centre moves to this frame, pixels.
        correction: ``(3, 3)`` float64 applied after the gyro's warp (frame pixel ``x`` reads
            the gyro's warp at ``C^-1 x``), found from the frames (:meth:`BurstViews.aligned`); the
            identity until then.
    """

    index: int
    orientations: np.ndarray
    field: PSFField
    blur_px: float
    motion_px: float
    correction: torch.Tensor


class BurstViews:
    """The frames of a burst as seen from its reference frame (see the module docstring).

    Args:
        log: :class:`~torchdeblur.imu.ImuLog` covering the frames.
        camera: :class:`~torchdeblur.motion.camera.Camera` of the frames (their size).
        frame_times: ``(N,)`` increasing, seconds on the camera clock.
        exposure_time: seconds, the same for every frame.
        reference: index ``k`` of the reference frame.
        frame_times_at: :data:`FRAME_TIMES_AT`: a time marks the first row's exposure start
            (default) or the exposure's middle (video timestamps often do).
        grid: ``(gh, gw)`` of each frame's PSF field.
        frames: indices to build (default: every frame); the others are left out.
        extended: the reference image reaches beyond the reference's pixels by the margins its
            own kernels read (:attr:`margins`, the masked border model of the single photo's
            solvers: light from beyond the frame's edge is estimated, not guessed); ``False``
            (default): the reference image is the frame's size, its edge replicated in its own blur.

    Attributes:
        margins: ``(top, bottom, left, right)`` pixels of the reference image beyond the
            reference's pixels (zero unless ``extended``).
        domain: ``(H', W')`` of the reference image every method takes: the frame's size plus
            :attr:`margins`.

    Raises:
        InputValueError, ShapeError: malformed times, exposure, reference (named).
        ExposureError: a frame to build lies outside the log (see :meth:`covered` to find them).

    Example:
        >>> from torchdeblur.imu import ImuLog
        >>> from torchdeblur.motion.camera import Camera
        >>> t = np.arange(101) * 0.01
        >>> log = ImuLog(time=t, gyro=np.tile([0.0, 0.5, 0.0], (101, 1)))
        >>> views = BurstViews(log, Camera(focal_length_px=100.0, image_size=(30, 40)), [0.2, 0.25, 0.3], 0.01, 1)
        >>> round(views.view(2).motion_px, 1), round(views.view(1).motion_px, 6)
        (2.5, 0.0)
    """

    def __init__(self, log, camera, frame_times, exposure_time: float, reference: int, *, frame_times_at: str = "start",
                 grid: Tuple[int, int] = (4, 6), frames: Optional[Sequence[int]] = None, extended: bool = False):
        t = as_float64_array(frame_times, "frame_times", ndim=1)
        if t.size < 2:
            raise InputValueError(f"`frame_times` must hold at least two frames (a burst), got {t.size}")
        check_increasing(t, "frame_times", " (the frames must be given in time order)")
        self.exposure_time = check_positive(exposure_time, "exposure_time")
        self.starts = exposure_start(t, self.exposure_time, frame_times_at)
        self.reference = _check_reference(reference, t.size)
        self.log, self.camera, self.grid = log, camera, grid
        wanted = list(range(t.size)) if frames is None else sorted(set(int(j) for j in frames) | {self.reference})
        a = float(self.starts[wanted].min()) + camera.time_offset
        b = float(self.starts[wanted].max()) + camera.time_offset + self.exposure_time + camera.readout_time
        motion = Motion(log, camera, (a, b))
        h, w = camera.image_size
        rows = np.arange(h, dtype=np.float64)
        orient = {j: motion.orientations(self.starts[j] + camera.time_offset + camera.row_delay(rows)) for j in wanted}
        centre = torch.tensor([[(w - 1) / 2, (h - 1) / 2]], dtype=torch.float64)
        self._views = {}
        for j in wanted:
            fld = psf_field(log, camera, (float(self.starts[j]), float(self.starts[j]) + self.exposure_time), grid=grid,
                            motion=motion)
            moved = self._carry(centre, orient[self.reference], orient[j])
            self._views[j] = FrameView(j, orient[j], fld, fld.meta["max_displacement_px"], float((moved - centre).norm()),
                                       torch.eye(3, dtype=torch.float64))
        self._ops, self._visible, self._samplers = {}, {}, {}
        self.margins = self._operator(self.reference, torch.float32).margins if extended else (0, 0, 0, 0)
        top, bottom, left, right = self.margins
        self.domain = (h + top + bottom, w + left + right)

    def _carry(self, uv: torch.Tensor, orient_a: np.ndarray, orient_b: np.ndarray,
               rows: Optional[torch.Tensor] = None) -> torch.Tensor:
        """``(n, 2)``: where frame ``b`` saw the rays that frame ``a`` saw at pixels ``uv`` ``(n, 2)``
        float64, given each frame's per-row orientations ``(H, 3, 3)``: ``a`` at the times of
        ``rows`` ``(n,)`` (default: ``uv``'s own rows) and ``b`` at the point's own row
        (:data:`ROW_ITERATIONS` fixed-point steps from ``a``'s row)."""
        kmat = torch.from_numpy(self.camera.K)
        rows = uv[:, 1] if rows is None else rows
        x = torch.cat([uv, torch.ones_like(uv[:, :1])], dim=1)
        ray = torch.einsum("nij,nj->ni", _at_rows(torch.from_numpy(orient_a), rows), torch.linalg.solve(kmat, x.T).T)
        to_b = kmat @ torch.from_numpy(orient_b).transpose(-1, -2)  # (H, 3, 3): a ray to b's pixel
        s = rows
        for _ in range(ROW_ITERATIONS + 1):
            q = torch.einsum("nij,nj->ni", _at_rows(to_b, s), ray)
            p = q[:, :2] / q[:, 2:3]
            s = p[:, 1]
        return p

    def _coarse_source(self, j: int, margins: Tuple[int, int, int, int]) -> Tuple[torch.Tensor, Tuple[int, int]]:
        """``((2, nv, nu) float64, (H', W'))``: where the pixels of frame ``j``'s grid extended by
        ``margins`` ``(top, bottom, left, right)`` (``H' = H + top + bottom``) read the reference,
        its correction applied first, exact on a grid of :data:`SOURCE_STEP` pixels; :func:`_rows_of`
        resamples it bilinearly onto every pixel (the map is smooth: a rotation's perspective and
        the rows' times)."""
        h, w = self.camera.image_size
        top, bottom, left, right = margins
        hh, ww = h + top + bottom, w + left + right
        cinv = torch.linalg.inv(self.view(j).correction)
        vc = torch.linspace(-top, h - 1 + bottom, max(2, math.ceil((hh - 1) / SOURCE_STEP) + 1), dtype=torch.float64)
        uc = torch.linspace(-left, w - 1 + right, max(2, math.ceil((ww - 1) / SOURCE_STEP) + 1), dtype=torch.float64)
        vv, uu = torch.meshgrid(vc, uc, indexing="ij")
        x = torch.stack([uu.reshape(-1), vv.reshape(-1), torch.ones(uu.numel(), dtype=torch.float64)], dim=1) @ cinv.T
        coarse = self._carry(x[:, :2] / x[:, 2:3], self.view(j).orientations, self.view(self.reference).orientations,
                             rows=vv.reshape(-1))
        return coarse.T.reshape(2, vc.numel(), uc.numel()), (hh, ww)

    # ----- what it holds -----

    @property
    def frames(self) -> List[int]:
        """The indices of the frames it built, in order (the reference among them)."""
        return sorted(self._views)

    def view(self, j: int) -> FrameView:
        """The :class:`FrameView` of frame ``j``."""
        if j not in self._views:
            raise InputValueError(f"frame {j} is not one of the burst's views {self.frames}")
        return self._views[j]

    @staticmethod
    def covered(log, camera, frame_times, exposure_time: float, frame_times_at: str = "start") -> Tuple[List[int], dict]:
        """``(indices, reasons)``: the frames whose exposure (all rows) the log covers, and why the
        others are not (:meth:`~torchdeblur.imu.ImuLog.require_span`'s message per index)."""
        t = as_float64_array(frame_times, "frame_times", ndim=1)
        starts = exposure_start(t, exposure_time, frame_times_at) + camera.time_offset
        kept, reasons = [], {}
        for j, s in enumerate(starts):
            try:
                log.require_span(s, s + exposure_time + camera.readout_time, name=f"frame {j}")
                kept.append(j)
            except ExposureError as exc:
                reasons[j] = str(exc)
        return kept, reasons

    # ----- the operator -----

    def pad(self, x: torch.Tensor) -> torch.Tensor:
        """A reference-sized image ``(B, C, H, W)`` on :attr:`domain`, its edge replicated into the margins."""
        top, bottom, left, right = self.margins
        return F.pad(x, (left, right, top, bottom), mode="replicate") if any(self.margins) else x

    def crop(self, x: torch.Tensor) -> torch.Tensor:
        """The reference's pixels ``(B, C, H, W)`` of an image on :attr:`domain`."""
        top, _, left, _ = self.margins
        h, w = self.camera.image_size
        return x[..., top:top + h, left:left + w]

    def _sampling(self, j: int, margins: Tuple[int, int, int, int]) -> _Bilinear:
        """Where each pixel of frame ``j``'s blur domain (its pixels and its kernels' ``margins``)
        reads the reference image (on :attr:`domain`); kept per frame until its warp changes."""
        if j not in self._samplers:
            shift = torch.tensor([self.margins[2], self.margins[0]], dtype=torch.float64)
            coarse, (hh, ww) = self._coarse_source(j, margins)
            step = max(1, ADJOINT_CHUNK // ww)  # rows at a time: the float64 map of a 12 MP frame at once is 0.2 GB a copy
            parts = [_Bilinear.points(_rows_of(coarse, (hh, ww), (r, min(r + step, hh))) + shift, self.domain)
                     for r in range(0, hh, step)]
            self._samplers[j] = _Bilinear(*(torch.cat(z) for z in zip(*parts)), size=self.domain, out_size=(hh, ww))
        return self._samplers[j]

    def warp(self, x: torch.Tensor, j: int) -> torch.Tensor:
        """``(B, C, H, W)``: the reference image ``x`` (on :attr:`domain`) carried to frame ``j``'s
        viewpoint, on frame ``j``'s pixels (zero outside the reference image); the reference itself
        is its own pixels."""
        if j == self.reference:
            return self.crop(x)
        cd = compute_dtype(x.dtype)
        op = self._operator(j, cd)
        return op.crop(self._sampling(j, op.margins).forward(x.to(cd))).to(x.dtype)

    def _operator(self, j: int, dtype: torch.dtype) -> FieldOperator:
        """Frame ``j``'s field as one engine operator per compute dtype, built once (its kernel spectra
        cached while all the frames' fit :data:`SPECTRA_BUDGET`, the reference's first)."""
        key = (j, dtype)
        if key not in self._ops:
            fld = self.view(j).field
            kept = sum(op.spectra_bytes for op in self._ops.values())
            self._ops[key] = FieldOperator(fld.kernels[None].to(dtype), fld.image_size, dtype=dtype,
                                           max_spectra_bytes=max(0, SPECTRA_BUDGET - kept))
        return self._ops[key]

    def blur(self, x: torch.Tensor, j: int) -> torch.Tensor:
        """Frame ``j``'s own blur of an image ``(B, C, H, W)`` on its pixels (the edge replicated beyond them):
        :func:`~torchdeblur.forward.blur.spatially_variant_blur` with the operator kept."""
        cd = compute_dtype(x.dtype)
        op = self._operator(j, cd)
        return op.forward(op.pad(x.to(cd), "replicate")).to(x.dtype)

    def blur_adjoint(self, y: torch.Tensor, j: int) -> torch.Tensor:
        """The exact adjoint of :meth:`blur`."""
        cd = compute_dtype(y.dtype)
        op = self._operator(j, cd)
        return op.pad_adjoint(op.adjoint(y.to(cd)), "replicate").to(y.dtype)

    def forward(self, x: torch.Tensor, j: int) -> torch.Tensor:
        """``A_j x``: frame ``j`` as the reference image ``x`` makes it. The reference is carried
        onto frame ``j``'s blur domain, its pixels and the margins its kernels read beyond them, so
        that what the reference saw past frame ``j``'s edge blurs in (replicating frame ``j``'s edge
        there put 20 dB errors within a blur length of it on a 300 px pan); the reference itself
        is its own blur (of its margins, where ``extended``; else of its replicated edge).

        ``x``: ``(B, C, H', W')`` on :attr:`domain`; returns ``(B, C, H, W)`` on frame ``j``'s pixels."""
        cd = compute_dtype(x.dtype)
        op = self._operator(j, cd)
        if j == self.reference:
            return op.forward(x.to(cd)).to(x.dtype) if any(self.margins) else self.blur(x, j)
        return op.forward(self._sampling(j, op.margins).forward(x.to(cd))).to(x.dtype)

    def adjoint(self, y: torch.Tensor, j: int) -> torch.Tensor:
        """``A_j^T y``, exact: ``(B, C, H, W)`` on frame ``j``'s pixels to :attr:`domain`."""
        cd = compute_dtype(y.dtype)
        op = self._operator(j, cd)
        if j == self.reference:
            return op.adjoint(y.to(cd)).to(y.dtype) if any(self.margins) else self.blur_adjoint(y, j)
        return self._sampling(j, op.margins).adjoint(op.adjoint(y.to(cd))).to(y.dtype)

    def visible(self, j: int, dtype=torch.float32) -> torch.Tensor:
        """``(1, 1, H, W)``: 1 where all of frame ``j``'s blur at a pixel comes from inside the reference image.

        :meth:`forward` of ones over the blur of ones: the field's blur of a constant image is
        not quite constant where the kernels change from cell to cell (a few percent for long blur).
        """
        if j not in self._visible:
            h, w = self.camera.image_size
            self._visible[j] = self.forward(torch.ones(1, 1, *self.domain), j) > (1 - 1e-3) * self.blur(torch.ones(1, 1, h, w), j)
        return self._visible[j].to(dtype)

    def release(self, j: int) -> None:
        """Drop frame ``j``'s cached warp (rebuilt when next used): a caller that moves on to a
        :meth:`corrected` copy lets the uncorrected one go."""
        self._samplers.pop(j, None)

    # ----- what the frames say -----

    def corrected(self, j: int, t: Optional[torch.Tensor]) -> Optional["BurstViews"]:
        """A copy whose frame ``j`` predictions are resampled by the affine ``t`` (``(3, 3)``: the
        prediction ``p`` becomes ``p(t x)``), or ``None`` for ``t = None`` (an alignment that failed)."""
        if t is None:
            return None
        out = object.__new__(BurstViews)
        out.__dict__.update(self.__dict__)
        out._views, out._visible = dict(self._views), {i: m for i, m in self._visible.items() if i != j}
        out._samplers = {i: m for i, m in self._samplers.items() if i != j}
        out._views[j] = replace(self._views[j], correction=torch.linalg.inv(t) @ self._views[j].correction)
        return out

    def aligned(self, frames: torch.Tensor, valid: Optional[torch.Tensor] = None) -> "BurstViews":
        """A copy whose warps carry a correction found from the frames themselves.

        For each frame ``j``, the *cross-blurred* images ``blur_j(warp_j(frame_k))`` and
        ``blur_k(frame_j)`` both show the scene blurred by both frames' PSFs (the PSF of frame ``k``
        taken on frame ``j``'s pixels, a close approximation where the fields vary slowly); an
        affine map between them is fitted by robust Gauss-Newton on an image pyramid
        (:data:`ALIGN_LEVELS`, :data:`ALIGN_STEPS`, Huber weights): the parallax of the camera's
        translation and the calibration's remaining error, the same for any restoration.

        Args:
            frames: ``(N, C, H, W)`` linear-light frames (the views' size).
            valid: ``(N, 1, H, W)`` pixels to use (e.g. not clipped), or ``None``.

        Returns:
            :class:`BurstViews` with each view's ``correction`` set (the reference's stays the identity).
        """
        out = self
        k = self.reference
        grey = frames.mean(dim=1, keepdim=True).to(torch.float32)
        for j in self.frames:
            if j == k:
                continue
            a = self.forward(self.pad(grey[k:k + 1]), j)
            b = self.blur(grey[j:j + 1], k)
            use = self.visible(j)
            if valid is not None:
                use = use * valid[j:j + 1] * (self.warp(self.pad(valid[k:k + 1].to(torch.float32)), j) > 0.999)
            out = out.corrected(j, _affine_alignment(a, b, use)) or out
        return out


class _Bilinear:
    """Bilinear sampling of an image at fixed points, and its exact transpose.

    Args:
        u, v: ``(H' W',)`` each, float32: where each output pixel (row-major) reads the input,
            in input pixels (:meth:`points`).
        size: ``(H, W)`` of the input.
        out_size: ``(H', W')`` of the output.

    The points are kept as float32 pixel coordinates only, 8 bytes a point (the 13 M points of a
    12 MP frame's blur domain: 0.1 GB, where corners, fractions and a cached ``grid_sample`` grid
    took 0.3 GB), and are the same points in every dtype (float32 rounds them by at most 2.5e-4 px below 8192 px).
    :meth:`forward` reads ``x`` at them with the four neighbours' bilinear weights, zero outside the
    input (``grid_sample``'s ``zeros`` with ``align_corners=True``, its grid made
    :data:`ADJOINT_CHUNK` points at a time); :meth:`adjoint` adds each output value back onto the
    same four input pixels with the same weights (a scatter, 5x faster than autograd's), so
    ``<forward(x), y> = <x, adjoint(y)>`` to the rounding of the weights in the input's dtype.
    """

    def __init__(self, u: torch.Tensor, v: torch.Tensor, *, size: Tuple[int, int], out_size: Tuple[int, int]):
        self.size, self.out_size = tuple(size), tuple(out_size)
        self.at = (u, v)

    @staticmethod
    def points(coords: torch.Tensor, size: Tuple[int, int]) -> tuple:
        """``(u, v)`` float32 of points ``coords`` ``(n, 2)`` float64 ``(u, v)`` pixels in an input of
        ``size`` ``(H, W)``, clamped to [-2, W + 1] x [-2, H + 1] (beyond it every neighbour is outside)."""
        h, w = size
        return coords[:, 0].clamp(-2, w + 1).to(torch.float32), coords[:, 1].clamp(-2, h + 1).to(torch.float32)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``(B, C, H, W) -> (B, C, H', W')``."""
        b, c = x.shape[:2]
        h, w = self.size
        out = x.new_empty(b, c, self.at[0].numel())
        for lo in range(0, out.shape[-1], ADJOINT_CHUNK):
            part = slice(lo, lo + ADJOINT_CHUNK)
            grid = torch.stack([self.at[0][part].to(torch.float64) * (2.0 / max(w - 1, 1)) - 1.0,
                                self.at[1][part].to(torch.float64) * (2.0 / max(h - 1, 1)) - 1.0], dim=-1)
            grid = grid.to(x.dtype).view(1, 1, -1, 2).expand(b, -1, -1, -1)
            out[..., part] = F.grid_sample(x, grid, mode="bilinear", padding_mode="zeros", align_corners=True)[:, :, 0]
        return out.view(b, c, *self.out_size)

    def adjoint(self, y: torch.Tensor) -> torch.Tensor:
        """``(B, C, H', W') -> (B, C, H, W)``, :data:`ADJOINT_CHUNK` points at a time."""
        b, c = y.shape[:2]
        h, w = self.size
        flat = y.reshape(b * c, -1)
        out = flat.new_zeros(b * c, h * w)
        for lo in range(0, flat.shape[1], ADJOINT_CHUNK):
            part = slice(lo, lo + ADJOINT_CHUNK)
            u, v = (a[part].to(y.dtype) for a in self.at)
            x0, y0 = torch.floor(u), torch.floor(v)
            fx, fy = u - x0, v - y0
            x0, y0 = x0.to(torch.int64), y0.to(torch.int64)
            values = flat[:, part]
            for dy, wy in ((0, 1 - fy), (1, fy)):
                for dx, wx in ((0, 1 - fx), (1, fx)):
                    xi, yi = x0 + dx, y0 + dy
                    inside = (xi >= 0) & (xi <= w - 1) & (yi >= 0) & (yi <= h - 1)
                    idx = torch.where(inside, yi * w + xi, 0)
                    out.scatter_add_(1, idx[None].expand(b * c, -1), values * torch.where(inside, wx * wy, 0))
        return out.view(b, c, h, w)


def _rows_of(coarse: torch.Tensor, size: Tuple[int, int], rows: Tuple[int, int]) -> torch.Tensor:
    """``(n W', 2)``: rows ``rows = (r0, r1)`` (``n = r1 - r0``) of the ``(2, nv, nu)`` map ``coarse``
    resampled bilinearly onto ``size = (H', W')`` (corners aligned), row-major: along the rows, then along each row."""
    (hh, ww), (r0, r1) = size, rows
    pos = torch.arange(r0, r1, dtype=torch.float64) * ((coarse.shape[1] - 1) / max(hh - 1, 1))
    i0 = pos.floor().long().clamp(0, coarse.shape[1] - 2)
    band = torch.lerp(coarse[:, i0], coarse[:, i0 + 1], (pos - i0)[None, :, None])  # (2, n, nu)
    return F.interpolate(band[None], size=(r1 - r0, ww), mode="bilinear", align_corners=True)[0].reshape(2, -1).T


def _at_rows(table: torch.Tensor, rows: torch.Tensor) -> torch.Tensor:
    """``(n, 3, 3)``: the per-row ``table`` ``(H, 3, 3)`` at fractional ``rows`` ``(n,)``, linear
    between rows (a row's step of rotation is ~1e-5 rad: linear is exact to its square) and carried
    on linearly beyond the first and last row, so that the map stays smooth across the frame's edge
    (a clamped time put a kink there, 0.5 px off in the interpolation of :meth:`BurstViews._source`)."""
    h = table.shape[0]
    i0 = rows.floor().long().clamp(0, max(h - 2, 0))
    f = (rows - i0)[:, None, None]
    return (1 - f) * table[i0] + f * table[(i0 + 1).clamp(max=h - 1)]


def _check_reference(reference, n: int) -> int:
    if isinstance(reference, bool) or not isinstance(reference, (int, np.integer)):
        raise InputValueError(f"`reference` must be the index of a frame (an int in [0, {n})), got {reference!r}")
    if not 0 <= int(reference) < n:
        raise InputValueError(f"`reference` must be the index of one of the {n} frames, in [0, {n}), got {reference}")
    return int(reference)


def _affine_alignment(a: torch.Tensor, b: torch.Tensor, use: torch.Tensor) -> Optional[torch.Tensor]:
    """``(3, 3)`` float64 affine ``T`` with ``a(T x) = b(x)`` on the pixels ``use``, or ``None``
    where it fails (too few pixels, or a correction past :data:`ALIGN_LIMIT`).

    ``a``, ``b``, ``use``: ``(1, 1, H, W)``. Forward-additive Gauss-Newton over a pyramid, the
    parameters in pixels of the full size (``T`` about the image centre).
    """
    h, w = a.shape[-2:]
    p = torch.zeros(6, dtype=torch.float64)  # (a11 - 1, a12, a21, a22 - 1, tx, ty) about the centre
    finest = 0
    while max(h, w) // 2 ** finest > ALIGN_SIDE:  # the correction is smooth: fitted on a few hundred pixels a side
        finest += 1
    for level in range(finest + ALIGN_LEVELS - 1, finest - 1, -1):
        s = 2 ** level
        if min(h, w) // s < 16:
            continue
        al, bl, ul = (F.avg_pool2d(z, s) if s > 1 else z for z in (a, b, use))
        ul = (ul > 0.999).to(al.dtype)
        hl, wl = al.shape[-2:]
        if float(ul.sum()) < 64:
            continue
        v, u = torch.meshgrid(torch.arange(hl, dtype=torch.float64), torch.arange(wl, dtype=torch.float64), indexing="ij")
        cu, cv = (wl - 1) / 2, (hl - 1) / 2
        x, y = u - cu, v - cv
        gy, gx = torch.gradient(al[0, 0].to(torch.float64))
        target = bl[0, 0].to(torch.float64)
        for _ in range(ALIGN_STEPS):
            m = p.clone()
            m[4:] /= s
            xs = (1 + m[0]) * x + m[1] * y + m[4] + cu
            ys = m[2] * x + (1 + m[3]) * y + m[5] + cv
            grid = torch.stack([xs / max(wl - 1, 1) * 2 - 1, ys / max(hl - 1, 1) * 2 - 1], dim=-1)[None].to(al.dtype)
            warped = F.grid_sample(al, grid, mode="bilinear", padding_mode="zeros", align_corners=True)[0, 0].to(torch.float64)
            inside = F.grid_sample(ul, grid, mode="bilinear", padding_mode="zeros", align_corners=True)[0, 0] > 0.999
            mask = inside & (ul[0, 0] > 0.999)
            if int(mask.sum()) < 64:
                return None
            gxw = F.grid_sample(gx[None, None].to(al.dtype), grid, align_corners=True)[0, 0].to(torch.float64)
            gyw = F.grid_sample(gy[None, None].to(al.dtype), grid, align_corners=True)[0, 0].to(torch.float64)
            r = (warped - target)[mask]
            jac = torch.stack([gxw * x, gxw * y, gyw * x, gyw * y, gxw / s, gyw / s], dim=-1)[mask]
            scale = 1.4826 * float((r - r.median()).abs().median()) + 1e-12
            wgt = torch.clamp(1.345 * scale / r.abs().clamp_min(1e-12), max=1.0)
            hess = jac.T @ (jac * wgt[:, None])
            step = torch.linalg.lstsq(hess + 1e-9 * torch.eye(6, dtype=torch.float64) * hess.diagonal().mean(),
                                      -(jac.T @ (wgt * r))[:, None]).solution[:, 0]
            p = p + step
            if float(step[4:].abs().max()) < 0.01 * s and float(step[:4].abs().max()) < 1e-5:
                break
    diag = math.hypot(h, w)
    if float(p[4:].norm()) > ALIGN_LIMIT * diag or float(p[:4].abs().max()) > ALIGN_LIMIT:
        return None
    cu, cv = (w - 1) / 2, (h - 1) / 2
    lin = torch.tensor([[1 + p[0], p[1]], [p[2], 1 + p[3]]], dtype=torch.float64)
    t = torch.eye(3, dtype=torch.float64)
    t[:2, :2] = lin
    t[:2, 2] = p[4:] + torch.tensor([cu, cv], dtype=torch.float64) - lin @ torch.tensor([cu, cv], dtype=torch.float64)
    return t
