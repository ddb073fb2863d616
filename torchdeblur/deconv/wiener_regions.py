"""Wiener-Hunt deconvolution per region of a PSF field: window tiles or the engine's blocks.

:func:`wiener_field` filters each cell's window support (plus a context) with its PSF and
blends the results by the forward model's windows, or runs on the engine's blocks
(:func:`~torchdeblur.forward.regions.filter_regions`) where :func:`wiener_tiling` finds them
cheaper and as accurate: every probed filter keeps :data:`BLOCKS_CONTAINED` of its response
within the blocks' context (:func:`probe_containment`).
"""

from __future__ import annotations

from functools import partial
from typing import Optional, Tuple, Union

import torch

from .._check import as_image_batch, check_int, check_positive
from .._fft import fast_size
from .._image import compute_dtype
from ..forward.regions import deconvolve_regions, filter_margin, filter_regions, filter_saving, support_radius
from ..errors import InputValueError
from ..psf.field import PSFField
from .boundary import PERIODIC_EXTENSIONS, UNPADDED, check_border
from .saturation import saturation_mask
from ._fourier import psf_to_otf, psf_to_otf_transposed, regulariser_power
from .wiener import DEFAULT_WEIGHT as WIENER_WEIGHT
from .wiener import WIENER_BORDERS, Callback, is_identity_psf, masked_wiener, wiener, wiener_filter


def context_margin(radius: int) -> int:
    """The default context of the per-region Wiener-Hunt solvers around each window's support:
    twice the kernels' support ``2 radius + 1`` (``2 k`` for kernels that fill their box; 4
    radius measured 0.5 dB worse on a k = 71 scene of ``scripts/deblur_quality.py``)."""
    return 2 * (2 * radius + 1)



def _regions(blurred, field, solve, margin, window, overlap, callback, trusted=None):
    margin = context_margin(support_radius(field.kernels)) if margin is None else check_int(margin, "margin", minimum=0)
    out = deconvolve_regions(blurred, field, solve, margin=margin, window=window, overlap=overlap, trusted=trusted)
    if callback is not None:
        callback(0, out)
    return out



