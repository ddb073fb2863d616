"""The exact camera-shake blur: the time-weighted average of the image warped by each homography.

:func:`projective_blur` is the model the PSF fields approximate, and the reference every
forward-model and deconvolution measurement here is made against (never our own field blur).

Convention:
    Images are ``(B, C, H, W)``; ``u`` is the column, ``v`` the row, pixel centres at integers.
    A homography ``H`` maps ``t0`` pixels to ``t`` pixels, so the image recorded at ``t`` is
    ``I_t(x) = I_t0(H^-1 x)``.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import torch
import torch.nn.functional as F

from .._check import check_choice, check_finite, check_int, check_type
from .._image import compute_dtype, finite_or_raise, image_batch
from ..errors import InputTypeError, InputValueError, ProjectionError, ShapeError, TorchDeblurWarning
from ..psf.field import SUM_TOLERANCE
from .windows import BORDER_TYPES, border_index, gather_padded

__all__ = ["field_projective_blur", "projective_blur"]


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
    x, restore = image_batch(image, "image")
    out_dtype = x.dtype
    cdtype = compute_dtype(x.dtype)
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
        if bool(((wts.sum(-1) - 1).abs() > SUM_TOLERANCE).any()):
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
        src_img, mode = gather_padded(gather_padded(x, 2, rpad), 3, cpad), "border"  # (B, C, H + 2, W + 2)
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
    return restore(finite_or_raise(out.to(out_dtype), "`image` values or `weights`"))


def field_projective_blur(image: torch.Tensor, field, *, border_type: str = "reflect") -> torch.Tensor:
    """The exact blur of the motion a :func:`~torchdeblur.psf.psf_field` field was made from.

    Warps by the field's own homographies (``field.homographies``, the ones its paths came from:
    nothing is integrated again) with its time weights: one set for the whole image with a global
    shutter, one per row band of cells with a rolling shutter (band ``i`` = the rows of cell row
    ``i``, each with its own window).

    Args:
        image: ``(B, C, H, W)``, ``(C, H, W)`` or ``(H, W)`` float tensor, ``(H, W) = field.image_size``.
        field: a :class:`~torchdeblur.psf.field.PSFField` from :func:`~torchdeblur.psf_field`.
        border_type: as :func:`projective_blur`.

    Returns:
        The blurred image in the layout, dtype and device of ``image``.

    Raises:
        InputValueError: a field without homographies (kernels from elsewhere). Otherwise as
            :func:`projective_blur`.
    """
    if field.homographies is None or field.weights is None or field.times is None:
        raise InputValueError("`field` has no homographies (kernels from elsewhere): the exact blur needs the motion; "
                              "use psf_field's field, or projective_blur with homographies")
    hs, weights, times = field.homographies, field.weights[:, 0], field.times[:, 0]
    if all(torch.equal(times[i], times[0]) for i in range(1, len(times))):  # global shutter: one window for every row
        return projective_blur(image, hs[0], weights[0], border_type=border_type)
    return projective_blur(image, hs, weights, border_type=border_type)
