"""The forward model: spatially-variant blur (efficient filter flow) and the exact projective blur.

:func:`spatially_variant_blur` applies a :class:`~torchdeblur.field.PSFField` (one PSF per cell
of a ``gh x gw`` grid) to an image by *efficient filter flow* (Hirsch et al. 2010), also known
as product convolution (Nagy and O'Leary 1998): a partition of unity of smooth, overlapping
windows ``w_ij`` centred on the cell centres splits the image into pieces; each piece is
convolved with its cell's PSF and the results are added::

    b = sum_ij K_ij * (w_ij . x)

Inside a window the PSF is its cell's; between two cell centres it is the windows' blend of the
neighbouring PSFs, so the field varies smoothly and no seams appear. The operator is linear;
:func:`spatially_variant_blur_adjoint` is its exact adjoint (a shipped test checks
``<A x, y> = <x, A^T y>`` to rounding). :func:`projective_blur` is the exact model the PSFs
approximate: the average of the sharp image warped by each homography of the exposure.

Accuracy: the windows weight the *input*, so each source pixel spreads by (a blend of) its
cells' PSFs, as its light does; with hat windows the error against :func:`projective_blur`
falls as the square of the cell size. One term does not: kernels that sum to 1 conserve flux,
whereas a warp conserves radiance, so the two differ by the homography's area change
``|det d(H p)/dp| = det H / w(p)^3`` (about 1 % near the edge of a 1024 px image after 0.02
rad about x or y at ``f = 3000`` px). Weighting each path point of a cell's kernel by it
removes that floor (``scripts/blur_fidelity.py``: 57.7 -> 64.4 dB at 6 x 8 cells).

Convention:
    Images are ``(B, C, H, W)``; ``u`` is the column, ``v`` the row, pixel centres at integers.
    Kernels are ``(gh, gw, k, k)`` or ``(B, gh, gw, k, k)``, ``k`` odd, zero displacement on
    ``(k // 2, k // 2)``; blurring is true convolution ``b(x) = sum_d K[c + d] I(x - d)``.
    Cell ``(i, j)`` has its centre at ``((j + 0.5) W / gw - 0.5, (i + 0.5) H / gh - 0.5)``.
    A homography ``H`` maps ``t0`` pixels to ``t`` pixels, so the image recorded at ``t`` is
    ``I_t(x) = I_t0(H^-1 x)``.

References:
    M. Hirsch, S. Sra, B. Schoelkopf, S. Harmeling, "Efficient filter flow for space-variant
    multiframe blind deconvolution", CVPR 2010.
    J. G. Nagy, D. P. O'Leary, "Restoring images degraded by spatially variant blur",
    SIAM J. Sci. Comput. 19(4), 1998.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from typing import Callable, Dict, Optional, Tuple, Union

import numpy as np
import torch
import torch.nn.functional as F
from kornia.filters import filter2d

from ._check import as_image_batch, check_choice, check_finite, check_int, check_type, choose
from .errors import InputTypeError, InputValueError, ProjectionError, ShapeError, TorchDeblurWarning
from .field import PSFField

__all__ = [
    "BORDER_TYPES",
    "WINDOWS",
    "AxisWindows",
    "partition_windows",
    "border_index",
    "FFT_FROM_KERNEL_SIZE",
    "spatially_variant_blur",
    "spatially_variant_blur_adjoint",
    "projective_blur",
    "SpatiallyVariantBlur",
]

BORDER_TYPES = ("reflect", "replicate", "circular", "constant")
"""Border types of every blur here: what the image is taken to be outside ``[0, H) x [0, W)``.

