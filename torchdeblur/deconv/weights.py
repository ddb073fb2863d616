"""Weights from the image's noise level: the sparse-prior solvers' data weight, and every method's default.

:func:`estimate_noise` measures the noise of a (blurred) image; :func:`default_lambda` turns it
into the hyper-Laplacian's data weight ``lam`` by the measured rule of :data:`LAMBDA_SCALE`.
:data:`NOISE_WEIGHTS` does the same for every method of :func:`~torchdeblur.deconv.deblur_field`
(its default ``weight="auto"``, issue 32): a tensor's weights follow its measured noise, as a
photo's do (:mod:`torchdeblur.photo.regularisation`, which adds what a photo carries beside
noise: JPEG, and PSFs that may be 20% off).
"""

from __future__ import annotations

import math
from typing import Callable, Dict, Union

import torch

from .._check import as_image_batch, check_finite, check_positive
from ..errors import InputValueError, ShapeError
from .richardson_lucy import TV_DAMPING

__all__ = ["LAMBDA_SCALE", "LAMBDA_POWER", "NOISE_FLOOR", "NOISE_WEIGHTS", "RL_NOISE_POWER", "RL_NOISE_SCALE", "TENSOR_NOISE_FLOOR",
           "TV_NOISE_POWER", "TV_NOISE_SCALE", "WIENER_NOISE_OFFSET", "WIENER_NOISE_SCALE", "default_lambda",
           "estimate_noise", "data_weight", "noise_level", "noise_weights", "tensor_noise"]

LAMBDA_SCALE = 0.6
"""``a`` of the default data weight ``lam = a sigma^-p`` (``sigma`` in image units, [0, 1]).

In the MAP reading of the objective ``lam / 2 ||k * x - y||^2`` is the Gaussian likelihood
with variance ``sigma^2`` over the prior's weight, so ``lam`` would scale as ``1 / sigma^2``.
Measured (``scripts/hyper_laplacian_quality.py --tune``: uniform and spatially-variant
hand-shake blurs of three scikit-image photos, ``sigma`` = 1, 2, 4, 8 / 255, ``alpha = 2/3``,
the default schedule, ``sigma`` estimated by :func:`estimate_noise`), the best ``lam`` falls
more slowly, about as ``sigma^-1.5``: ``1 / sigma^2`` with its best constant loses up to
0.9 dB against each case's best ``lam``, ``0.6 sigma^-1.6`` at most 0.44 dB (mean 0.16). At one 8-bit
level (``sigma = 1/255``) it is ``lam = 4.3e3``."""

LAMBDA_POWER = 1.6
"""``p`` of the default data weight ``lam = LAMBDA_SCALE sigma^-p`` (see :data:`LAMBDA_SCALE`)."""

NOISE_FLOOR = 1.0 / 255.0
"""Smallest noise level ``sigma`` used for the default ``lam``: even a noise-free image is
quantised and interpolated, and ``sigma^-p`` must stay bounded (an all-black image has
``sigma = 0``). One 8-bit step."""


