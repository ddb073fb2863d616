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

from ..deconv.saturation import saturation_mask
from ..deconv.total_variation import DEFAULT_WEIGHT as TV_WEIGHT
from ..deconv.weights import NOISE_FLOOR, noise_level
from ..deconv.wiener import DEFAULT_WEIGHT as WIENER_WEIGHT
from ..forward.blur import spatially_variant_blur
from ..psf.field import PSFField

__all__ = ["AMPLIFICATION_LIMIT", "PSF_ERROR_GAIN", "PSF_UNCERTAINTY", "REGULARISERS", "RL_TV_LIMIT", "RL_TV_SCALE",
           "WIENER_LIMITS", "WIENER_PSF_BALANCE", "WIENER_SCALE", "effective_noise", "noise_amplification"]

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
3.5 and 6.4 / 255. A PSF that is off needs more: :data:`WIENER_PSF_BALANCE`."""

WIENER_PSF_BALANCE = 0.5
"""Wiener's least balance for a PSF whose length may be off by ``u = 0.2``, as
``0.5 (u / 0.2)^2`` (the re-blur error is about ``u`` times the blur's own change, a power
ratio: ``u^2``). Not from the effective noise: a length error is an error *relative* to the
signal, the balance it needs is the same for a dull and a contrasted image, while
``rms(A y - y)`` is not (5.5-6 / 255 on ``coffee``, 7-9 / 255 on ``astronaut`` with the same
shake; through ``sigma^2`` it gave Wiener 0.18 on ``coffee``: +0.40 dB with the 20%-short
gyro). Measured on ``scripts/realism.py``'s scenes (576 x 768, JPEG 85, the whole image, the
plan's 1 x 1 grid), gain over the input at a fixed balance 0.3 / 0.5 / 1, ISO 200 (ISO 1600
within 0.1 dB): ``coffee`` 20%-short gyro +0.85 / +1.30 / +1.85 dB, true PSF +4.03 / +3.63 /
+3.14; ``astronaut`` short gyro +1.32 / - / +2.13, true PSF +4.53 / - / +3.56 (0.1: +0.56 and
+5.42). 0.5 keeps the short gyro above the 1 dB the issue asks on both, for about 0.5 dB of
the true PSF's gain."""

WIENER_LIMITS = (WIENER_WEIGHT, 1.0)
"""The range of the Wiener balance the rule gives (below: the 8-bit default; above: a filter
that barely deblurs; the safeguard's strengthening stops there)."""

RL_TV_SCALE = 1e-3
"""Richardson-Lucy's total-variation weight (Dey et al. 2006, ``weight`` of
:func:`~torchdeblur.deconv.richardson_lucy.richardson_lucy`) per 8-bit step of effective noise,
``weight = 1e-3 (255 sigma)``, at most :data:`RL_TV_LIMIT`; its iterations stay its default 30.
Measured on ``scripts/realism.py``'s scene (576 x 768, JPEG 85, saturation mask, the plan's
grid; the effective noise reads 7-9 / 255, so the rule gives 0.007-0.009), PSNR (input 14.6
dB) at 30 iterations, ISO 200 / ISO 1600: weight 0: true PSF 24.11 / 22.28 dB, 20%-short gyro
18.35 / 17.82; 0.002: 24.22 / 22.94, 18.41 / 18.06; 0.006: 24.21 / 23.46, 18.46 / 18.26.
With a finer grid (field tolerance 0.25 px): 0.006: 24.24 / 23.48, 18.56 / 18.36; 0.01:
24.16 / 23.62, 18.59 / 18.45; 0.02: 23.90 / 23.56, 18.62 / 18.53. Linear in ``sigma`` (not the
MAP ``sigma^2``) so that the safeguard's doubling strengthens it without leaving that flat
range; 40-45 iterations gained 0.4-0.7 dB with the true PSF and lost 0.1-0.4 with the short
gyro."""

RL_TV_LIMIT = 0.2
"""Largest total-variation weight the rule gives (Richardson-Lucy refuses 0.25 and more: its
curvature term must stay below ``A^T 1``)."""


def _wiener(sigma: float, uncertainty: float = 0.0) -> dict:
    # the balance of a Wiener-Hunt filter is a noise-to-signal power ratio: it scales as sigma^2
    balance = max(WIENER_SCALE * (sigma / _REFERENCE_SIGMA) ** 2, WIENER_PSF_BALANCE * (uncertainty / PSF_UNCERTAINTY) ** 2)
    return {"weight": min(max(balance, WIENER_LIMITS[0]), WIENER_LIMITS[1])}


