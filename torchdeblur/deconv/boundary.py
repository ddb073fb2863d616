"""Image borders for FFT deconvolution: periodic extensions of a non-periodic blurred image.

An FFT deconvolver assumes the blurred image is periodic, a circular convolution. A photo is
not: its left and right columns do not meet, and near its border the blur mixed in light from
outside the frame. Each function here extends an ``(H, W)`` image to an ``(N0, N1)`` torus
(the image at ``[0, H) x [0, W)``, the band ``[H, N0)`` / ``[W, N1)`` wrapping round to its
top and left edges) so that the jump at the seam becomes smooth; the deconvolver works on the
torus and crops. :data:`PERIODIC_EXTENSIONS` is the registry the Wiener filters choose from.

What each costs and gives is measured in :func:`torchdeblur.deconv.wiener` (table there).

References:
    R. Liu, J. Jia, "Reducing boundary artifacts in image deconvolution", ICIP 2008.
    MATLAB ``edgetaper`` (Image Processing Toolbox): blend the image with its own circular blur
    near the border, weighted by the PSF's autocorrelation.
"""

from __future__ import annotations

import math
from typing import Callable, Dict, Tuple

import torch

from ..errors import InputValueError
from ..forward.windows import border_index
from .._fft import fast_size, irfft2
from ._fourier import psf_to_otf

Extension = Callable[[torch.Tensor, Tuple[int, int], torch.Tensor], torch.Tensor]

BORDERS = ("masked", "liu_jia", "reflect", "edgetaper", "circular", "zero")
"""The one vocabulary of every deconvolver's ``border``: how the photo's edge is modelled.

``masked``: the image is unknown beyond its edge and estimated with it (the blur of a photo
brings in light from outside the frame; the solver works on a domain larger than the photo and
fits only the observed pixels). ``liu_jia``: a smooth periodic extension (Liu and Jia 2008)
held fixed. ``reflect``: mirrored about the edge pixels. ``edgetaper``: MATLAB's taper of the
image into its own blur. ``circular``: the image is periodic. ``zero``: black outside
(scikit-image's ``richardson_lucy``). Each deconvolver supports the subset its model allows
and names it in its error message."""


def check_border(border, supported: Tuple[str, ...], method: str) -> str:
    """``border`` if it is one of ``supported`` (a subset of :data:`BORDERS`), else a clear error.

    Example:
        >>> check_border("masked", ("masked", "circular"), "richardson_lucy")
        'masked'
    """
    if border not in supported:
        known = "" if border in BORDERS else f" (the border models are {', '.join(BORDERS)})"
        raise InputValueError(f"`border` of {method} must be one of {', '.join(supported)}, got {border!r}{known}")
    return border


def extension_shape(size: Tuple[int, int], psf_size: Tuple[int, int]) -> Tuple[int, int]:
    """The torus an ``(H, W)`` image is extended to: a band at least as wide as the PSF (and 8 px),
    rounded up to fast FFT sizes.

    Example:
        >>> extension_shape((37, 53), (5, 7))
        (45, 64)
    """
    band = max(psf_size[0], psf_size[1], 8)
    return fast_size(size[0] + band), fast_size(size[1] + band)


def _interp(a: torch.Tensor, b: torch.Tensor, n: int) -> torch.Tensor:
    """``n`` points strictly between ``a`` and ``b`` (..., ) on a straight line, ``(..., n)``."""
    t = torch.arange(1, n + 1, dtype=a.dtype, device=a.device) / (n + 1)
    return a[..., None] + (b - a)[..., None] * t


def _dst1(x: torch.Tensor, dim: int) -> torch.Tensor:
    """Type-I discrete sine transform along ``dim``: ``X_k = sum_j x_j sin(pi j k / (n + 1))``.

    Through the real FFT of the odd extension ``[0, x, 0, -reversed(x)]`` of length ``2 (n + 1)``.
    """
    x = x.movedim(dim, -1)
    z = torch.zeros_like(x[..., :1])
    ext = torch.cat([z, x, z, -x.flip(-1)], dim=-1)
    out = -torch.fft.rfft(ext, dim=-1).imag[..., 1 : x.shape[-1] + 1] / 2
    return out.movedim(-1, dim)


