"""Unsupervised Wiener-Hunt deconvolution: scikit-image's reference and a batched torch port.

Orieux, Giovannelli and Rodet (2010) make the Wiener-Hunt filter unsupervised: the noise
precision ``gn`` and the image (prior) precision ``gx`` are unknown too, and a Gibbs sampler
draws, in turn, the image given both (a Gaussian in Fourier space), ``gn`` given the image
(a Gamma law) and ``gx`` given the image (a Gamma law); the estimate is the mean of the image
samples after a burn-in. scikit-image's ``unsupervised_wiener`` implements it for one 2-D
image with circular boundaries; the seed used it on the whole image once per PSF.

- :func:`unsupervised_wiener_skimage` calls it per image and channel (NumPy, CPU), inside the
  same border handling as the torch filters: the reference path.
- :func:`unsupervised_wiener` is the same sampler in torch for a whole batch at once (every
  image and channel its own chain), on any device, with the noise and prior precisions bounded
  so that a noise-free (or flat) image stays finite.
"""

from __future__ import annotations

from typing import Callable, Dict, Optional, Tuple, Union

import numpy as np
import torch

from .._check import as_image_batch, check_int, check_positive
from .._image import compute_dtype
from ..errors import InputTypeError, InputValueError
from .._fft import irfft2
from ._fourier import batch_psf, psf_to_otf, regulariser_power
from .boundary import check_border, extension_shape, liu_jia_extension
from .wiener import keep_identity

__all__ = ["GIBBS_BORDERS", "unsupervised_wiener", "unsupervised_wiener_skimage", "gamma_sample"]

GIBBS_BORDERS = ("liu_jia", "circular")
"""The borders of :data:`~torchdeblur.deconv.boundary.BORDERS` that the unsupervised
(Gibbs-sampled) Wiener-Hunt methods support: a periodic model, extended or not."""
"""Borders of the unsupervised Wiener-Hunt paths: the Liu-Jia smooth periodic extension
(default) or the image taken as periodic (scikit-image's own assumption)."""


def _extend(y: torch.Tensor, psf: torch.Tensor, border: str) -> Tuple[torch.Tensor, Tuple[int, int]]:
    h, w = y.shape[-2:]
    if border == "circular":
        return y, (h, w)
    shape = extension_shape((h, w), tuple(psf.shape[-2:]))
    return liu_jia_extension(y, shape), shape


def estimated_weight(weight, method: str) -> None:
    """The unsupervised methods estimate their weight: refuse a given one, naming the alternative."""
    if weight is not None:
        raise InputValueError(
            f"`weight` of {method} must be None: the sampler estimates the noise and prior precisions (their ratio is "
            f"the weight); for a fixed weight use wiener, got {weight!r}"
        )


def unsupervised_wiener_skimage(
    image: torch.Tensor,
    psf: torch.Tensor,
    weight: None = None,
    *,
    num_iter: int = 200,
    border: str = "liu_jia",
    callback: Optional[Callable[[int, torch.Tensor], None]] = None,
    user_params: Optional[dict] = None,
    rng: Union[int, np.random.Generator, None] = 0,
) -> torch.Tensor:
    """scikit-image's ``unsupervised_wiener`` per image and channel, inside our border handling.

    Each ``(H, W)`` channel is extended (``border``), passed to
    ``skimage.restoration.unsupervised_wiener(y, psf, clip=False, user_params=..., rng=...)``
    in float64 on the CPU, and cropped. All channels draw from one NumPy generator in order
    (image 0 channel 0 first), so a seed reproduces the whole batch.

    Args:
        image: ``(B, C, H, W)``, ``(C, H, W)`` or ``(H, W)`` float tensor.
        psf: ``(kh, kw)`` or ``(B, kh, kw)``, zero displacement on ``(kh // 2, kw // 2)``
            (scikit-image's ``uft.ir2tf`` convention). A centred delta returns the image.
        weight: ``None``: estimated by the sampler (the method's point).
        num_iter: the sampler's ``max_num_iter`` (scikit-image's default, 200).
        border: one of :data:`GIBBS_BORDERS`.
        callback: ``callback(0, x)`` once, with the result.
        user_params: scikit-image's other sampler settings (``threshold``, ``burnin``,
            ``min_num_iter``).
        rng: seed or NumPy ``Generator``.

    Returns:
        The posterior mean in the layout, dtype and device of ``image``.

    Note:
        scikit-image does not bound the noise precision: on a noise-free circular image it
        grows every iteration until it overflows and the result is NaN. With the Liu-Jia
        border the band's mismatch keeps it finite; :func:`unsupervised_wiener` bounds it.
    """
    from skimage.restoration import unsupervised_wiener as sk_unsupervised_wiener

    estimated_weight(weight, "unsupervised_wiener_skimage")
    check_border(border, GIBBS_BORDERS, "unsupervised_wiener_skimage")
    params = {"max_num_iter": check_int(num_iter, "num_iter", minimum=1), **(user_params or {})}
    x, restore = as_image_batch(image, "image")
    y = x.detach().to(device="cpu", dtype=torch.float64)
    kern = batch_psf(psf, y.shape[0], torch.float64, "cpu")
    ext, _ = _extend(y, kern, border)
    h, w = y.shape[-2:]
    generator = np.random.default_rng(rng)
    out = torch.empty_like(y)
    for i in range(y.shape[0]):
        k = kern[min(i, kern.shape[0] - 1), 0].numpy()
        for c in range(y.shape[1]):
            est, _ = sk_unsupervised_wiener(ext[i, c].numpy(), k, clip=False, user_params=params, rng=generator)
            out[i, c] = torch.from_numpy(est[:h, :w])
    out = keep_identity(out, y, kern)
    if callback is not None:
        callback(0, out)
    return restore(out.to(device=x.device, dtype=x.dtype))


