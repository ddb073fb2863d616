"""Wiener-Hunt deconvolution in torch: one PSF per image, batched, with border handling.

The Wiener-Hunt filter restores ``x`` from ``y = k * x + n`` as the minimiser of
``||k * x - y||^2 + weight ||d * x||^2`` with ``d`` a fixed regulariser (the Laplacian by
default, as scikit-image): ``x = F^-1[conj(K) Y / (|K|^2 + weight |D|^2)]`` when the blur is
circular. A photo's blur is not circular, and the border decides how good the result is; see
:func:`wiener` for the measured choice.
"""

from __future__ import annotations

from typing import Callable, Optional, Union

import torch

from .._check import as_image_batch, check_int, check_positive, recorded
from .._image import compute_dtype
from .._fft import fast_size, irfft2
from ._fourier import batch_psf, psf_to_otf, regulariser_power
from .boundary import PERIODIC_EXTENSIONS, UNPADDED, check_border, extension_shape, liu_jia_extension

__all__ = ["WIENER_BORDERS", "DEFAULT_WEIGHT", "wiener", "conjugate_gradient", "is_identity_psf"]

WIENER_BORDERS = ("masked",) + tuple(PERIODIC_EXTENSIONS)
"""The borders of :data:`~torchdeblur.deconv.boundary.BORDERS` that :func:`wiener` supports:
``"masked"`` (default) and the periodic extensions of
:data:`torchdeblur.deconv.boundary.PERIODIC_EXTENSIONS`."""

DEFAULT_WEIGHT = 1e-3
"""Default ``weight`` (the balance of the regulariser) with the Laplacian: the best of a sweep on
8-bit images (noise ``rint(N(0, 1)) / 255``) blurred by motion PSFs of 31 to 61 px. The fixed
weight of the functions; :func:`~torchdeblur.deconv.deblur_field` (and :func:`torchdeblur.deblur`)
default to one that follows the image's measured noise instead
(:data:`~torchdeblur.deconv.weights.NOISE_WEIGHTS`, issue 32)."""

Callback = Callable[[int, torch.Tensor], None]
"""``callback(iteration, x)``: every deconvolver's progress hook, called after each iteration with
the current ``(B, C, H, W)`` estimate (once, with iteration 0, by the closed-form ones)."""