def estimate_noise(image: torch.Tensor) -> torch.Tensor:
    """Noise standard deviation per image and channel, by the MAD of the finest Haar band.

    The finest diagonal Haar wavelet coefficients
    ``d = (x[2i, 2j] - x[2i, 2j+1] - x[2i+1, 2j] + x[2i+1, 2j+1]) / 2`` of white noise with
    standard deviation ``sigma`` have standard deviation ``sigma`` too, while a (blurred)
    image contributes little there; the robust estimate is ``median(|d|) / 0.6745`` (Donoho
    1995), the estimator of :func:`skimage.restoration.estimate_sigma` with the Haar instead of
    the Daubechies-2 wavelet and without PyWavelets (a test compares the two where PyWavelets
    is installed). Sharp edges and fine texture add to it; a blurred image has little of
    either. Images with one row or column use the 1-D band
    ``(x[2j] - x[2j+1]) / sqrt(2)``; a single pixel gives 0.

    Args:
        image: ``(B, C, H, W)``, ``(C, H, W)`` or ``(H, W)`` float tensor.

    Returns:
        ``(B, C)``, ``(C,)`` or ``()`` tensor (following the layout of ``image``), its dtype and
        device: the estimated ``sigma`` in the units of ``image``.

    Raises:
        InputTypeError: not a floating-point tensor.
        InputValueError: NaN or Inf in ``image``.

    References:
        D. L. Donoho, "De-noising by soft-thresholding", IEEE Trans. Inf. Theory, 1995.

    Example:
        >>> g = torch.Generator().manual_seed(0)
        >>> noisy = 0.5 + 0.02 * torch.randn(1, 1, 128, 160, generator=g, dtype=torch.float64)
        >>> round(float(estimate_noise(noisy)), 3)
        0.02
    """
    x, _ = as_image_batch(image, "image")
    b, c, h, w = x.shape
    if h >= 2 and w >= 2:
        z = x[..., : h - h % 2, : w - w % 2]
        d = (z[..., 0::2, 0::2] - z[..., 0::2, 1::2] - z[..., 1::2, 0::2] + z[..., 1::2, 1::2]) / 2
    elif max(h, w) >= 2:
        z = x.reshape(b, c, -1)
        n = z.shape[-1] - z.shape[-1] % 2
        d = (z[..., 0:n:2] - z[..., 1:n:2]) / math.sqrt(2.0)
    else:
        d = torch.zeros_like(x)
    sigma = d.reshape(b, c, -1).abs().median(dim=-1).values / 0.6745
    if image.ndim == 4:
        return sigma
    return sigma[0] if image.ndim == 3 else sigma[0, 0]


def noise_level(image: torch.Tensor) -> torch.Tensor:
    """Noise standard deviation per image that survives JPEG: the larger of the finest and the
    next Haar band's estimates, RMS over channels.

    :func:`estimate_noise` reads the finest diagonal band, which JPEG quantises away: on the
    phone-noise scenes of ``scripts/realism.py`` (true noise 3.1 and 8.5 / 255, encoded) it
    reads 0.7 and 3.0 / 255 after quality 85. The next band (the image averaged over 2 x 2
    blocks, whose white noise has half the standard deviation, so its estimate doubled) keeps
    more: 2.2 and 5.9 / 255 there. A blurred image contributes little to either band.

    Args:
        image: ``(B, C, H, W)`` float tensor.

    Returns:
        ``(B,)`` in the units, dtype and device of ``image``.

    Example:
        >>> g = torch.Generator().manual_seed(0)
        >>> noisy = 0.5 + 0.02 * torch.randn(2, 3, 64, 96, generator=g, dtype=torch.float64)
        >>> noise_level(noisy).round(decimals=2)
        tensor([0.0200, 0.0200], dtype=torch.float64)
    """
    x, _ = as_image_batch(image, "image")
    fine = estimate_noise(x)
    h, w = x.shape[-2:]
    if h >= 4 and w >= 4:
        z = x[..., : h - h % 2, : w - w % 2]
        z = 0.25 * (z[..., 0::2, 0::2] + z[..., 0::2, 1::2] + z[..., 1::2, 0::2] + z[..., 1::2, 1::2])
        fine = torch.maximum(fine, 2.0 * estimate_noise(z))
    return (fine**2).mean(dim=1).sqrt()