def wiener_field(
    blurred: torch.Tensor,
    field: PSFField,
    weight: float = WIENER_WEIGHT,
    *,
    num_iter: int = 30,
    border: str = "liu_jia",
    callback: Optional[Callback] = None,
    reg: Union[str, torch.Tensor] = "laplacian",
    margin: Optional[int] = None,
    window: str = "hat",
    overlap: float = 1.0,
    saturation: Union[str, float, None] = "off",
    blocks: Union[bool, str] = "auto",
) -> torch.Tensor:
    """Wiener-Hunt deconvolution per region, blended with the forward model's windows.

    Each cell's PSF filters the blurred image where its window is non-zero, and the results
    are weighted by the windows and added: each window's support plus ``margin`` is
    deconvolved by :func:`~torchdeblur.deconv.wiener.wiener` (all regions of all images in one
    batched call). With ``blocks`` and a one-FFT border (:data:`BLOCK_BORDERS`) it runs on the
    engine's blocks instead (:func:`~torchdeblur.engine.filter_regions`): each block between
    window centres, with ``margin`` pixels of context, is extended by ``border``, transformed
    once and filtered by each of its windows' PSFs; by default (``"auto"``) where that is
    cheaper and as accurate (:func:`wiener_tiling`). A tile's edges inside the photo have real
    image beyond them and are handled like the photo's border, far enough away (``margin``)
    that their error falls off.

    Args:
        blurred: ``(B, C, H, W)``, ``(C, H, W)`` or ``(H, W)`` float tensor.
        field: :class:`~torchdeblur.field.PSFField`, ``image_size == (H, W)``.
        weight, num_iter, border, reg: as :func:`~torchdeblur.deconv.wiener.wiener`, for every
            region's edges; ``border="liu_jia"`` (one FFT pair per region) by default, where
            the single-PSF filter defaults to ``"masked"``: a region's edges inside the photo
            have real image beyond them and lie ``margin`` pixels from its window, and the
            unknown-boundary model costs ``2 num_iter`` FFT pairs per region.
        callback: ``callback(0, x)`` once, with the blended result.
        margin: pixels of context around each window's support (or block); ``None`` =
            :func:`context_margin` (:func:`~torchdeblur.engine.filter_margin` for blocks) of
            the kernels' measured support radius.
        window, overlap: the blending windows (:func:`~torchdeblur.blur.partition_windows`).
        saturation: clipped highlights, as :func:`richardson_lucy_field`: where the image has
            clipped pixels, every region is solved with them (and their rim) masked out of the
            data term, by the unknown-boundary solve
            (:func:`~torchdeblur.deconv.wiener.masked_wiener`, ``num_iter`` conjugate-gradient
            steps); an image without clipped pixels keeps the one-FFT filter.
        blocks: filter on the engine's blocks: one transform per block instead of one per
            window (12 MP RGB, 3 x 4 field: 1.94 s against 3.29 s, ``scripts/bench_engine.py``),
            +0.2 to +2.2 dB on ``scripts/deblur_quality.py``'s scenes and the 12 MP bench, the
            same PSNR on short PSFs, but 2.1 to 5.9 dB worse on long ones (k = 51 to 185 on 3 x
            4 cells of 153 to 576 px) and 1.5 dB worse at 12 MP (k = 85), where long PSFs under
            a weak prior ring from a block's cut (``scripts/wiener_tilings.py``, which also
            measures narrower ``overlap``: faster, and 0.2 to 5.5 dB worse on average).
            ``"auto"`` (default): with ``border="liu_jia"``, :func:`wiener_tiling`: blocks
            where every probed filter's reach fits their context and they do less work there,
            with the least such context from ``2 radius`` (the 12 MP bench: ``2.7 radius``,
            1.29 s and 40.68 dB against 1.94 s and 40.84 dB with ``8 radius``), else the window
            tiles (which the other borders keep).

    Returns:
        The restored image in the layout, dtype and device of ``blurred`` (not clipped).

    Raises:
        InputTypeError, ShapeError, InputValueError: as :func:`~torchdeblur.deconv.wiener.wiener`.

    Example:
        >>> field = PSFField.from_kernels(torch.ones(2, 3, 5, 5) / 25, (37, 53))
        >>> wiener_field(torch.rand(1, 3, 37, 53), field).shape
        torch.Size([1, 3, 37, 53])
    """

    check_border(border, WIENER_BORDERS, "wiener_field")
    if not (blocks is True or blocks is False or blocks == "auto"):
        raise InputValueError(f"`blocks` of wiener_field must be True, False or 'auto', got {blocks!r}")
    x, restore = as_image_batch(blurred, "blurred")
    trusted = saturation_mask(x.to(compute_dtype(x.dtype)), saturation)
    if trusted is not None:
        check_positive(weight, "weight")

        def masked(tiles: torch.Tensor, psfs: torch.Tensor, trusted_tiles: torch.Tensor) -> torch.Tensor:
            return masked_wiener(tiles, psfs, weight, trusted_tiles, reg=reg, num_iter=max(num_iter, 1))

        out = _regions(x.to(trusted.dtype), field, masked, margin, window, overlap, callback, trusted)
        return restore(out.to(x.dtype))

    context = None
    if blocks == "auto":  # measured with the default border only; the others keep their window tiles
        tiling, context = wiener_tiling(field, x.shape[-2:], weight, reg, margin, window=window,
                                        overlap=overlap) if border == "liu_jia" else ("windows", None)
        blocks = tiling == "blocks"
    if blocks is True and border in BLOCK_BORDERS:
        if context is None:
            context = filter_margin(support_radius(field.kernels)) if margin is None else check_int(margin, "margin", minimum=0)
        weight = check_positive(weight, "weight")
        out = filter_regions(blurred, field, partial(_wiener_transfer, weight=weight, reg=reg),
                             partial(PERIODIC_EXTENSIONS[border], psf=None), border not in UNPADDED,
                             margin=context, window=window, overlap=overlap)
        if callback is not None:
            callback(0, as_image_batch(out, "out")[0])
        return out

    def solve(tiles: torch.Tensor, psfs: torch.Tensor) -> torch.Tensor:
        return wiener(tiles, psfs, weight, reg=reg, border=border, num_iter=num_iter)

    return _regions(blurred, field, solve, margin, window, overlap, callback)



BLOCKS_CONTAINED = 0.975
"""The share of its impulse response's energy that every probed cell's Wiener-Hunt filter must
keep within the blocks' context for :func:`wiener_tiling` to take blocks: where a filter's
response reaches farther, a block's cut rings into the block. Measured on the 18 scenes of
``scripts/wiener_tilings.py`` (``weight = 1e-3``, the Laplacian, ``8 radius`` of context, the
``share`` column of ``scripts/results/wiener_tilings.md``): the long hand shakes' filters keep
0.942 to 0.959 (blocks 1.5 to 5.9 dB worse than window tiles there), the short ones 0.998 to
1.0 (the same PSNR either way) and the 12 MP bench scene's 0.993 (+1.6 dB on blocks). On
``scripts/deblur_quality.py``'s three scenes (all cells, not committed) 0.941, 0.947 and 0.982,
with blocks +1.5, +0.2 and +2.1 dB: the rule gives up the first two gains. The least context
where the bench scene's probes keep it, ``2.7 radius``, gave 40.68 dB (``8 radius``: 40.84,
window tiles 39.24)."""



