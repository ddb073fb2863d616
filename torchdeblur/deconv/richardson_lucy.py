"""Richardson-Lucy deconvolution in torch: batched, non-negative, boundary-aware.

Richardson-Lucy is the EM algorithm for ``y ~ Poisson(A x)``: ``x <- x . A^T(y / A x) / A^T 1``.
Written once over any linear blur ``A`` with its adjoint (:class:`BlurOperator`), it serves the
single-PSF :func:`richardson_lucy` here and the spatially-variant one of
:mod:`torchdeblur.deconv.spatial`.

The division by ``A^T 1`` matters at the border. scikit-image's ``richardson_lucy`` blurs
with zero padding (``scipy.signal.convolve(mode="same")``) and leaves it out; where the PSF
hangs over the edge ``A^T 1 < 1`` and the fixed point darkens a frame of PSF width
(scikit-image issue #3859). Here the unknown image lives on a domain ``k - 1`` pixels larger
than the photo (the light that the blur brought in from outside the frame), ``A`` blurs it and
keeps the observed pixels, and the update is normalised by ``A^T 1`` (Bertero and Boccacci
2005): no dark frame, no ringing from a wrong border assumption.
"""

from __future__ import annotations

import warnings
from typing import Callable, Optional, Tuple, Union

import torch
import torch.nn.functional as F

from .._check import as_image_batch, check_int, check_positive
from ..forward.engine import BlurOperator
from .._image import compute_dtype
from ..errors import InputValueError, ShapeError, TorchDeblurWarning
from .._fft import fast_size, irfft2
from ._fourier import batch_psf, psf_to_otf
from .boundary import check_border, reflect_extension
from .wiener import batched_dot, keep_identity

__all__ = [
    "RL_BORDERS",
    "TV_EPSILON",
    "BlurOperator",
    "convolution_operator",
    "forward_differences",
    "forward_differences_adjoint",
    "richardson_lucy",
    "richardson_lucy_iterations",
    "total_variation_curvature",
]

RL_BORDERS = ("masked", "zero", "circular")
"""The borders of :data:`~torchdeblur.deconv.boundary.BORDERS` that :func:`richardson_lucy` (and
:func:`~torchdeblur.deconv.total_variation.total_variation`) support; see its docstring."""

TV_EPSILON = 1e-3
"""Smoothing of ``|grad x|`` in Richardson-Lucy's total-variation term, in image units (a model
parameter, like a Huber threshold, not a rounding guard): ``|grad x| = sqrt(dx^2 + dy^2 +
TV_EPSILON^2)``. Not the same model as :data:`~torchdeblur.deconv.total_variation.TV_SMOOTHING`:
here the curvature enters a multiplicative update's denominator (Dey et al. 2006 use a value
near zero), there the weights of a quadratic majoriser, which a larger smoothing keeps
well conditioned."""


def forward_differences(z: torch.Tensor) -> Tuple[torch.Tensor, torch.Tensor]:
    """``(dx, dy)``: forward differences along the last two dimensions, zero on the last column/row (Neumann)."""
    dx = torch.zeros_like(z)
    dy = torch.zeros_like(z)
    dx[..., :, :-1] = z[..., :, 1:] - z[..., :, :-1]
    dy[..., :-1, :] = z[..., 1:, :] - z[..., :-1, :]
    return dx, dy


def forward_differences_adjoint(px: torch.Tensor, py: torch.Tensor) -> torch.Tensor:
    """``D^T (px, py)``, the transpose of :func:`forward_differences` (minus the divergence).

    Example:
        >>> z, p, q = torch.rand(3, 5, 6, dtype=torch.float64).unbind(0)
        >>> dx, dy = forward_differences(z)
        >>> lhs = (dx * p).sum() + (dy * q).sum()
        >>> bool(torch.isclose(lhs, (z * forward_differences_adjoint(p, q)).sum()))
        True
    """
    px = px.clone()
    py = py.clone()
    px[..., :, -1] = 0
    py[..., -1, :] = 0
    out = -px - py
    out[..., :, 1:] += px[..., :, :-1]
    out[..., 1:, :] += py[..., :-1, :]
    return out


