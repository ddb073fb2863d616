"""Fast non-blind deconvolution with a hyper-Laplacian (sparse) gradient prior.

Krishnan and Fergus (2009) restore ``x`` from ``y = k * x + n`` by minimising::

    (lam / 2) ||k * x - y||^2 + sum_i |(dx * x)_i|^alpha + |(dy * x)_i|^alpha,   0 < alpha <= 2,

the negative log-posterior of Gaussian noise and a heavy-tailed prior on image gradients
(natural images have gradient histograms close to ``exp(-|g|^alpha)`` with ``alpha`` in
``[1/2, 4/5]``). *Half-quadratic splitting* introduces auxiliary gradients ``w`` and a penalty
``(beta / 2) ||w - dx * x||^2`` (the same for ``dy``), then alternates two easy steps while
``beta`` grows along a continuation schedule:

- **x-step** (quadratic in ``x``): one FFT solve,
  ``X = (lam conj(K) Y + beta (conj(Dx) Wx + conj(Dy) Wy)) / (lam |K|^2 + beta (|Dx|^2 + |Dy|^2))``,
  with the transfer functions computed once per call;
- **w-step** (separable): one shrinkage per pixel, ``argmin_w |w|^alpha + (beta / 2)(w - v)^2``
  (:func:`shrink`): closed forms for ``alpha`` = 1 (soft threshold), 1/2 (a cubic), 2/3 (a
  quartic, solved by Ferrari's resolvent as in the paper) and 2; safeguarded Newton otherwise.

A handful of FFTs per ``beta`` level (6 levels by default) make it one of the cheapest
sparse-prior deconvolvers: on the hand-shake scene of ``scripts/hyper_laplacian_quality.py``
(k = 17) it is 2.4 dB above the best Richardson-Lucy at about half its run time, and 0.9 dB
above the best per-region Wiener filter at about ten times the Wiener filter's. For long PSFs
see :func:`hyper_laplacian_field`'s operator solver.

Convention:
    Images are ``(B, C, H, W)`` floats in ``[0, 1]`` (also ``(C, H, W)``, ``(H, W)``). A PSF
    is a *true convolution* kernel with odd size ``k`` and zero displacement on
    ``(k // 2, k // 2)``: ``b(x) = sum_d K[c + d] x(x - d)``. Gradients are forward differences
    ``(dx * x)[v, u] = x[v, u + 1] - x[v, u]`` (``dy`` the same along rows), periodic on the
    (extended) FFT domain. Output is not clipped to ``[0, 1]``.

Border handling (``border``, the vocabulary of :data:`~torchdeblur.deconv.boundary.BORDERS`):
    the image is extended by at least ``2 r`` pixels (``r = k // 2``) per axis, to a fast FFT
    size, with the Liu-Jia smooth periodic extension
    (:func:`~torchdeblur.deconv.boundary.liu_jia_extension`), so the FFT sees no jump at the
    wrap-around. ``border="masked"`` (the default) then treats the extension as unknown: after
    every x-step the pixels outside the image are replaced by the blur of the current
    estimate, which majorises (and, at a fixed point, minimises) the data term restricted to
    the image's own pixels. ``"liu_jia"`` keeps the extension fixed; ``"circular"`` assumes
    the image itself is periodic (no extension; used by the tests for exact comparisons).

References:
    D. Krishnan, R. Fergus, "Fast Image Deconvolution using Hyper-Laplacian Priors",
    NIPS 2009.
    D. Geman, C. Yang, "Nonlinear image recovery with half-quadratic regularization",
    IEEE Trans. Image Process. 4(7), 1995.
    Y. Wang, J. Yang, W. Yin, Y. Zhang, "A new alternating minimization algorithm for total
    variation image reconstruction", SIAM J. Imaging Sci. 1(3), 2008 (continuation on beta).
    D. L. Donoho, "De-noising by soft-thresholding", IEEE Trans. Inf. Theory 41(3), 1995
    (the MAD noise estimate).
    R. Liu, J. Jia, "Reducing boundary artifacts in image deconvolution", ICIP 2008; M. S. C.
    Almeida, M. A. T. Figueiredo, "Deconvolving images with unknown boundaries using the
    alternating direction method of multipliers", IEEE Trans. Image Process. 22(8), 2013
    (smooth extension; the unknown-boundary data term).
"""

from __future__ import annotations

import math
import warnings
from typing import List, Optional, Sequence, Tuple, Union

import torch

from .._check import as_image_batch, check_choice, check_finite, check_int, check_positive, check_type
from .._fft import fast_size, irfft2
from .._image import compute_dtype
from ..errors import InputTypeError, InputValueError, ShapeError, TorchDeblurWarning
from ..forward.engine import FieldOperator
from ..forward.regions import deconvolve_regions
from ..psf.field import SUM_TOLERANCE, PSFField, field_kernels_for
from .boundary import check_border, liu_jia_extension
from .richardson_lucy import forward_differences, forward_differences_adjoint
from .shrinkage import _shrink, shrink, threshold
from .saturation import saturation_mask
from .weights import LAMBDA_POWER, LAMBDA_SCALE, NOISE_FLOOR, data_weight, default_lambda, estimate_noise
from .wiener import Callback, conjugate_gradient, is_identity_psf

