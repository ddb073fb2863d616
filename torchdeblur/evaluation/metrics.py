"""Image and PSF quality metrics: PSNR, SSIM (Wang et al. 2004), PSF similarity."""

from __future__ import annotations

import kornia
import torch

from .._check import as_image_batch, check_int
from ..errors import ShapeError


def _crop(x: torch.Tensor, crop: int) -> torch.Tensor:
    if crop == 0:
        return x
    if 2 * crop >= min(x.shape[-2:]):
        raise ShapeError(f"`crop` {crop} leaves nothing of a {tuple(x.shape[-2:])} image")
    return x[..., crop:-crop, crop:-crop]


def _pair(x: torch.Tensor, y: torch.Tensor, crop: int):
    x4, _ = as_image_batch(x, "x")
    y4, _ = as_image_batch(y, "y")
    if x4.shape != y4.shape:
        raise ShapeError(f"`x` and `y` must have the same shape, got {tuple(x.shape)} and {tuple(y.shape)}")
    crop = check_int(crop, "crop")
    dtype = torch.promote_types(x4.dtype, torch.float32)
    return _crop(x4.to(dtype), crop), _crop(y4.to(dtype), crop)


def psnr(x: torch.Tensor, y: torch.Tensor, data_range: float = 1.0, crop: int = 0) -> torch.Tensor:
    """Peak signal-to-noise ratio per image, dB.

    Args:
        x, y: ``(B, C, H, W)``, ``(C, H, W)`` or ``(H, W)``.
        data_range: peak value (1 for images in [0, 1]).
        crop: pixels left out at every border (an interior PSNR).

    Returns:
        ``(B,)`` tensor (``inf`` where the images are equal).

    Example:
        >>> round(float(psnr(torch.zeros(8, 8), torch.full((8, 8), 0.1))[0]), 6)
        20.0
    """
    x4, y4 = _pair(x, y, crop)
    mse = ((x4 - y4) ** 2).flatten(1).mean(1)
    return 10.0 * torch.log10(data_range**2 / mse)


def ssim(x: torch.Tensor, y: torch.Tensor, data_range: float = 1.0, crop: int = 0, size: int = 11) -> torch.Tensor:
    """Mean structural similarity per image (Wang, Bovik, Sheikh, Simoncelli 2004): Kornia's.

    :func:`kornia.metrics.ssim` (Gaussian window of ``size`` taps, sigma 1.5, ``K1 = 0.01``,
    ``K2 = 0.03``) over the valid part of the image, averaged over pixels and channels: the
    numbers of ``skimage.metrics.structural_similarity(..., gaussian_weights=True, sigma=1.5,
    use_sample_covariance=False, data_range=data_range)`` (measured within 1.3e-11 in float64;
    ``tests/test_metrics.py`` keeps scikit-image as the reference).

    Args:
        x, y: ``(B, C, H, W)``, ``(C, H, W)`` or ``(H, W)``, at least ``size`` pixels each way
            after ``crop``.
        data_range: peak value.
        crop: pixels left out at every border before the comparison.
        size: odd window size.

    Returns:
        ``(B,)`` tensor in ``[-1, 1]``.

    Example:
        >>> round(float(ssim(torch.full((16, 16), 0.5), torch.full((16, 16), 0.5))[0]), 6)
        1.0
    """
    x4, y4 = _pair(x, y, crop)
    if min(x4.shape[-2:]) < size:
        raise ShapeError(f"`x` must be at least {size}x{size} for SSIM, got {tuple(x4.shape[-2:])}")
    return kornia.metrics.ssim(x4, y4, size, max_val=data_range, padding="valid").mean((1, 2, 3))


def psf_similarity(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Normalised cross-correlation of kernels at zero shift, ``(..., k, k) -> (...)`` in [0, 1].

    1 for identical kernels (up to scale), 0 for kernels with disjoint support.
    """
    if a.shape[-2:] != b.shape[-2:]:
        raise ShapeError(f"`a` and `b` must have the same kernel size, got {tuple(a.shape[-2:])} and {tuple(b.shape[-2:])}")
    num = (a * b).sum((-2, -1))
    den = torch.sqrt((a * a).sum((-2, -1)) * (b * b).sum((-2, -1)))
    return num / den.clamp_min(torch.finfo(den.dtype).tiny)