def harmonic_fill(frame: torch.Tensor) -> torch.Tensor:
    """Fill the inside of each ``(..., m, n)`` array so it is harmonic (zero 5-point Laplacian).

    The first and last rows and columns are kept (Dirichlet data); the inside is the solution
    of Laplace's equation, by a sine-transform Poisson solve (``O(m n log(m n))``). This is the
    membrane of least squared gradient spanning the frame.

    The right-hand side (the frame's neighbours of the inside) lies on the inside's rim, so its
    2-D sine transform is a sum of four outer products: each edge's 1-D transform times the
    transform of a unit impulse at the first or last row or column. Only the inverse transform
    runs over the whole inside.

    Example:
        >>> f = torch.zeros(5, 6, dtype=torch.float64); f[:, -1] = 1.0   # right edge hot
        >>> u = harmonic_fill(f)
        >>> bool((u[1:-1, 1:-1] > 0).all() and (u[1:-1, 1:-1] < 1).all())
        True
    """
    m, n = frame.shape[-2:]
    if m <= 2 or n <= 2:
        return frame
    p, q = m - 2, n - 2
    kw = dict(dtype=frame.dtype, device=frame.device)
    kp = math.pi * torch.arange(1, p + 1, **kw) / (p + 1)
    kq = math.pi * torch.arange(1, q + 1, **kw) / (q + 1)
    batch = frame.shape[:-2]
    # (..., p, 4) @ (..., 4, q): [impulse at the first row, at the last row, left edge, right edge]
    # times [top edge, bottom edge, impulse at the first column, at the last column], transformed
    impulses_p = torch.stack([torch.sin(kp), torch.sin(kp * p)], dim=-1).expand(*batch, p, 2)
    impulses_q = torch.stack([torch.sin(kq), torch.sin(kq * q)], dim=-2).expand(*batch, 2, q)
    sides = _dst1(torch.stack([frame[..., 1:-1, 0], frame[..., 1:-1, -1]], dim=-1), -2)  # (..., p, 2)
    ends = _dst1(torch.stack([frame[..., 0, 1:-1], frame[..., -1, 1:-1]], dim=-2), -1)  # (..., 2, q)
    rhs = torch.cat([impulses_p, sides], dim=-1) @ torch.cat([ends, impulses_q], dim=-2)
    spec = rhs.div_((2 - 2 * torch.cos(kp))[:, None] + (2 - 2 * torch.cos(kq))[None, :])
    sol = _dst1(_dst1(spec, -2), -1) * (4.0 / ((p + 1) * (q + 1)))
    out = frame.clone()
    out[..., 1:-1, 1:-1] = sol
    return out


def liu_jia_extension(x: torch.Tensor, shape: Tuple[int, int], psf: torch.Tensor = None) -> torch.Tensor:
    """Smooth periodic extension of Liu and Jia (2008): harmonic bands between opposite edges.

    The band below the image (between its last row and, wrapping round, its first row) is the
    harmonic membrane spanning those two rows, with straight lines down its left and right
    sides; the band to the right likewise between the last and first columns; the corner
    block spans the two bands' edges. The result is periodic and continuous, with the least
    squared gradient in the bands, so the periodic image has no jump for the deconvolver to
    ring on. This is the construction of ``wrap_boundary_liu`` in Xu and Jia's published code.

    Args:
        x: ``(..., H, W)``.
        shape: ``(N0, N1)`` with ``N0 >= H``, ``N1 >= W``.
        psf: unused (the registry's signature).

    Returns:
        ``(..., N0, N1)``, ``x`` at ``[:H, :W]``.

    Example:
        >>> x = torch.rand(2, 7, 9, dtype=torch.float64)
        >>> e = liu_jia_extension(x, (12, 16))
        >>> e.shape, bool(torch.equal(e[..., :7, :9], x))
        (torch.Size([2, 12, 16]), True)
    """
    h, w = x.shape[-2:]
    hw, ww = shape[0] - h, shape[1] - w
    batch = x.shape[:-2]
    if hw > 0:
        a = x.new_zeros(*batch, hw + 2, w)
        a[..., 0, :], a[..., -1, :] = x[..., -1, :], x[..., 0, :]
        a[..., 1:-1, 0] = _interp(a[..., 0, 0], a[..., -1, 0], hw)
        a[..., 1:-1, -1] = _interp(a[..., 0, -1], a[..., -1, -1], hw)
        a = harmonic_fill(a)
    if ww > 0:
        b = x.new_zeros(*batch, h, ww + 2)
        b[..., :, 0], b[..., :, -1] = x[..., :, -1], x[..., :, 0]
        b[..., 0, 1:-1] = _interp(b[..., 0, 0], b[..., 0, -1], ww)
        b[..., -1, 1:-1] = _interp(b[..., -1, 0], b[..., -1, -1], ww)
        b = harmonic_fill(b)
    out = x.new_empty(*batch, h + hw, w + ww)  # written once, block by block
    out[..., :h, :w] = x
    if ww > 0:
        out[..., :h, w:] = b[..., :, 1:-1]
    if hw > 0:
        out[..., h:, :w] = a[..., 1:-1, :]
    if hw > 0 and ww > 0:
        c = x.new_zeros(*batch, hw + 2, ww + 2)
        c[..., 0, :], c[..., -1, :] = b[..., -1, :], b[..., 0, :]
        c[..., :, 0], c[..., :, -1] = a[..., :, -1], a[..., :, 0]
        out[..., h:, w:] = harmonic_fill(c)[..., 1:-1, 1:-1]
    return out


