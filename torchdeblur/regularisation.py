"""Regularisation from what a real photo carries: its noise, and how wrong its PSFs may be.

A photo's noise is not the seed's 8-bit noise: it depends on the signal (shot noise), JPEG
removes its finest band, and a PSF from a gyro calibrated 20% off mismatches the blur as much
as noise would. :func:`effective_noise` puts both in one standard deviation,

``sigma_eff^2 = noise_level(y)^2 + (g u rms(A y - y))^2``,

the noise (:func:`~torchdeblur.deconv.weights.noise_level`, robust to JPEG) plus the re-blur
error of a PSF whose length is off by the fraction ``u`` (to first order the blur of a path
scaled by ``1 + u`` differs from ``A y`` by about ``u (A y - y)``; the blurred ``y`` stands
for the sharp image, whose differences are larger: :data:`PSF_ERROR_GAIN` ``g``). :data:`REGULARISERS` turns
it into each method's own weight. :func:`noise_amplification` checks the result without a reference; :func:`torchdeblur.restore`
strengthens the prior while it fails.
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

__all__ = ["AMPLIFICATION_LIMIT", "PSF_ERROR_GAIN", "PSF_UNCERTAINTY", "REGULARISERS", "effective_noise", "noise_amplification"]

PSF_UNCERTAINTY = 0.2
"""Default ``u``: the fraction by which a PSF's length may be off (gyro calibrations are
commonly about 20% off in magnitude, issue 13)."""

PSF_ERROR_GAIN = 2.0
"""``g``: measured on a 384 x 384 crop of ``scripts/realism.py``'s scene (JPEG 85, ISO 200 and
1600; input 14.2 dB): the hyper-Laplacian's best noise level with the 20%-short gyro was 8-10 /
255 (17.9 dB; 17.0-17.3 at 4-5 / 255), with the true PSF 2-4 / 255 (23.8 / 22.9 dB; 21.4 /
21.5 at 8-10 / 255). ``g = 2`` puts the effective noise at 7.7 and 9.7 / 255 there (``g = 1``:
4.3 and 7.1): 3.5 dB of the short gyro's deficit recovered for 1.5-2 dB of the true PSF's gain."""

AMPLIFICATION_LIMIT = 4.0
"""Largest accepted :func:`noise_amplification` of a restored image. A sharp photo's own fine
band sits near its blurred and noisy version's (``scripts/realism.py``'s scene: 2.8 / 255
sharp against 1.8-5.5 / 255 for its blurred, noisy JPEGs, linear light: ratios 0.5-1.5); a
result destroyed by amplified noise reads many times its input."""

_REFERENCE_SIGMA = 1.0 / 255.0

WIENER_SCALE = 3e-3
"""Wiener's balance at one 8-bit step of effective noise, ``weight = 3e-3 (255 sigma)^2``
(three times the 8-bit default, :data:`~torchdeblur.deconv.wiener.DEFAULT_WEIGHT`): measured on
a 384 x 384 crop of ``scripts/realism.py``'s scene (JPEG 85, true PSF): the best balance of
1e-3 ... 0.1 was 0.03 at ISO 200 and 0.1 at ISO 1600, where the effective noise reads about
3.5 and 6.4 / 255; with the 20%-short gyro 0.1 or more."""


def _wiener(sigma: float) -> dict:
    # the balance of a Wiener-Hunt filter is a noise-to-signal power ratio: it scales as sigma^2
    return {"weight": min(max(WIENER_SCALE * (sigma / _REFERENCE_SIGMA) ** 2, WIENER_WEIGHT), 0.3)}


def _total_variation(sigma: float) -> dict:
    return {"weight": TV_WEIGHT * (sigma / _REFERENCE_SIGMA) ** 2}


REGULARISERS: Dict[str, Callable[[float], dict]] = {
    "hyper_laplacian": lambda sigma: {"noise_sigma": sigma},
    "wiener": _wiener,
    "total_variation": _total_variation,
}
"""Method -> ``f(sigma_eff) -> options``: the hyper-Laplacian's data weight from the noise level
(:func:`~torchdeblur.deconv.weights.default_lambda`), Wiener's balance and total variation's
weight as ``sigma^2`` (the MAP scaling; Wiener's :data:`WIENER_SCALE`, kept within
``[1e-3, 0.3]``; total variation's from its 8-bit default). Richardson-Lucy and the unsupervised samplers are not in it: the samplers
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
    sigma_psf = PSF_ERROR_GAIN * uncertainty * (diff.sum(dim=(1, 2, 3)) / count.clamp_min(1)).sqrt()
    return (sigma_noise**2 + sigma_psf**2).sqrt(), sigma_noise, sigma_psf


def noise_amplification(restored: torch.Tensor, blurred: torch.Tensor, floor: Optional[float] = None) -> torch.Tensor:
    """``(B,)`` fine-band noise level of ``restored`` over ``blurred``'s (both by
    :func:`~torchdeblur.deconv.weights.noise_level`, the denominator at least ``floor``, default
    :data:`~torchdeblur.deconv.weights.NOISE_FLOOR`): how much noise the restoration added."""
    floor = NOISE_FLOOR if floor is None else floor
    return noise_level(restored) / noise_level(blurred).clamp_min(floor)