``reflect`` mirrors about the edge pixel (``x[-1] = x[1]``, as :func:`torch.nn.functional.pad`
and OpenCV's ``BORDER_REFLECT_101``), ``replicate`` repeats it, ``circular`` wraps around,
``constant`` is zero."""

# Kernel size from which method="auto" switches from direct convolution (kornia filter2d) to
# the FFT path, by compute dtype. Measured on 2 CPU threads (scripts/bench_blur.py, "method
# crossover" table, 768 x 1024 RGB, 3 x 4 grid): in float32 direct is faster up to k = 13;
# PyTorch's CPU float64 convolution has no fast kernel, so there FFT wins from k = 5 on.
FFT_FROM_KERNEL_SIZE = {torch.float32: 15, torch.float64: 5}


def _auto_method(k: int, dtype: torch.dtype, device: torch.device) -> str:
    if device.type != "cpu":  # GPUs convolve float64 fast too: use the float32 rule
        dtype = torch.float32
    return "fft" if k >= FFT_FROM_KERNEL_SIZE[dtype] else "direct"


# ----------------------------------------------------------------------------------------------
# windows
# ----------------------------------------------------------------------------------------------


def _ramp_linear(z: torch.Tensor) -> torch.Tensor:
    return z.clamp(0.0, 1.0)


def _ramp_cosine(z: torch.Tensor) -> torch.Tensor:
    return 0.5 - 0.5 * torch.cos(math.pi * z.clamp(0.0, 1.0))


WINDOWS: Dict[str, Callable[[torch.Tensor], torch.Tensor]] = {"hat": _ramp_linear, "cosine": _ramp_cosine}
"""Window shapes: the ramp with which one window hands over to the next.

``hat``: linear ramp; with ``overlap=1`` the windows are triangles from one cell centre to the
next (bilinear interpolation of the PSFs between cell centres). ``cosine``: raised-cosine ramp
(with ``overlap=1`` a Hann-like window; smooth, but it interpolates the PSFs less accurately,
see ``scripts/blur_fidelity.py``). ``overlap=0`` gives hard-edged (box) windows with either."""


@dataclass(frozen=True)
class AxisWindows:
    """A 1-D partition of unity over one image axis, as tiles of equal length.

    Window ``i`` is stored as ``weights[i]``, its values at the positions
    ``starts[i], starts[i] + 1, ..., starts[i] + length - 1`` (pixel indices along the axis;
    they may reach ``margin`` pixels beyond the image on either side). It is zero outside its
    ``support[i] = (lo, hi)`` (``lo <= p < hi``), which the tile contains. For every position
    ``p`` in ``[-margin, size + margin)`` the windows sum to one.

    Attributes:
        size: number of pixels along the axis (``H`` or ``W``).
        cells: number of windows (``gh`` or ``gw``).
        margin: how far the partition reaches beyond the image on each side.
        weights: ``(cells, length)`` window values on each tile.
        starts: ``(cells,)`` int64 position of each tile's first sample.
        support: ``cells`` pairs ``(lo, hi)``: where each window is non-zero.
        centres: ``(cells,)`` float64 cell centres (DESIGN section 3).

    Example:
        >>> rows = partition_windows(6, 2)            # 2 windows over 6 pixels
        >>> rows.dense()
        tensor([[1.0000, 1.0000, 0.6667, 0.3333, 0.0000, 0.0000],
                [0.0000, 0.0000, 0.3333, 0.6667, 1.0000, 1.0000]], dtype=torch.float64)
        >>> rows.support, rows.length
        (((0, 4), (2, 6)), 4)
    """

    size: int
    cells: int
    margin: int
    weights: torch.Tensor
    starts: torch.Tensor
    support: Tuple[Tuple[int, int], ...]
    centres: torch.Tensor

    @property
    def length(self) -> int:
        """Length of every tile, the longest support."""
        return int(self.weights.shape[-1])

    def positions(self) -> torch.Tensor:
        """``(cells, length)`` int64: the pixel position of each tile sample."""
        return self.starts[:, None] + torch.arange(self.length, device=self.starts.device)

    def dense(self) -> torch.Tensor:
        """``(cells, size + 2 * margin)``: every window at every position ``-margin ... size + margin - 1``."""
        out = torch.zeros(self.cells, self.size + 2 * self.margin, dtype=self.weights.dtype, device=self.weights.device)
        return out.scatter_add(1, self.positions() + self.margin, self.weights)


def partition_windows(
    size: int,
    cells: int,
    *,
    window: str = "hat",
    overlap: float = 1.0,
    margin: int = 0,
    dtype: torch.dtype = torch.float64,
    device: Optional[Union[str, torch.device]] = None,
) -> AxisWindows:
    """Smooth overlapping 1-D windows that sum to one, one per cell along an image axis.

    The 2-D windows of :func:`spatially_variant_blur` are products of these: with
    ``r = partition_windows(H, gh, ...)`` and ``c = partition_windows(W, gw, ...)``, window
    ``(i, j)`` at pixel ``(v, u)`` is ``r.dense()[i, v] * c.dense()[j, u]``, and the ``gh * gw``
    products again sum to one at every pixel. Per-region deconvolution uses the same windows to
    blend its regions.

    Window ``i`` is 1 around its cell centre ``c_i = (i + 0.5) size / cells - 0.5`` and hands
    over to its neighbour in a ramp centred on the cell boundary ``(c_i + c_{i+1}) / 2``. The
    ramp is ``overlap`` cell widths wide (``size / cells * overlap`` pixels): ``overlap=1``
    ramps from one centre to the next (with ``window="hat"``: triangles, i.e. bilinear
    interpolation of the PSFs between centres), ``overlap=0`` gives hard edges. The first and
    the last window stay 1 up to the image border and beyond it, into the ``margin``.

    Args:
        size: pixels along the axis, ``>= 1``.
        cells: number of windows, ``>= 1``.
        window: ramp shape, one of :data:`WINDOWS` (``"hat"``, ``"cosine"``).
        overlap: ramp width in cell widths, in ``[0, 1]``. Tiles are ``(1 + overlap) size /
            cells`` long, so the cost of the blur grows as ``(1 + overlap) ** 2``.
        margin: extend the partition this many pixels beyond each end (the blur uses the
            kernel radius, for the padded border).
        dtype, device: of ``weights`` (computed in float64, then cast).

    Returns:
        AxisWindows: tiles of equal length holding each window's support.

    Raises:
        InputValueError: unknown ``window``, ``overlap`` outside ``[0, 1]``, sizes < 1.

    Example:
        >>> w = partition_windows(37, 3, window="cosine", overlap=0.5, margin=2)
        >>> bool(torch.allclose(w.dense().sum(0), torch.ones(41, dtype=torch.float64)))
        True
    """
    size = check_int(size, "size", minimum=1)
    cells = check_int(cells, "cells", minimum=1)
    margin = check_int(margin, "margin", minimum=0)
    ramp = choose(WINDOWS, window, "window")
    if isinstance(overlap, bool) or not isinstance(overlap, (int, float, np.integer, np.floating)):
        raise InputTypeError(f"`overlap` must be a real number in [0, 1], got {type(overlap).__name__}")
    overlap = float(overlap)
    if not 0.0 <= overlap <= 1.0:
        raise InputValueError(f"`overlap` must be in [0, 1] (cell widths), got {overlap}")

    p = torch.arange(-margin, size + margin, dtype=torch.float64)
    spacing = size / cells
    boundaries = (torch.arange(1, cells, dtype=torch.float64)) * spacing - 0.5
    width = overlap * spacing
    if width > 0:
        steps = ramp((p[None, :] - boundaries[:, None]) / width + 0.5)  # (cells - 1, P): 0 before, 1 after
    else:
        diff = p[None, :] - boundaries[:, None]
        steps = (diff > 0).to(torch.float64) + 0.5 * (diff == 0).to(torch.float64)
    ones = torch.ones(1, p.numel(), dtype=torch.float64)
    zeros = torch.zeros(1, p.numel(), dtype=torch.float64)
    upper = torch.cat([ones, steps])  # S_{b_{i-1}}, with S_{b_{-1}} = 1
    lower = torch.cat([steps, zeros])  # S_{b_i}, with S_{b_{cells-1}} = 0
    dense = upper - lower  # telescopes: sum over cells is exactly 1

    support = []
    centres = (torch.arange(cells, dtype=torch.float64) + 0.5) * spacing - 0.5
    for i in range(cells):
        nz = torch.nonzero(dense[i] > 0).flatten()
        if nz.numel():
            support.append((int(nz[0]) - margin, int(nz[-1]) + 1 - margin))
        else:  # a window with no pixel (more cells than pixels): empty, placed at its centre
            c = int(min(max(round(float(centres[i])), -margin), size + margin - 1))
            support.append((c, c))
    length = max(1, max(hi - lo for lo, hi in support))
    starts = [min(max(lo, -margin), size + margin - length) for lo, _ in support]
    idx = torch.tensor(starts, dtype=torch.int64)[:, None] + margin + torch.arange(length)
    weights = torch.gather(dense, 1, idx)
    return AxisWindows(
        size=size,
        cells=cells,
        margin=margin,
        weights=weights.to(dtype=dtype, device=device),
        starts=torch.tensor(starts, dtype=torch.int64, device=device),
        support=tuple(support),
        centres=centres.to(device=device),
    )


# ----------------------------------------------------------------------------------------------
# borders as index maps (exact, any pad size, adjoint = index_add)
# ----------------------------------------------------------------------------------------------


def border_index(positions: torch.Tensor, size: int, border_type: str) -> torch.Tensor:
    """Map pixel positions (any integers) to indices of an axis of ``size`` pixels plus a zero slot.

    Padding an axis with a border rule is the gather ``x_ext[border_index(p, n, b)]`` where
    ``x_ext`` is the axis followed by one zero (index ``n``, used by ``constant``). As an index
    map it works for pads of any size (:func:`torch.nn.functional.pad` refuses a ``reflect``
    pad wider than the image) and its adjoint is the matching ``index_add``.

    Args:
        positions: int64 tensor of positions along the axis.
        size: ``n``, pixels along the axis.
        border_type: one of :data:`BORDER_TYPES`.

    Returns:
        int64 tensor like ``positions`` with values in ``[0, n]``.

    Example:
        >>> p = torch.arange(-3, 7)
        >>> border_index(p, 4, "reflect").tolist()
        [3, 2, 1, 0, 1, 2, 3, 2, 1, 0]
        >>> border_index(p, 4, "constant").tolist()
        [4, 4, 4, 0, 1, 2, 3, 4, 4, 4]
    """
    check_choice(border_type, BORDER_TYPES, "border_type")
    n = size
    if border_type == "reflect":
        if n == 1:
            return torch.zeros_like(positions)
        period = 2 * (n - 1)
        m = torch.remainder(positions, period)
        return torch.where(m < n, m, period - m)
    if border_type == "replicate":
        return positions.clamp(0, n - 1)
    if border_type == "circular":
        return torch.remainder(positions, n)
    inside = (positions >= 0) & (positions < n)
    return torch.where(inside, positions, torch.full_like(positions, n))


def _gather(x: torch.Tensor, dim: int, index: torch.Tensor) -> torch.Tensor:
    """``x`` extended by one zero along ``dim``, indexed by ``index`` along ``dim``."""
    pad = [0, 0] * (x.ndim - 1 - (dim % x.ndim)) + [0, 1]
    return F.pad(x, pad).index_select(dim, index)


def _scatter(src: torch.Tensor, dim: int, index: torch.Tensor, size: int) -> torch.Tensor:
    """Adjoint of :func:`_gather`: add ``src`` into ``size + 1`` slots along ``dim``, drop the last."""
    shape = list(src.shape)
    shape[dim] = size + 1
    out = torch.zeros(shape, dtype=src.dtype, device=src.device).index_add(dim, index, src)
    return out.narrow(dim, 0, size)


# ----------------------------------------------------------------------------------------------
# plan: windows, tiles, index maps and FFT sizes for one (image size, grid, k) combination
# ----------------------------------------------------------------------------------------------


def _fast_len(n: int) -> int:
    """Smallest even 13-smooth integer ``>= n`` (fast for MKL/pocketfft real transforms, measured)."""
    m = max(n, 2)
    while True:
        if m % 2 == 0:
            r = m
            for q in (2, 3, 5, 7, 11, 13):
                while r % q == 0:
                    r //= q
            if r == 1:
                return m
        m += 1


@dataclass(frozen=True)
class _Axis:
    """The cells of one axis whose tiles share an FFT length (edge tiles are shorter)."""

    cells: torch.Tensor  # (n,) int64 cell indices
    starts: Tuple[int, ...]  # tile starts, image coordinates (>= -R); output tiles start R earlier
    weights: torch.Tensor  # (n, L) window values on the tiles
    tile: int  # L
    out: int  # L + 2R
    nfft: int  # fast FFT length >= L + 2R


def _axis_plan(size: int, cells: int, radius: int, window: str, overlap: float, dtype, device) -> Tuple[_Axis, ...]:
    win = partition_windows(size, cells, window=window, overlap=overlap, margin=radius)
    dense = win.dense()
    groups: Dict[int, list] = {}
    for i, (lo, hi) in enumerate(win.support):
        groups.setdefault(_fast_len(max(1, hi - lo) + 2 * radius), []).append(i)
    plan = []
    for nfft, members in sorted(groups.items()):
        length = max(max(1, win.support[i][1] - win.support[i][0]) for i in members)
        starts = [min(max(win.support[i][0], -radius), size + radius - length) for i in members]
        weights = torch.stack([dense[i, s0 + radius:s0 + radius + length] for i, s0 in zip(members, starts)])
        plan.append(_Axis(torch.tensor(members, device=device), tuple(starts), weights.to(dtype=dtype, device=device),
                          length, length + 2 * radius, nfft))
    return tuple(plan)


def _compute_dtype(dtype: torch.dtype) -> torch.dtype:
    return dtype if dtype in (torch.float32, torch.float64) else torch.float32


_PAD_MODE = {"reflect": "reflect", "replicate": "replicate", "circular": "circular", "constant": "constant"}


def _pad_fits(radius: int, size: Tuple[int, int], border_type: str) -> bool:
    """Whether :func:`torch.nn.functional.pad` (and the slice-based adjoint) can pad by ``radius``."""
    n = min(size)
    return border_type in ("replicate", "constant") or (border_type == "reflect" and radius < n) or (
        border_type == "circular" and radius <= n)


def _pad(x: torch.Tensor, radius: int, border_type: str) -> torch.Tensor:
    """``P x``: ``(B, C, H, W)`` -> ``(B, C, H + 2R, W + 2R)`` by the border rule."""
    if radius == 0:
        return x
    h, w = x.shape[-2:]
    if _pad_fits(radius, (h, w), border_type):
        return F.pad(x, (radius,) * 4, mode=_PAD_MODE[border_type])
    rows = border_index(torch.arange(-radius, h + radius, device=x.device), h, border_type)
    cols = border_index(torch.arange(-radius, w + radius, device=x.device), w, border_type)
    return _gather(_gather(x, 2, rows), 3, cols)


def _fold_axis(y: torch.Tensor, dim: int, radius: int, n: int, border_type: str) -> torch.Tensor:
    """Adjoint of padding one axis by ``radius``: add each margin sample onto the pixel it copies."""
    out = y.narrow(dim, radius, n).clone()
    lo, hi = y.narrow(dim, 0, radius), y.narrow(dim, n + radius, radius)
    if border_type == "reflect":  # p = -m -> m, p = n - 1 + m -> n - 1 - m
        out.narrow(dim, 1, radius).add_(lo.flip(dim))
        out.narrow(dim, n - 1 - radius, radius).add_(hi.flip(dim))
    elif border_type == "replicate":
        out.narrow(dim, 0, 1).add_(lo.sum(dim, keepdim=True))
        out.narrow(dim, n - 1, 1).add_(hi.sum(dim, keepdim=True))
    elif border_type == "circular":
        out.narrow(dim, n - radius, radius).add_(lo)
        out.narrow(dim, 0, radius).add_(hi)
    return out  # constant: the margins were zeros, nothing flows back


def _pad_adjoint(y: torch.Tensor, radius: int, border_type: str, size: Tuple[int, int]) -> torch.Tensor:
    """``P^T y``: ``(B, C, H + 2R, W + 2R)`` -> ``(B, C, H, W)``."""
    if radius == 0:
        return y
    h, w = size
    if _pad_fits(radius, size, border_type):
        return _fold_axis(_fold_axis(y, 2, radius, h, border_type), 3, radius, w, border_type)
    rows = border_index(torch.arange(-radius, h + radius, device=y.device), h, border_type)
    cols = border_index(torch.arange(-radius, w + radius, device=y.device), w, border_type)
    return _scatter(_scatter(y, 3, cols, w), 2, rows, h)


def _windows_2d(rows: _Axis, cols: _Axis) -> torch.Tensor:
    return rows.weights[:, None, :, None] * cols.weights[None, :, None, :]  # (nr, nc, Lr, Lc)


def _group_kernels(kernels: torch.Tensor, rows: _Axis, cols: _Axis) -> torch.Tensor:
    return kernels.index_select(1, rows.cells).index_select(2, cols.cells)  # (Bk, nr, nc, k, k)


def _cut(xp: torch.Tensor, rows: _Axis, cols: _Axis, length: Tuple[int, int], offset: int,
         windows: Optional[torch.Tensor] = None) -> torch.Tensor:
    """Tiles ``(B, C, gh, gw, lr, lc)`` cut from a padded image: tile ``(i, j)`` starts at
    ``(starts_i + offset, starts_j + offset)``, optionally multiplied by its window (one pass)."""
    b, c = xp.shape[:2]
    lr, lc = length
    gh, gw = len(rows.starts), len(cols.starts)
    need_graph = torch.is_grad_enabled() and (xp.requires_grad or (windows is not None and windows.requires_grad))
    pieces = [] if need_graph else None
    out = None if need_graph else torch.empty(b, c, gh, gw, lr, lc, dtype=xp.dtype, device=xp.device)
    for i, r0 in enumerate(rows.starts):
        for j, c0 in enumerate(cols.starts):
            piece = xp[:, :, r0 + offset:r0 + offset + lr, c0 + offset:c0 + offset + lc]
            if need_graph:
                pieces.append(piece * windows[i, j] if windows is not None else piece)
            elif windows is not None:
                torch.mul(piece, windows[i, j], out=out[:, :, i, j])
            else:
                out[:, :, i, j].copy_(piece)
    if need_graph:
        return torch.stack(pieces, dim=2).view(b, c, gh, gw, lr, lc)
    return out


def _paste(canvas: torch.Tensor, t: torch.Tensor, rows: _Axis, cols: _Axis, offset: int) -> None:
    """Adjoint of :func:`_cut` (without windows): overlap-add tiles into ``canvas`` in place."""
    lr, lc = t.shape[-2:]
    for i, r0 in enumerate(rows.starts):
        for j, c0 in enumerate(cols.starts):
            canvas[:, :, r0 + offset:r0 + offset + lr, c0 + offset:c0 + offset + lc] += t[:, :, i, j]


def _conv_direct(t: torch.Tensor, kernels: torch.Tensor, adjoint: bool, radius: int) -> torch.Tensor:
    """Per-tile full convolution (forward) or valid correlation (adjoint) with kornia's filter2d."""
    b, c, gh, gw, h, w = t.shape
    k = kernels.shape[-1]
    kern = kernels[:, None].expand(b, c, gh, gw, k, k).reshape(-1, k, k)
    flat = t.reshape(-1, 1, h, w)
    if not adjoint:
        flat = F.pad(flat, (2 * radius,) * 4)
    out = filter2d(flat, kern, padding="valid", behaviour="corr" if adjoint else "conv")
    return out.view(b, c, gh, gw, out.shape[-2], out.shape[-1])


def _conv_fft(t: torch.Tensor, kernels: torch.Tensor, adjoint: bool, rows: _Axis, cols: _Axis) -> torch.Tensor:
    """Per-tile full convolution (forward) or valid correlation (adjoint) by FFT.

    With the kernel at ``[0, k)`` and the tile at ``[0, L)`` of an FFT of length
    ``N >= L + k - 1``, circular convolution equals the full linear convolution (no wrap), and
    multiplying by ``conj(K^)`` gives the valid correlation at ``[0, L)``: the exact adjoint.
    """
    s = (rows.nfft, cols.nfft)
    spec = torch.fft.rfft2(t, s=s)
    kspec = torch.fft.rfft2(kernels, s=s)[:, None]  # (Bk, 1, gh, gw, Nr, Nc // 2 + 1)
    kspec = kspec.conj() if adjoint else kspec
    spec = spec * kspec if (spec.requires_grad or kspec.requires_grad) else spec.mul_(kspec)
    out = torch.fft.irfft2(spec, s=s)
    h, w = (rows.tile, cols.tile) if adjoint else (rows.out, cols.out)
    return out[..., :h, :w]


_METHODS = ("auto", "fft", "direct")


def _image_batch(x, name: str):
    """:func:`as_image_batch` with a one-pass finiteness test: NaN/Inf make the sum non-finite;
    only then (or on overflow) the full count of :func:`check_finite` runs for the message."""
    check_type(x, torch.Tensor, name)
    if x.is_floating_point() and x.ndim in (2, 3, 4) and bool(torch.isfinite(x.sum(dtype=torch.float64))):
        if x.ndim == 4:
            return x, lambda y: y
        if x.ndim == 3:
            return x.unsqueeze(0), lambda y: y.squeeze(0)
        return x[None, None], lambda y: y[0, 0]
    return as_image_batch(x, name)


def _finite_or_raise(y: torch.Tensor, what: str) -> torch.Tensor:
    """Return ``y`` if it is finite (one-pass test), else raise naming what made it overflow."""
    if bool(torch.isfinite(y.sum(dtype=torch.float64))) or bool(torch.isfinite(y).all()):
        return y
    raise InputValueError(
        f"the result overflowed {y.dtype} (Inf/NaN): {what} too large for this dtype; scale them down "
        "(kernels and time weights normally sum to 1) or use float64"
    )


def _prepare(image, field, border_type, window, overlap, method, name):
    check_choice(border_type, BORDER_TYPES, "border_type")
    check_choice(method, _METHODS, "method")
    x, restore = _image_batch(image, name)
    if not isinstance(field, PSFField):
        raise InputTypeError(
            f"`field` must be a PSFField, got {type(field).__name__}; build one with PSFField.from_kernels(kernels, image_size)"
        )
    b, _, h, w = x.shape
    if tuple(field.image_size) != (h, w):
        raise ShapeError(
            f"`field` was built for image_size (H, W) = {tuple(field.image_size)}, but `{name}` has (H, W) = {(h, w)}"
        )
    kernels = field.kernels
    check_finite(kernels, "field.kernels")
    if bool((kernels < 0).any()):
        raise InputValueError(f"`field.kernels` must be non-negative, got minimum {float(kernels.min()):.3g}")
    if kernels.ndim == 5:
        if kernels.shape[0] != b:
            raise ShapeError(
                f"`field.kernels` has a batch of {kernels.shape[0]} fields (B, gh, gw, k, k) = {tuple(kernels.shape)}, "
                f"but `{name}` has a batch of {b} images; pass one field per image or an unbatched (gh, gw, k, k) field"
            )
    else:
        kernels = kernels[None]
    cdtype = _compute_dtype(x.dtype)
    x = x.to(cdtype)
    kernels = kernels.to(device=x.device, dtype=cdtype)
    if not bool(torch.isfinite(kernels).all()):
        raise InputValueError(
            f"`field.kernels` do not fit in {cdtype} (largest {float(field.kernels.abs().max()):.3g}), the image's "
            "compute dtype; scale them (kernels normally sum to 1) or pass a float64 image"
        )
    gh, gw, k = kernels.shape[1], kernels.shape[2], kernels.shape[-1]
    radius = k // 2
    rows = _axis_plan(h, gh, radius, window, overlap, cdtype, x.device)
    cols = _axis_plan(w, gw, radius, window, overlap, cdtype, x.device)
    if method == "auto":
        method = _auto_method(k, cdtype, x.device)
    return x, restore, kernels, rows, cols, radius, method, image.dtype


def spatially_variant_blur(
    image: torch.Tensor,
    field: PSFField,
    border_type: str = "reflect",
    window: str = "hat",
    overlap: float = 1.0,
    method: str = "auto",
) -> torch.Tensor:
    """Blur an image with a spatially-variant PSF field by efficient filter flow.

    ``b = sum_ij K_ij * (w_ij . P x)``: ``P`` extends the image beyond its border
    (``border_type``, once for the whole image), ``w_ij`` are the products of the 1-D windows
    of :func:`partition_windows` (a smooth partition of unity centred on the cell centres),
    ``*`` is true convolution with cell ``(i, j)``'s kernel, and the sum is cropped to the
    image. Each window's support is cut out as a tile and convolved with its kernel: directly
    (kornia ``filter2d``) for small kernels, by FFT at fast sizes for large ones; the results
    are overlap-added. Tiles of the same FFT size (the interior ones; edge tiles are shorter) of
    all images go through one batched call.

    Cost: the tiles cover ``(1 + overlap) ** 2`` times the image (plus the kernel margins), so
    at ``overlap=1`` the FFT work is about 3.5x one whole-image FFT convolution, at 0.5 about
    2x (``scripts/bench_blur.py``); accuracy against the exact projective blur is best at
    ``overlap=1`` with hat windows (``scripts/blur_fidelity.py``).

    A uniform field gives exactly one plain convolution of the padded image. Kernels are used
    as given: a kernel not summing to 1 changes the brightness (``PSFField.from_kernels`` warns).

    Args:
        image: ``(B, C, H, W)``, ``(C, H, W)`` or ``(H, W)`` float tensor; non-contiguous and
            channels-last layouts are accepted.
        field: :class:`~torchdeblur.field.PSFField` with ``image_size == (H, W)`` and kernels
            ``(gh, gw, k, k)`` (applied to every image) or ``(B, gh, gw, k, k)`` (one per image).
        border_type: one of :data:`BORDER_TYPES`.
        window: window ramp, one of :data:`WINDOWS`.
        overlap: window ramp width in cell widths, ``[0, 1]`` (see :func:`partition_windows`).
            ``1`` (default) is the most accurate; smaller is cheaper (tiles ``(1 + overlap)``
            cells wide per axis).
        method: ``"auto"`` (as measured on CPU: direct convolution with kornia's ``filter2d``
            for float32 kernels up to ``k = 13`` (float64: ``k = 3``), FFT for larger ones, see
            :data:`FFT_FROM_KERNEL_SIZE`), ``"fft"`` or ``"direct"``; all give the same
            result to rounding.

    Returns:
        Blurred image in the layout of ``image``, on its device and with its dtype (float16 and
        bfloat16 are computed in float32). Kernels are cast to the image's dtype and device.

    Raises:
        InputTypeError: ``image`` not a float tensor, ``field`` not a PSFField.
        ShapeError: ``field.image_size`` differs from the image's ``(H, W)``; batched field with
            a different batch size.
        InputValueError: NaN/Inf in ``image`` or kernels, negative kernels, unknown
            ``border_type``/``window``/``method``, ``overlap`` outside ``[0, 1]``; kernels
            that do not fit the image's dtype, or a result that overflows it (never Inf/NaN out).

    Convention:
        True convolution: a kernel with all its mass at ``(k // 2 + dv, k // 2 + du)`` moves
        the image by ``(du, dv)``: ``b(u, v) = x(u - du, v - dv)``. Window centres are the cell
        centres ``((j + 0.5) W / gw - 0.5, (i + 0.5) H / gh - 0.5)``. The windows weight the
        *input* (each source pixel spreads with the blend of its neighbouring cells' PSFs, as
        light from a scene point does), the Hirsch et al. form.

    References:
        Hirsch, Sra, Schoelkopf, Harmeling, "Efficient filter flow for space-variant multiframe
        blind deconvolution", CVPR 2010. Nagy, O'Leary, "Restoring images degraded by spatially
        variant blur", SIAM J. Sci. Comput. 1998.

    Example:
        >>> k = torch.zeros(2, 3, 5, 5); k[..., 2, 3] = 1.0      # every cell: shift right by 1
        >>> field = PSFField.from_kernels(k, (37, 53))
        >>> x = torch.rand(37, 53)
        >>> b = spatially_variant_blur(x, field, border_type="circular")
        >>> bool(torch.allclose(b, torch.roll(x, 1, dims=1), atol=1e-6))
        True
    """
    x, restore, kernels, rows, cols, radius, method, dtype = _prepare(
        image, field, border_type, window, overlap, method, "image"
    )
    h, w = x.shape[-2:]
    xp = _pad(x, radius, border_type)  # the border, once for the whole image
    # output tile (i, j) covers positions starts - R ...; the canvas starts at position -2R
    canvas = torch.zeros(x.shape[0], x.shape[1], h + 4 * radius, w + 4 * radius, dtype=x.dtype, device=x.device)
    for rg in rows:  # tiles grouped by FFT size: all tiles of a group in one batched call
        for cg in cols:
            t = _cut(xp, rg, cg, (rg.tile, cg.tile), radius, _windows_2d(rg, cg))
            kern = _group_kernels(kernels, rg, cg)
            out = _conv_fft(t, kern, False, rg, cg) if method == "fft" else _conv_direct(t, kern, False, radius)
            del t
            _paste(canvas, out, rg, cg, radius)
    y = canvas[:, :, 2 * radius:2 * radius + h, 2 * radius:2 * radius + w]
    return restore(_finite_or_raise(y.to(dtype), "`image` values or `field.kernels`"))


def spatially_variant_blur_adjoint(
    image: torch.Tensor,
    field: PSFField,
    border_type: str = "reflect",
    window: str = "hat",
    overlap: float = 1.0,
    method: str = "auto",
) -> torch.Tensor:
    """The exact adjoint (transpose) of :func:`spatially_variant_blur` with the same arguments.

    ``A^T y = P^T sum_ij w_ij . (K_ij (star) y)``: each output tile (the window's support grown
    by the kernel radius, zero outside the image) is correlated with its kernel ("valid"),
    weighted by its window and added back; ``P^T`` folds what lies beyond the border back onto
    the pixels it was copied from (``reflect``, ``replicate``, ``circular``) or drops it
    (``constant``). So ``<A x, y> = <x, A^T y>`` holds to rounding for every border type, which
    gradient-based deconvolution (Richardson-Lucy, Landweber, CG) relies on.

    Args:
        image: ``(B, C, H, W)``, ``(C, H, W)`` or ``(H, W)`` float tensor (``y``, in the output
            space of the blur).
        field, border_type, window, overlap, method: as in :func:`spatially_variant_blur`.

    Returns:
        ``A^T y`` in the layout, dtype and device of ``image``.

    Raises:
        As :func:`spatially_variant_blur`.

    Convention:
        As :func:`spatially_variant_blur`; for a uniform field in ``circular`` mode the adjoint
        is correlation with the kernel (convolution with the kernel flipped).

    Example:
        >>> k = torch.rand(2, 2, 5, 5); field = PSFField(k / k.sum((-2, -1), keepdim=True), (9, 11))
        >>> x, y = torch.rand(9, 11, dtype=torch.float64), torch.rand(9, 11, dtype=torch.float64)
        >>> lhs = (spatially_variant_blur(x, field) * y).sum()
        >>> rhs = (x * spatially_variant_blur_adjoint(y, field)).sum()
        >>> bool(torch.isclose(lhs, rhs, rtol=1e-12))
        True
    """
    y, restore, kernels, rows, cols, radius, method, dtype = _prepare(
        image, field, border_type, window, overlap, method, "image"
    )
    h, w = y.shape[-2:]
    yp = F.pad(y, (2 * radius,) * 4)  # adjoint of the crop: zeros outside the image
    acc = torch.zeros(y.shape[0], y.shape[1], h + 2 * radius, w + 2 * radius, dtype=y.dtype, device=y.device)
    for rg in rows:
        for cg in cols:
            t = _cut(yp, rg, cg, (rg.out, cg.out), radius)
            kern = _group_kernels(kernels, rg, cg)
            t = _conv_fft(t, kern, True, rg, cg) if method == "fft" else _conv_direct(t, kern, True, radius)
            _paste(acc, t * _windows_2d(rg, cg), rg, cg, radius)
    x = _pad_adjoint(acc, radius, border_type, (h, w))
    return restore(_finite_or_raise(x.to(dtype), "`image` values or `field.kernels`"))


# ----------------------------------------------------------------------------------------------
# exact projective blur
# ----------------------------------------------------------------------------------------------


def _fold(coord: torch.Tensor, n: int, border_type: str) -> torch.Tensor:
    """Fold sample coordinates so that bilinear sampling of the image padded by one pixel
    (with the same border rule) equals sampling the infinitely padded image."""
    if border_type == "reflect":
        if n == 1:
            return torch.zeros_like(coord)
        period = 2.0 * (n - 1)
        m = torch.remainder(coord, period)
        return torch.where(m <= n - 1, m, period - m)
    if border_type == "replicate":
        return coord.clamp(0.0, n - 1.0)
    if border_type == "circular":
        return torch.remainder(coord, float(n))
    return coord.clamp(-1.0, float(n))  # constant: beyond one pixel out everything is zero


def _affine(coef: torch.Tensor, uu: torch.Tensor, vv: torch.Tensor) -> torch.Tensor:
    """``coef[:, 0] u + coef[:, 1] v + coef[:, 2]`` over a grid: ``(n, 3)`` -> ``(n, rows, W)``."""
    coef = coef.to(uu.dtype)
    return (coef[:, 0, None, None] * uu + coef[:, 2, None, None]) + coef[:, 1, None, None] * vv


def _as_float64(x, name: str) -> torch.Tensor:
    if isinstance(x, np.ndarray):
        x = torch.from_numpy(x)
    check_type(x, torch.Tensor, name)
    if not (x.is_floating_point() or x.dtype in (torch.int32, torch.int64)):
        raise InputTypeError(f"`{name}` must be a real tensor or array, got dtype {x.dtype}")
    x = x.to(torch.float64)
    check_finite(x, name)
    return x


def _row_bands(rows, bands: int, h: int) -> list:
    if rows is None:
        edges = [int(math.ceil(r * h / bands)) for r in range(bands + 1)]  # band r: r H / R <= v < (r + 1) H / R
        return [(edges[r], edges[r + 1]) for r in range(bands)]
    edges = [int(e) for e in (rows.tolist() if isinstance(rows, (torch.Tensor, np.ndarray)) else rows)]
    if len(edges) != bands + 1 or edges[0] != 0 or edges[-1] != h or any(a >= b for a, b in zip(edges, edges[1:])):
        raise InputValueError(
            f"`rows` must be {bands + 1} increasing row edges from 0 to H = {h} (one band per homography set), got {edges}"
        )
    return [(edges[r], edges[r + 1]) for r in range(bands)]


def projective_blur(
    image: torch.Tensor,
    homographies,
    weights=None,
    *,
    border_type: str = "reflect",
    chunk: int = 8,
    rows=None,
) -> torch.Tensor:
    """The exact camera-shake blur: the time-weighted average of the image warped by each homography.

    ``b(x) = sum_s w_s I(H_s^-1 x)`` with bilinear interpolation: ``H_s`` maps ``t0`` pixels to
    pixels at time ``s``, so at ``t_s`` pixel ``x`` sees what ``t0``'s pixel ``H_s^-1 x`` saw.
    For a translation ``H = [[1, 0, du], [0, 1, dv], [0, 0, 1]]`` this is ``I(x - d)``, the
    PSF convention ``b(x) = sum_s w_s I(x - d_s)``; for translations the result equals
    :func:`spatially_variant_blur` with the bilinearly rasterised path as its kernel.

    Rolling shutter: ``homographies`` of shape ``(R, S, 3, 3)`` give each of ``R`` row bands its
    own set; band ``r`` covers rows ``r H / R <= v < (r + 1) H / R`` (or the edges in ``rows``).

    Args:
        image: ``(B, C, H, W)``, ``(C, H, W)`` or ``(H, W)`` float tensor.
        homographies: ``(S, 3, 3)`` or ``(R, S, 3, 3)`` tensor or array, ``t0`` pixels to ``t``
            pixels (integer pixel centres), applied to every image of the batch. Inverted in
            float64.
        weights: ``(S,)`` (or ``(R, S)``) non-negative time weights; ``None`` = ``1 / S`` each.
            Weights not summing to 1 are warned about and used as given.
        border_type: one of :data:`BORDER_TYPES`, the same rule as :func:`spatially_variant_blur`
            (reflect about the edge pixel by default).
        chunk: number of warps computed at once; memory is ``O(chunk * B * C * H * W)``.
        rows: ``None`` or ``R + 1`` increasing row edges ``0 = r_0 < ... < r_R = H`` of the bands.

    Returns:
        Blurred image in the layout, dtype and device of ``image``.

    Raises:
        ShapeError: ``homographies`` not ``(S, 3, 3)`` / ``(R, S, 3, 3)``; ``weights`` shape.
        ProjectionError: a homography whose inverse sends an image point to ``w <= 0``
            (behind the camera) or that is singular.
        InputValueError: NaN/Inf, negative weights, bad ``rows``, unknown ``border_type``;
            weights that overflow the image's dtype (never Inf/NaN out).

    Convention:
        Pixel centres at integers (``align_corners=True``, as
        :func:`kornia.geometry.transform.warp_perspective`). Border: sampling at any point
        equals bilinear sampling of the image padded by ``border_type`` (coordinates are folded).

    Example:
        >>> x = torch.rand(1, 1, 37, 53)
        >>> shift = torch.tensor([[[1.0, 0.0, 2.0], [0.0, 1.0, -1.0], [0.0, 0.0, 1.0]]])
        >>> b = projective_blur(x, shift, border_type="circular")
        >>> bool(torch.allclose(b, torch.roll(x, (-1, 2), dims=(2, 3)), atol=1e-5))
        True
    """
    check_choice(border_type, BORDER_TYPES, "border_type")
    chunk = check_int(chunk, "chunk", minimum=1)
    x, restore = _image_batch(image, "image")
    out_dtype = x.dtype
    cdtype = _compute_dtype(x.dtype)
    x = x.to(cdtype)
    b, c, h, w = x.shape

    hom = _as_float64(homographies, "homographies").to(x.device)
    if hom.ndim == 3:
        hom = hom[None]
    if hom.ndim != 4 or hom.shape[-2:] != (3, 3) or hom.shape[1] == 0:
        raise ShapeError(f"`homographies` must have shape (S, 3, 3) or (R, S, 3, 3), got {tuple(hom.shape)}")
    nb, s = hom.shape[:2]
    if weights is None:
        wts = torch.full((nb, s), 1.0 / s, dtype=torch.float64, device=x.device)
    else:
        wts = _as_float64(weights, "weights").to(x.device)
        if wts.ndim == 1 and wts.shape[0] == s:
            wts = wts[None].expand(nb, s)
        if tuple(wts.shape) != (nb, s):
            raise ShapeError(f"`weights` must have shape (S,) = ({s},) or (R, S) = ({nb}, {s}), got {tuple(wts.shape)}")
        if bool((wts < 0).any()):
            raise InputValueError(f"`weights` must be non-negative, got minimum {float(wts.min()):.3g}")
        if not bool(torch.isfinite(wts.to(cdtype)).all()):
            raise InputValueError(f"`weights` do not fit in {cdtype} (largest {float(wts.max()):.3g}); they normally sum to 1")
        if bool(((wts.sum(-1) - 1).abs() > 1e-3).any()):
            warnings.warn(
                f"`weights` do not sum to 1 (sums {wts.sum(-1).tolist()}); the blur changes brightness",
                TorchDeblurWarning,
                stacklevel=2,
            )
    bands = _row_bands(rows, nb, h)

    det = torch.linalg.det(hom)
    if bool((det.abs() <= torch.finfo(torch.float64).eps * hom.abs().amax((-2, -1)) ** 3).any()):
        raise ProjectionError("`homographies` must be invertible, got a singular 3x3 matrix")
    inv = torch.linalg.inv(hom)  # (R, S, 3, 3): t pixels -> t0 pixels

    # reflect / replicate / constant are grid_sample's reflection / border / zeros modes with
    # align_corners=True (pixel centres at integers); circular (and 1-pixel axes) go through a
    # one-pixel pad with the border rule and folded coordinates.
    native = border_type != "circular" and h > 1 and w > 1
    if native:
        src_img, mode = x, {"reflect": "reflection", "replicate": "border", "constant": "zeros"}[border_type]
        size_u, size_v, offset = w, h, 0.0
    else:
        rpad = border_index(torch.arange(-1, h + 1, device=x.device), h, border_type)
        cpad = border_index(torch.arange(-1, w + 1, device=x.device), w, border_type)
        src_img, mode = _gather(_gather(x, 2, rpad), 3, cpad), "border"  # (B, C, H + 2, W + 2)
        size_u, size_v, offset = w + 2, h + 2, 1.0

    out = torch.zeros_like(x)
    u = torch.arange(w, dtype=torch.float64, device=x.device)
    for r, (r0, r1) in enumerate(bands):
        if r1 <= r0:
            continue
        # behind-the-camera check at the band's corners (w is linear in x, so corners bound it)
        corners = torch.tensor([[0.0, r0, 1.0], [w - 1.0, r0, 1.0], [0.0, r1 - 1.0, 1.0], [w - 1.0, r1 - 1.0, 1.0]],
                               dtype=torch.float64, device=x.device)
        wz = torch.einsum("sij,pj->spi", inv[r], corners)[..., 2]
        if bool((wz <= 0).any()):
            bad = int(torch.nonzero((wz <= 0).any(-1))[0])
            raise ProjectionError(
                f"`homographies`[{r}, {bad}] sends image points behind the camera (w <= 0 for H^-1 x); "
                "scale each homography so that w > 0 over the image"
            )
        nrow = r1 - r0
        vv = torch.arange(r0, r1, dtype=cdtype, device=x.device)[None, :, None]
        uu = u.to(cdtype)[None, None, :]
        acc = torch.zeros(b, c, nrow, w, dtype=cdtype, device=x.device)
        for s0 in range(0, s, chunk):
            a = inv[r, s0:s0 + chunk]  # (n, 3, 3), float64
            n = a.shape[0]
            grid = torch.empty(n, nrow, w, 2, dtype=cdtype, device=x.device)
            den = _affine(a[:, 2], uu, vv)
            if native:  # normalised coordinate 2 u / (W - 1) - 1 = (2 / (W - 1) num - den) / den
                for axis, size in ((0, size_u), (1, size_v)):
                    coef = 2.0 / (size - 1) * a[:, axis] - a[:, 2]
                    torch.div(_affine(coef, uu, vv), den, out=grid[..., axis])
            else:
                for axis, (n_img, size) in enumerate(((w, size_u), (h, size_v))):
                    coord = _fold(_affine(a[:, axis], uu, vv) / den, n_img, border_type) + offset
                    grid[..., axis] = coord * (2.0 / (size - 1)) - 1.0
            grid = grid.view(1, n * nrow, w, 2).expand(b, -1, -1, -1)
            warped = F.grid_sample(src_img, grid, mode="bilinear", padding_mode=mode, align_corners=True)
            acc = acc + torch.einsum("bcnhw,n->bchw", warped.view(b, c, n, nrow, w), wts[r, s0:s0 + chunk].to(cdtype))
        out[:, :, r0:r1] = acc
    return restore(_finite_or_raise(out.to(out_dtype), "`image` values or `weights`"))


# ----------------------------------------------------------------------------------------------
# module
# ----------------------------------------------------------------------------------------------


class SpatiallyVariantBlur(torch.nn.Module):
    """:func:`spatially_variant_blur` as a module, with its adjoint.

    The field's kernels are a buffer (they follow ``.to()``, are saved in the ``state_dict``);
    gradients flow to the image and, when ``kernels.requires_grad`` is set, to the kernels.

    Args:
        field: :class:`~torchdeblur.field.PSFField`, ``(gh, gw, k, k)`` or ``(B, gh, gw, k, k)``.
        border_type, window, overlap, method: as :func:`spatially_variant_blur`.

    Example:
        >>> blur = SpatiallyVariantBlur(PSFField.from_kernels(torch.ones(2, 2, 3, 3) / 9, (37, 53)))
        >>> blur(torch.rand(1, 3, 37, 53)).shape
        torch.Size([1, 3, 37, 53])
    """

    kernels: torch.Tensor

    def __init__(
        self,
        field: PSFField,
        border_type: str = "reflect",
        window: str = "hat",
        overlap: float = 1.0,
        method: str = "auto",
    ):
        super().__init__()
        if not isinstance(field, PSFField):
            raise InputTypeError(f"`field` must be a PSFField, got {type(field).__name__}")
        check_choice(border_type, BORDER_TYPES, "border_type")
        check_choice(method, _METHODS, "method")
        partition_windows(1, 1, window=window, overlap=overlap)  # validates window and overlap now
        self.register_buffer("kernels", field.kernels)
        self.image_size = tuple(field.image_size)
        self.border_type = border_type
        self.window = window
        self.overlap = overlap
        self.method = method

    @property
    def field(self) -> PSFField:
        """The field of the current kernels."""
        return PSFField(kernels=self.kernels, image_size=self.image_size)

    def _options(self) -> dict:
        return dict(border_type=self.border_type, window=self.window, overlap=self.overlap, method=self.method)

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        """Blur ``image`` ``(B, C, H, W)``; see :func:`spatially_variant_blur`."""
        return spatially_variant_blur(image, self.field, **self._options())

    def adjoint(self, image: torch.Tensor) -> torch.Tensor:
        """Apply the transpose; see :func:`spatially_variant_blur_adjoint`."""
        return spatially_variant_blur_adjoint(image, self.field, **self._options())

    def extra_repr(self) -> str:
        gh, gw = self.kernels.shape[-4:-2]
        return (f"grid=({gh}, {gw}), kernel_size={self.kernels.shape[-1]}, image_size={self.image_size}, "
                f"border_type={self.border_type!r}, window={self.window!r}, overlap={self.overlap}, method={self.method!r}")