__all__ = [
    "LAMBDA_SCALE",
    "LAMBDA_POWER",
    "NOISE_FLOOR",
    "HL_BORDERS",
    "beta_schedule",
    "default_lambda",
    "estimate_noise",
    "shrink",
    "threshold",
    "hyper_laplacian",
    "hyper_laplacian_field",
    "FIELD_SOLVERS",
    "LONG_PSF",
    "SCHEDULES",
    "deconvolve_regions",
]

HL_BORDERS = ("masked", "liu_jia", "circular")
"""The borders of :data:`~torchdeblur.deconv.boundary.BORDERS` that :func:`hyper_laplacian`
supports (see the module docstring)."""

_DEFAULT_RATE = 2.0 * math.sqrt(2.0)

MASK_REFRESHES = 4
"""x-steps per w-step of the per-region solver where observations are masked (clipped pixels):
each refreshes the masked values with the blur of the estimate (the missing-data step), which
one x-step per level does too slowly for a masked region inside the image. Measured on the lamp
of ``tests/test_saturation.py`` (RMS error near it; no mask 0.156): 1 refresh 0.143, 4 0.109,
12 0.080."""


def beta_schedule(beta_start: float = 1.0, beta_max: float = 256.0, beta_rate: float = _DEFAULT_RATE) -> List[float]:
    """The continuation levels ``beta_start * beta_rate ** j <= beta_max`` (at least one).

    Krishnan and Fergus use ``beta`` from 1 to 256 growing by ``2 sqrt(2)``: 6 levels.

    Example:
        >>> [round(b, 2) for b in beta_schedule()]
        [1.0, 2.83, 8.0, 22.63, 64.0, 181.02]
    """
    beta_start = check_positive(beta_start, "beta_start")
    beta_max = check_positive(beta_max, "beta_max")
    beta_rate = check_positive(beta_rate, "beta_rate")
    if beta_max < beta_start:
        raise InputValueError(f"`beta_max` must be >= `beta_start` = {beta_start}, got {beta_max}")
    if beta_rate <= 1.0 and beta_max > beta_start:
        raise InputValueError(f"`beta_rate` must be > 1 when `beta_max` > `beta_start`, got {beta_rate}")
    levels = [beta_start]
    while levels[-1] * beta_rate <= beta_max * (1 + 1e-12):
        levels.append(levels[-1] * beta_rate)
    return levels


# ----------------------------------------------------------------------------------------------
# the solver
# ----------------------------------------------------------------------------------------------


def _prepare_psf(psf: torch.Tensor, b: int, c: int, dtype, device) -> torch.Tensor:
    """Check the PSF and return it as ``(Bk, Ck, k, k)`` with ``Bk in {1, B}``, ``Ck in {1, C}``."""
    check_type(psf, torch.Tensor, "psf")
    if not psf.is_floating_point():
        raise InputTypeError(f"`psf` must be a floating-point tensor, got dtype {psf.dtype}")
    if psf.ndim < 2 or psf.ndim > 4:
        raise ShapeError(f"`psf` must have shape (k, k), (B, k, k) or (B, C, k, k), got {tuple(psf.shape)}")
    if psf.shape[-1] != psf.shape[-2] or psf.shape[-1] % 2 == 0:
        raise ShapeError(
            f"`psf` must be square with odd size k (zero displacement on (k // 2, k // 2)), got {tuple(psf.shape[-2:])}; "
            "pad an even kernel with `PSFField.from_kernels`, which says where its centre goes"
        )
    check_finite(psf, "psf")
    if bool((psf < 0).any()):
        raise InputValueError(f"`psf` must be non-negative, got minimum {float(psf.min()):.3g}")
    p = psf.reshape((1,) * (4 - psf.ndim) + tuple(psf.shape))
    if psf.ndim == 3:  # (B, k, k): one PSF per image
        p = psf[:, None]
    if p.shape[0] not in (1, b) or p.shape[1] not in (1, c):
        raise ShapeError(
            f"`psf` of shape {tuple(psf.shape)} does not match a batch of {b} image(s) with {c} channel(s): "
            "expected (k, k), (B, k, k) or (B, C, k, k) with B and C equal to the image's or 1"
        )
    sums = p.sum(dim=(-2, -1))
    if bool((sums <= 0).any()):
        raise InputValueError("`psf` must have a positive sum, got an all-zero kernel")
    if bool(((sums - 1).abs() > SUM_TOLERANCE).any()):
        warnings.warn(
            f"`psf` does not sum to 1 (largest deviation {float((sums - 1).abs().max()):.3g}); it is used as given "
            "and the restored image's brightness is divided by its sum",
            TorchDeblurWarning,
            stacklevel=3,
        )
    return p.to(dtype=dtype, device=device)