def total_variation_curvature(x: torch.Tensor, epsilon: float = TV_EPSILON) -> torch.Tensor:
    """``div(grad x / |grad x|)`` over the last two dimensions (forward differences, Neumann border).

    Example:
        >>> x = torch.zeros(1, 1, 5, 6, dtype=torch.float64); x[..., 2:, :] = 1.0   # a step
        >>> total_variation_curvature(x).abs().sum(-1).squeeze().round(decimals=3)   # on the step
        tensor([0., 6., 6., 0., 0.], dtype=torch.float64)
    """
    # -D^T (dx / |grad|, dy / |grad|) written out: the last column of px and row of py are zero
    dx = F.pad(torch.diff(x, dim=-1), (0, 1))
    dy = F.pad(torch.diff(x, dim=-2), (0, 0, 0, 1))
    inv = torch.rsqrt(dx * dx + dy * dy + epsilon**2)
    px, py = dx * inv, dy * inv
    out = px + py
    out[..., :, 1:] -= px[..., :, :-1]
    out[..., 1:, :] -= py[..., :-1, :]
    return out


def richardson_lucy_iterations(
    y: torch.Tensor,
    op: BlurOperator,
    num_iter: int,
    *,
    init: Optional[Union[float, torch.Tensor]] = None,
    normalize: bool = True,
    weight: float = 0.0,
    accelerate: bool = False,
    tol: Optional[float] = None,
    callback: Optional[Callable[[int, torch.Tensor], None]] = None,
    trusted: Optional[torch.Tensor] = None,
) -> torch.Tensor:
    """The Richardson-Lucy loop over a :class:`BlurOperator` (the engine of every RL here).

    ``x <- x . A^T(y / A x) / (A^T 1 - weight div(grad x / |grad x|))``, optionally extrapolated
    (Biggs and Andrews 1997). See :func:`richardson_lucy` for the arguments.

    Args:
        y: ``(B, C, H, W)`` observed image, non-negative, float32/float64.
        op: the blur and its adjoint.
        num_iter: number of iterations (the regularisation of plain RL).
        init: ``None`` (the observed image extended to the domain by mirroring), a constant,
            or a ``(B, C, H, W)`` tensor (extended the same way).
        normalize: divide by ``A^T 1`` (``False`` is the textbook update of scikit-image).
        weight, accelerate, tol, callback: as :func:`richardson_lucy`.
        trusted: ``(B or 1, 1, H, W)`` weights of the observations (1 = trusted, 0 =
            clipped, e.g. :func:`~torchdeblur.deconv.saturation.saturation_mask`): a clipped
            observation is a lower bound, its ratio ``y / A x`` taken as ``max(y / A x, 1)``
            (the EM step for data known only to be at least ``y``).

    Returns:
        ``(B, C, H, W)`` restored image (the domain cropped to the photo).
    """
    eps = torch.finfo(y.dtype).eps
    if init is None:
        x = op.extend(y)
    elif isinstance(init, torch.Tensor):
        if tuple(init.shape) != tuple(y.shape):
            raise ShapeError(f"`init` must have the shape of the image {tuple(y.shape)}, got {tuple(init.shape)}")
        x = op.extend(init.to(y))
    else:
        x = torch.full_like(op.extend(y), float(init))
    x = x.clamp_min(eps)
    norm = None
    if normalize:
        # A^T 1: how much of each unknown pixel the photo sees. Pixels it sees less than
        # sqrt(eps) of (beyond the PSF's reach, or only rounding) are left at zero: nothing
        # constrains them, and dividing by their rounding noise would make them explode.
        norm = op.adjoint(torch.ones_like(y))
        seen = norm > eps**0.5 * norm.amax(dim=(-2, -1), keepdim=True)
        norm = torch.where(seen, norm, torch.ones_like(norm))
        x = torch.where(seen, x, torch.zeros_like(x))
        inv_norm = 1.0 / norm
    x_prev = g1 = g2 = None
    for it in range(num_iter):
        if accelerate and g2 is not None:
            alpha = (batched_dot(g1, g2) / batched_dot(g2, g2).clamp_min(torch.finfo(y.dtype).tiny)).clamp(0.0, 1.0)
            point = (x + alpha * (x - x_prev)).clamp_min(0.0)
        else:
            point = x
        # (in place only on this iteration's own temporaries)
        ratio = y / op.forward(point).clamp_min_(eps)
        if trusted is not None:
            # a clipped observation says only "at least y": it pulls up where A x falls below it
            ratio = torch.lerp(ratio.clamp_min(1.0), ratio, trusted)
        step = op.adjoint(ratio).clamp_min_(0.0)  # FFT rounding can dip below zero where the ratio is 0
        if norm is None:
            new = point * step
        elif weight > 0:
            denom = norm - weight * total_variation_curvature(point)
            new = point * step / torch.maximum(denom, 0.5 * norm)
        else:
            new = (point * inv_norm).mul_(step)
        if accelerate:
            g2, g1 = g1, new - point
        x_prev, x = x, new
        if callback is not None:
            callback(it, op.crop(x))
        if tol is not None:
            change = (x - x_prev).norm(dim=(-2, -1)) / x_prev.norm(dim=(-2, -1)).clamp_min(eps)
            if bool((change < tol).all()):
                break
    return op.crop(x)


