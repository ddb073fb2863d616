"""Regularisation from what a real photo carries: its noise, and how wrong its PSFs may be.

A photo's noise is not the seed's 8-bit noise: it depends on the signal (shot noise), JPEG
removes its finest band, and a PSF from a gyro calibrated 20% off mismatches the blur as much
as noise would. :func:`effective_noise` puts both in one standard deviation,

``sigma_eff^2 = noise_level(y)^2 + (u * rms(A y - y))^2``,

the noise (:func:`~torchdeblur.deconv.weights.noise_level`, robust to JPEG) plus the re-blur
error of a PSF whose length is off by the fraction ``u`` (to first order the blur of a path
scaled by ``1 + u`` differs from ``A y`` by about ``u (A y - y)``). :data:`REGULARISERS` turns
it into each method's own weight. :func:`safeguard` checks the result without a reference and
says whether to strengthen the prior.
"""

from __future__ import annotations

from typing import Callable, Dict, Optional

import torch

from .deconv.saturation import saturation_mask
from .deconv.total_variation import DEFAULT_WEIGHT as TV_WEIGHT
from .deconv.weights import NOISE_FLOOR, noise_level
from .deconv.wiener import DEFAULT_WEIGHT as WIENER_WEIGHT
from .blur import spatially_variant_blur
from .field import PSFField

__all__ = ["AMPLIFICATION_LIMIT", "PSF_UNCERTAINTY", "REGULARISERS", "effective_noise", "noise_amplification"]

PSF_UNCERTAINTY = 0.2
"""Default ``u``: the fraction by which a PSF's length may be off (gyro calibrations are
commonly about 20% off in magnitude, issue 13)."""

AMPLIFICATION_LIMIT = 4.0
"""Largest accepted :func:`noise_amplification` of a restored image. A sharp photo's own fine
band sits near its blurred and noisy version's (``scripts/realism.py``'s scene: 2.8 / 255
sharp against 1.8-5.5 / 255 for its blurred, noisy JPEGs, linear light: ratios 0.5-1.5); a
result destroyed by amplified noise reads many times its input."""

_REFERENCE_SIGMA = 1.0 / 255.0


def _wiener(sigma: float) -> dict:
    # the balance of a Wiener-Hunt filter is a noise-to-signal power ratio: it scales as sigma^2
    return {"weight": min(max(WIENER_WEIGHT * (sigma / _REFERENCE_SIGMA) ** 2, WIENER_WEIGHT), 0.3)}


def _total_variation(sigma: float) -> dict:
    return {"weight": TV_WEIGHT * (sigma / _REFERENCE_SIGMA) ** 2}


REGULARISERS: Dict[str, Callable[[float], dict]] = {
    "hyper_laplacian": lambda sigma: {"noise_sigma": sigma},
    "wiener": _wiener,
    "total_variation": _total_variation,
}
"""Method -> ``f(sigma_eff) -> options``: the hyper-Laplacian's data weight from the noise level
(:func:`~torchdeblur.deconv.weights.default_lambda`), Wiener's balance and total variation's
weight as ``sigma^2`` from their 8-bit defaults (the MAP scaling; Wiener's kept within
``[1e-3, 0.3]``). Richardson-Lucy and the unsupervised samplers are not in it: the samplers
estimate their own weight, and Richardson-Lucy's regularisation is its iteration count, for
which no rule was measured."""


def effective_noise(y: torch.Tensor, field: PSFField, uncertainty: float = PSF_UNCERTAINTY,
                    saturation="auto") -> tuple:
    """``(sigma_eff, sigma_noise, sigma_psf)``, each ``(B,)``: see the module docstring.

    Args:
        y: ``(B, C, H, W)`` the image the deconvolver sees (linear light where linearised).
        field: its :class:`~torchdeblur.field.PSFField`.
        uncertainty: ``u``, ``>= 0``.
        saturation: the clipped pixels left out of ``rms(A y - y)`` (as the deconvolvers do).

    Returns:
        Three ``(B,)`` tensors in the units of ``y``.
    """
    sigma_noise = noise_level(y)
    if uncertainty <= 0:
        return sigma_noise, sigma_noise, torch.zeros_like(sigma_noise)
    ay = spatially_variant_blur(y, field, border_type="replicate")
    trusted = saturation_mask(y, saturation)
    diff = (ay - y) ** 2
    if trusted is not None:
        diff = diff * trusted
        count = trusted.sum(dim=(1, 2, 3)) * y.shape[1]
    else:
        count = torch.full_like(sigma_noise, float(y[0].numel()))
    sigma_psf = uncertainty * (diff.sum(dim=(1, 2, 3)) / count.clamp_min(1)).sqrt()
    return (sigma_noise**2 + sigma_psf**2).sqrt(), sigma_noise, sigma_psf


def noise_amplification(restored: torch.Tensor, blurred: torch.Tensor, floor: Optional[float] = None) -> torch.Tensor:
    """``(B,)`` fine-band noise level of ``restored`` over ``blurred``'s (both by
    :func:`~torchdeblur.deconv.weights.noise_level`, the denominator at least ``floor``, default
    :data:`~torchdeblur.deconv.weights.NOISE_FLOOR`): how much noise the restoration added."""
    floor = NOISE_FLOOR if floor is None else floor
    return noise_level(restored) / noise_level(blurred).clamp_min(floor)