def filter_containment(psfs: torch.Tensor, weight: float, reg, margin: int) -> torch.Tensor:
    """How much of each Wiener-Hunt filter's impulse response lies near its centre: ``(N, margin
    + 1)``, column ``m`` the share of its energy in the ``(2 m + 1)^2`` square, computed on a
    torus of ``4 margin + 1`` (fast size) in the PSFs' dtype (so non-decreasing along a row).

    The filter ``conj(K) / (|K|^2 + weight |D|^2)`` of a long motion PSF under a weak prior
    (``|D|^2`` small at low frequencies) has a response that decays slowly: whatever cuts the
    image within its reach rings through the result.

    Args:
        psfs: ``(N, k, k)``; weight, reg: as :func:`~torchdeblur.deconv.wiener.wiener`.
        margin: pixels, ``>= 0``.

    Example:
        >>> delta = torch.zeros(1, 3, 3, dtype=torch.float64); delta[0, 1, 1] = 1.0
        >>> float(filter_containment(delta, 1e-3, "laplacian", 8)[0, -1]) > 0.9999
        True
    """
    n = fast_size(4 * margin + 1)
    power = weight * regulariser_power(reg, (n, n), psfs.dtype, psfs.device)
    energy = torch.fft.irfft2(wiener_filter(psf_to_otf(psfs, (n, n)), power), s=(n, n)).square_()
    d = torch.arange(n, device=psfs.device)
    d = torch.minimum(d, n - d)
    ring = torch.maximum(d[:, None], d[None, :]).clamp_(max=margin + 1).flatten()  # beyond margin: margin + 1
    rings = torch.zeros(energy.shape[0], margin + 2, dtype=energy.dtype, device=energy.device)
    rings.index_add_(1, ring, energy.flatten(1))
    return rings.cumsum(1)[:, :-1] / energy.sum((-2, -1))[:, None]



