"""The spatially-variant operator engine: one tile driver for every field blur and its adjoint.

A :class:`~torchdeblur.field.PSFField` blurs by efficient filter flow (Hirsch et al. 2010),
``A x = crop(sum_ij K_ij * (w_ij . x))``: the windows ``w_ij`` of
:func:`~torchdeblur.windows.partition_windows` (a partition of unity centred on the cell
centres) cut the image into tiles, each tile is convolved with its cell's kernel and the
results are added. :class:`FieldOperator` is that operator on an *extended domain* (the image
plus the margin the kernels reach beyond it) with its exact adjoint. It is the only tile driver
of the package: :func:`~torchdeblur.blur.spatially_variant_blur` and its adjoint apply it to a
border-padded image, and every iterative field deconvolver iterates with it.

What the cost depends on, and what it does not:

- **Kernel support, measured.** The kernels are cropped to the bounding box of their non-zero
  entries (the union over the field), so a tile's transform is its window's support plus the
  path's actual extent, not plus ``k - 1`` (a 0.1 s hand shake fills a fraction of its ``k x k``
  box; a purely horizontal streak has one row).
- **Memory by chunks.** Tiles are transformed in chunks whose spectra fit ``max_bytes``
  (:data:`CHUNK_BYTES` by default), whatever the grid: a 24 x 32 field of 287 px kernels costs
  a chunk of tiles at a time, not the whole grid.
- **Kernel transforms cached.** The kernels' spectra are computed once per operator (up to
  :data:`SPECTRA_BYTES`; else once per chunk and call), so an iterative solver pays one FFT pair
  per tile for :meth:`FieldOperator.forward` and one for :meth:`FieldOperator.adjoint`.
- **Blocks where they are cheaper.** The domain can also be cut into *blocks*, the pieces
  between window centres where the same few windows overlap (:data:`TILINGS`). A block's
  contribution is ``K_ij * (w_ij . x)`` summed over its windows ``ij``, and the sum is taken in
  the Fourier domain, so each block costs one inverse transform. The windows are separable,
  ``w_ij = a_i(r) b_j(c)``, so the forward transforms share their first pass: one transform along
  the columns per column window ``j``, one along the rows per pair ``ij``. With hat windows at
  overlap 1 every interior point lies in four windows: windowed tiles transform it four times
  forwards and four times back, blocks about three times in all. At 12 MP with a 3 x 4 field of
  65 px kernels the blur took 1.04 s as blocks against 2.23 s as tiles, an operator built once
  (0.58 s FFT floor, 2 threads; ``scripts/results/bench_engine.md`` for a fresh one). Window
  tiles win on small images with many cells, where a block's few hundred pixels do not pay for
  its tensor operations; ``tiling="auto"`` picks the one with less work (:func:`transform_work`).
- **Batched.** Batch, channels and the tiles of a chunk go through one batched transform;
  tiles are cut (window applied in the same pass) and overlap-added as slices, one copy each.
- **Small kernels directly.** Below :data:`FFT_FROM_KERNEL_SIZE` (measured) a tile is
  convolved directly with kornia's ``filter2d`` instead.

Convention:
    Images ``(B, C, H, W)``. Kernels ``(Bk, gh, gw, k, k)`` (``Bk`` 1 or ``B``), true
    convolution ``b(x) = sum_d K[c + d] x(x - d)`` with ``c = (k // 2, k // 2)``. The domain is
    image rows ``-top ... H + bottom - 1`` and columns ``-left ... W + right - 1``, stored as a
    ``(H + top + bottom, W + left + right)`` array (:attr:`FieldOperator.margins`).

References:
    M. Hirsch, S. Sra, B. Schoelkopf, S. Harmeling, "Efficient filter flow for space-variant
    multiframe blind deconvolution", CVPR 2010. J. G. Nagy, D. P. O'Leary, SIAM J. Sci. Comput.
    19(4), 1998.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
import warnings
from typing import Callable, Dict, Optional, Tuple

import numpy as np
import torch
import torch.nn.functional as F
from kornia.filters import filter2d

from ._check import as_image_batch, check_choice, check_int
from ._fft import fast_size, irfft2
from ._image import compute_dtype
from .errors import InputValueError, ShapeError, TorchDeblurWarning, user_stacklevel
from .field import cell_centres, field_kernels_for
from .windows import border_index, gather_padded, partition_windows

__all__ = ["BLOCK_OPERATIONS", "CALL_PIXELS", "CHUNK_BYTES", "FFT_FROM_KERNEL_SIZE", "REGION_WORK_LIMIT", "TILINGS", "BlurOperator", "FieldOperator", "deconvolve_regions", "filter_margin", "filter_regions", "filter_saving", "filter_work", "kernel_support", "region_grid", "region_length", "region_margin", "region_work", "support_radius", "transform_work"]

CHUNK_BYTES = 128 * 2**20
"""Default bound on the transforms of one chunk of tiles in flight (bytes): the engine's working
memory beyond its input, output and cached kernel spectra. Smaller chunks are also faster, up to
a point (the per-region hyper-Laplacian at 768 x 1024, 3 x 4 cells, 2 threads: 7.5 s at 512 MiB,
3.0 s at 128 MiB, 2.9-3.0 s at 64 and 32 MiB)."""

SPECTRA_BYTES = 2**30
"""Kernel spectra up to this size are cached by :class:`FieldOperator` for every later call
(a 3 x 4 field at 12 MP holds about 200 MB); larger ones are recomputed per chunk and call."""

FFT_FROM_KERNEL_SIZE = {torch.float32: 11, torch.float64: 3}
"""Kernel extent from which ``method="auto"`` convolves tiles by FFT instead of directly (kornia
``filter2d``), by compute dtype. Measured on 2 CPU threads (``scripts/bench_blur.py``, "method
crossover", 768 x 1024 RGB, 3 x 4 grid, the block tiling): in float32 direct is faster up to
k = 9 (0.035 s against 0.041 s), FFT from k = 11 (0.041 s against 0.043 s; at k = 13 0.042 s
against 0.054 s); PyTorch's
CPU float64 convolution has no fast kernel, so there FFT wins from k = 3 on (0.067 s against
0.076 s, 0.060 against 0.121 s in an earlier run; 1.50 s against 5.98 s at 12 MP; only on tiny
images is direct faster, 4.4 ms against 5.7 ms at 96 x 128). GPUs convolve float64 fast too: there the float32 rule is used."""

METHODS = ("auto", "fft", "direct")
"""How tiles are convolved: by FFT, directly, or chosen by :data:`FFT_FROM_KERNEL_SIZE`."""

TILINGS = ("auto", "windows", "blocks")
"""How :class:`FieldOperator` cuts its domain for the FFT: one tile per window (its support),
blocks between the window centres, or whichever has less work (:func:`transform_work`). Both
give the same operator to rounding; direct convolution always uses windows."""


def kernel_support(kernels: torch.Tensor) -> Tuple[Tuple[int, int], Tuple[int, int]]:
    """Bounding box of the non-zero entries of all kernels: ``((row0, row1), (col0, col1))``, half-open.

    Args:
        kernels: ``(..., k, k)``, not all zero.

    Example:
        >>> k = torch.zeros(2, 7, 7); k[0, 3, 1:5] = 1; k[1, 2, 3] = 1
        >>> kernel_support(k)
        ((2, 4), (1, 5))
    """
    mass = kernels.detach().abs().reshape(-1, *kernels.shape[-2:]).sum(0)
    rows = torch.nonzero(mass.sum(1) > 0).flatten()
    cols = torch.nonzero(mass.sum(0) > 0).flatten()
    if rows.numel() == 0:
        c = kernels.shape[-1] // 2
        return (c, c + 1), (c, c + 1)
    return (int(rows[0]), int(rows[-1]) + 1), (int(cols[0]), int(cols[-1]) + 1)


@dataclass(frozen=True)
class _Axis:
    """The tiles of one axis that share a length: domain indices, windows, transform length."""

    cells: torch.Tensor  # (n,) int64 cell indices
    starts: Tuple[int, ...]  # domain index of each tile's first sample
    weights: torch.Tensor  # (n, L) window values on the tiles
    nfft: int  # transform length >= L + extent - 1

    @property
    def length(self) -> int:
        return int(self.weights.shape[1])


def _axis_tiles(size: int, cells: int, before: int, after: int, extent: int, window: str, overlap: float,
                dtype, device) -> Tuple[_Axis, ...]:
    """Tiles of one axis over the domain ``[-before, size + after)``, grouped by transform length.

    A tile holds its window's support within the domain; tiles whose transforms have the same
    fast length form one group (the interior tiles; the edge ones are shorter), each group as
    long as its longest support.
    """
    margin = max(before, after)
    win = partition_windows(size, cells, window=window, overlap=overlap, margin=margin, dtype=torch.float64)
    dense = win.dense()[:, margin - before: margin + size + after]  # (cells, D): domain index 0 = position -before
    domain = size + before + after
    supports = []
    for i in range(cells):
        nz = torch.nonzero(dense[i] > 0).flatten()
        supports.append((int(nz[0]), int(nz[-1]) + 1) if nz.numel() else (0, 1))
    groups: Dict[int, list] = {}
    for i, (lo, hi) in enumerate(supports):
        groups.setdefault(fast_size(hi - lo + extent - 1), []).append(i)
    out = []
    for nfft, members in sorted(groups.items()):
        length = max(supports[i][1] - supports[i][0] for i in members)
        starts = torch.tensor([min(supports[i][0], domain - length) for i in members])
        index = starts[:, None] + torch.arange(length)
        weights = torch.gather(dense[members], 1, index)
        out.append(_Axis(torch.tensor(members, device=device), tuple(starts.tolist()),
                         weights.to(dtype=dtype, device=device), nfft))
    return tuple(out)


@dataclass(frozen=True)
class _Block:
    """A piece ``[start, stop)`` of one axis of the domain and the windows non-zero on it."""

    start: int
    stop: int
    cells: Tuple[int, ...]  # the windows that overlap the block
    weights: torch.Tensor  # (n, stop - start) their values on it
    nfft: int  # transform length >= stop - start + extent - 1


def _axis_blocks(size: int, cells: int, before: int, after: int, extent: int, window: str, overlap: float,
                 dtype, device) -> Tuple[_Block, ...]:
    """Blocks of one axis over the domain ``[-before, size + after)`` with the fewest transforms.

    The axis splits where the set of non-zero windows changes; consecutive pieces are merged
    into blocks by dynamic programming over ``sum (windows + 1) * nfft`` (each block transforms
    once per window forwards and once back), so a one-sample piece at a window's centre joins a
    neighbour instead of paying a transform padded by the kernel.
    """
    margin = max(before, after)
    win = partition_windows(size, cells, window=window, overlap=overlap, margin=margin, dtype=torch.float64)
    dense = win.dense()[:, margin - before: margin + size + after]
    active = (dense > 0).numpy()
    cuts = np.flatnonzero((active[:, 1:] != active[:, :-1]).any(0)) + 1
    bounds = [0, *cuts.tolist(), active.shape[1]]
    best, prev = [0.0] + [float("inf")] * (len(bounds) - 1), [0] * len(bounds)
    for e in range(1, len(bounds)):
        for s in range(e):
            n = int(active[:, bounds[s]: bounds[e]].any(1).sum())
            cost = best[s] + (n + 1) * fast_size(bounds[e] - bounds[s] + extent - 1)
            if cost < best[e]:
                best[e], prev[e] = cost, s
    out, e = [], len(bounds) - 1
    while e > 0:
        lo, hi = bounds[prev[e]], bounds[e]
        members = np.flatnonzero(active[:, lo:hi].any(1)).tolist()
        out.append(_Block(lo, hi, tuple(members), dense[members, lo:hi].to(dtype=dtype, device=device),
                          fast_size(hi - lo + extent - 1)))
        e = prev[e]
    return tuple(out[::-1])


CALL_PIXELS = 600
"""The fixed cost of one tensor operation of the tile loop (a transform, a product, a paste), in
pixels of FFT-pair work: about 25 us against 45 ns a pixel, 2 CPU threads (fitted to the forward
blur, windows against blocks, at 240 x 320 with 3 x 4 cells and 768 x 1024 with 3 x 4 and
12 x 16 cells). It is why many small blocks lose to batched window tiles on small images."""


def transform_work(rows, cols, tiling: str) -> float:
    """Work of one application of the operator, in pixels of FFT pairs, with :data:`CALL_PIXELS`
    per tensor operation.

    ``windows``: one forward and one inverse 2-D transform per tile, ``sum Nr Nc``, batched by
    tile group (about six operations a group). ``blocks``: per block of ``nr x nc`` windows,
    ``nc`` transforms along the columns of its ``Lr`` rows and ``nr nc`` along the rows
    forwards (each a quarter of a pair's work per pixel) and one inverse 2-D transform,
    ``(nc Lr / Nr / 4 + nr nc / 4 + 1 / 2) Nr Nc``, in ``3 + 2 nc + 4 nr nc`` operations.

    Args:
        rows, cols: the axes' tile groups (``windows``) or blocks (``blocks``).
    """
    if tiling == "windows":
        work = sum(len(r.cells) * r.nfft for r in rows) * sum(len(c.cells) * c.nfft for c in cols)
        return float(work + 6 * len(rows) * len(cols) * CALL_PIXELS)
    work = 0.0
    for r in rows:
        for c in cols:
            nr, nc = len(r.cells), len(c.cells)
            work += (nc * (r.stop - r.start) / r.nfft / 4 + nr * nc / 4 + 0.5) * r.nfft * c.nfft
            work += (3 + 2 * nc + 4 * nr * nc) * CALL_PIXELS
    return work


def choose_tiling(image_size: Tuple[int, int], grid: Tuple[int, int], margins: Tuple[int, int, int, int],
                  extent: Tuple[int, int], window: str, overlap: float, tiling: str = "auto", dtype=torch.float32,
                  device=None):
    """The tiling of :class:`FieldOperator`'s domain: ``(name, rows, cols)``, the axes' tile groups
    or blocks; ``"auto"`` takes the one with less :func:`transform_work`.

    Args:
        image_size: ``(H, W)``; grid: ``(gh, gw)``.
        margins: ``(top, bottom, left, right)`` of the domain; extent: the kernels' ``(rows, cols)``.
        window, overlap: as :func:`~torchdeblur.windows.partition_windows`.
        tiling: one of :data:`TILINGS`.
    """
    (h, w), (gh, gw), (top, bottom, left, right) = image_size, grid, margins
    choices = {}
    if tiling != "blocks":
        choices["windows"] = (_axis_tiles(h, gh, top, bottom, extent[0], window, overlap, dtype, device),
                              _axis_tiles(w, gw, left, right, extent[1], window, overlap, dtype, device))
    if tiling != "windows":
        choices["blocks"] = (_axis_blocks(h, gh, top, bottom, extent[0], window, overlap, dtype, device),
                             _axis_blocks(w, gw, left, right, extent[1], window, overlap, dtype, device))
    name = min(choices, key=lambda t: transform_work(*choices[t], t))
    return (name, *choices[name])


def spectra_size(rows, cols, tiling: str) -> int:
    """Complex values of the kernel spectra one field of a tiling holds (per kernel batch)."""
    if tiling == "windows":
        return sum(len(r.cells) * len(c.cells) * r.nfft * (c.nfft // 2 + 1) for r in rows for c in cols)
    shapes = {(i, j, r.nfft, c.nfft) for r in rows for c in cols for i in r.cells for j in c.cells}
    return sum(nr * (nc // 2 + 1) for _, _, nr, nc in shapes)


@dataclass(frozen=True)
class BlurOperator:
    """A blur ``A`` from an unknown domain to the observed image, with its adjoint.

    Attributes:
        forward: ``x (B, C, *domain) -> (B, C, H, W)``.
        adjoint: ``r (B, C, H, W) -> (B, C, *domain)``, the exact transpose of ``forward``.
        extend: ``y (B, C, H, W) -> (B, C, *domain)``: a starting guess on the domain from the
            observed image (the identity when the domain is the image).
        crop: ``x (B, C, *domain) -> (B, C, H, W)``: the part of the domain that is the photo.
    """

    forward: Callable[[torch.Tensor], torch.Tensor]
    adjoint: Callable[[torch.Tensor], torch.Tensor]
    extend: Callable[[torch.Tensor], torch.Tensor]
    crop: Callable[[torch.Tensor], torch.Tensor]


class FieldOperator:
    """The efficient-filter-flow blur of a field on its extended domain, and its exact adjoint.

    ``forward`` maps a domain array ``x`` (the image and the margin its kernels reach beyond it)
    to ``crop(sum_ij K_ij * (w_ij . x))`` on the image; ``adjoint`` is its transpose. Applied
    to the image padded by a border rule (:meth:`pad`), ``forward`` is
    :func:`~torchdeblur.blur.spatially_variant_blur`. Built once per field, it keeps the
    tile geometry and the kernels' spectra for every later call.

    Args:
        kernels: ``(Bk, gh, gw, k, k)``, ``k`` odd, non-negative, finite in ``dtype``.
        image_size: ``(H, W)``.
        window, overlap: the windows, as :func:`~torchdeblur.windows.partition_windows`.
        dtype, device: of the computation (``kernels`` are cast).
        method: one of :data:`METHODS`.
        max_bytes: bound on the transforms of one chunk of tiles (:data:`CHUNK_BYTES` if
            ``None``; blocks go one at a time); kernel spectra are cached up to :data:`SPECTRA_BYTES`.
        tiling: one of :data:`TILINGS`.

    Attributes:
        margins: ``(top, bottom, left, right)``: how far the domain reaches beyond the image,
            the kernels' measured support (at most ``k // 2``).
        domain: ``(H + top + bottom, W + left + right)``.
        radius: ``k // 2``.
        tiling: ``"windows"`` or ``"blocks"``, as chosen.

    Raises:
        InputValueError: kernels that overflow ``dtype``; unknown ``method`` or ``tiling``.

    Example:
        >>> k = torch.rand(1, 2, 3, 5, 5, dtype=torch.float64); k /= k.sum((-2, -1), keepdim=True)
        >>> op = FieldOperator(k, (37, 53), dtype=torch.float64)
        >>> x, y = torch.rand(2, 3, *op.domain, dtype=torch.float64), torch.rand(2, 3, 37, 53, dtype=torch.float64)
        >>> bool(torch.isclose((op.forward(x) * y).sum(), (x * op.adjoint(y)).sum(), rtol=1e-12))
        True
    """

    def __init__(self, kernels: torch.Tensor, image_size: Tuple[int, int], *, window: str = "hat",
                 overlap: float = 1.0, dtype: torch.dtype = torch.float32, device=None, method: str = "auto",
                 max_bytes: Optional[int] = None, tiling: str = "auto"):
        if method not in METHODS:
            raise InputValueError(f"`method` must be one of {METHODS}, got {method!r}")
        check_choice(tiling, TILINGS, "tiling")
        self.h, self.w = (int(image_size[0]), int(image_size[1]))
        k = kernels.shape[-1]
        self.radius = c = k // 2
        (r0, r1), (c0, c1) = kernel_support(kernels)
        # b(x) = sum_d K[c + d] x(x - d) reads x from x - (r1 - 1 - c) to x - (r0 - c)
        top, bottom, left, right = max(0, r1 - 1 - c), max(0, c - r0), max(0, c1 - 1 - c), max(0, c - c0)
        self.margins = (top, bottom, left, right)
        self.domain = (self.h + top + bottom, self.w + left + right)
        kern = kernels[..., r0:r1, c0:c1].to(dtype=dtype, device=device)
        if not bool(torch.isfinite(kern).all()):
            raise InputValueError(
                f"`field.kernels` do not fit in {dtype} (largest magnitude {float(kernels.abs().max()):.3g}); a PSF "
                "sums to 1: normalise the kernels, or compute in float64"
            )
        self.kernels = kern  # (Bk, gh, gw, kr, kc)
        self.extent = (r1 - r0, c1 - c0)
        # full convolution of a tile starting at domain index s lands at output index s + n, which is
        # image position s + n - top + (r0 - c); the image starts at output index top + c - r0
        self.offset = (top + c - r0, left + c - c0)
        if method == "auto":
            rule = dtype if torch.device(device or "cpu").type == "cpu" else torch.float32
            method = "fft" if max(self.extent) >= FFT_FROM_KERNEL_SIZE.get(rule, 15) else "direct"
        self.method = method
        self.max_bytes = CHUNK_BYTES if max_bytes is None else int(max_bytes)
        self.tiling, self.rows, self.cols = choose_tiling(
            (self.h, self.w), kernels.shape[1:3], self.margins, self.extent, window, overlap,
            "windows" if method == "direct" else tiling, dtype, device)
        self._spectra: Dict[Tuple[int, ...], torch.Tensor] = {}
        cached = self.kernels.shape[0] * spectra_size(self.rows, self.cols, self.tiling)
        self._cache = method == "fft" and cached * 2 * self.kernels.element_size() <= SPECTRA_BYTES

    # -- geometry ------------------------------------------------------------------------------

    def pad(self, x: torch.Tensor, border_type: str = "reflect") -> torch.Tensor:
        """``(B, C, H, W) -> (B, C, *domain)`` by a border rule of :data:`torchdeblur.windows.BORDER_TYPES`."""
        top, bottom, left, right = self.margins
        if _native_pad(self.margins, (self.h, self.w), border_type):
            return F.pad(x, (left, right, top, bottom), mode=border_type)
        ri = border_index(torch.arange(-top, self.h + bottom, device=x.device), self.h, border_type)
        ci = border_index(torch.arange(-left, self.w + right, device=x.device), self.w, border_type)
        return gather_padded(gather_padded(x, -2, ri), -1, ci)

    def pad_adjoint(self, y: torch.Tensor, border_type: str = "reflect") -> torch.Tensor:
        """The transpose of :meth:`pad`: ``(B, C, *domain) -> (B, C, H, W)``."""
        top, bottom, left, right = self.margins
        if _native_pad(self.margins, (self.h, self.w), border_type):
            return _fold(_fold(y, -2, top, bottom, self.h, border_type), -1, left, right, self.w, border_type)
        ri = border_index(torch.arange(-top, self.h + bottom, device=y.device), self.h, border_type)
        ci = border_index(torch.arange(-left, self.w + right, device=y.device), self.w, border_type)
        rows = y.new_zeros(*y.shape[:-2], self.h + 1, y.shape[-1]).index_add(-2, ri, y)
        out = y.new_zeros(*y.shape[:-2], self.h + 1, self.w + 1).index_add(-1, ci, rows)
        return out[..., : self.h, : self.w]

    def crop(self, x: torch.Tensor) -> torch.Tensor:
        """The image's part of a domain array."""
        top, _, left, _ = self.margins
        return x[..., top: top + self.h, left: left + self.w]

    def as_blur_operator(self, border_type: str = "reflect"):
        """This operator for the iterative solvers, starting guesses extended by ``border_type``."""
        return BlurOperator(self.forward, self.adjoint, lambda y: self.pad(y, border_type), self.crop)

    # -- the tile loop -------------------------------------------------------------------------

    def _kernels(self, rg: _Axis, cg: _Axis, ri: slice, ci: slice) -> torch.Tensor:
        """Cropped kernels ``(Bk, nr, nc, er, ec)`` of a chunk of tiles."""
        return self.kernels.index_select(1, rg.cells[ri]).index_select(2, cg.cells[ci])

    @staticmethod
    def _windows(rg: _Axis, cg: _Axis, ri: slice, ci: slice) -> torch.Tensor:
        """Windows ``(nr, nc, Lr, Lc)`` of a chunk of tiles."""
        return rg.weights[ri, None, :, None] * cg.weights[None, ci, None, :]

    def _spectrum(self, rg: _Axis, cg: _Axis, ri: slice, ci: slice) -> torch.Tensor:
        """Kernel spectra ``(Bk, nr, nc, Nr, Nc // 2 + 1)`` of a chunk of tiles (cached per group)."""
        if not self._cache:
            return torch.fft.rfft2(self._kernels(rg, cg, ri, ci), s=(rg.nfft, cg.nfft))
        key = (int(rg.cells[0]), int(cg.cells[0]))
        if key not in self._spectra:
            self._spectra[key] = torch.fft.rfft2(self._kernels(rg, cg, slice(None), slice(None)), s=(rg.nfft, cg.nfft))
        return self._spectra[key][:, ri, ci]

    def _block_spectrum(self, i: int, j: int, nr: int, nc: int, transposed: bool = True) -> torch.Tensor:
        """Kernel ``(i, j)``'s spectrum for a block's transform, ``(Bk, 1, nc // 2 + 1, nr)``
        (``transposed``) or ``(Bk, 1, nr, nc // 2 + 1)`` (cached)."""
        key = (i, j, nr, nc, transposed)
        spec = self._spectra.get(key)
        if spec is None:
            spec = torch.fft.rfft2(self.kernels[:, i, j], s=(nr, nc))[:, None]
            spec = spec.transpose(-1, -2).contiguous() if transposed else spec
            if self._cache:
                self._spectra[key] = spec
        return spec

    # A block of several windows keeps its spectra transposed, (N1 // 2 + 1, N0): every transform
    # along the rows (one per window pair) then runs over contiguous memory, which on the CPU is
    # the faster half. A block of one window is one plain FFT convolution (transposing a 12 MP
    # spectrum costs more than it saves: 1.9 s against 1.1 s for a 1 x 1 field's blur).

    def _single(self, piece: torch.Tensor, rb: _Block, cb: _Block, adjoint: bool) -> torch.Tensor:
        """The one-window block: ``K * (w . piece)`` in full, or its transpose, the valid correlation."""
        kspec = self._block_spectrum(rb.cells[0], cb.cells[0], rb.nfft, cb.nfft, transposed=False)
        s = (rb.nfft, cb.nfft)
        if adjoint:
            lr, lc = rb.stop - rb.start, cb.stop - cb.start
            out = irfft2(torch.fft.rfft2(piece, s=s) * kspec.conj(), s)[..., :lr, :lc]
            return out * (rb.weights[0][:, None] * cb.weights[0][None, :])
        lr, lc = rb.stop - rb.start + self.extent[0] - 1, cb.stop - cb.start + self.extent[1] - 1
        return irfft2(torch.fft.rfft2(piece * (rb.weights[0][:, None] * cb.weights[0][None, :]), s=s) * kspec, s)[..., :lr, :lc]

    def _forward_blocks(self, x: torch.Tensor, canvas: torch.Tensor) -> None:
        """Add ``sum_ij K_ij * (w_ij . x)`` into ``canvas`` block by block, the sum in the Fourier domain."""
        er, ec = self.extent
        track = torch.is_grad_enabled() and (x.requires_grad or self.kernels.requires_grad)
        for rb in self.rows:
            for cb in self.cols:
                piece = x[..., rb.start: rb.stop, cb.start: cb.stop]
                lr, lc = rb.stop - rb.start + er - 1, cb.stop - cb.start + ec - 1
                if len(rb.cells) == len(cb.cells) == 1:
                    canvas[..., rb.start: rb.start + lr, cb.start: cb.start + lc] += self._single(piece, rb, cb, False)
                    continue
                total = None
                for b, j in zip(cb.weights, cb.cells):
                    cols = torch.fft.rfft(piece * b, n=cb.nfft, dim=-1).transpose(-1, -2).contiguous()
                    for a, i in zip(rb.weights, rb.cells):
                        spec = torch.fft.fft(cols * a, n=rb.nfft, dim=-1)
                        kspec = self._block_spectrum(i, j, rb.nfft, cb.nfft)
                        term = spec * kspec if track else spec.mul_(kspec)
                        total = term if total is None else (total + term if track else total.add_(term))
                rows = torch.fft.ifft(total, dim=-1)[..., :lr].transpose(-1, -2)
                canvas[..., rb.start: rb.start + lr, cb.start: cb.start + lc] += torch.fft.irfft(rows, n=cb.nfft, dim=-1)[..., :lc]

    def _adjoint_blocks(self, canvas: torch.Tensor, out: torch.Tensor) -> None:
        """Write the transpose of :meth:`_forward_blocks` of ``canvas`` into ``out``, block by block."""
        er, ec = self.extent
        for rb in self.rows:
            for cb in self.cols:
                lr, lc = rb.stop - rb.start, cb.stop - cb.start
                piece = canvas[..., rb.start: rb.stop + er - 1, cb.start: cb.stop + ec - 1]
                if len(rb.cells) == len(cb.cells) == 1:
                    out[..., rb.start: rb.stop, cb.start: cb.stop] = self._single(piece, rb, cb, True)
                    continue
                spec = torch.fft.rfft2(piece, s=(rb.nfft, cb.nfft)).transpose(-1, -2).contiguous()
                out[..., rb.start: rb.stop, cb.start: cb.stop] = _blend_inverse(
                    spec, lambda i, j: self._block_spectrum(i, j, rb.nfft, cb.nfft).conj(), rb, slice(0, lr), cb,
                    slice(0, lc), cb.nfft)

    def _chunks(self, rg: _Axis, cg: _Axis, batch: int):
        """Rectangular chunks ``(row slice, col slice)`` of a group's tiles within ``max_bytes``."""
        per_tile = batch * rg.nfft * (cg.nfft // 2 + 1) * 2 * self.kernels.element_size() * 3  # input, spectrum, output
        nr, nc = rg.cells.numel(), cg.cells.numel()
        cols = max(1, min(nc, self.max_bytes // per_tile))
        rows = max(1, min(nr, self.max_bytes // (per_tile * cols)))
        for a in range(0, nr, rows):
            for b in range(0, nc, cols):
                yield slice(a, min(a + rows, nr)), slice(b, min(b + cols, nc))

    def _convolve(self, tiles: torch.Tensor, rg: _Axis, cg: _Axis, ri: slice, ci: slice, adjoint: bool) -> torch.Tensor:
        """Full convolution ``(B, C, nr, nc, L) -> (.., L + e - 1)`` or its transpose, the valid correlation."""
        er, ec = self.extent
        if self.method == "fft":
            s = (rg.nfft, cg.nfft)
            kspec = self._spectrum(rg, cg, ri, ci)[:, None]
            kspec = kspec.conj() if adjoint else kspec
            spec = torch.fft.rfft2(tiles, s=s)
            spec = spec * kspec if (spec.requires_grad or kspec.requires_grad) else spec.mul_(kspec)
            out = irfft2(spec, s)
            lr, lc = tiles.shape[-2:]
            return out[..., : lr - er + 1, : lc - ec + 1] if adjoint else out[..., : lr + er - 1, : lc + ec - 1]
        b, c, nr, nc, lr, lc = tiles.shape
        kern = self._kernels(rg, cg, ri, ci)[:, None].expand(b, c, nr, nc, er, ec).reshape(-1, er, ec)
        flat = tiles.reshape(-1, 1, lr, lc)
        if not adjoint:
            flat = F.pad(flat, (ec - 1, ec - 1, er - 1, er - 1))
        out = filter2d(flat, kern, padding="valid", behaviour="corr" if adjoint else "conv")
        return out.view(b, c, nr, nc, out.shape[-2], out.shape[-1])

    @staticmethod
    def _cut(x: torch.Tensor, rows, cols, length: Tuple[int, int], windows: Optional[torch.Tensor] = None) -> torch.Tensor:
        """Tiles ``(B, C, nr, nc, Lr, Lc)`` of ``x`` starting at ``rows`` x ``cols`` (domain indices),
        multiplied by ``windows`` ``(nr, nc, Lr, Lc)`` in the same pass."""
        lr, lc = length
        if torch.is_grad_enabled() and (x.requires_grad or (windows is not None and windows.requires_grad)):
            pieces = [x[..., r: r + lr, c: c + lc] * (1 if windows is None else windows[i, j])
                      for i, r in enumerate(rows) for j, c in enumerate(cols)]
            return torch.stack(pieces, dim=-3).view(*x.shape[:-2], len(rows), len(cols), lr, lc)
        out = x.new_empty(*x.shape[:-2], len(rows), len(cols), lr, lc)
        for i, r in enumerate(rows):
            for j, c in enumerate(cols):
                piece = x[..., r: r + lr, c: c + lc]
                if windows is None:
                    out[..., i, j, :, :].copy_(piece)
                else:
                    torch.mul(piece, windows[i, j], out=out[..., i, j, :, :])
        return out

    @staticmethod
    def _paste(canvas: torch.Tensor, tiles: torch.Tensor, rows, cols) -> None:
        """Overlap-add tiles ``(B, C, nr, nc, Lr, Lc)`` into ``canvas`` in place, the transpose of :meth:`_cut`."""
        lr, lc = tiles.shape[-2:]
        for i, r in enumerate(rows):
            for j, c in enumerate(cols):
                canvas[..., r: r + lr, c: c + lc] += tiles[..., i, j, :, :]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Blur a domain array ``(B, C, *domain)`` into ``(B, C, H, W)``."""
        er, ec = self.extent
        canvas = x.new_zeros(*x.shape[:-2], self.domain[0] + er - 1, self.domain[1] + ec - 1)
        if self.tiling == "blocks":
            self._forward_blocks(x, canvas)
        else:
            self._forward_windows(x, canvas)
        a, b = self.offset
        return canvas[..., a: a + self.h, b: b + self.w]

    def adjoint(self, y: torch.Tensor) -> torch.Tensor:
        """The transpose of :meth:`forward`: ``(B, C, H, W) -> (B, C, *domain)``."""
        er, ec = self.extent
        a, b = self.offset
        canvas = F.pad(y, (b, self.domain[1] + ec - 1 - b - self.w, a, self.domain[0] + er - 1 - a - self.h))
        if self.tiling == "blocks":
            out = y.new_empty(*y.shape[:-2], *self.domain)
            self._adjoint_blocks(canvas, out)
        else:
            out = y.new_zeros(*y.shape[:-2], *self.domain)
            self._adjoint_windows(canvas, out)
        return out

    def _forward_windows(self, x: torch.Tensor, canvas: torch.Tensor) -> None:
        """Overlap-add ``K_ij * (w_ij . x)`` into ``canvas``, a chunk of window tiles at a time."""
        for rg in self.rows:
            for cg in self.cols:
                for ri, ci in self._chunks(rg, cg, x.shape[0] * x.shape[1]):
                    tiles = self._cut(x, rg.starts[ri], cg.starts[ci], (rg.length, cg.length), self._windows(rg, cg, ri, ci))
                    out = self._convolve(tiles, rg, cg, ri, ci, adjoint=False)
                    del tiles
                    self._paste(canvas, out, rg.starts[ri], cg.starts[ci])

    def _adjoint_windows(self, canvas: torch.Tensor, out: torch.Tensor) -> None:
        """Add the transpose of :meth:`_forward_windows` of ``canvas`` into ``out``."""
        er, ec = self.extent
        for rg in self.rows:
            for cg in self.cols:
                for ri, ci in self._chunks(rg, cg, canvas.shape[0] * canvas.shape[1]):
                    tiles = self._cut(canvas, rg.starts[ri], cg.starts[ci], (rg.length + er - 1, cg.length + ec - 1))
                    corr = self._convolve(tiles, rg, cg, ri, ci, adjoint=True)
                    del tiles
                    corr = corr * self._windows(rg, cg, ri, ci)
                    self._paste(out, corr, rg.starts[ri], cg.starts[ci])


def _blend_inverse(spec: torch.Tensor, filters: Callable[[int, int], torch.Tensor], rb: _Block, rows: slice,
                   cb: _Block, cols: slice, n1: int) -> torch.Tensor:
    """``sum_ij a_i b_j . F^-1(G_ij . spec)`` on a block, the separable windows applied within the
    inverse: one transform along the rows per window pair, one along the columns per column window.

    Args:
        spec: a tile's real spectrum, transposed ``(..., N1 // 2 + 1, N0)``.
        filters: ``G(i, j)``, broadcastable to ``spec``.
        rb, cb: the block's axes (their windows' cells and weights); rows, cols: where the block
            lies in the tile.
        n1: the tile's transform length along the columns.

    Returns:
        ``(..., rows, cols)``.
    """
    total = None
    for b, j in zip(cb.weights, cb.cells):
        part = None
        for a, i in zip(rb.weights, rb.cells):
            term = torch.fft.ifft(spec * filters(i, j), dim=-1)[..., rows] * a
            part = term if part is None else part + term
        term = torch.fft.irfft(part.transpose(-1, -2), n=n1, dim=-1)[..., cols] * b
        total = term if total is None else total + term
    return total


def _native_pad(margins: Tuple[int, int, int, int], size: Tuple[int, int], border_type: str) -> bool:
    """Whether :func:`torch.nn.functional.pad` pads by ``margins`` (and :func:`_fold` transposes it)."""
    n = min(size)
    widest = max(margins)
    return border_type in ("replicate", "constant") or (border_type == "reflect" and widest < n) or (
        border_type == "circular" and widest <= n)


def _fold(y: torch.Tensor, dim: int, lo: int, hi: int, n: int, border_type: str) -> torch.Tensor:
    """Transpose of padding one axis by ``(lo, hi)``: add each margin sample onto the pixel it copies."""
    out = y.narrow(dim, lo, n).clone()
    before, after = y.narrow(dim, 0, lo), y.narrow(dim, lo + n, hi)
    if border_type == "reflect":  # position -m -> m, n - 1 + m -> n - 1 - m
        out.narrow(dim, 1, lo).add_(before.flip(dim))
        out.narrow(dim, n - 1 - hi, hi).add_(after.flip(dim))
    elif border_type == "replicate":
        out.narrow(dim, 0, 1).add_(before.sum(dim, keepdim=True))
        out.narrow(dim, n - 1, 1).add_(after.sum(dim, keepdim=True))
    elif border_type == "circular":
        out.narrow(dim, n - lo, lo).add_(before)
        out.narrow(dim, 0, hi).add_(after)
    return out  # constant: the margins were zeros, nothing flows back


# ----------------------------------------------------------------------------------------------
# per region: each cell's tile solved on its own, blended by the same windows
# ----------------------------------------------------------------------------------------------

REGION_WORK = 16
"""Working arrays per tile pixel that a per-region solver holds at once (the hyper-Laplacian's
extension, spectra, gradients and shrunk gradients), used to size the chunks of
:func:`deconvolve_regions`."""


def support_radius(kernels: torch.Tensor) -> int:
    """How far from the centre the non-zero entries of the kernels reach, pixels (at most ``k // 2``).

    Example:
        >>> k = torch.zeros(1, 1, 9, 9); k[0, 0, 4, 4:7] = 1
        >>> support_radius(k)
        2
    """
    (r0, r1), (c0, c1) = kernel_support(kernels)
    c = kernels.shape[-1] // 2
    return max(c - r0, r1 - 1 - c, c - c0, c1 - 1 - c, 0)


def region_margin(radius: int) -> int:
    """The default context of :func:`deconvolve_regions` around each window's support, pixels:
    ``2 radius``, the reach of the PSF's blur and of its inverse's boundary ringing."""
    return 2 * radius


REGION_WORK_LIMIT = 8.0
"""The most tile pixels per image pixel along each axis (64 per pixel in all) that the per-region
solvers (:func:`deconvolve_regions`, :func:`filter_regions`) cut. Cells much smaller than their
tiles' context make every tile nearly the whole image, so the cost grows with the number of
cells: on the rolling-shutter field of ``torchdeblur bench --scene rolling`` (24 x 32 cells of
50 px, 279 px kernels, 1200 x 1600) the per-region Wiener filter (558 px of context) cut 584
image areas of tiles and took 129.6 s for 13.24 dB (input 12.45 dB). Such a field is solved on
the densest coarser grid within the limit (:func:`region_grid`; there 8 x 8: 12.9 s, 13.62 dB;
the per-region filter gains nothing from dense cells on such a field: on fields built for 3 x 4
and 4 x 5 cells it gave 16.2 and 16.1 dB in 2.3 and 3.8 s). Ordinary fields are well below the
limit: 12 MP at 3 x 4 cells and k = 65 cut 2.3 per axis, 768 x 1024 at 12 x 16 cells and
k = 51 5.1."""


def region_grid(kernels: torch.Tensor, image_size: Tuple[int, int], work: Callable[[int, int], float], margin: int,
                window: str, overlap: float) -> torch.Tensor:
    """The kernels a per-region solver uses: ``kernels`` ``(B, gh, gw, k, k)`` as given where its
    tiles stay within :data:`REGION_WORK_LIMIT`, else those of the densest coarser grid that does
    (each axis on its own), with a :class:`~torchdeblur.errors.TorchDeblurWarning`.

    ``work(size, cells)``: the tile pixels per image pixel along an axis of ``size`` pixels cut
    into ``cells``. A coarse cell's kernel is the field's own blend at the coarse cell's centre
    (the windows' weights there, as the forward model blends the kernels between centres).
    """
    (h, w), (gh, gw) = image_size, kernels.shape[1:3]

    def cells_within(size: int, cells: int) -> int:
        while cells > 1 and work(size, cells) > REGION_WORK_LIMIT:
            cells -= 1
        return cells

    rows, cols = cells_within(h, gh), cells_within(w, gw)
    if (rows, cols) == (gh, gw):
        return kernels
    warnings.warn(
        f"the {gh}x{gw} field's regions would cut {work(h, gh) * work(w, gw):.0f} image areas of tiles "
        f"(cells of {h // gh}x{w // gw} px with {margin} px of context each side); they are solved on {rows}x{cols} "
        f"cells, each with the field's blend of kernels at its centre. Pass a coarser field, or use an operator "
        f"solver (hyper_laplacian_field(solver='operator'), richardson_lucy_field, total_variation_field)",
        TorchDeblurWarning,
        stacklevel=user_stacklevel(),
    )

    centres = cell_centres((h, w), (rows, cols), device=kernels.device).round().long()  # (rows, cols, (u, v))

    def weights(size: int, fine: int, at: torch.Tensor) -> torch.Tensor:  # (coarse, fine): fine windows at coarse centres
        dense = partition_windows(size, fine, window=window, overlap=overlap, dtype=kernels.dtype, device=kernels.device).dense()
        return dense[:, at].T

    return torch.einsum("ai,bj,nijkl->nabkl", weights(h, gh, centres[:, 0, 1]), weights(w, gw, centres[0, :, 0]), kernels)


def region_length(size: int, cells: int, margin: int, window: str = "hat", overlap: float = 1.0) -> int:
    """The length of :func:`deconvolve_regions`' tiles along an axis of ``size`` pixels cut into
    ``cells``: a window's support plus ``margin`` on each side, at most the axis."""
    return min(partition_windows(size, cells, window=window, overlap=overlap).length + 2 * margin, size)


def region_work(image_size: Tuple[int, int], grid: Tuple[int, int], margin: int, pad: int, *, window: str = "hat",
                overlap: float = 1.0) -> float:
    """Work of :func:`deconvolve_regions` with a one-FFT-pair solver, in pixels of FFT pairs: one
    pair per tile, each tile its window's support plus ``margin`` (:func:`region_length`),
    extended by ``pad`` for the solver's border to fast sizes.

    Example:
        >>> region_work((100, 100), (1, 1), 0, 8)   # one 100 x 100 tile extended to 108 x 108
        11664.0
    """
    (h, w), (gh, gw) = image_size, grid
    th, tw = region_length(h, gh, margin, window, overlap), region_length(w, gw, margin, window, overlap)
    return float(gh * gw * fast_size(th + pad) * fast_size(tw + pad))


def _region_tiles(size: int, cells: int, margin: int, window: str, overlap: float, dtype, device):
    """Tile starts and windows of one axis: equal-length tiles inside the image that hold each
    window's support plus ``margin`` (shifted inwards at the image's edges)."""
    win = partition_windows(size, cells, window=window, overlap=overlap, dtype=dtype, device=device)
    length = region_length(size, cells, margin, window, overlap)
    starts = [min(max(s - margin, 0), size - length) for s in win.starts.tolist()]
    idx = torch.tensor(starts, device=device)[:, None] + torch.arange(length, device=device)
    return starts, length, torch.gather(win.dense(), 1, idx)  # (cells, length): each window on its tile


def deconvolve_regions(
    blurred: torch.Tensor,
    field,
    deconvolve: Callable[[torch.Tensor, torch.Tensor], torch.Tensor],
    *,
    margin: Optional[int] = None,
    window: str = "hat",
    overlap: float = 1.0,
    max_bytes: Optional[int] = None,
    trusted: Optional[torch.Tensor] = None,
) -> torch.Tensor:
    """Per-region deconvolution with any single-PSF function, blended by the windows.

    Each cell ``(i, j)`` of the field gets a tile of the blurred image: the support of its
    window (the partition of unity of :func:`~torchdeblur.windows.partition_windows`, the one
    :class:`FieldOperator` uses) grown by ``margin`` pixels on each side, shifted inwards where
    it would leave the image, so all tiles have one size. The tiles are deconvolved a chunk of
    cells at a time (all images of the batch together), ``deconvolve(tiles, psfs)`` with
    ``tiles`` ``(B * n, C, Th, Tw)`` and ``psfs`` ``(B * n, k', k')`` image-major (the ``n``
    cells of image 0 first), each chunk's working memory about ``max_bytes``
    (:data:`CHUNK_BYTES`); the results are weighted by their windows and added:
    ``x = sum_ij w_ij . x_ij``. The kernels are cropped to their measured support
    (``k' = 2 support_radius + 1``, still centred). Since the windows sum to one, a uniform
    field gives the single-PSF result away from tile edges. A field whose cells are small against
    ``margin`` is solved on a coarser grid (:func:`region_grid`, :data:`REGION_WORK_LIMIT`), so
    the cost stays within a fixed number of image areas whatever the grid.

    Args:
        blurred: ``(B, C, H, W)``, ``(C, H, W)`` or ``(H, W)`` float tensor.
        field: :class:`~torchdeblur.field.PSFField` with ``image_size == (H, W)``, kernels
            ``(gh, gw, k, k)`` or ``(B, gh, gw, k, k)``.
        deconvolve: ``f(tiles (N, C, Th, Tw), psfs (N, k', k')) -> (N, C, Th, Tw)``; it sees
            a tile's outer edge as an image boundary (so it should handle boundaries). A
            chunk of one cell passes views of ``blurred``, which it must not write to.
        margin: pixels of context around each window's support, discarded after the solve;
            ``None`` = ``2 support_radius(kernels)`` (the reach of the PSF's blur and of its
            inverse's boundary ringing).
        window, overlap: the windows, as :func:`~torchdeblur.windows.partition_windows`.
        max_bytes: working memory of one chunk (``REGION_WORK`` arrays per tile pixel).
        trusted: optional ``(B, 1, H, W)`` observation weights (1 = data, 0 = clipped, e.g.
            :func:`~torchdeblur.deconv.saturation.saturation_mask`), cut into tiles with the
            image and passed on: ``deconvolve(tiles, psfs, trusted_tiles (N, 1, Th, Tw))``.

    Returns:
        The restored image in the layout, dtype and device of ``blurred``.

    Raises:
        InputTypeError, ShapeError: as :func:`~torchdeblur.blur.spatially_variant_blur`;
        ShapeError: ``deconvolve`` returned tiles of another shape.

    Example:
        >>> from torchdeblur.field import PSFField
        >>> field = PSFField.from_kernels(torch.ones(2, 3, 3, 3) / 9, (37, 53))
        >>> out = deconvolve_regions(torch.rand(1, 3, 37, 53), field, lambda t, p: t)   # identity "deconvolver"
        >>> out.shape
        torch.Size([1, 3, 37, 53])
    """
    x, restore = as_image_batch(blurred, "blurred")
    b, c, h, w = x.shape
    kernels = field_kernels_for(field, x)
    dtype = compute_dtype(x.dtype)
    x = x.to(dtype)
    r = support_radius(kernels)
    centre = kernels.shape[-1] // 2
    kernels = kernels[..., centre - r: centre + r + 1, centre - r: centre + r + 1]
    kernels = kernels.expand(b, *kernels.shape[1:]).to(dtype=dtype, device=x.device)
    margin = region_margin(r) if margin is None else check_int(margin, "margin", minimum=0)

    def work(size: int, cells: int) -> float:
        return cells * region_length(size, cells, margin, window, overlap) / size

    kernels = region_grid(kernels, (h, w), work, margin, window, overlap)
    gh, gw, k = kernels.shape[1], kernels.shape[2], kernels.shape[-1]
    rows, th, rw = _region_tiles(h, gh, margin, window, overlap, dtype, x.device)
    cols, tw, cw = _region_tiles(w, gw, margin, window, overlap, dtype, x.device)
    budget = CHUNK_BYTES if max_bytes is None else int(max_bytes)
    if trusted is not None:
        trusted = trusted.to(dtype=dtype, device=x.device).expand(b, 1, h, w)
    per_cell = b * (c + (trusted is not None)) * th * tw * x.element_size() * REGION_WORK
    step = max(1, budget // per_cell)
    cells = [(i, j) for i in range(gh) for j in range(gw)]
    result = torch.zeros(b, c, h, w, dtype=dtype, device=x.device)
    for first in range(0, len(cells), step):
        chunk = cells[first: first + step]
        n = len(chunk)

        def cut(a: torch.Tensor) -> torch.Tensor:  # (B * n, C', th, tw): the chunk's tiles, a view for one cell
            parts = [a[:, :, rows[i]: rows[i] + th, cols[j]: cols[j] + tw] for i, j in chunk]
            return (torch.stack(parts, dim=1) if n > 1 else parts[0][:, None]).reshape(b * n, a.shape[1], th, tw)

        psfs = torch.stack([kernels[:, i, j] for i, j in chunk], dim=1)  # (B, n, k, k)
        if trusted is None:
            out = deconvolve(cut(x), psfs.reshape(b * n, k, k))
        else:
            out = deconvolve(cut(x), psfs.reshape(b * n, k, k), cut(trusted))
        if tuple(out.shape) != (b * n, c, th, tw):
            raise ShapeError(f"`deconvolve` must return tiles of shape {(b * n, c, th, tw)}, got {tuple(out.shape)}")
        out = out.to(dtype).view(b, n, c, th, tw)
        for m, (i, j) in enumerate(chunk):
            result[:, :, rows[i]: rows[i] + th, cols[j]: cols[j] + tw].addcmul_(out[:, m], rw[i][:, None] * cw[j][None, :])
    return restore(result.to(blurred.dtype))


# ----------------------------------------------------------------------------------------------
# per region, one linear filter per cell: blocks, the windows' blend in the Fourier domain
# ----------------------------------------------------------------------------------------------


def filter_margin(radius: int) -> int:
    """The default context of :func:`filter_regions` around each block, pixels: ``8 radius``.

    Measured on the three scenes of ``scripts/deblur_quality.py`` (768 x 1024, k = 55 / 51 / 71),
    the per-region Wiener filter on blocks against the per-window tiles with ``2 (2 radius + 1)``
    context: +0.01 / +3.69 / -0.73 dB at ``4 radius + 2``, +1.54 / +2.15 / +0.17 dB at
    ``8 radius``; +1.60 dB at 12 MP (``scripts/bench_engine.py``). A block's edge lies on a
    window centre, where that window's weight is one, so it needs more context than a window's
    tile, whose edge has weight zero. Not enough everywhere: on ``scripts/error_vs_runtime.py``'s
    long scene, -2.72 dB at 0.44 MP (3 x 4 cells) and -6.45 dB at 1 MP (2 x 2 cells, the fast
    pipeline's field), where the window tiles are the whole image; -0.86 and 0 dB with the
    whole image as every block's context. Long PSFs under a weak prior ring from a tile's cut
    farther than any margin that keeps blocks cheap, which is why
    :func:`~torchdeblur.deconv.wiener_field` takes blocks by default only where its probes find
    the filters' reach within this context (:func:`~torchdeblur.deconv.spatial.wiener_tiling`,
    which then gives the blocks the least context that holds it).
    """
    return 8 * radius


def _filter_tiles(size: int, cells: int, margin: int, window: str, overlap: float, dtype, device):
    """The blocks of one image axis, each with its tile ``[lo, hi)``: the block plus ``margin``, within the image."""
    blocks = _axis_blocks(size, cells, 0, 0, 1, window, overlap, dtype, device)
    return [(b, max(0, b.start - margin), min(size, b.stop + margin)) for b in blocks]


def _filter_axis_work(tiles, size: int) -> float:
    """The tile pixels per image pixel of one axis's :func:`_filter_tiles` (:data:`REGION_WORK_LIMIT`)."""
    return sum(t1 - t0 for _, t0, t1 in tiles) / size


def filter_regions(
    blurred: torch.Tensor,
    field,
    transfer: Callable[[torch.Tensor, Tuple[int, int]], torch.Tensor],
    extend: Callable[[torch.Tensor, Tuple[int, int]], torch.Tensor],
    padded: bool = True,
    *,
    margin: Optional[int] = None,
    window: str = "hat",
    overlap: float = 1.0,
) -> torch.Tensor:
    """Per-region linear filtering, ``x = sum_ij w_ij . F^-1(G_ij F(tile))``, one block at a time.

    The image is cut into the blocks of :class:`FieldOperator` (the pieces between window
    centres where the same windows overlap). Each block's tile (the block and ``margin`` pixels
    around it, within the image) is extended by ``extend`` to fast sizes at least
    ``max(k', 8)`` larger (the band of :func:`~torchdeblur.deconv.boundary.extension_shape`)
    and transformed once; each window ``ij`` over the block gets its filter ``G_ij``
    (``transfer``) and the results are blended by the windows in the same pass as the inverse
    transform (the separable windows: one inverse along the rows per window pair, one along
    the columns per column window). The result is the per-window filter of
    :func:`deconvolve_regions` with each region's tiles cut around the blocks instead of the
    windows: one forward transform per block instead of one per window and cell. As there, a
    field whose tiles exceed :data:`REGION_WORK_LIMIT` is filtered on a coarser grid.

    Args:
        blurred: ``(B, C, H, W)``, ``(C, H, W)`` or ``(H, W)`` float tensor.
        field: :class:`~torchdeblur.field.PSFField` with ``image_size == (H, W)``.
        transfer: ``G(psfs (Bk, k', k'), (N0, N1)) -> (Bk, N1 // 2 + 1, N0)`` complex, a
            window's filter on a tile's real transform, laid out transposed (the rows'
            frequencies last; kernels cropped to their support, centred).
        extend: ``f(tile (B, C, th, tw), (N0, N1)) -> (B, C, N0, N1)``, the tile at ``[:th, :tw]``.
        padded: whether ``extend`` grows the tile (else ``(N0, N1) = (th, tw)``).
        margin: context around each block, pixels; ``None`` = :func:`filter_margin`.
        window, overlap: the windows, as :func:`~torchdeblur.windows.partition_windows`.

    Returns:
        The filtered image in the layout and dtype of ``blurred``.

    Example:
        >>> from torchdeblur.field import PSFField
        >>> field = PSFField.from_kernels(torch.ones(2, 3, 3, 3) / 9, (37, 53))
        >>> ones = lambda k, s: torch.ones(k.shape[0], s[1] // 2 + 1, s[0], dtype=torch.complex64)
        >>> x = torch.rand(1, 3, 37, 53)
        >>> out = filter_regions(x, field, ones, lambda t, s: t, padded=False)   # the all-pass filter
        >>> bool(torch.allclose(out, x, atol=1e-6))
        True
    """
    x, restore = as_image_batch(blurred, "blurred")
    h, w = x.shape[-2:]
    kernels = field_kernels_for(field, x)
    dtype = compute_dtype(x.dtype)
    x = x.to(dtype)
    r = support_radius(kernels)
    centre = kernels.shape[-1] // 2
    kernels = kernels[..., centre - r: centre + r + 1, centre - r: centre + r + 1].to(dtype=dtype, device=x.device)
    margin = filter_margin(r) if margin is None else check_int(margin, "margin", minimum=0)

    def work(size: int, cells: int) -> float:
        return _filter_axis_work(_filter_tiles(size, cells, margin, window, overlap, dtype, x.device), size)

    kernels = region_grid(kernels, (h, w), work, margin, window, overlap)
    pad = max(2 * r + 1, 8) if padded else 0
    rows = _filter_tiles(h, kernels.shape[1], margin, window, overlap, dtype, x.device)
    cols = _filter_tiles(w, kernels.shape[2], margin, window, overlap, dtype, x.device)
    out = torch.empty_like(x)
    filters: Dict[Tuple[int, int, int, int], torch.Tensor] = {}  # a window's filter, kept while its blocks last
    for n, (rb, t0, t1) in enumerate(rows):
        later = set(rows[n + 1][0].cells) if n + 1 < len(rows) else set()
        for cb, s0, s1 in cols:
            shape = (fast_size(t1 - t0 + pad), fast_size(s1 - s0 + pad)) if pad else (t1 - t0, s1 - s0)
            # the spectrum transposed, (N1 // 2 + 1, N0), as the blocks of FieldOperator keep theirs
            spec = torch.fft.rfft2(extend(x[..., t0:t1, s0:s1], shape)).transpose(-1, -2).contiguous()

            def window_filter(i: int, j: int, shape=shape) -> torch.Tensor:
                key = (i, j, *shape)
                if key not in filters:
                    filters[key] = transfer(kernels[:, i, j], shape)[:, None]
                return filters[key]

            out[..., rb.start: rb.stop, cb.start: cb.stop] = _blend_inverse(
                spec, window_filter, rb, slice(rb.start - t0, rb.stop - t0), cb, slice(cb.start - s0, cb.stop - s0),
                shape[1])
        for key in [key for key in filters if key[0] not in later]:
            del filters[key]
    return restore(out.to(blurred.dtype))


BLOCK_OPERATIONS = 160
"""Tensor operations per block of :func:`filter_regions` beyond those :func:`filter_work` counts
(the block's periodic extension, its windows' transfer functions, the Python around them), as
:func:`filter_saving` counts them. Fitted to the per-region Wiener filter on the 3 x 4 fields of
``scripts/wiener_tilings.py`` (2 CPU threads, blocks with ``8 radius`` of context): there the
work model ordered blocks and window tiles as measured on 15 of its 18 scenes, the three misses
within 0.03 s (at 0.4 to 1.4 MP); blocks took 0.08 against 0.04 s at 460 x 614 (k = 9) and
1.53 against 2.89 s at 12 MP RGB (k = 65). In the rerun of ``scripts/results/wiener_tilings.md``
it orders 16 of 18, the misses at 864 x 1152 (blocks 0.09 against 0.13 s) and 1008 x 1344
(0.11 s either way); blocks 0.07 against 0.04 s at 460 x 614, 1.51 against 2.60 s at 12 MP RGB."""


def filter_saving(image_size: Tuple[int, int], grid: Tuple[int, int], tile_margin: int, block_margin: int, pad: int, *,
                  window: str = "hat", overlap: float = 1.0) -> float:
    """The work :func:`filter_regions` (blocks with ``block_margin`` of context) saves against
    :func:`deconvolve_regions` with a one-FFT-pair solver (window tiles with ``tile_margin``),
    both extended by ``pad`` for the border, in pixels of FFT pairs (negative where the blocks do
    more): one pair per tile pixel less :func:`filter_work` and :data:`BLOCK_OPERATIONS` per
    block. ``-inf`` where the blocks would exceed :data:`REGION_WORK_LIMIT` (a coarser grid).

    Example:
        >>> filter_saving((460, 614), (3, 4), 10, 16, 9) < 0 < filter_saving((3024, 4032), (3, 4), 130, 256, 65)
        True
    """
    h, w = image_size
    rows = _filter_tiles(h, grid[0], block_margin, window, overlap, torch.float32, None)
    cols = _filter_tiles(w, grid[1], block_margin, window, overlap, torch.float32, None)
    if max(_filter_axis_work(rows, h), _filter_axis_work(cols, w)) > REGION_WORK_LIMIT:
        return -math.inf
    tiles = region_work(image_size, grid, tile_margin, pad, window=window, overlap=overlap)
    return tiles - _blocks_work(rows, cols, pad) - BLOCK_OPERATIONS * len(rows) * len(cols) * CALL_PIXELS


def filter_work(image_size: Tuple[int, int], grid: Tuple[int, int], margin: int, pad: int, *, window: str = "hat",
                overlap: float = 1.0) -> float:
    """Work of :func:`filter_regions`, in pixels of FFT pairs as :func:`transform_work`: per block's
    ``N0 x N1`` transform, one forward (half a pair), ``nr nc`` inverses along the rows (a quarter
    each) and ``nc`` along the columns of its rows (``Lr / N0`` of a quarter), in
    ``2 + 4 nr nc + 3 nc`` operations of :data:`CALL_PIXELS`."""
    h, w = image_size
    return _blocks_work(_filter_tiles(h, grid[0], margin, window, overlap, torch.float32, None),
                        _filter_tiles(w, grid[1], margin, window, overlap, torch.float32, None), pad)


def _blocks_work(rows, cols, pad: int) -> float:
    """:func:`filter_work` of the blocks of both axes (:func:`_filter_tiles`)."""
    work = 0.0
    for rb, t0, t1 in rows:
        n0 = fast_size(t1 - t0 + pad) if pad else t1 - t0
        for cb, s0, s1 in cols:
            n1 = fast_size(s1 - s0 + pad) if pad else s1 - s0
            nr, nc = len(rb.cells), len(cb.cells)
            work += (0.5 + nr * nc / 4 + nc * (rb.stop - rb.start) / n0 / 4) * n0 * n1
            work += (2 + 4 * nr * nc + 3 * nc) * CALL_PIXELS
    return work
