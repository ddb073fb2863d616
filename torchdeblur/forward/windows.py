"""Windows and borders: the partition of unity the field blur and the per-region solvers share,
and the border rules as index maps.

:func:`partition_windows` gives the smooth, overlapping 1-D windows (a partition of unity
centred on the cell centres) whose products weight the tiles of
:class:`~torchdeblur.engine.FieldOperator` and blend the regions of the per-region
deconvolvers. :func:`border_index` writes each border rule of :data:`BORDER_TYPES` as an index
map, exact for pads of any size and with the matching ``index_add`` as its adjoint.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Dict, Optional, Tuple, Union

import numpy as np
import torch
import torch.nn.functional as F

from .._check import check_choice, check_int, choose
from ..errors import InputTypeError, InputValueError

__all__ = ["BORDER_TYPES", "WINDOWS", "AxisWindows", "partition_windows", "border_index"]

BORDER_TYPES = ("reflect", "replicate", "circular", "constant")
"""Border types of every blur here: what the image is taken to be outside ``[0, H) x [0, W)``.

``reflect`` mirrors about the edge pixel (``x[-1] = x[1]``, as :func:`torch.nn.functional.pad`
and OpenCV's ``BORDER_REFLECT_101``), ``replicate`` repeats it, ``circular`` wraps around,
``constant`` is zero."""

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


def gather_padded(x: torch.Tensor, dim: int, index: torch.Tensor) -> torch.Tensor:
    """``x`` extended by one zero along ``dim``, indexed by ``index`` along ``dim``."""
    pad = [0, 0] * (x.ndim - 1 - (dim % x.ndim)) + [0, 1]
    return F.pad(x, pad).index_select(dim, index)