def _probe_cells(gh: int, gw: int):
    """The cells :func:`wiener_tiling` probes: the corners and the centre."""
    return sorted({(0, 0), (0, gw - 1), (gh - 1, 0), (gh - 1, gw - 1), (gh // 2, gw // 2)})



def probe_containment(field: PSFField, weight: float = WIENER_WEIGHT, reg: Union[str, torch.Tensor] = "laplacian",
                      margin: Optional[int] = None, *, stop_below: Optional[float] = None) -> torch.Tensor:
    """The least :func:`filter_containment` of the probed cells' filters (the field's corner
    cells and its centre cell, of every image, in float32) within each radius up to ``margin``
    pixels (``None`` = :func:`~torchdeblur.engine.filter_margin` of the kernels' support radius):
    ``(margin + 1,)``, what :func:`wiener_tiling` compares with :data:`BLOCKS_CONTAINED`.

    The filters are probed one at a time, the most spread kernels (largest second moment about
    their centroid: the longest paths) first; with ``stop_below``, the probing stops at the
    first filter that keeps less than that within ``margin`` (the result's last entry is then
    below it).

    Example:
        >>> kernels = torch.zeros(3, 4, 9, 9); kernels[..., 4, 4] = 1.0   # no blur
        >>> float(probe_containment(PSFField.from_kernels(kernels, (200, 300)))[-1]) > 0.9999
        True
    """
    kernels = field.kernels if field.kernels.ndim == 5 else field.kernels[None]
    r = support_radius(kernels)
    c = kernels.shape[-1] // 2
    psfs = torch.stack([kernels[:, i, j, c - r: c + r + 1, c - r: c + r + 1] for i, j in _probe_cells(*kernels.shape[1:3])],
                       dim=1).reshape(-1, 2 * r + 1, 2 * r + 1).float()
    margin = filter_margin(r) if margin is None else check_int(margin, "margin", minimum=0)
    weight = check_positive(weight, "weight")
    d = torch.arange(2 * r + 1, dtype=psfs.dtype, device=psfs.device)
    mass = psfs.sum((-2, -1))[:, None].clamp_min(torch.finfo(psfs.dtype).tiny)

    def variance(marginal: torch.Tensor) -> torch.Tensor:  # (N, 2r + 1) -> (N,)
        return (marginal * d**2).sum(-1) - (marginal * d).sum(-1) ** 2

    spread = variance(psfs.sum(-1) / mass) + variance(psfs.sum(-2) / mass)
    least = None
    for n in spread.argsort(descending=True).tolist():
        share = filter_containment(psfs[n: n + 1], weight, reg, margin)[0]
        least = share if least is None else torch.minimum(least, share)
        if stop_below is not None and share[-1] < stop_below:
            break
    return least



BLOCK_CONTEXT = 2
"""The least context :func:`wiener_tiling` gives the blocks, in kernel support radii. On the short
hand shakes of ``scripts/wiener_tilings.py`` (k = 9 to 29) every probed filter keeps
:data:`BLOCKS_CONTAINED` of its response within 1.1 to 1.8 radii, and blocks with that context
were up to 0.11 dB worse than with ``8 radius`` (1728 x 2304: 36.99 against 37.11 dB); with
``2 radius`` at least, 0.01 to 0.03 dB."""



def wiener_tiling(field: PSFField, image_size, weight: float = WIENER_WEIGHT, reg: Union[str, torch.Tensor] = "laplacian",
                  margin: Optional[int] = None, *, window: str = "hat", overlap: float = 1.0) -> Tuple[str, int]:
    """How :func:`wiener_field` cuts its regions with ``blocks="auto"``: ``("blocks", context)``
    or ``("windows", margin)``, the tiling and its context in pixels.

    Blocks where every probed filter keeps :data:`BLOCKS_CONTAINED` of its response within the
    blocks' context (:func:`probe_containment`: the field's corner cells and its centre cell, of
    every image, in float32) and they do less work there
    (:func:`~torchdeblur.engine.filter_saving`: large images; small ones pay for each block's
    operations); else the window tiles. The context is the least radius within which the probed
    filters keep that share, from :data:`BLOCK_CONTEXT` radii of the kernels' support up to
    :func:`~torchdeblur.engine.filter_margin` (a given ``margin`` is the context of either
    tiling). The probes cost one FFT pair of ``(4 filter_margin + 1)^2`` each and stop at the
    first filter that fails, the most spread kernels first; where all of them would cost more
    than half the work the blocks would save at their least context (long kernels, whose
    context is wide), the window tiles are kept unprobed.

    Args:
        field: :class:`~torchdeblur.field.PSFField`; image_size: ``(H, W)``.
        weight, reg, margin, window, overlap: as :func:`wiener_field`.

    Example:
        >>> kernels = torch.zeros(3, 4, 9, 9); kernels[..., 4, 3:6] = 1 / 3
        >>> wiener_tiling(PSFField.from_kernels(kernels, (200, 300)), (200, 300))   # small: blocks cost more
        ('windows', 6)
    """
    kernels = field.kernels if field.kernels.ndim == 5 else field.kernels[None]
    h, w = int(image_size[0]), int(image_size[1])
    gh, gw = kernels.shape[1:3]
    r = support_radius(kernels)
    tile_margin = context_margin(r) if margin is None else check_int(margin, "margin", minimum=0)
    widest = filter_margin(r) if margin is None else tile_margin
    least = min(BLOCK_CONTEXT * r, widest) if margin is None else tile_margin

    def saving(context: int) -> float:
        return filter_saving((h, w), (gh, gw), tile_margin, context, max(2 * r + 1, 8), window=window, overlap=overlap)

    if saving(least) <= 2 * kernels.shape[0] * len(_probe_cells(gh, gw)) * fast_size(4 * widest + 1) ** 2:
        return "windows", tile_margin
    kept = torch.nonzero(probe_containment(field, weight, reg, widest, stop_below=BLOCKS_CONTAINED)[least:] >= BLOCKS_CONTAINED)
    context = least + int(kept[0]) if len(kept) else None
    return ("blocks", context) if context is not None and saving(context) > 0 else ("windows", tile_margin)



BLOCK_BORDERS = ("liu_jia", "reflect", "circular")
"""The borders for which :func:`wiener_field` filters on the engine's blocks when asked
(``blocks=True``, :func:`~torchdeblur.engine.filter_regions`); ``"masked"`` and ``"edgetaper"``
(which tapers each tile by its own PSF) always solve per window tile
(:func:`~torchdeblur.engine.deconvolve_regions`)."""



def _wiener_transfer(psfs: torch.Tensor, shape, weight: float, reg) -> torch.Tensor:
    """The Wiener-Hunt filter ``conj(K) / (|K|^2 + weight |D|^2)`` of ``(N, k, k)`` PSFs on an
    ``(N0, N1)`` torus, transposed ``(N, N1 // 2 + 1, N0)`` as :func:`~torchdeblur.engine.filter_regions`
    takes it; ``1 / sum(psf)`` for an identity PSF (as :func:`~torchdeblur.deconv.wiener.wiener`)."""
    power = regulariser_power(reg, shape, psfs.dtype, psfs.device).transpose(-1, -2)
    filt = wiener_filter(psf_to_otf_transposed(psfs, shape), weight * power)
    ident = is_identity_psf(psfs[:, None])
    if bool(ident.any()):
        filt = torch.where(ident[:, None, None], (1 / psfs.sum((-2, -1)))[:, None, None].to(filt.dtype), filt)
    return filt


__all__ = ["BLOCK_BORDERS", "BLOCK_CONTEXT", "BLOCKS_CONTAINED", "context_margin", "filter_containment", "probe_containment",
           "wiener_field", "wiener_tiling"]