def convolution_operator(shape_hw, psf: torch.Tensor, border: str) -> BlurOperator:
    """The blur of one PSF per image under a border model of :data:`RL_BORDERS`, by FFT.

    Args:
        shape_hw: ``(H, W)`` of the photo.
        psf: ``(B or 1, 1, kh, kw)``.
        border: ``"masked"`` (unknown on a torus at least ``k - 1`` larger, the photo its
            ``[0, H) x [0, W)`` corner), ``"zero"`` or ``"circular"``.

    Returns:
        :class:`BlurOperator`.
    """
    h, w = shape_hw
    kh, kw = psf.shape[-2:]
    if border == "circular":
        torus = (h, w)
    else:
        torus = (fast_size(h + kh - 1), fast_size(w + kw - 1))
    otf = psf_to_otf(psf, torus)
    otf_adjoint = otf.conj().resolve_conj()  # materialised once: a lazy conj costs a copy per product

    def conv(z, spec_filter):
        return irfft2(spec_filter * torch.fft.rfft2(z, s=torus), s=torus)

    if border == "circular":
        return BlurOperator(lambda x: conv(x, otf), lambda r: conv(r, otf_adjoint), lambda y: y, lambda x: x)
    if border == "zero":  # x on the image, zero outside: scipy.signal.convolve(mode="same")
        return BlurOperator(
            lambda x: conv(x, otf)[..., :h, :w],
            lambda r: conv(r, otf_adjoint)[..., :h, :w],
            lambda y: y,
            lambda x: x,
        )
    # masked: x on the torus, the photo its [0, H) x [0, W) corner; blur then keep the photo
    return BlurOperator(
        lambda x: conv(x, otf)[..., :h, :w],
        lambda r: conv(r, otf_adjoint),
        lambda y: reflect_extension(y, torus),
        lambda x: x[..., :h, :w],
    )


def check_rl_options(num_iter, weight, tol) -> tuple:
    """Validate the options shared by every Richardson-Lucy entry point."""
    num_iter = check_int(num_iter, "num_iter", minimum=0)
    weight = check_positive(weight, "weight", strict=False)
    if weight >= 0.25:
        raise InputValueError(
            f"`weight` (of the total-variation term) must be < 0.25 (the curvature term reaches 4 in magnitude and "
            f"must stay below A^T 1 = 1), got {weight}"
        )
    if tol is not None:
        tol = check_positive(tol, "tol")
    return num_iter, weight, tol


ROUNDING_NEGATIVE = 64
"""Negative values down to this many ``torch.finfo(dtype).eps`` times the image's largest magnitude
(at least 1) are rounding, such as the library's own FFT blur leaves (``-3.5e-7`` in float32):
clamped to 0 without a word. Below it the data are negative, which is warned about."""


def non_negative(y: torch.Tensor, name: str) -> torch.Tensor:
    """Richardson-Lucy models counts: use 0 for negative values, warning where they are more than rounding
    (:data:`ROUNDING_NEGATIVE`).

    Example:
        >>> non_negative(torch.tensor([[0.5, -3.5e-7]]), "image").tolist()
        [[0.5, 0.0]]
    """
    low = float(y.min()) if y.numel() else 0.0
    if low < 0 and low >= -ROUNDING_NEGATIVE * torch.finfo(y.dtype).eps * max(1.0, float(y.abs().max())):
        return y.clamp_min(0.0)
    if low < 0:
        warnings.warn(
            f"`{name}` has negative values (minimum {low:.3g}); Richardson-Lucy needs a non-negative image and "
            "uses 0 for them",
            TorchDeblurWarning,
            stacklevel=3,
        )
        y = y.clamp_min(0.0)
    return y


