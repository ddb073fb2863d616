"""Total-variation deconvolution by lagged diffusivity, over any blur with its adjoint.

Minimises ``(1/2) ||A x - y||^2 + weight sum sqrt(|grad x|^2 + epsilon^2)`` (smoothed total
variation: flat areas denoised, edges kept) with ``A`` the blur of a photo: ``x`` lives on a
domain larger than the photo (the masked, unknown-outside border model) and ``A`` blurs it and
keeps the photo's pixels. Each outer step freezes the diffusivity
``w = 1 / sqrt(|grad x|^2 + epsilon^2)`` and solves the quadratic problem
``(A^T A + weight D^T W D) x = A^T y`` by a few conjugate-gradient steps, warm-started: the
fixed-point ("lagged diffusivity") iteration of Vogel and Oman, which decreases the objective
at every outer step.

With the spatially-variant operator of a PSF field (:class:`~torchdeblur.engine.FieldOperator`)
this is the best measured method of ``scripts/deblur_quality.py`` (30.6-33.8 dB, SSIM
0.91-0.92 on three 0.8 MP hand-shake scenes with 16-18 dB input): one image is estimated, so
there are no seams, and the border is modelled, so it does not ring. Cost: ``num_iter *
inner_iterations`` forward and adjoint blurs (80 by default).
"""

from __future__ import annotations

from typing import Optional

import torch

from .._check import as_image_batch, check_int, check_positive
from .._image import compute_dtype
from ..errors import ShapeError
from ._fourier import batch_psf
from .boundary import check_border
from .differences import forward_differences, forward_differences_adjoint
from .richardson_lucy import RL_BORDERS, BlurOperator, convolution_operator
from .wiener import Callback, conjugate_gradient, keep_identity

__all__ = ["DEFAULT_WEIGHT", "TV_SMOOTHING", "total_variation", "total_variation_iterations"]

DEFAULT_WEIGHT = 6e-4
"""Default ``weight``: the best of a sweep (3e-5 to 2e-3) on the first hand-shake scene of
``scripts/deblur_quality.py`` (seed 5, 8-bit noise ``rint(N(0, 1)) / 255``); the other two
scenes there were not used to choose it. The weight of a MAP estimate scales with the noise
variance: for noise of standard deviation ``s`` (image units) take about ``6e-4 (255 s)^2``. The
fixed weight of the functions; :func:`~torchdeblur.deconv.deblur_field` (and
:func:`torchdeblur.deblur`) default to one that follows the image's measured noise instead
(:data:`~torchdeblur.deconv.weights.NOISE_WEIGHTS`, issue 32)."""


TV_SMOOTHING = 1e-2
"""Default ``epsilon``, the smoothing of ``|grad x|`` in image units (below it the penalty is
quadratic): a few 8-bit steps, so that noise-level gradients are smoothed rather than kept as
edges, and the lagged-diffusivity weights ``1 / sqrt(|grad x|^2 + epsilon^2)`` stay within
``1 / epsilon`` (the conditioning of the inner conjugate gradients)."""


def check_tv_options(weight, epsilon, num_iter, inner_iterations) -> tuple:
    """Validate the options shared by the total-variation entry points."""
    return (
        check_positive(weight, "weight", strict=False),
        check_positive(epsilon, "epsilon"),
        check_int(num_iter, "num_iter", minimum=0),
        check_int(inner_iterations, "inner_iterations", minimum=0),
    )


def total_variation_iterations(
    y: torch.Tensor,
    op: BlurOperator,
    weight: float,
    epsilon: float,
    num_iter: int,
    inner_iterations: int,
    init: Optional[torch.Tensor] = None,
    callback: Optional[Callback] = None,
) -> torch.Tensor:
    """The lagged-diffusivity loop over a :class:`~torchdeblur.engine.BlurOperator`.

    Args:
        y: ``(B, C, H, W)`` observed image.
        op: the blur (from the unknown domain to the photo) and its adjoint.
        weight, epsilon, num_iter, inner_iterations, callback: as :func:`total_variation`.
        init: ``(B, C, H, W)`` starting estimate (``None``: the observed image), extended to
            the domain by ``op.extend``.

    Returns:
        ``(B, C, H, W)``, the domain cropped to the photo.
    """
    if init is not None and tuple(init.shape) != tuple(y.shape):
        raise ShapeError(f"`init` must have the shape of the image {tuple(y.shape)}, got {tuple(init.shape)}")
    x = op.extend(y if init is None else init.to(y))
    rhs = op.adjoint(y)
    for it in range(num_iter):
        dx, dy = forward_differences(x)
        diffusivity = torch.rsqrt(dx * dx + dy * dy + epsilon**2)

        def normal(z: torch.Tensor, w: torch.Tensor = diffusivity) -> torch.Tensor:
            gx, gy = forward_differences(z)
            return op.adjoint(op.forward(z)) + weight * forward_differences_adjoint(w * gx, w * gy)

        x = conjugate_gradient(normal, rhs, x, inner_iterations)
        if callback is not None:
            callback(it, op.crop(x))
    return op.crop(x)