def is_identity_psf(psf: torch.Tensor) -> torch.Tensor:
    """``(B,)`` bool: which of ``(B, 1, kh, kw)`` PSFs hold all their mass on the centre pixel.

    Such a PSF is no blur; every deconvolver here returns its image unchanged for it.
    """
    kh, kw = psf.shape[-2:]
    centre = psf[..., kh // 2, kw // 2]
    rest = psf.abs().sum(dim=(-2, -1)) - centre.abs()
    return ((rest <= torch.finfo(psf.dtype).eps * centre.abs()) & (centre != 0)).reshape(-1)


def keep_identity(out: torch.Tensor, y: torch.Tensor, psf: torch.Tensor) -> torch.Tensor:
    """``out`` with the images whose PSF is the identity replaced by their input ``y``."""
    ident = is_identity_psf(psf)
    if not bool(ident.any()):
        return out
    ident = ident.expand(y.shape[0]) if ident.numel() == 1 else ident
    return torch.where(ident[:, None, None, None], y / psf.sum(dim=(-2, -1), keepdim=True), out)


def batched_dot(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """``<a, b>`` over the last two dimensions, one per image and channel (kept as ``(..., 1, 1)``)."""
    return (a * b).sum(dim=(-2, -1), keepdim=True)


def conjugate_gradient(
    normal: Callable[[torch.Tensor], torch.Tensor],
    rhs: torch.Tensor,
    x: torch.Tensor,
    num_iter: int,
    precondition: Optional[Callable[[torch.Tensor], torch.Tensor]] = None,
    callback: Optional[Callable[[int, torch.Tensor], None]] = None,
) -> torch.Tensor:
    """``num_iter`` conjugate-gradient steps on ``normal(x) = rhs``, every image and channel its own system.

    Args:
        normal: a symmetric positive semi-definite linear map on ``(..., H, W)`` tensors.
        rhs: ``(..., H, W)``.
        x: ``(..., H, W)`` starting point.
        num_iter: steps; a system that is already solved (zero residual) stays put.
        precondition: optional symmetric positive definite map ``M^-1`` (preconditioned CG).
        callback: ``callback(step, x)`` after every step.

    Returns:
        ``(..., H, W)``.

    Example:
        >>> d = torch.tensor([1.0, 2.0, 4.0], dtype=torch.float64).view(1, 3)
        >>> x = conjugate_gradient(lambda z: d * z, torch.ones(1, 3, dtype=torch.float64), torch.zeros(1, 3, dtype=torch.float64), 3)
        >>> bool(torch.allclose(x, 1 / d))
        True
    """
    tiny = torch.finfo(rhs.dtype).tiny
    r = rhs - normal(x)
    z = r if precondition is None else precondition(r)
    p = z
    rz = batched_dot(r, z)
    for step in range(num_iter):
        q = normal(p)
        pq = batched_dot(p, q)
        alpha = torch.where(pq > tiny, rz / pq.clamp_min(tiny), torch.zeros_like(pq))
        x = x + alpha * p
        if callback is not None:
            callback(step, x)
        if step + 1 == num_iter:
            break
        r = r - alpha * q
        z = r if precondition is None else precondition(r)
        rz_new = batched_dot(r, z)
        p = z + (rz_new / rz.clamp_min(tiny)) * p
        rz = rz_new
    return x


def _masked(y: torch.Tensor, psf: torch.Tensor, balance: float, reg, num_iter: int, callback,
            trusted: Optional[torch.Tensor] = None) -> torch.Tensor:
    """Conjugate gradients on ``min ||M (k * x) - y||^2 + balance ||d * x||^2`` over an extended ``x``
    (``M`` keeps the photo's pixels, weighted by ``trusted`` ``(N or 1, 1, H, W)`` where given)."""
    h, w = y.shape[-2:]
    kh, kw = psf.shape[-2:]
    shape = (fast_size(h + kh - 1), fast_size(w + kw - 1))
    otf = psf_to_otf(psf, shape)
    power = balance * regulariser_power(reg, shape, y.dtype, y.device)

    def normal(z: torch.Tensor) -> torch.Tensor:
        spec = torch.fft.rfft2(z)
        blurred = irfft2(otf * spec, s=shape)
        inside = blurred[..., :h, :w] if trusted is None else blurred[..., :h, :w] * trusted
        blurred = torch.nn.functional.pad(inside, (0, shape[1] - w, 0, shape[0] - h))  # M^T M
        return irfft2(otf.conj() * torch.fft.rfft2(blurred) + power * spec, s=shape)

    data = torch.nn.functional.pad(y if trusted is None else y * trusted, (0, shape[1] - w, 0, shape[0] - h))
    rhs = irfft2(otf.conj() * torch.fft.rfft2(data), s=shape)
    x = liu_jia_extension(y, shape)  # start from the blurred image, smoothly extended
    step = None if callback is None else (lambda i, z: callback(i, z[..., :h, :w]))
    return conjugate_gradient(normal, rhs, x, num_iter, callback=step)[..., :h, :w]


def wiener_filter(otf: torch.Tensor, power: torch.Tensor) -> torch.Tensor:
    """``conj(K) / (|K|^2 + power)``, one PSF's transfer function for every channel, taken on the
    real view (3x faster than a complex division)."""
    den = (otf.real.square() + otf.imag.square()).add_(power)
    return torch.view_as_complex(torch.view_as_real(otf) / den[..., None]).conj()


def _direct(y: torch.Tensor, psf: torch.Tensor, balance: float, reg, border: str) -> torch.Tensor:
    """The Wiener filter on the torus of a periodic extension of ``y``, cropped."""
    h, w = y.shape[-2:]
    kh, kw = psf.shape[-2:]
    shape = (h, w) if border in UNPADDED else extension_shape((h, w), (kh, kw))
    ext = PERIODIC_EXTENSIONS[border](y, shape, psf)
    otf = psf_to_otf(psf, shape)
    power = balance * regulariser_power(reg, shape, y.dtype, y.device)
    filt = wiener_filter(otf, power)
    spec = torch.fft.rfft2(ext)
    spec = spec * filt if recorded(spec, filt) else spec.mul_(filt)
    return irfft2(spec, s=shape, overwrite=True)[..., :h, :w]


def wiener(
    image: torch.Tensor,
    psf: torch.Tensor,
    weight: float = DEFAULT_WEIGHT,
    *,
    num_iter: int = 30,
    border: str = "masked",
    callback: Optional[Callback] = None,
    reg: Union[str, torch.Tensor] = "laplacian",
) -> torch.Tensor:
    """Wiener-Hunt deconvolution of images blurred by one PSF each.

    Minimises ``||k * x - y||^2 + weight ||d * x||^2`` (``d`` the regulariser; the Laplacian
    gives scikit-image's ``wiener``). How the image's border is treated decides the quality on
    real (non-periodic) blur:

    - ``"masked"`` (default): the blur model of a photo, ``y = M (k * x)`` with ``x`` unknown
      on a domain ``k - 1`` pixels larger and ``M`` keeping the observed pixels; solved by
      conjugate gradients on the normal equations, ``num_iter`` iterations (each two FFT
      pairs), starting from the Liu-Jia extension of ``y``.
    - ``"liu_jia"``: one filter on a smooth periodic extension (Liu and Jia 2008), one FFT pair.
    - ``"edgetaper"``: MATLAB's ``edgetaper`` then the circular filter.
    - ``"reflect"``: mirrored padding, then the circular filter.
    - ``"circular"``: the image taken as periodic (exactly scikit-image's ``wiener`` with
      ``clip=False``).

    Measured (``scripts/deblur_quality.py --borders``): grey astronaut 512 x 640 blurred by full
    convolution of a larger image (then cropped) with asymmetric motion PSFs of size ``k``,
    8-bit noise, ``weight = 1e-3``; PSNR in dB over the interior (``k`` px from the border);
    time for one 512 x 640 image on 2 CPU threads:

    ====  ========  =======  =========  =======  ======  ==============
    k     circular  reflect  edgetaper  liu_jia  masked  circular ideal
    ====  ========  =======  =========  =======  ======  ==============
    31    31.10     32.69    34.04      34.40    34.37   34.52
    45    16.84     18.79    25.01      27.85    31.27   32.05
    61    13.30     10.01    17.88      26.24    30.68   32.95
    time  0.2 s     0.2 s    0.1-0.5 s  0.2-0.9  4.5 s
    ====  ========  =======  =========  =======  ======  ==============

    "circular ideal": the same crop blurred circularly, the circular filter's best case. A fixed
    extension leaves a residual in the band that the inverse filter amplifies across the whole
    image; with short PSFs Liu-Jia's extension is as good as the ideal, with long motion PSFs
    that residual dominates and only the masked model stays within 1-2 dB of the ideal. So
    ``masked`` is the default and ``liu_jia`` the fast choice (the per-region filter of
    :func:`~torchdeblur.deconv.spatial.wiener_field` uses it).

    Args:
        image: ``(B, C, H, W)``, ``(C, H, W)`` or ``(H, W)`` float tensor (blurred).
        psf: ``(kh, kw)`` for every image, or ``(B, kh, kw)`` one per image; true convolution
            kernel, zero displacement on ``(kh // 2, kw // 2)``. A PSF with all its mass on the
            centre pixel is no blur and returns its image unchanged.
        weight: ``> 0``, weight of the regulariser (the balance, a noise-to-signal ratio).
        num_iter: conjugate-gradient iterations of ``border="masked"`` (ignored otherwise).
        border: one of :data:`WIENER_BORDERS`.
        callback: :data:`Callback`, after every conjugate-gradient step (``"masked"``) or once.
        reg: ``"laplacian"``, ``"gradient"``, ``"identity"`` (:data:`~torchdeblur.deconv._fourier.REGULARISERS`)
            or an impulse response tensor ``(rh, rw)``.

    Returns:
        The restored image in the layout, dtype and device of ``image`` (float16/bfloat16 are
        computed in float32). Not clipped: values may leave ``[0, 1]``.

    Raises:
        InputTypeError: ``image`` or ``psf`` not floating point.
        ShapeError: ``psf`` not ``(kh, kw)`` / ``(B, kh, kw)``.
        InputValueError: NaN/Inf input, negative or all-zero PSF, ``weight <= 0``, unknown ``border``/``reg``.

    Convention:
        True convolution, ``b(x) = sum_d K[c + d] x(x - d)``, ``c = (kh // 2, kw // 2)``; the
        same PSF centring as scikit-image's ``uft.ir2tf`` for odd and even sizes.

    References:
        B. R. Hunt, "A matrix theory proof of the discrete convolution theorem", IEEE Trans.
        Audio Electroacoust. 19(4), 1971. F. Orieux, J.-F. Giovannelli, T. Rodet, J. Opt. Soc.
        Am. A 27(7), 2010 (the Wiener-Hunt form of scikit-image). R. Liu, J. Jia, "Reducing
        boundary artifacts in image deconvolution", ICIP 2008. S. J. Reeves, "Fast image
        restoration without boundary artifacts", IEEE Trans. Image Process. 14(10), 2005, and
        A. Matakos, S. Ramani, J. A. Fessler, IEEE Trans. Image Process. 22(5), 2013 (the
        masked, unknown-boundary model).

    Example:
        >>> psf = torch.zeros(5, 5, dtype=torch.float64); psf[2, 1:4] = 1 / 3
        >>> x = torch.rand(2, 3, 37, 53, dtype=torch.float64)
        >>> y = torch.fft.irfft2(torch.fft.rfft2(x) * torch.fft.rfft2(torch.roll(
        ...     torch.nn.functional.pad(psf, (0, 48, 0, 32)), (-2, -2), (0, 1))), s=(37, 53))
        >>> out = wiener(y, psf, 1e-6, reg="identity", border="circular")
        >>> bool(torch.allclose(out, x, atol=1e-3))
        True
    """
    check_border(border, WIENER_BORDERS, "wiener")
    weight = check_positive(weight, "weight")
    num_iter = check_int(num_iter, "num_iter", minimum=0)
    x, restore = as_image_batch(image, "image")
    dtype = compute_dtype(x.dtype)
    y = x.to(dtype)
    kern = batch_psf(psf, y.shape[0], dtype, y.device)
    if border == "masked":
        out = _masked(y, kern, weight, reg, num_iter, callback)
    else:
        out = _direct(y, kern, weight, reg, border)
        if callback is not None:
            callback(0, out)
    out = keep_identity(out, y, kern)
    return restore(out.to(x.dtype))


def masked_wiener(y: torch.Tensor, psf: torch.Tensor, weight: float, trusted: torch.Tensor, *, reg="laplacian",
                  num_iter: int = 30) -> torch.Tensor:
    """The unknown-boundary Wiener-Hunt solve of :func:`wiener` (``border="masked"``) with
    observation weights: ``min ||T M (k * x) - T y||^2 + weight ||d * x||^2``, ``T`` =
    ``trusted`` ``(N or 1, 1, H, W)`` (1 = data, 0 = discarded, e.g. clipped pixels of
    :func:`~torchdeblur.deconv.saturation.saturation_mask`).

    Args:
        y: ``(N, C, H, W)`` float32/float64; psf: ``(N, k, k)``; weight, reg, num_iter: as
            :func:`wiener`.

    Returns:
        ``(N, C, H, W)``, not clipped; a centred-delta PSF returns ``y``.
    """
    kern = batch_psf(psf, y.shape[0], y.dtype, y.device)
    return keep_identity(_masked(y, kern, weight, reg, num_iter, None, trusted=trusted), y, kern)
