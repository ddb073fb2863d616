"""Per-region deconvolution: each cell's tile solved on its own, blended by the engine's windows.

:func:`deconvolve_regions` runs a single-PSF solver on each window's tile (its support plus a
context) and blends the results with the partition-of-unity windows; :func:`filter_regions`
applies one linear filter per cell on blocks, the windows' blend done in the Fourier domain.
Both chunk their tiles to a memory budget (:data:`~torchdeblur.forward.engine.CHUNK_BYTES`) and
refuse fields whose tiles would be many times the image (:data:`REGION_WORK_LIMIT`).
"""

from __future__ import annotations

import math
import warnings
from typing import Callable, Dict, Optional, Tuple

import torch

from .._check import as_image_batch, check_int
from .._fft import fast_size
from .._image import compute_dtype
from ..errors import ShapeError, TorchDeblurWarning, user_stacklevel
from ..psf.field import cell_centres, field_kernels_for
from . import engine
from .engine import _blend_inverse
from .tiles import CALL_PIXELS, _axis_blocks, kernel_support
from .windows import partition_windows

__all__ = ["BLOCK_OPERATIONS", "REGION_WORK", "REGION_WORK_LIMIT", "deconvolve_regions", "filter_margin", "filter_regions",
           "filter_saving", "filter_work", "region_grid", "region_length", "region_margin", "region_work", "support_radius"]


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
    (:data:`~torchdeblur.forward.engine.CHUNK_BYTES`); the results are weighted by their windows and added:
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
    budget = engine.CHUNK_BYTES if max_bytes is None else int(max_bytes)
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
    :func:`~torchdeblur.deconv.wiener_regions.wiener_field` takes blocks by default only where its probes find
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
                spec, window_filter, zip(rb.weights, rb.cells), slice(rb.start - t0, rb.stop - t0),
                zip(cb.weights, cb.cells), slice(cb.start - s0, cb.stop - s0), shape[1])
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