def _total_variation(sigma: float, uncertainty: float = 0.0) -> dict:
    return {"weight": TV_WEIGHT * (sigma / _REFERENCE_SIGMA) ** 2}


def _richardson_lucy(sigma: float, uncertainty: float = 0.0) -> dict:
    return {"weight": min(RL_TV_SCALE * sigma / _REFERENCE_SIGMA, RL_TV_LIMIT)}


REGULARISERS: Dict[str, Callable[..., dict]] = {
    "hyper_laplacian": lambda sigma, uncertainty=0.0: {"noise_sigma": sigma},
    "richardson_lucy": _richardson_lucy,
    "wiener": _wiener,
    "total_variation": _total_variation,
}
"""Method -> ``f(sigma_eff, uncertainty=0) -> options`` (``uncertainty``: the PSF-length fraction
``u`` already in ``sigma_eff``; only Wiener uses it again, :data:`WIENER_PSF_BALANCE`): the
hyper-Laplacian's data weight from the noise level
(:func:`~torchdeblur.deconv.weights.default_lambda`), Wiener's balance and total variation's
weight as ``sigma^2`` (the MAP scaling; Wiener's :data:`WIENER_SCALE`, at least
:data:`WIENER_PSF_BALANCE` for the uncertainty, kept within :data:`WIENER_LIMITS`; total variation's from its 8-bit default), Richardson-Lucy's
total-variation weight as ``sigma`` (:data:`RL_TV_SCALE`; its iterations stay its default).
The unsupervised samplers are not in it: they estimate their own weight."""


def effective_noise(y: torch.Tensor, field: PSFField, uncertainty: float = PSF_UNCERTAINTY,
                    saturation="auto", blur: Optional[Callable[[torch.Tensor], torch.Tensor]] = None) -> tuple:
    """``(sigma_eff, sigma_noise, sigma_psf)``, each ``(B,)``: see the module docstring.

    Args:
        y: ``(B, C, H, W)`` the image the deconvolver sees (linear light where linearised).
        field: its :class:`~torchdeblur.field.PSFField`.
        uncertainty: ``u``, ``>= 0``.
        saturation: the clipped pixels left out of ``rms(A y - y)`` (as the deconvolvers do;
            a mask already made, :func:`~torchdeblur.deconv.saturation.saturation_mask`).
        blur: ``y -> A y`` (``y``'s shape, the edge replicated) where the caller holds the field's
            operator already (a burst's views keep each frame's kernel spectra: a second set was
            0.1 GB a frame at 12 MP); ``None``: :func:`~torchdeblur.forward.blur.spatially_variant_blur`.

    Returns:
        Three ``(B,)`` tensors in the units of ``y``.
    """
    sigma_noise = noise_level(y)
    if uncertainty <= 0:
        return sigma_noise, sigma_noise, torch.zeros_like(sigma_noise)
    ay = spatially_variant_blur(y, field, border_type="replicate") if blur is None else blur(y)
    trusted = saturation_mask(y, saturation)
    diff = (ay - y) ** 2
    if trusted is not None:
        diff = diff * trusted
        count = trusted.sum(dim=(1, 2, 3)) * y.shape[1]
    else:
        count = torch.full_like(sigma_noise, float(y[0].numel()))
    sigma_psf = PSF_ERROR_GAIN * uncertainty * (diff.sum(dim=(1, 2, 3)) / count.clamp_min(1)).sqrt()
    return (sigma_noise**2 + sigma_psf**2).sqrt(), sigma_noise, sigma_psf


def noise_amplification(restored: torch.Tensor, blurred: torch.Tensor, floor: Optional[float] = None, *,
                        blurred_noise: Optional[torch.Tensor] = None) -> torch.Tensor:
    """``(B,)`` fine-band noise level of ``restored`` over ``blurred``'s (both by
    :func:`~torchdeblur.deconv.weights.noise_level`, the denominator at least ``floor``, default
    :data:`~torchdeblur.deconv.weights.NOISE_FLOOR`): how much noise the restoration added.
    ``blurred_noise``: ``blurred``'s noise level ``(B,)`` where the caller measured it already."""
    floor = NOISE_FLOOR if floor is None else floor
    below = noise_level(blurred) if blurred_noise is None else blurred_noise
    return noise_level(restored) / below.clamp_min(floor)