def gamma_sample(shape: torch.Tensor, generator: Optional[torch.Generator] = None) -> torch.Tensor:
    """Gamma(``shape``, scale 1) samples, one per entry, drawn from ``generator``.

    Marsaglia and Tsang's squeeze method (acceptance above 95 % for ``shape >= 1``, so a few
    vectorised rounds), with ``Gamma(a) = Gamma(a + 1) U^(1 / a)`` for ``a < 1``; ``a = 0``
    gives 0. :class:`torch.distributions.Gamma` cannot take an explicit generator.

    Args:
        shape: non-negative float tensor of shape parameters.
        generator: :class:`torch.Generator`; ``None`` uses the global one.

    Returns:
        Tensor like ``shape``.

    References:
        G. Marsaglia, W. W. Tsang, "A simple method for generating gamma variables", ACM
        Trans. Math. Softw. 26(3), 2000.

    Example:
        >>> g = torch.Generator().manual_seed(0)
        >>> s = gamma_sample(torch.full((20000,), 3.0, dtype=torch.float64), g)
        >>> bool(abs(float(s.mean()) - 3.0) < 0.05)
        True
    """
    a = shape
    small = a < 1
    a1 = torch.where(small, a + 1, a)
    d = a1 - 1.0 / 3.0
    c = 1.0 / torch.sqrt(9.0 * d)
    out = d.clone()  # the mode, should 64 rounds not suffice (probability < 1e-80)
    done = torch.zeros_like(a, dtype=torch.bool)
    for _ in range(64):
        z = torch.randn(a.shape, generator=generator, dtype=a.dtype, device=a.device)
        u = torch.rand(a.shape, generator=generator, dtype=a.dtype, device=a.device)
        v = (1 + c * z) ** 3
        ok = (v > 0) & (torch.log(u) < 0.5 * z * z + d - d * v + d * torch.log(v.clamp_min(torch.finfo(a.dtype).tiny)))
        out = torch.where(~done & ok, d * v, out)
        done = done | ok
        if bool(done.all()):
            break
    if bool(small.any()):
        u = torch.rand(a.shape, generator=generator, dtype=a.dtype, device=a.device)
        boost = torch.where(a > 0, u ** (1.0 / a.clamp_min(torch.finfo(a.dtype).tiny)), torch.zeros_like(u))
        out = torch.where(small, out * boost, out)
    return out


def _quad_norm(spec: torch.Tensor, width: int) -> torch.Tensor:
    """``sum |x|^2`` of real images from their unitary ``rfft2`` half-spectra ``(..., N0, N1 // 2 + 1)`` (Parseval)."""
    energy = spec.real**2 + spec.imag**2
    total = 2 * energy.sum(dim=(-2, -1)) - energy[..., 0].sum(-1)
    if width % 2 == 0:
        total = total - energy[..., -1].sum(-1)
    return total