def default_lambda(sigma: Union[float, torch.Tensor]) -> Union[float, torch.Tensor]:
    """The default data weight ``lam = LAMBDA_SCALE * max(sigma, NOISE_FLOOR) ** -LAMBDA_POWER``.

    ``LAMBDA_SCALE = 0.6``, ``LAMBDA_POWER = 1.6``, ``NOISE_FLOOR = 1/255``: measured, see
    :data:`LAMBDA_SCALE`.

    Args:
        sigma: noise standard deviation (images in ``[0, 1]``): a number or a tensor.

    Returns:
        ``lam`` of the same kind (a float, or a tensor shaped like ``sigma``).

    Example:
        >>> round(default_lambda(1 / 255)), round(default_lambda(4 / 255))
        (4252, 463)
    """
    if isinstance(sigma, torch.Tensor):
        return LAMBDA_SCALE * sigma.clamp(min=NOISE_FLOOR) ** -LAMBDA_POWER
    sigma = check_positive(sigma, "sigma", strict=False)
    return LAMBDA_SCALE * max(sigma, NOISE_FLOOR) ** -LAMBDA_POWER


def data_weight(lam, sigma, y: torch.Tensor) -> torch.Tensor:
    """``(B or 1, 1, 1, 1)`` data weights from ``weight`` (``lam``) / ``noise_sigma`` / the image itself."""
    b = y.shape[0]
    if lam is not None:
        if isinstance(lam, torch.Tensor):
            check_finite(lam, "weight")
            if bool((lam <= 0).any()):
                raise InputValueError("`weight` (the data weight lam) must be > 0")
            if lam.numel() not in (1, b):
                raise ShapeError(f"`weight` must be a number or hold 1 or B = {b} values, got shape {tuple(lam.shape)}")
            return lam.to(dtype=y.dtype, device=y.device).reshape(-1, 1, 1, 1)
        return torch.tensor(check_positive(lam, "weight"), dtype=y.dtype, device=y.device).reshape(1, 1, 1, 1)
    if sigma is None:
        s = estimate_noise(y)  # (B, C)
        s = (s ** 2).mean(dim=1).sqrt()  # RMS over channels: one lam per image
    elif isinstance(sigma, torch.Tensor):
        check_finite(sigma, "noise_sigma")
        if bool((sigma < 0).any()) or sigma.numel() not in (1, b):
            raise InputValueError(f"`noise_sigma` must be >= 0 with 1 or B = {b} values, got shape {tuple(sigma.shape)}")
        s = sigma.to(dtype=y.dtype, device=y.device).reshape(-1)
    else:
        s = torch.tensor(check_positive(sigma, "noise_sigma", strict=False), dtype=y.dtype, device=y.device).reshape(1)
    return default_lambda(s).reshape(-1, 1, 1, 1)


# -- every method's default weight from the noise (issue 32) -------------------------------------

TENSOR_NOISE_FLOOR = 0.25 / 255.0
"""Smallest noise level :func:`tensor_noise` returns: a float tensor need not be quantised (its
noise may be far below one 8-bit step), and an estimate below this is taken as no noise measured
(a flat or tiny image), where Richardson-Lucy keeps its plain update."""

WIENER_NOISE_SCALE, WIENER_NOISE_OFFSET = 3e-3, 0.8
"""Wiener's balance ``a ((255 sigma)^2 + b)``: a noise-to-signal power ratio, so ``sigma^2``, and a
least one for what is not noise (the per-region filters' own error against the field's blur).
Fitted by ``scripts/tensor_weights.py`` (best weights 2.5e-3, 2.1e-2, 0.2 at 0.5, 2.6 and 8 / 255)."""

TV_NOISE_SCALE, TV_NOISE_POWER = 1.0e-3, 1.25
"""Total variation's weight ``a (255 sigma)^p``: flatter than the MAP scaling ``sigma^2`` (what the
per-region field's own error asks for stays as the noise falls). Fitted to the best weights of
``scripts/tensor_weights.py``'s sweep at 0.5, 2.6 and 8 / 255 (4.7e-4, 4.1e-3, 1.2e-2; the
``sigma^2`` rule gave 0.039 at 8 / 255, 2 dB below the best)."""