def _split_index(n: int, size: int, device) -> torch.Tensor:
    """Torus positions ``0..n-1`` as image positions: the first half of the band continues past
    the bottom/right edge, the second half wraps round to before the top/left edge."""
    p = torch.arange(n, device=device)
    after = size + (n - size + 1) // 2
    return torch.where(p < after, p, p - n)


def reflect_extension(x: torch.Tensor, shape: Tuple[int, int], psf: torch.Tensor = None) -> torch.Tensor:
    """Mirror the image about its edge pixels into the band: half the band after the bottom
    (right) edge, half before the top (left) edge. Continuous at the image edges, with a jump
    in the middle of the band where the two mirrors meet.

    Example:
        >>> reflect_extension(torch.arange(4.0)[None], (1, 8))
        tensor([[0., 1., 2., 3., 2., 1., 2., 1.]])
    """
    h, w = x.shape[-2:]
    ri = border_index(_split_index(shape[0], h, x.device), h, "reflect")
    ci = border_index(_split_index(shape[1], w, x.device), w, "reflect")
    return x.index_select(-2, ri).index_select(-1, ci)


def edgetaper(x: torch.Tensor, psf: torch.Tensor) -> torch.Tensor:
    """MATLAB's ``edgetaper``: blend the image into its own circular blur near the border.

    ``J = alpha x + (1 - alpha) (psf * x)`` (circular), ``alpha = a0 (outer) a1`` with
    ``a_d = 1 - r_d / max r_d`` and ``r_d`` the circular autocorrelation of the PSF's
    projection on axis ``d``: ``alpha`` is 0 on the border and 1 farther in than the PSF
    reaches, so ``J`` is periodic-consistent with the blur at the border.

    Args:
        x: ``(B, C, H, W)``.
        psf: ``(B or 1, 1, kh, kw)``.

    Returns:
        ``(B, C, H, W)``.
    """
    h, w = x.shape[-2:]
    alpha = None
    for dim, n in ((-2, h), (-1, w)):
        proj = psf.sum(dim=-1 if dim == -2 else -2)  # (B, 1, k)
        if n < 2:
            a = torch.ones(*proj.shape[:-1], n, dtype=x.dtype, device=x.device)
        else:
            # fold the projection onto n - 1 bins (a PSF longer than the image wraps round)
            bins = torch.remainder(torch.arange(proj.shape[-1], device=proj.device), n - 1)
            folded = proj.new_zeros(*proj.shape[:-1], n - 1).index_add(-1, bins, proj)
            spec = torch.fft.fft(folded, dim=-1)
            r = torch.fft.ifft(spec.abs() ** 2, dim=-1).real
            r = torch.cat([r, r[..., :1]], dim=-1)
            a = 1 - r / r.amax(dim=-1, keepdim=True)
        alpha = a[..., :, None] if alpha is None else alpha * a[..., None, :]
    blurred = irfft2(psf_to_otf(psf, (h, w)) * torch.fft.rfft2(x), s=(h, w))
    return alpha * x + (1 - alpha) * blurred


def _circular(x: torch.Tensor, shape: Tuple[int, int], psf: torch.Tensor) -> torch.Tensor:
    return x


def _edgetaper(x: torch.Tensor, shape: Tuple[int, int], psf: torch.Tensor) -> torch.Tensor:
    return edgetaper(x, psf)


PERIODIC_EXTENSIONS: Dict[str, Extension] = {
    "circular": _circular,
    "reflect": reflect_extension,
    "edgetaper": _edgetaper,
    "liu_jia": liu_jia_extension,
}
"""Border name -> ``f(x (B, C, H, W), (N0, N1), psf (B|1, 1, kh, kw)) -> (B, C, N0, N1)``.

``circular`` and ``edgetaper`` keep the image's own size (``(N0, N1) = (H, W)``); the others
extend it by a band at least as wide as the PSF."""

UNPADDED = ("circular", "edgetaper")
"""Borders of :data:`PERIODIC_EXTENSIONS` that work on the image's own size."""