def richardson_lucy(
    image: torch.Tensor,
    psf: torch.Tensor,
    weight: float = 0.0,
    *,
    num_iter: int = 30,
    border: str = "masked",
    callback: Optional[Callable[[int, torch.Tensor], None]] = None,
    accelerate: bool = False,
    tol: Optional[float] = None,
    init: Optional[Union[float, torch.Tensor]] = None,
) -> torch.Tensor:
    """Richardson-Lucy deconvolution of images blurred by one PSF each.

    ``x <- x . A^T(y / A x) / A^T 1``: multiplicative, so the estimate stays non-negative; each
    iteration costs two FFT pairs. Border models (``border``):

    - ``"masked"`` (default): ``x`` is unknown on a domain ``k - 1`` pixels larger than the
      photo, ``A`` blurs it and keeps the photo's pixels; normalised by ``A^T 1``. No dark
      frame and no ringing from a wrong guess of what lies outside the frame.
    - ``"zero"``: the image is zero outside (``scipy.signal.convolve(..., mode="same")``) and the
      update is *not* normalised: exactly scikit-image's ``richardson_lucy`` (with
      ``init=0.5``, ``clip=False``) for odd PSFs, dark frame included. (For an even PSF
      scikit-image blurs about pixel ``(k - 1) // 2`` and back-projects about ``k // 2``, one
      pixel apart; here both use ``k // 2``.)
    - ``"circular"``: periodic image.

    Stopping rule: ``num_iter`` iterations (early stopping is plain RL's only regularisation:
    more iterations restore finer detail and amplify more noise); with ``tol`` the loop also
    stops once every image's relative change ``||x_k+1 - x_k|| / ||x_k||`` falls below it.

    Args:
        image: ``(B, C, H, W)``, ``(C, H, W)`` or ``(H, W)`` float tensor, non-negative (negative
            values are warned about and used as 0).
        psf: ``(kh, kw)`` or ``(B, kh, kw)`` non-negative true convolution kernel, zero
            displacement on ``(kh // 2, kw // 2)``. A centred delta returns the image.
        weight: of the total-variation regularisation of Dey et al. (2006), ``[0, 0.25)``;
            ``0`` (default) is plain RL. About ``2e-3`` suits 8-bit noise. The denominator
            ``A^T 1 - weight div(grad x / |grad x|)`` is kept at least ``A^T 1 / 2``.
        num_iter: iterations, ``>= 0``.
        border: one of :data:`RL_BORDERS`.
        accelerate: Biggs-Andrews vector extrapolation: each iteration starts from
            ``x_k + a (x_k - x_k-1)``, ``a = <g_k-1, g_k-2> / <g_k-2, g_k-2>`` clipped to
            ``[0, 1]``, ``g`` the previous RL steps; about twice the progress per iteration
            (so about half ``num_iter`` for the same result).
        tol: optional relative-change threshold (see the stopping rule).
        init: starting estimate: ``None`` (the blurred image), a constant (scikit-image
            uses 0.5) or a ``(B, C, H, W)`` tensor.
        callback: ``callback(iteration, x)`` with the current ``(B, C, H, W)`` estimate after
            every iteration.

    Returns:
        The restored image in the layout, dtype and device of ``image`` (float16/bfloat16 are
        computed in float32); non-negative, not clipped above.

    Raises:
        InputTypeError, ShapeError: bad ``image``/``psf`` types or shapes.
        InputValueError: NaN/Inf, negative or all-zero PSF, negative ``num_iter``/``weight``/``tol``,
            ``weight >= 0.25``, unknown ``border``.

    Convention:
        True convolution, ``b(x) = sum_d K[c + d] x(x - d)``, ``c = (kh // 2, kw // 2)``.
        Divisions are guarded by ``torch.finfo(dtype).eps``.

    References:
        W. H. Richardson, J. Opt. Soc. Am. 62(1), 1972; L. B. Lucy, Astron. J. 79(6), 1974.
        M. Bertero, P. Boccacci, "A simple method for the reduction of boundary effects in the
        Richardson-Lucy approach to image deconvolution", Astron. Astrophys. 437, 2005.
        N. Dey et al., "Richardson-Lucy algorithm with total variation regularization for 3D
        confocal microscope deconvolution", Microsc. Res. Tech. 69(4), 2006.
        D. S. C. Biggs, M. Andrews, "Acceleration of iterative image restoration algorithms",
        Appl. Opt. 36(8), 1997.

    Example:
        >>> psf = torch.zeros(5, 5, dtype=torch.float64); psf[2, 1:4] = 1 / 3
        >>> flat = torch.full((1, 1, 37, 53), 0.5, dtype=torch.float64)
        >>> out = richardson_lucy(flat, psf, num_iter=10)   # a flat image stays flat, up to its border
        >>> bool(torch.allclose(out, flat))
        True
    """
    check_border(border, RL_BORDERS, "richardson_lucy")
    num_iter, weight, tol = check_rl_options(num_iter, weight, tol)
    x, restore = as_image_batch(image, "image")
    dtype = compute_dtype(x.dtype)
    y = non_negative(x.to(dtype), "image")
    kern = batch_psf(psf, y.shape[0], dtype, y.device)
    op = convolution_operator(y.shape[-2:], kern, border)
    out = richardson_lucy_iterations(
        y, op, num_iter, init=init, normalize=border != "zero", weight=weight, accelerate=accelerate, tol=tol, callback=callback
    )
    out = keep_identity(out, y, kern)
    return restore(out.to(x.dtype))
