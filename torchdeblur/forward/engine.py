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
  Small blocks of one kind (the same windows, length and transform length) go through each
  tensor operation together (:func:`~torchdeblur.forward.tiles.block_batches`): the quarter-size
  level of a 12 MP photo's multiscale start, 221 blocks of 63 px, took 2.7x less time so.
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
from typing import Callable, Dict, Optional, Tuple

import torch
import torch.nn.functional as F
from kornia.filters import filter2d

from .._check import check_choice, recorded
from .._fft import irfft2
from ..errors import InputValueError
from .tiles import TILINGS, _Axis, _Block, _Run, batch_run, block_batches, choose_tiling, kernel_support, spectra_size
from .windows import border_index, gather_padded

__all__ = ["CHUNK_BYTES", "FFT_FROM_KERNEL_SIZE", "METHODS", "SPECTRA_BYTES", "BlurOperator", "FieldOperator"]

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
            ``None``; blocks go one at a time).
        tiling: one of :data:`TILINGS`.
        max_spectra_bytes: the kernel spectra are cached where they fit this
            (:data:`SPECTRA_BYTES` if ``None``), else made afresh per chunk and call.

    Attributes:
        margins: ``(top, bottom, left, right)``: how far the domain reaches beyond the image,
            the kernels' measured support (at most ``k // 2``).
        domain: ``(H + top + bottom, W + left + right)``.
        radius: ``k // 2``.
        tiling: ``"windows"`` or ``"blocks"``, as chosen.
        spectra_bytes: what the cached kernel spectra take (0 where they are not cached).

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
                 max_bytes: Optional[int] = None, tiling: str = "auto", max_spectra_bytes: Optional[int] = None):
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
        batches, self._blocks = block_batches(self.rows, self.cols) if self.tiling == "blocks" else ([], [])
        self._batches = [(batch_run(r), batch_run(c)) for r, c in batches]
        self._spectra: Dict[Tuple[int, ...], torch.Tensor] = {}
        self._indices: Dict[tuple, Tuple[torch.Tensor, torch.Tensor]] = {}  # the batches' gathers (:meth:`_gather`)
        cached = self.kernels.shape[0] * spectra_size(self.rows, self.cols, self.tiling) * 2 * self.kernels.element_size()
        self._cache = method == "fft" and cached <= (SPECTRA_BYTES if max_spectra_bytes is None else max_spectra_bytes)
        self.spectra_bytes = cached if self._cache else 0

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

    def _batch_spectrum(self, n: int, rr: _Run, cr: _Run, i: int, j: int) -> torch.Tensor:
        """Window pair ``(i, j)``'s kernel spectra of batch ``n``, ``(Bk, 1, R, C, Nc // 2 + 1, Nr)`` (cached)."""
        key = ("batch", n, i, j)
        spec = self._spectra.get(key)
        if spec is None:
            kern = self.kernels.index_select(1, rr.cells[:, i]).index_select(2, cr.cells[:, j])
            spec = torch.fft.rfft2(kern, s=(rr.nfft, cr.nfft)).transpose(-1, -2).contiguous()[:, None]
            if self._cache:
                self._spectra[key] = spec
        return spec

    def _gather(self, x: torch.Tensor, n: int, lr: int, lc: int) -> torch.Tensor:
        """The pieces of batch ``n``'s blocks, ``lr x lc`` from each start: ``(..., R, lr, C, lc)``, one
        copy out of the batch's bounding box (its indices made once per batch and length)."""
        rr, cr = self._batches[n]
        key = ("gather", n, lr, lc, x.device)
        if key not in self._indices:
            rows = torch.tensor(rr.starts, device=x.device)[:, None] - rr.starts[0] + torch.arange(lr, device=x.device)
            cols = torch.tensor(cr.starts, device=x.device)[:, None] - cr.starts[0] + torch.arange(lc, device=x.device)
            self._indices[key] = (rows.flatten(), cols.flatten())
        rows, cols = self._indices[key]
        box = x[..., rr.starts[0]: rr.starts[-1] + lr, cr.starts[0]: cr.starts[-1] + lc]
        return box.index_select(-2, rows).index_select(-1, cols).view(*x.shape[:-2], len(rr.starts), lr, len(cr.starts), lc)

    def _forward_blocks(self, x: torch.Tensor, canvas: torch.Tensor) -> None:
        """Add ``sum_ij K_ij * (w_ij . x)`` into ``canvas`` block by block (small ones batched), the sum
        in the Fourier domain."""
        er, ec = self.extent
        track = recorded(x, self.kernels)
        for rb, cb in self._blocks:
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
        for n, (rr, cr) in enumerate(self._batches):
            lr, lc = rr.length + er - 1, cr.length + ec - 1
            piece = self._gather(x, n, rr.length, cr.length)  # (B, C, R, Lr, C', Lc)
            total = None
            for j in range(cr.cells.shape[1]):
                cols = torch.fft.rfft(piece * cr.weights[:, j], n=cr.nfft, dim=-1).permute(0, 1, 2, 4, 5, 3).contiguous()
                for i in range(rr.cells.shape[1]):
                    spec = torch.fft.fft(cols * rr.weights[:, i, None, None, :], n=rr.nfft, dim=-1)
                    kspec = self._batch_spectrum(n, rr, cr, i, j)
                    term = spec * kspec if track else spec.mul_(kspec)
                    total = term if total is None else (total + term if track else total.add_(term))
            rows = torch.fft.ifft(total, dim=-1)[..., :lr].transpose(-1, -2)
            out = torch.fft.irfft(rows, n=cr.nfft, dim=-1)[..., :lc]  # (B, C, R, C', lr, lc)
            for r, r0 in enumerate(rr.starts):
                for c, c0 in enumerate(cr.starts):
                    canvas[..., r0: r0 + lr, c0: c0 + lc] += out[:, :, r, c]

    def _adjoint_blocks(self, canvas: torch.Tensor, out: torch.Tensor) -> None:
        """Write the transpose of :meth:`_forward_blocks` of ``canvas`` into ``out``, block by block."""
        er, ec = self.extent
        for rb, cb in self._blocks:
            lr, lc = rb.stop - rb.start, cb.stop - cb.start
            piece = canvas[..., rb.start: rb.stop + er - 1, cb.start: cb.stop + ec - 1]
            if len(rb.cells) == len(cb.cells) == 1:
                out[..., rb.start: rb.stop, cb.start: cb.stop] = self._single(piece, rb, cb, True)
                continue
            spec = torch.fft.rfft2(piece, s=(rb.nfft, cb.nfft)).transpose(-1, -2).contiguous()
            out[..., rb.start: rb.stop, cb.start: cb.stop] = _blend_inverse(
                spec, lambda i, j: self._block_spectrum(i, j, rb.nfft, cb.nfft).conj(), zip(rb.weights, rb.cells),
                slice(0, lr), zip(cb.weights, cb.cells), slice(0, lc), cb.nfft)
        for n, (rr, cr) in enumerate(self._batches):
            lr, lc = rr.length, cr.length
            piece = self._gather(canvas, n, lr + er - 1, lc + ec - 1).permute(0, 1, 2, 4, 3, 5)
            spec = torch.fft.rfft2(piece, s=(rr.nfft, cr.nfft)).transpose(-1, -2).contiguous()
            blocks = _blend_inverse(
                spec, lambda i, j: self._batch_spectrum(n, rr, cr, i, j).conj(),
                [(rr.weights[:, i, None, None, :], i) for i in range(rr.cells.shape[1])], slice(0, lr),
                [(cr.weights[:, j, None, :], j) for j in range(cr.cells.shape[1])], slice(0, lc), cr.nfft)
            for r, r0 in enumerate(rr.starts):
                for c, c0 in enumerate(cr.starts):
                    out[..., r0: r0 + lr, c0: c0 + lc] = blocks[:, :, r, c]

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
            spec = spec * kspec if recorded(spec, kspec) else spec.mul_(kspec)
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
        if recorded(x, windows):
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


def _blend_inverse(spec: torch.Tensor, filters: Callable[[int, int], torch.Tensor], row_windows, rows: slice,
                   col_windows, cols: slice, n1: int) -> torch.Tensor:
    """``sum_ij a_i b_j . F^-1(G_ij . spec)`` on a block, the separable windows applied within the
    inverse: one transform along the rows per window pair, one along the columns per column window.

    Args:
        spec: a tile's real spectrum, transposed ``(..., N1 // 2 + 1, N0)``.
        filters: ``G(i, j)``, broadcastable to ``spec``.
        row_windows, col_windows: the block's windows along each axis, ``(a_i, i)`` and ``(b_j, j)``:
            values broadcastable to the rows of ``spec``'s inverse (``(..., rows)``) and to the
            block (``(..., rows, cols)``), and the keys ``filters`` takes; rows, cols: where the
            block lies in the tile.
        n1: the tile's transform length along the columns.

    Returns:
        ``(..., rows, cols)``.
    """
    row_windows = list(row_windows)
    total = None
    for b, j in col_windows:
        part = None
        for a, i in row_windows:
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