def unsupervised_wiener(
    image: torch.Tensor,
    psf: torch.Tensor,
    weight: None = None,
    *,
    num_iter: int = 200,
    border: str = "liu_jia",
    callback: Optional[Callable[[int, torch.Tensor], None]] = None,
    reg: Union[str, torch.Tensor] = "laplacian",
    threshold: float = 1e-4,
    burnin: int = 15,
    min_num_iter: int = 30,
    max_precision: Optional[float] = None,
    generator: Optional[Union[torch.Generator, int]] = None,
    return_chains: bool = False,
) -> Union[torch.Tensor, Tuple[torch.Tensor, Dict[str, torch.Tensor]]]:
    """Unsupervised Wiener-Hunt deconvolution (Gibbs sampler), batched in torch.

    The sampler of scikit-image's ``unsupervised_wiener`` (Orieux et al. 2010), step for step,
    with every image and channel of the batch its own chain: per iteration one image sample
    ``x ~ N(gn conj(H) Y / P, 1 / P)`` in Fourier space (``P = gn |H|^2 + gx |D|^2``, unitary
    FFT), then ``gn ~ Gamma(N / 2, 2 / ||Y - H x||^2)`` and ``gx ~ Gamma((N - 1) / 2, 2 /
    ||D x||^2)``. The estimate is the mean of the samples after ``burnin``; a chain stops (and
    its mean is frozen) after ``min_num_iter`` once the relative change of its mean falls below
    ``threshold``, or at ``num_iter`` (scikit-image's ``max_num_iter``).

    Differences from scikit-image, each on purpose: the random numbers come from torch (the
    samples differ; the posterior mean agrees within the Monte-Carlo error, see the parity
    test); ``||.||^2`` is the exact Parseval sum of the half spectrum (scikit-image doubles the
    Nyquist column of even widths and, when the half spectrum happens to be square, does not
    double at all); and ``gn`` and ``gx`` are bounded by ``max_precision``.

    Args:
        image: ``(B, C, H, W)``, ``(C, H, W)`` or ``(H, W)`` float tensor.
        psf: ``(kh, kw)`` or ``(B, kh, kw)``, zero displacement on ``(kh // 2, kw // 2)``.
            A centred delta returns the image.
        weight: ``None``: estimated by the sampler (the method's point).
        num_iter: most sampler iterations (scikit-image's ``max_num_iter``, 200).
        border: one of :data:`GIBBS_BORDERS`.
        callback: ``callback(iteration, x)`` after every iteration past the burn-in, with the
            current posterior mean ``(B, C, H, W)``.
        reg: regulariser, as :func:`~torchdeblur.deconv.wiener.wiener` (Laplacian = scikit-image).
        threshold, burnin, min_num_iter: the sampler's settings (scikit-image's defaults).
        max_precision: upper bound of ``gn`` and ``gx``. Without noise ``||Y - H x||^2``
            shrinks with every sample and ``gn`` grows without bound until it overflows
            (likewise ``gx`` on a flat image). ``None`` = ``1 / eps^2`` of the dtype: a noise
            standard deviation of one rounding unit of an image in ``[0, 1]``, below which
            the data carry no information (``7.0e13`` for float32, ``2.0e31`` for float64). The
            result stays finite.
        generator: :class:`torch.Generator` or int seed (on the image's device); ``None``
            uses the global generator.
        return_chains: also return ``{"noise": (T, B, C), "prior": (T, B, C)}``, the
            precision samples of every chain (``T`` iterations run, with the initial 1 first).

    Returns:
        The posterior mean in the layout, dtype and device of ``image`` (float16/bfloat16 are
        computed in float32), and the chains if ``return_chains``.

    Raises:
        InputTypeError, ShapeError, InputValueError: bad image, PSF or settings.

    References:
        F. Orieux, J.-F. Giovannelli, T. Rodet, "Bayesian estimation of regularization and
        point spread function parameters for Wiener-Hunt deconvolution", J. Opt. Soc. Am. A
        27(7), 1593-1607, 2010.

    Example:
        >>> psf = torch.ones(5, 5, dtype=torch.float64) / 25
        >>> y = torch.rand(2, 3, 37, 53, dtype=torch.float64)
        >>> out, chains = unsupervised_wiener(y, psf, generator=0, return_chains=True)
        >>> out.shape, chains["noise"].shape[1:]
        (torch.Size([2, 3, 37, 53]), torch.Size([2, 3]))
    """
    estimated_weight(weight, "unsupervised_wiener")
    check_border(border, GIBBS_BORDERS, "unsupervised_wiener")
    threshold = check_positive(threshold, "threshold")
    burnin = check_int(burnin, "burnin", minimum=0)
    min_num_iter = check_int(min_num_iter, "min_num_iter", minimum=0)
    max_num_iter = check_int(num_iter, "num_iter", minimum=burnin + 2)
    x, restore = as_image_batch(image, "image")
    dtype = compute_dtype(x.dtype)
    y = x.to(dtype)
    if isinstance(generator, int) and not isinstance(generator, bool):
        generator = torch.Generator(device=y.device).manual_seed(generator)
    elif generator is not None and not isinstance(generator, torch.Generator):
        raise InputTypeError(f"`generator` must be a torch.Generator or an int seed, got {type(generator).__name__}")
    bound = (1.0 / torch.finfo(dtype).eps ** 2) if max_precision is None else check_positive(max_precision, "max_precision")
    kern = batch_psf(psf, y.shape[0], dtype, y.device)
    h, w = y.shape[-2:]
    ext, shape = _extend(y, kern, border)
    n = shape[0] * shape[1]

    tf = psf_to_otf(kern, shape)  # (B|1, 1, N0, N1 // 2 + 1)
    atf2 = tf.real**2 + tf.imag**2
    areg2 = regulariser_power(reg, shape, dtype, y.device)
    data = torch.fft.rfft2(ext, norm="ortho")
    chains_shape = y.shape[:2]
    gn = torch.ones(chains_shape, dtype=dtype, device=y.device)
    gx = torch.ones_like(gn)
    shape_n = torch.full_like(gn, n / 2)
    shape_x = torch.full_like(gn, (n - 1) / 2)
    total = torch.zeros_like(data)
    active = torch.ones(chains_shape, dtype=torch.bool, device=y.device)
    count = torch.zeros(chains_shape, dtype=dtype, device=y.device)  # samples in each chain's mean
    history_n, history_x = [gn.clone()], [gx.clone()]
    for iteration in range(max_num_iter):
        gn4, gx4 = gn[..., None, None], gx[..., None, None]
        precision = gn4 * atf2 + gx4 * areg2
        noise = torch.complex(
            torch.randn(data.shape, generator=generator, dtype=dtype, device=y.device),
            torch.randn(data.shape, generator=generator, dtype=dtype, device=y.device),
        )
        sample = gn4 * tf.conj() / precision * data + torch.sqrt(0.5 / precision) * noise
        gn_new = gamma_sample(shape_n, generator) * 2 / _quad_norm(data - sample * tf, shape[1])
        gx_new = gamma_sample(shape_x, generator) * 2 / _quad_norm(sample * torch.sqrt(areg2), shape[1])
        gn = torch.where(active, gn_new.clamp(max=bound), gn)
        gx = torch.where(active, gx_new.clamp(max=bound), gx)
        history_n.append(gn.clone())
        history_x.append(gx.clone())
        if iteration > burnin:
            previous = total / count.clamp_min(1)[..., None, None]
            total = torch.where(active[..., None, None], total + sample, total)
            count = count + active.to(dtype)
            if iteration > burnin + 1:
                current = total / count[..., None, None]
                delta = (current - previous).abs().sum(dim=(-2, -1)) / total.abs().sum(dim=(-2, -1)).clamp_min(
                    torch.finfo(dtype).tiny) / count
                if iteration > min_num_iter:
                    active = active & ~(delta < threshold)
            if callback is not None:
                callback(iteration, irfft2(total / count.clamp_min(1)[..., None, None], s=shape, norm="ortho")[..., :h, :w])
        if not bool(active.any()):
            break
    mean = total / count.clamp_min(1)[..., None, None]
    out = irfft2(mean, s=shape, norm="ortho")[..., :h, :w]
    out = keep_identity(out, y, kern)
    out = restore(out.to(x.dtype))
    if return_chains:
        return out, {"noise": torch.stack(history_n), "prior": torch.stack(history_x)}
    return out