def _otf(psf: torch.Tensor, size: Tuple[int, int]) -> torch.Tensor:
    """Transfer function (rfft2) of a centred ``(…, k, k)`` kernel on an ``size`` periodic grid."""
    k = psf.shape[-1]
    r = k // 2
    hp, wp = size
    if k > hp or k > wp:
        # a kernel larger than the grid: fold it periodically (exact circular convolution)
        big = torch.zeros(*psf.shape[:-2], hp, wp, dtype=psf.dtype, device=psf.device)
        rows = torch.remainder(torch.arange(k, device=psf.device) - r, hp)
        cols = torch.remainder(torch.arange(k, device=psf.device) - r, wp)
        tmp = torch.zeros(*psf.shape[:-2], hp, k, dtype=psf.dtype, device=psf.device).index_add(-2, rows, psf)
        big = big.index_add(-1, cols, tmp)
        return torch.fft.rfft2(big)
    pad = torch.nn.functional.pad(psf, (0, wp - k, 0, hp - k))
    return torch.fft.rfft2(torch.roll(pad, shifts=(-r, -r), dims=(-2, -1)))


def _difference_otfs(size: Tuple[int, int], dtype, device) -> Tuple[torch.Tensor, torch.Tensor]:
    """Transfer functions of the forward differences ``x[u + 1] - x[u]`` along columns and rows."""
    hp, wp = size
    fu = torch.exp(2j * math.pi * torch.arange(wp // 2 + 1, dtype=torch.float64, device=device) / wp) - 1.0
    fv = torch.exp(2j * math.pi * torch.arange(hp, dtype=torch.float64, device=device) / hp) - 1.0
    cdtype = torch.complex64 if dtype == torch.float32 else torch.complex128
    dx = fu[None, :].expand(hp, -1).to(cdtype)
    dy = fv[:, None].expand(-1, wp // 2 + 1).to(cdtype)
    return dx, dy


def _grad(x: torch.Tensor, out: Optional[Tuple[torch.Tensor, torch.Tensor]] = None) -> Tuple[torch.Tensor, torch.Tensor]:
    """Circular forward differences ``(x[u + 1] - x[u], x[v + 1] - x[v])``, each written in one
    pass (``torch.roll`` first copies: 1.10 s against 0.21 s at 12 MP RGB, 2 threads), into
    ``out`` (two tensors like ``x``) where given; under autograd by ``torch.diff`` (``out=``
    has no gradient)."""
    if torch.is_grad_enabled() and x.requires_grad:
        return torch.diff(x, dim=-1, append=x[..., :1]), torch.diff(x, dim=-2, append=x[..., :1, :])
    gx, gy = (torch.empty_like(x), torch.empty_like(x)) if out is None else out
    torch.sub(x[..., 1:], x[..., :-1], out=gx[..., :-1])
    torch.sub(x[..., :1], x[..., -1:], out=gx[..., -1:])
    torch.sub(x[..., 1:, :], x[..., :-1, :], out=gy[..., :-1, :])
    torch.sub(x[..., :1, :], x[..., -1:, :], out=gy[..., -1:, :])
    return gx, gy


def _grad_adjoint(wx: torch.Tensor, wy: torch.Tensor, out: Optional[torch.Tensor] = None) -> torch.Tensor:
    """The transpose of :func:`_grad`: ``(wx[u - 1] - wx[u]) + (wy[v - 1] - wy[v])``, in place
    on one array (``out`` where given)."""
    g = torch.neg(wx, out=out).sub_(wy)
    g[..., 1:].add_(wx[..., :-1])
    g[..., :1].add_(wx[..., -1:])
    g[..., 1:, :].add_(wy[..., :-1, :])
    g[..., :1, :].add_(wy[..., -1:, :])
    return g


class _Fourier:
    """Transfer functions of one problem, computed once: ``|K|^2``, ``|Dx|^2 + |Dy|^2``, ``conj(K)``.

    The steps take ``scratch`` tensors for the solver's loop to reuse (see
    :func:`~torchdeblur._fft.irfft2`); ``None``: fresh tensors (autograd)."""

    def __init__(self, psf: torch.Tensor, size: Tuple[int, int], lam: torch.Tensor):
        self.size = size
        self.k = _otf(psf, size)  # (Bk, Ck, Hp, Wp // 2 + 1)
        self.k2 = self.k.real ** 2 + self.k.imag ** 2
        dx, dy = _difference_otfs(size, psf.dtype, psf.device)
        self.d2 = dx.real ** 2 + dx.imag ** 2 + dy.real ** 2 + dy.imag ** 2
        self.lam = lam  # (Bl, Cl, 1, 1)
        self.lam_k2 = lam * self.k2
        self.lam_kconj = lam * self.k.conj()

    def blur(self, x_hat: torch.Tensor, scratch=None) -> torch.Tensor:
        return irfft2(torch.mul(self.k, x_hat, out=scratch), s=self.size, overwrite=True)

    def data_term(self, y: torch.Tensor) -> torch.Tensor:
        """``lam conj(K) Y``."""
        spec = torch.fft.rfft2(y)
        return spec * self.lam_kconj if spec.requires_grad or self.lam_kconj.requires_grad else spec.mul_(self.lam_kconj)

    def x_step(self, data: torch.Tensor, wx: torch.Tensor, wy: torch.Tensor, beta: float, scratch=None) -> torch.Tensor:
        """Solve ``(lam K^T K + beta D^T D) x = lam K^T y + beta D^T w``; returns ``X`` (Fourier)
        (``scratch``: real, like ``wx``, for ``D^T w``)."""
        rhs = torch.fft.rfft2(_grad_adjoint(wx, wy, out=scratch)).mul_(beta).add_(data)
        return rhs.div_(self.lam_k2 + beta * self.d2)


def _solve(
    y: torch.Tensor,
    psf: torch.Tensor,
    lam: torch.Tensor,
    alpha: float,
    betas: Sequence[float],
    inner_iterations: int,
    border: str,
    pad: Optional[int],
    callback: Optional[Callback],
    trusted: Optional[torch.Tensor] = None,
) -> torch.Tensor:
    """Half-quadratic splitting on ``(N, C, H, W)`` ``y`` (compute dtype) with checked inputs;
    ``trusted`` ``(N or 1, 1, H, W)``: 0 where an observation is clipped (discarded): its
    value is replaced by the blur of the estimate after every x-step (as the unknown border's)."""
    _, _, h, w = y.shape
    k = psf.shape[-1]
    r = k // 2
    if border == "circular":
        size = (h, w)
        ext = y
    else:
        margin = 2 * r if pad is None else pad
        size = (fast_size(h + margin), fast_size(w + margin)) if margin > 0 else (h, w)
        ext = liu_jia_extension(y, size)
    ops = _Fourier(psf, size, lam)
    data = ops.data_term(ext)
    x = ext
    masked = border == "masked" and size != (h, w)
    # without autograd the steps write into arrays allocated once: D^T w and the blur's
    # spectrum here, the gradients (shrunk in place) by the first pass
    reuse = not (torch.is_grad_enabled() and (y.requires_grad or lam.requires_grad or psf.requires_grad))
    refresh = masked or trusted is not None
    scratch = torch.empty_like(ext) if reuse else None
    blur_spec = torch.empty_like(data) if reuse and refresh else None
    grads = None
    step = 0
    for beta in betas:
        for _ in range(inner_iterations):
            grads = _grad(x, grads if reuse else None)
            wx = _shrink(grads[0], beta, alpha, out=grads[0] if reuse else None)
            wy = _shrink(grads[1], beta, alpha, out=grads[1] if reuse else None)
            for _ in range(1 if trusted is None else MASK_REFRESHES):
                x_hat = ops.x_step(data, wx, wy, beta, scratch=scratch)
                if refresh:
                    # the pixels outside the image (and discarded ones) are unknown: the blur of x there
                    blur = ops.blur(x_hat, scratch=blur_spec)
                    kx = blur if masked else ext.clone()
                    if trusted is None:
                        kx[..., :h, :w] = y
                    elif reuse:
                        torch.lerp(blur[..., :h, :w], y, trusted, out=kx[..., :h, :w])
                    else:
                        kx[..., :h, :w] = torch.lerp(blur[..., :h, :w], y, trusted)
                    data = ops.data_term(kx)
            x = irfft2(x_hat, s=size, overwrite=True)
            if callback is not None:
                callback(step, x[..., :h, :w])
            step += 1
    return _keep_identity(x[..., :h, :w], y, psf)


def _keep_identity(out: torch.Tensor, y: torch.Tensor, kern: torch.Tensor) -> torch.Tensor:
    """``out`` with the images/channels whose PSF ``(B|1, C|1, k, k)`` is a centred delta
    replaced by their input: no blur, nothing to remove (the rule of every deconvolver here)."""
    ident = is_identity_psf(kern).reshape(kern.shape[:2])
    if not bool(ident.any()):
        return out
    return torch.where(ident[..., None, None], y / kern.sum(dim=(-2, -1), keepdim=True), out)


def _check_options(alpha, inner_iterations, border, pad, num_iter, beta_start, beta_max, beta_rate, method):
    alpha = check_positive(alpha, "alpha")
    if alpha > 2.0:
        raise InputValueError(f"`alpha` must be in (0, 2], got {alpha}")
    inner_iterations = check_int(inner_iterations, "inner_iterations", minimum=1)
    check_border(border, HL_BORDERS, method)
    if pad is not None:
        pad = check_int(pad, "pad", minimum=0)
    betas = beta_schedule(beta_start, beta_max, beta_rate)
    if num_iter is not None:
        num_iter = check_int(num_iter, "num_iter", minimum=1)
        betas = [betas[0] * beta_rate**j for j in range(num_iter)]
    return alpha, inner_iterations, pad, betas


def hyper_laplacian(
    image: torch.Tensor,
    psf: torch.Tensor,
    weight: Optional[Union[float, torch.Tensor]] = None,
    *,
    num_iter: Optional[int] = None,
    border: str = "masked",
    callback: Optional[Callback] = None,
    alpha: float = 2.0 / 3.0,
    noise_sigma: Optional[Union[float, torch.Tensor]] = None,
    beta_start: float = 1.0,
    beta_max: float = 256.0,
    beta_rate: float = _DEFAULT_RATE,
    inner_iterations: int = 1,
    pad: Optional[int] = None,
) -> torch.Tensor:
    """Non-blind deconvolution with a hyper-Laplacian gradient prior (Krishnan and Fergus 2009).

    Minimises ``(weight / 2) ||psf * x - y||^2 + sum |dx * x|^alpha + |dy * x|^alpha`` by
    half-quadratic splitting: for each ``beta`` of :func:`beta_schedule` (``beta_start`` to
    ``beta_max`` by ``beta_rate``: 6 levels by default), ``inner_iterations`` times a w-step
    (:func:`shrink` of the gradients of ``x``) and an x-step (one FFT solve with the transfer
    functions computed once per call). ``x`` starts from ``y``. All images and channels of the
    batch are solved at once.

    Args:
        image: blurred ``(B, C, H, W)``, ``(C, H, W)`` or ``(H, W)`` float tensor in
            ``[0, 1]``; any device; float32 or float64 (others are computed in float32).
        psf: true convolution kernel, odd ``k``, centre ``(k // 2, k // 2)``: ``(k, k)`` for
            every image, ``(B, k, k)`` one per image, or ``(B, C, k, k)`` (``B``, ``C`` may be
            1). Cast to the image's dtype and device. Should sum to 1 (warned otherwise).
        weight: the data weight ``lam > 0``: a number, or a tensor of ``B`` values (one per
            image). ``None`` (default): ``default_lambda(sigma) = 0.6 max(sigma, 1/255)^-1.6``
            (:data:`LAMBDA_SCALE`, :data:`LAMBDA_POWER`, :data:`NOISE_FLOOR`) with ``sigma``
            from ``noise_sigma`` or, if that is ``None`` too, from :func:`estimate_noise`
            (RMS over channels, per image).
        num_iter: ``beta`` levels, ``beta_start * beta_rate ** j``; ``None`` = as many as
            reach ``beta_max`` (6 by default); a number overrides ``beta_max``.
        border: ``"masked"`` (default: Liu-Jia extension by ``pad`` pixels, treated as
            unknown and refreshed with the blur of the estimate), ``"liu_jia"`` (the same
            extension, fixed) or ``"circular"`` (the image is taken as periodic, no padding).
        callback: ``callback(step, x)`` after every x-step with the current ``(B, C, H, W)``
            estimate (for error-against-iteration curves).
        alpha: prior exponent in ``(0, 2]``; ``2/3`` (default) and ``1/2`` have closed-form
            w-steps, ``1`` is total variation (anisotropic), ``2`` a Gaussian (Wiener-like)
            gradient prior.
        noise_sigma: noise standard deviation of ``image`` (a number, or ``B`` values), used
            for the default ``weight``.
        beta_start, beta_max, beta_rate: the continuation schedule of the penalty weight.
        inner_iterations: w/x-step pairs per ``beta`` level.
        pad: extension in pixels per axis, at least this many (rounded up to a fast FFT size);
            ``None`` = ``2 (k // 2)``.

    Returns:
        The restored image in the layout, dtype and device of ``image`` (not clipped).

    Raises:
        InputTypeError: ``image`` or ``psf`` not a floating-point tensor.
        ShapeError: ``psf`` not odd and square, or not matching the batch.
        InputValueError: NaN/Inf in ``image`` or ``psf``; negative or all-zero ``psf``;
            ``weight <= 0``; ``alpha`` outside ``(0, 2]``; bad schedule; unknown ``border``.

    Convention:
        True convolution (``b(x) = sum_d K[c + d] x(x - d)``); gradients are forward
        differences; see the module docstring for the border models.

    References:
        D. Krishnan, R. Fergus, "Fast Image Deconvolution using Hyper-Laplacian Priors",
        NIPS 2009.

    Example:
        >>> g = torch.Generator().manual_seed(0)
        >>> sharp = torch.zeros(1, 1, 37, 53, dtype=torch.float64); sharp[..., 10:25, 15:40] = 1.0
        >>> psf = torch.zeros(7, 7, dtype=torch.float64); psf[3, :] = 1 / 7        # horizontal motion
        >>> blurred = torch.nn.functional.conv2d(torch.nn.functional.pad(sharp, (3, 3, 3, 3), mode="replicate"),
        ...                                      psf.flip(-1, -2)[None, None])
        >>> restored = hyper_laplacian(blurred, psf, noise_sigma=0.0)
        >>> bool((restored - sharp).abs().mean() < 0.5 * (blurred - sharp).abs().mean())
        True
    """
    alpha, inner_iterations, pad, betas = _check_options(
        alpha, inner_iterations, border, pad, num_iter, beta_start, beta_max, beta_rate, "hyper_laplacian"
    )
    x, restore = as_image_batch(image, "image")
    dtype = compute_dtype(x.dtype)
    y = x.to(dtype)
    b, c = y.shape[:2]
    kern = _prepare_psf(psf, b, c, dtype, y.device)
    lam_t = data_weight(weight, noise_sigma, y)
    out = _solve(y, kern, lam_t, alpha, betas, inner_iterations, border, pad, callback)
    return restore(out.to(image.dtype))


# ----------------------------------------------------------------------------------------------
# spatially variant: per region, blended with the partition-of-unity windows of blur.py
# ----------------------------------------------------------------------------------------------


FIELD_SOLVERS = ("auto", "regions", "operator")
"""Ways :func:`hyper_laplacian_field` handles a spatially-variant blur (its ``solver``; see there).
Not ``method``: that name is :func:`~torchdeblur.deconv.spatial.deblur_field`'s, which passes
the options on."""

LONG_PSF = 45
"""Kernel size from which ``solver="auto"`` of :func:`hyper_laplacian_field` uses the operator.
Measured on hand-shake scenes (PSNR, regions against operator): k = 17, 38.53 against
38.34 dB (``scripts/hyper_laplacian_quality.py``); k = 35, 31.45 against 31.03 dB (the
``torchdeblur demo`` crop, 6 x 8 grid); k = 51-71, 25.4-27.0 against 30.5-33.5 dB
(``scripts/deblur_quality.py``). 45 lies between the last two; no scene in between was
measured."""

SCHEDULES = {"regions": (1.0, 256.0), "operator": (8.0, 2048.0)}
"""Default ``(beta_start, beta_max)`` of :func:`hyper_laplacian_field` per solver. The regions
use Krishnan and Fergus' 1 to 256 (6 levels). With the operator (``scripts/deblur_quality.py``,
seed 5, k = 55): starting at 8 instead of 1 gained 0.2 dB and going on to 1448 another 1.0 dB
(31.6 -> 33.5 dB at 8 CG steps)."""


def _solve_operator(
    y: torch.Tensor,
    op,
    mean_psf: torch.Tensor,
    lam: torch.Tensor,
    alpha: float,
    betas: Sequence[float],
    inner_iterations: int,
    cg_iterations: int,
    callback: Optional[Callback],
    trusted: Optional[torch.Tensor] = None,
) -> torch.Tensor:
    """Half-quadratic splitting with a blur operator ``A`` from an extended domain to the photo.

    ``op`` is a :class:`~torchdeblur.deconv.richardson_lucy.BlurOperator` (for a field, the
    efficient-filter-flow blur of :class:`~torchdeblur.deconv.spatial.FieldOperator` on a
    domain ``k // 2`` pixels wider than the photo: the light the blur brought in from outside
    is estimated, not guessed). x-step: ``(lam A^T A + beta D^T D) x = lam A^T y + beta D^T w``
    by ``cg_iterations`` preconditioned conjugate-gradient steps, warm-started from the previous
    ``x``; the preconditioner is the FFT solve with ``mean_psf`` (periodic, on the domain). ``D``
    are forward differences on the domain (none across its last row/column). ``trusted``
    ``(B or 1, 1, H, W)``, 0 at clipped observations: those are lower bounds, in the data term
    (``A^T T A``, ``A^T T y``) only where the current ``A x`` falls below them (the active set,
    renewed before every x-step)."""
    x = op.extend(y)
    domain = tuple(x.shape[-2:])
    pre = _Fourier(mean_psf, domain, lam)
    t = None  # every observation in the data term: its A^T y is the same for every x-step
    aty = lam * op.adjoint(y) if trusted is None else None
    step = 0
    for beta in betas:
        denom = pre.lam_k2 + beta * pre.d2

        def precondition(r: torch.Tensor) -> torch.Tensor:
            return irfft2(torch.fft.rfft2(r) / denom, s=domain)

        for _ in range(inner_iterations):
            if trusted is not None:
                # clipped observations are lower bounds: in the data term only where A x falls below them
                t = torch.lerp((op.forward(x) < y).to(y.dtype), torch.ones_like(y), trusted)
                aty = lam * op.adjoint(y * t)

            def normal(v: torch.Tensor, t=t, beta=beta) -> torch.Tensor:
                gx, gy = forward_differences(v)
                av = op.forward(v)
                return lam * op.adjoint(av if t is None else av * t) + beta * forward_differences_adjoint(gx, gy)

            gx, gy = forward_differences(x)
            rhs = aty + beta * forward_differences_adjoint(_shrink(gx, beta, alpha), _shrink(gy, beta, alpha))
            x = conjugate_gradient(normal, rhs, x, cg_iterations, precondition)
            if callback is not None:
                callback(step, op.crop(x))
            step += 1
    return op.crop(x)


def hyper_laplacian_field(
    blurred: torch.Tensor,
    field: PSFField,
    weight: Optional[Union[float, torch.Tensor]] = None,
    *,
    num_iter: Optional[int] = None,
    border: str = "masked",
    callback: Optional[Callback] = None,
    alpha: float = 2.0 / 3.0,
    solver: str = "auto",
    noise_sigma: Optional[Union[float, torch.Tensor]] = None,
    beta_start: Optional[float] = None,
    beta_max: Optional[float] = None,
    beta_rate: float = _DEFAULT_RATE,
    inner_iterations: int = 1,
    cg_iterations: int = 8,
    margin: Optional[int] = None,
    window: str = "hat",
    overlap: float = 1.0,
    saturation: Union[str, float, None] = "off",
) -> torch.Tensor:
    """Hyper-Laplacian deconvolution of a spatially-variant blur.

    ``solver="auto"`` (default): ``"operator"`` for kernels of :data:`LONG_PSF` pixels or more,
    ``"regions"`` below.

    ``solver="regions"``: :func:`deconvolve_regions` with the solver of
    :func:`hyper_laplacian`: each cell's tile (its window's support plus ``margin`` pixels) is
    deconvolved with the cell's PSF, all tiles of all images in one batched call, and the
    results are blended with the partition-of-unity windows of
    :func:`torchdeblur.blur.partition_windows`.

    ``solver="operator"``: the same splitting on one image with the spatially-variant
    operator itself (:class:`~torchdeblur.deconv.spatial.FieldOperator`, the blur of
    :func:`~torchdeblur.blur.spatially_variant_blur` and its exact adjoint) on a domain
    ``k // 2`` pixels wider than the photo: the light the blur brought in from outside is
    estimated, not guessed, so neither tile edges nor the photo's border ring. The x-step is
    solved by ``cg_iterations`` preconditioned conjugate-gradient steps (the FFT solve with the
    field's mean PSF as preconditioner), warm-started; its schedule is longer (``beta`` 8 to
    1448, 6 levels). Each CG step is one forward and one adjoint blur, so it costs several times
    the per-region solve: ``"auto"`` picks it for long PSFs, where the regions'
    fixed extensions fail. Measured (``scripts/deblur_quality.py``, three
    768 x 1024 hand-shake scenes, exact projective blur, k = 51-71, 8-bit noise, input
    16.1-18.0 dB): 30.5-33.5 dB / SSIM 0.905-0.922 in about 15 s against 25.4-26.9 dB /
    0.81-0.85 per region; on short PSFs (``scripts/hyper_laplacian_quality.py``, k = 17) the
    two are within a few tenths of a dB and the regions take a third of the time.

    Per region assumes that neighbouring cells have similar PSFs (as camera shake gives:
    the field is smooth): between two cell centres the blur is a blend of their PSFs, which
    each region's solve takes for its own. For fields that change abruptly from cell to cell
    (e.g. a horizontal next to a vertical streak) use ``solver="operator"``.

    ``lam`` is set once per image (from the whole image's noise level), not per tile.

    Args:
        blurred: ``(B, C, H, W)``, ``(C, H, W)`` or ``(H, W)`` float tensor in ``[0, 1]``.
        field: :class:`~torchdeblur.field.PSFField`, kernels ``(gh, gw, k, k)`` or
            ``(B, gh, gw, k, k)``, ``image_size == (H, W)``.
        weight, num_iter, alpha, noise_sigma, beta_rate, inner_iterations: as
            :func:`hyper_laplacian`.
        callback: ``callback(step, x)``: the operator solver after every x-step, the regions
            (solved each on its own) once, with the blended result.
        border: ``"masked"`` (default); ``"regions"`` also takes the other borders of
            :data:`HL_BORDERS` for its tiles. The operator solver always models the photo's
            border as unknown (its domain reaches ``k // 2`` beyond the photo).
        solver: one of :data:`FIELD_SOLVERS`.
        beta_start, beta_max: the continuation schedule (:func:`beta_schedule`); ``None`` =
            the solver's own, :data:`SCHEDULES` (``"regions"``: 1 to 256, ``"operator"``: 8 to
            2048).
        margin: ``"regions"`` only: context around each window's support, pixels; ``None`` =
            ``2 (k // 2)``.
        window, overlap: the windows, as :func:`~torchdeblur.blur.partition_windows` (the
            defaults are those of :func:`~torchdeblur.blur.spatially_variant_blur`).
        cg_iterations: ``"operator"`` only: CG steps per x-step.
        saturation: clipped highlights: ``"auto"`` (what :func:`torchdeblur.restore` passes for
            photos read from files) finds the pixels at or above
            :data:`~torchdeblur.deconv.saturation.SATURATION_LEVEL` and a rim around them
            (:func:`~torchdeblur.deconv.saturation.saturation_mask`; Whyte et al. 2014): the
            regions drop them from the data term (refreshed with the blur of the estimate,
            :data:`MASK_REFRESHES`); the operator keeps them as lower bounds (in ``A^T T A``
            only where ``A x`` falls below them: dropped outright, the conjugate gradients
            left the unconstrained bright areas wrong, 24.6 against 31.0 dB on the demo scene
            of ``torchdeblur demo``, 30.9 this way); a level in ``(0, 1]``; ``"off"`` (default:
            a tensor's white pixels may be data, as in a rendered scene) or ``None``: every pixel
            is data.

    Returns:
        The restored image in the layout, dtype and device of ``blurred`` (not clipped).

    Raises:
        As :func:`hyper_laplacian` and :func:`deconvolve_regions`; InputValueError for an
        unknown ``solver``.

    References:
        D. Krishnan, R. Fergus, NIPS 2009; M. Hirsch et al., "Efficient filter flow for
        space-variant multiframe blind deconvolution", CVPR 2010 (the windows).

    Example:
        >>> field = PSFField.from_kernels(torch.ones(2, 3, 5, 5) / 25, (37, 53))
        >>> hyper_laplacian_field(torch.rand(1, 3, 37, 53), field).shape
        torch.Size([1, 3, 37, 53])
    """
    check_choice(solver, FIELD_SOLVERS, "solver")
    x, restore = as_image_batch(blurred, "blurred")
    kernels = field_kernels_for(field, x)  # (B or 1, gh, gw, k, k)
    trusted = saturation_mask(x.to(compute_dtype(x.dtype)), saturation)
    if solver == "auto":
        solver = "operator" if field.kernel_size >= LONG_PSF else "regions"
    default_start, default_max = SCHEDULES[solver]
    alpha, inner_iterations, _, betas = _check_options(
        alpha, inner_iterations, border, None, num_iter, default_start if beta_start is None else beta_start,
        default_max if beta_max is None else beta_max, beta_rate, "hyper_laplacian_field",
    )
    if solver == "operator" and border != "masked":
        raise InputValueError(
            f"`border` of hyper_laplacian_field's operator solver must be 'masked' (its domain reaches beyond the "
            f"photo, whose border is estimated), got {border!r}; use solver='regions' for other borders"
        )
    cg_iterations = check_int(cg_iterations, "cg_iterations", minimum=1)
    dtype = compute_dtype(x.dtype)
    y = x.to(dtype)
    b, c, h, w = y.shape
    lam_img = data_weight(weight, noise_sigma, y).reshape(-1)  # (1 or B,)
    # a field of centred deltas is no blur: the regions path returns the input tile by tile
    no_blur = bool(is_identity_psf(field.kernels.reshape(-1, 1, *field.kernels.shape[-2:])).all())
    if solver == "operator" and not no_blur:
        op = FieldOperator(kernels, (h, w), window=window, overlap=overlap, dtype=dtype, device=y.device)
        mean_psf = kernels.to(dtype=dtype, device=y.device).mean(dim=(1, 2))[:, None]  # (B or 1, 1, k, k)
        out = _solve_operator(
            y, op.as_blur_operator(), mean_psf, lam_img.reshape(-1, 1, 1, 1),
            alpha, betas, inner_iterations, cg_iterations, callback, trusted,
        )
        return restore(out.to(blurred.dtype))

    def solve(tiles: torch.Tensor, psfs: torch.Tensor, trusted_tiles=None) -> torch.Tensor:  # a chunk of cells, image-major
        kern = _prepare_psf(psfs, tiles.shape[0], c, dtype, tiles.device)
        lam_tiles = lam_img.expand(b).repeat_interleave(tiles.shape[0] // b).reshape(-1, 1, 1, 1)
        return _solve(tiles, kern, lam_tiles, alpha, betas, inner_iterations, border, None, None, trusted_tiles)

    out = deconvolve_regions(y, field, solve, margin=margin, window=window, overlap=overlap, trusted=trusted)
    if callback is not None:
        callback(len(betas) * inner_iterations - 1, out)
    return restore(out.to(blurred.dtype))