RL_NOISE_SCALE, RL_NOISE_POWER = 1.26e-3, 1.65
"""Richardson-Lucy's total-variation weight ``a (255 sigma)^p``, at most 0.2, with the damped step
(``tv_damping`` :data:`~torchdeblur.deconv.richardson_lucy.TV_DAMPING`); 0 (plain RL) where no noise
is measured (:data:`TENSOR_NOISE_FLOOR`). Fitted to the best weights of ``scripts/tensor_weights.py``'s
sweep of the damped step at 0.5, 2.6 and 8 / 255 (5e-4, 8.2e-3, and 2.5e-2 to 8e-2, flat between
those two: 30.90 and 30.84 dB); the rule gives 5.0e-4, 6.2e-3 and 3.9e-2, at most 0.09 dB below the
sweep's best (``scripts/results/tensor_weights.md``). The undamped step's linear rule ``1e-3 (255
sigma)`` stayed 0.4 and 0.7 dB below its sweep's best at 2.6 and 8 / 255: from about 5e-3 that step
made float32 and float64 part by more than 0.01 on ``scripts/stability_report.py``'s clipped tensor,
which reads as 2.84 / 255 of noise (its texture), where the damped step at this rule's 7.1e-3 keeps
them 0.0039 apart."""


def tensor_noise(blurred: torch.Tensor) -> float:
    """The noise level a default weight follows: :func:`estimate_noise`'s finest band, RMS over
    channels, the largest of the batch, at least :data:`TENSOR_NOISE_FLOOR` (image units).

    Args:
        blurred: ``(B, C, H, W)``, ``(C, H, W)`` or ``(H, W)`` float tensor.

    Example:
        >>> g = torch.Generator().manual_seed(0)
        >>> round(tensor_noise(0.5 + 0.01 * torch.randn(2, 3, 64, 96, generator=g)) * 255, 1)
        2.6
    """
    x, _ = as_image_batch(blurred, "blurred")
    if x.shape[-2] * x.shape[-1] < 2:
        return TENSOR_NOISE_FLOOR
    sigma = (estimate_noise(x.detach()) ** 2).mean(dim=1).sqrt()
    return max(float(sigma.max()), TENSOR_NOISE_FLOOR)


def _richardson_lucy_weight(sigma: float) -> dict:
    if sigma <= TENSOR_NOISE_FLOOR:
        return {"weight": 0.0}
    return {"weight": min(RL_NOISE_SCALE * (255.0 * sigma) ** RL_NOISE_POWER, 0.2), "tv_damping": TV_DAMPING}


NOISE_WEIGHTS: Dict[str, Callable[[float], dict]] = {
    "wiener": lambda sigma: {"weight": WIENER_NOISE_SCALE * ((255.0 * sigma) ** 2 + WIENER_NOISE_OFFSET)},
    "total_variation": lambda sigma: {"weight": TV_NOISE_SCALE * (255.0 * sigma) ** TV_NOISE_POWER},
    "richardson_lucy": _richardson_lucy_weight,
    "hyper_laplacian": lambda sigma: {},  # its own default: lam from each image's noise (default_lambda)
}
"""Method -> ``f(sigma) -> options``: the default weight of a tensor whose noise is ``sigma``
(:func:`tensor_noise`), for :func:`~torchdeblur.deconv.deblur_field`'s ``weight="auto"``. The
PSFs are taken as true (a photo's rules, :data:`~torchdeblur.regularisation.REGULARISERS`, add
their uncertainty). Measured by ``scripts/tensor_weights.py`` (``scripts/results/tensor_weights.md``)."""


def noise_weights(method: str, blurred: torch.Tensor) -> dict:
    """The options :data:`NOISE_WEIGHTS` gives ``method`` for ``blurred``'s noise (``{}`` for a method
    without a rule: the unsupervised samplers estimate their own)."""
    rule = NOISE_WEIGHTS.get(method)
    return {} if rule is None else rule(tensor_noise(blurred))