def total_variation(
    image: torch.Tensor,
    psf: torch.Tensor,
    weight: float = DEFAULT_WEIGHT,
    *,
    num_iter: int = 8,
    border: str = "masked",
    callback: Optional[Callback] = None,
    epsilon: float = TV_SMOOTHING,
    inner_iterations: int = 10,
    init: Optional[torch.Tensor] = None,
) -> torch.Tensor:
    """Total-variation deconvolution of images blurred by one PSF each.

    ``argmin_x (1/2) ||A x - y||^2 + weight sum sqrt(|grad x|^2 + epsilon^2)`` by lagged
    diffusivity: ``num_iter`` re-weightings, each followed by ``inner_iterations`` warm-started
    conjugate-gradient steps (two FFT pairs each). Forward differences, mirrored (Neumann) at
    the domain's edge.

    Args:
        image: ``(B, C, H, W)``, ``(C, H, W)`` or ``(H, W)`` float tensor.
        psf: ``(kh, kw)`` or ``(B, kh, kw)`` true convolution kernel, zero displacement on
            ``(kh // 2, kw // 2)``. A centred delta returns the image.
        weight: ``>= 0``, the total-variation weight (see :data:`DEFAULT_WEIGHT`; ``0`` is
            least squares stopped early).
        num_iter: re-weightings of the diffusivity.
        border: the border model, as :func:`~torchdeblur.deconv.richardson_lucy.richardson_lucy`
            (``"masked"``: unknown outside, the default).
        callback: ``callback(iteration, x)`` after every re-weighting.
        epsilon: ``> 0``, smoothing of ``|grad x|`` in image units (:data:`TV_SMOOTHING`).
        inner_iterations: conjugate-gradient steps per re-weighting.
        init: optional ``(B, C, H, W)`` starting estimate.
    Returns:
        The restored image in the layout, dtype and device of ``image`` (not clipped).

    Raises:
        InputTypeError, ShapeError, InputValueError: bad image, PSF or options.

    References:
        L. I. Rudin, S. Osher, E. Fatemi, "Nonlinear total variation based noise removal
        algorithms", Physica D 60, 1992. C. R. Vogel, M. E. Oman, "Iterative methods for total
        variation denoising", SIAM J. Sci. Comput. 17(1), 1996 (lagged diffusivity).
        A. Matakos, S. Ramani, J. A. Fessler, "Accelerated edge-preserving image restoration
        without boundary artifacts", IEEE Trans. Image Process. 22(5), 2013 (the masked model).

    Example:
        >>> psf = torch.zeros(5, 5, dtype=torch.float64); psf[2, 1:4] = 1 / 3
        >>> sharp = torch.zeros(1, 1, 37, 53, dtype=torch.float64); sharp[..., 10:25, 15:40] = 1.0
        >>> from torchdeblur.deconv.richardson_lucy import convolution_operator
        >>> blurred = convolution_operator((37, 53), psf[None, None], "circular").forward(sharp)
        >>> out = total_variation(blurred, psf, 1e-3, border="circular")
        >>> bool((out - sharp).abs().mean() < 0.25 * (blurred - sharp).abs().mean())
        True
    """
    check_border(border, RL_BORDERS, "total_variation")
    weight, epsilon, num_iter, inner_iterations = check_tv_options(weight, epsilon, num_iter, inner_iterations)
    x, restore = as_image_batch(image, "image")
    dtype = compute_dtype(x.dtype)
    y = x.to(dtype)
    kern = batch_psf(psf, y.shape[0], dtype, y.device)
    op = convolution_operator(y.shape[-2:], kern, border)
    out = total_variation_iterations(y, op, weight, epsilon, num_iter, inner_iterations, init, callback)
    out = keep_identity(out, y, kern)
    return restore(out.to(x.dtype))
