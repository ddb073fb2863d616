"""How the engine cuts a domain for its transforms: window tiles or blocks, and their work.

Each image axis is cut either into one tile per window (the window's support plus the kernels'
reach) or into *blocks*, the pieces between window centres where the same few windows overlap
(:data:`TILINGS`); :func:`transform_work` counts the transform work of each, and
:func:`choose_tiling` takes the smaller. The operator that uses them is
:class:`~torchdeblur.forward.engine.FieldOperator`; the per-region solvers cut their tiles here
too (:mod:`~torchdeblur.forward.regions`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Dict, Tuple

import numpy as np
import torch

from .._fft import fast_size
from .windows import partition_windows

__all__ = ["BATCH_VALUES", "CALL_PIXELS", "TILINGS", "block_batches", "choose_tiling", "kernel_support", "spectra_size",
           "transform_work"]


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


BATCH_VALUES = 2**15
"""Complex values of one channel's transforms that :class:`~torchdeblur.forward.engine.FieldOperator`
puts through one call for a batch of blocks (:func:`block_batches`): blocks whose transform holds at
most half of it go in batches of their kind (the same windows, length and transform length), larger
ones one at a time. A small block costs its tensor operations' fixed cost, not its pixels. Issue 32,
the 12 x 16 field of a 12 MP photo's multiscale start, blur + adjoint, 2 CPU threads: at 1/4 size
(221 blocks of about 63 px, an 8 x 14 px support) 0.141 + 0.155 s block by block, 0.053 + 0.054 s
batched; at 1/2 size 0.233 + 0.241 s against 0.198 + 0.232 s. A prototype's batches of about
2^15.4 values a channel (1 MiB of 3 channels) beat 2^17.4 (0.060 + 0.065 s against 0.072 + 0.067 s
at 1/4 size), and it lost at full size (252 px blocks, one a batch: 0.74 + 0.83 s against
0.56 + 0.62 s), hence the bound and the blocks left alone above it."""


@dataclass(frozen=True)
class _Run:
    """Blocks of one axis of one kind (windows, length, transform length): one axis of a batch."""

    starts: Tuple[int, ...]  # domain index of each block's first sample
    cells: torch.Tensor  # (n, m) int64: each block's m windows
    weights: torch.Tensor  # (n, m, L): their values on it
    nfft: int

    @property
    def length(self) -> int:
        return int(self.weights.shape[-1])


def _runs(blocks) -> list:
    kinds: Dict[Tuple[int, int, int], list] = {}
    for b in blocks:
        kinds.setdefault((len(b.cells), b.stop - b.start, b.nfft), []).append(b)
    return list(kinds.values())


def batch_run(blocks) -> _Run:
    """One axis of a batch of :func:`block_batches` as the tensors the engine reads."""
    return _Run(tuple(b.start for b in blocks), torch.tensor([b.cells for b in blocks], device=blocks[0].weights.device),
                torch.stack([b.weights for b in blocks]), blocks[0].nfft)


def block_batches(rows, cols) -> Tuple[list, list]:
    """The blocks of a ``blocks`` tiling as ``(batches, singles)``: ``batches``, ``[(row blocks, column
    blocks)]`` of small blocks of one kind (at most :data:`BATCH_VALUES` transform values each; the
    engine reads each axis as :func:`batch_run`); ``singles``, ``[(row block, column block)]`` the
    others, one at a time. Grouping only, no tensors: the plan counts every candidate tiling by it."""
    batches, singles = [], []
    for rkind in _runs(rows):
        for ckind in _runs(cols):
            per = rkind[0].nfft * (ckind[0].nfft // 2 + 1)
            if 2 * per > BATCH_VALUES:
                singles.extend((rb, cb) for rb in rkind for cb in ckind)
                continue
            nc = max(1, min(len(ckind), BATCH_VALUES // per))
            nr = max(1, min(len(rkind), BATCH_VALUES // (per * nc)))
            batches.extend((rkind[i: i + nr], ckind[j: j + nc])
                           for i in range(0, len(rkind), nr) for j in range(0, len(ckind), nc))
    return batches, singles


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
    ``(nc Lr / Nr / 4 + nr nc / 4 + 1 / 2) Nr Nc``, in ``3 + 2 nc + 4 nr nc`` operations, or
    batched (:func:`block_batches`) in ``6 + 3 nc + 4 nr nc`` a batch and one a block (its paste).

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
    batches, singles = block_batches(rows, cols)
    for r, c in singles:
        work += (3 + 2 * len(c.cells) + 4 * len(r.cells) * len(c.cells)) * CALL_PIXELS
    for r, c in batches:
        nr, nc = len(r[0].cells), len(c[0].cells)
        work += (6 + 3 * nc + 4 * nr * nc + len(r) * len(c)) * CALL_PIXELS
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
    batches, singles = block_batches(rows, cols)
    shapes = {(i, j, r.nfft, c.nfft) for r, c in singles for i in r.cells for j in c.cells}
    batched = sum(len(r) * len(r[0].cells) * len(c) * len(c[0].cells) * r[0].nfft * (c[0].nfft // 2 + 1)
                  for r, c in batches)
    return batched + sum(nr * (nc // 2 + 1) for _, _, nr, nc in shapes)


