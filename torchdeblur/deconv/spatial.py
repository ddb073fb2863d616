"""Spatially-variant deconvolution over a :class:`~torchdeblur.field.PSFField`.

Two ways, both on the partition-of-unity windows of the forward model
(:func:`torchdeblur.blur.partition_windows`, the windows of
:func:`~torchdeblur.blur.spatially_variant_blur`):

- **per region** (``wiener``, ``unsupervised_wiener``, ``hyper_laplacian`` for short PSFs):
  each cell's window support, grown by a margin of real image around it, is deconvolved with
  the cell's PSF; the results are weighted by the windows and added
  (:func:`~torchdeblur.deconv.hyper_laplacian.deconvolve_regions`). Because the windows sum to
  one and overlap smoothly there are no seams, and every region is one small FFT problem.
- **with the forward operator** (``richardson_lucy``, ``total_variation``, ``hyper_laplacian``
  for long PSFs): iterative solvers with the spatially-variant blur
  ``A x = sum_ij K_ij * (w_ij . x)`` and its exact adjoint (:class:`FieldOperator`). The
  estimate is one image, so there are no seams by construction, and its domain reaches
  ``k // 2`` pixels beyond the photo (the light the blur brought in from outside), so there is
  no border artefact either.

Measured on three hand-shake scenes of ``scripts/deblur_quality.py`` (768 x 1024 RGB, exact
projective blur, 3 x 4 true PSFs of 51-71 px, 8-bit noise, input 16.1-18.0 dB), interior PSNR
/ SSIM: ``total_variation`` 30.6-33.8 dB / 0.906-0.925 (about 20 s), ``hyper_laplacian``
(the operator at these sizes) 30.5-33.5 / 0.905-0.922 (about 15 s), masked per-region
``wiener`` 28.0-31.0 / 0.80-0.84, ``richardson_lucy`` (30 it.) 25.9-28.9 / 0.80-0.85, the
naive windowed Richardson-Lucy 25.8-28.0 / 0.80-0.84, and the seed's way (whole image per
PSF, periodic, hard stitch) 12.7-15.2 / 0.23-0.37, worse than its input.

:func:`deblur_field` picks a method from :data:`METHODS` (a registry, name -> function) and is
what :func:`torchdeblur.deblur` calls.
"""

from __future__ import annotations

import inspect
import math
from typing import Callable, Dict, Optional, Union

import numpy as np
import torch

from .._check import as_image_batch, check_choice, choose
from .._image import compute_dtype, finite_or_raise
from ..forward.engine import FieldOperator
from ..errors import InputTypeError
from ..psf.field import PSFField, field_kernels_for
from .boundary import check_border
from .hyper_laplacian import hyper_laplacian, hyper_laplacian_field
from .reference import GIBBS_BORDERS, estimated_weight, unsupervised_wiener, unsupervised_wiener_skimage
from .saturation import saturation_mask
from .richardson_lucy import check_rl_options, non_negative, richardson_lucy, richardson_lucy_iterations
from .total_variation import DEFAULT_WEIGHT, TV_SMOOTHING, check_tv_options, total_variation, total_variation_iterations
from .wiener import Callback, is_identity_psf, wiener
from .wiener_regions import (BLOCK_BORDERS, BLOCK_CONTEXT, BLOCKS_CONTAINED, _regions, context_margin, filter_containment,
                             probe_containment, wiener_field, wiener_tiling)


OPERATOR_BORDERS = ("masked",)
"""The border of the field-operator solvers: their domain reaches ``k // 2`` beyond the photo."""



__all__ = [
    "BLOCKS_CONTAINED",
    "BLOCK_BORDERS",
    "BLOCK_CONTEXT",
    "context_margin",
    "FieldOperator",
    "METHODS",
    "SPATIAL",
    "deblur_field",
    "filter_containment",
    "probe_containment",
    "richardson_lucy_field",
    "total_variation_field",
    "unsupervised_wiener_field",
    "unsupervised_wiener_skimage_field",
    "wiener_field",
    "wiener_tiling",
    "seed_stitch",
]



def richardson_lucy_field(
    blurred: torch.Tensor,
    field: PSFField,
    weight: float = 0.0,
    *,
    num_iter: int = 30,
    border: str = "masked",
    callback: Optional[Callback] = None,
    accelerate: bool = False,
    tol: Optional[float] = None,
    init: Optional[Union[float, torch.Tensor]] = None,
    window: str = "hat",
    overlap: float = 1.0,
    saturation: Union[str, float, None] = "off",
) -> torch.Tensor:
    """Richardson-Lucy with the spatially-variant forward operator and its adjoint.

    ``x <- x . A^T(y / A x) / A^T 1`` with ``A`` the efficient-filter-flow blur of the field
    (:class:`FieldOperator`: the windows and kernels of
    :func:`~torchdeblur.blur.spatially_variant_blur`) on a domain ``k // 2`` pixels wider than
    the photo on every side. One image is estimated, so there are no seams; the border is the
    masked (unknown-outside) model, so there is no dark frame.

    Args:
        blurred: ``(B, C, H, W)``, ``(C, H, W)`` or ``(H, W)`` float tensor, non-negative.
        field: :class:`~torchdeblur.field.PSFField` with ``image_size == (H, W)``, kernels
            ``(gh, gw, k, k)`` or ``(B, gh, gw, k, k)``.
        weight, num_iter, callback, accelerate, tol, init: as
            :func:`~torchdeblur.deconv.richardson_lucy.richardson_lucy`.
        border: ``"masked"``, the only model of the field operator (its domain reaches beyond
            the photo).
        window, overlap: the windows of the forward model (:func:`~torchdeblur.blur.partition_windows`);
            ``overlap`` below 1 is cheaper (tiles ``(1 + overlap)`` cells wide) and less
            faithful to a smoothly varying field.
        saturation: clipped highlights: ``"auto"`` (what :func:`torchdeblur.restore` passes for
            photos read from files) discards the pixels at or above
            :data:`~torchdeblur.deconv.saturation.SATURATION_LEVEL` and a rim of
            :data:`~torchdeblur.deconv.saturation.SATURATION_DILATION` pixels around them from the data term
            (:func:`~torchdeblur.deconv.saturation.saturation_mask`; Whyte et al. 2014); a
            level in ``(0, 1]``; ``"off"`` (default: a tensor's white pixels may be data, as in a
            rendered scene) or ``None``: every pixel is data.

    Returns:
        The restored image in the layout, dtype and device of ``blurred``; non-negative.

    Raises:
        InputTypeError, ShapeError: bad image or field; InputValueError: bad options.

    References:
        M. Hirsch, S. Sra, B. Schoelkopf, S. Harmeling, "Efficient filter flow for space-variant
        multiframe blind deconvolution", CVPR 2010. M. Bertero, P. Boccacci, Astron.
        Astrophys. 437, 2005 (the normalised update on an extended domain).

    Example:
        >>> field = PSFField.from_kernels(torch.ones(2, 3, 5, 5) / 25, (37, 53))
        >>> richardson_lucy_field(torch.rand(1, 3, 37, 53), field, num_iter=5).shape
        torch.Size([1, 3, 37, 53])
    """
    num_iter, weight, tol = check_rl_options(num_iter, weight, tol)
    check_border(border, OPERATOR_BORDERS, "richardson_lucy_field")
    x, restore = as_image_batch(blurred, "blurred")
    kernels = field_kernels_for(field, x)
    if _identity_field(kernels):
        return restore(x)
    dtype = compute_dtype(x.dtype)
    y = non_negative(x.to(dtype), "blurred")
    op = FieldOperator(kernels, (y.shape[-2], y.shape[-1]), window=window, overlap=overlap, dtype=dtype, device=y.device)
    trusted = saturation_mask(y, saturation)
    out = richardson_lucy_iterations(
        y, op.as_blur_operator(), num_iter, init=init, weight=weight, accelerate=accelerate, tol=tol, callback=callback,
        trusted=trusted,
    )
    return restore(out.to(x.dtype))



def _identity_field(kernels: torch.Tensor) -> bool:
    """Whether every kernel of a ``(B, gh, gw, k, k)`` field is a centred delta (no blur)."""
    return bool(is_identity_psf(kernels.reshape(-1, 1, *kernels.shape[-2:])).all())



def total_variation_field(
    blurred: torch.Tensor,
    field: PSFField,
    weight: float = DEFAULT_WEIGHT,
    *,
    num_iter: int = 8,
    border: str = "masked",
    callback: Optional[Callback] = None,
    epsilon: float = TV_SMOOTHING,
    inner_iterations: int = 10,
    init: Optional[torch.Tensor] = None,
    window: str = "hat",
    overlap: float = 1.0,
) -> torch.Tensor:
    """Total-variation deconvolution with the spatially-variant forward operator and its adjoint.

    :func:`~torchdeblur.deconv.total_variation.total_variation` with ``A`` the efficient-filter-flow
    blur of the field (:class:`FieldOperator`) on a domain ``k // 2`` pixels wider than the photo:
    ``argmin_x (1/2) ||A x - y||^2 + weight TV_epsilon(x)``, ``num_iter`` re-weightings of
    ``inner_iterations`` conjugate-gradient steps (each a forward and an adjoint blur). One image is
    estimated (no seams) and the border is unknown, not guessed (no ringing). The best method of
    ``scripts/deblur_quality.py`` (see the README table).

    Args:
        blurred: ``(B, C, H, W)``, ``(C, H, W)`` or ``(H, W)`` float tensor.
        field: :class:`~torchdeblur.field.PSFField`, ``image_size == (H, W)``, kernels
            ``(gh, gw, k, k)`` or ``(B, gh, gw, k, k)``.
        weight, num_iter, callback, epsilon, inner_iterations, init: as
            :func:`~torchdeblur.deconv.total_variation.total_variation`.
        border: ``"masked"``, the only model of the field operator.
        window, overlap: the forward model's windows (:func:`~torchdeblur.blur.partition_windows`).

    Returns:
        The restored image in the layout, dtype and device of ``blurred`` (not clipped). A field
        of centred deltas returns the image.

    Raises:
        InputTypeError, ShapeError, InputValueError: bad image, field or options.

    References:
        C. R. Vogel, M. E. Oman, SIAM J. Sci. Comput. 17(1), 1996; M. Hirsch et al., CVPR 2010.

    Example:
        >>> field = PSFField.from_kernels(torch.ones(2, 3, 5, 5) / 25, (37, 53))
        >>> total_variation_field(torch.rand(1, 3, 37, 53), field, num_iter=2).shape
        torch.Size([1, 3, 37, 53])
    """
    weight, epsilon, num_iter, inner_iterations = check_tv_options(weight, epsilon, num_iter, inner_iterations)
    check_border(border, OPERATOR_BORDERS, "total_variation_field")
    x, restore = as_image_batch(blurred, "blurred")
    kernels = field_kernels_for(field, x)
    if _identity_field(kernels):
        return restore(x)
    dtype = compute_dtype(x.dtype)
    y = x.to(dtype)
    op = FieldOperator(kernels, (y.shape[-2], y.shape[-1]), window=window, overlap=overlap, dtype=dtype, device=y.device)
    out = total_variation_iterations(y, op.as_blur_operator(), weight, epsilon, num_iter, inner_iterations, init, callback)
    return restore(out.to(x.dtype))



def unsupervised_wiener_field(
    blurred: torch.Tensor,
    field: PSFField,
    weight: None = None,
    *,
    num_iter: int = 200,
    border: str = "liu_jia",
    callback: Optional[Callback] = None,
    reg: Union[str, torch.Tensor] = "laplacian",
    threshold: float = 1e-4,
    burnin: int = 15,
    min_num_iter: int = 30,
    max_precision: Optional[float] = None,
    generator: Optional[Union[torch.Generator, int]] = None,
    margin: Optional[int] = None,
    window: str = "hat",
    overlap: float = 1.0,
) -> torch.Tensor:
    """Unsupervised Wiener-Hunt per region (the torch Gibbs sampler), blended with the windows.

    Every region of every image and channel is its own chain of
    :func:`~torchdeblur.deconv.reference.unsupervised_wiener`, all sampled at once; the
    posterior means are weighted by the forward model's windows and added.

    Args:
        blurred: ``(B, C, H, W)``, ``(C, H, W)`` or ``(H, W)`` float tensor.
        field: :class:`~torchdeblur.field.PSFField`, ``image_size == (H, W)``.
        weight, num_iter, border, reg, threshold, burnin, min_num_iter, max_precision, generator:
            as :func:`~torchdeblur.deconv.reference.unsupervised_wiener`.
        callback: ``callback(0, x)`` once, with the blended result.
        margin, window, overlap: as :func:`wiener_field`.

    Returns:
        The restored image in the layout, dtype and device of ``blurred`` (not clipped).

    Example:
        >>> field = PSFField.from_kernels(torch.ones(2, 3, 5, 5) / 25, (37, 53))
        >>> unsupervised_wiener_field(torch.rand(1, 3, 37, 53), field, generator=0).shape
        torch.Size([1, 3, 37, 53])
    """

    estimated_weight(weight, "unsupervised_wiener_field")
    check_border(border, GIBBS_BORDERS, "unsupervised_wiener_field")

    def solve(tiles: torch.Tensor, psfs: torch.Tensor) -> torch.Tensor:
        return unsupervised_wiener(tiles, psfs, num_iter=num_iter, reg=reg, border=border, threshold=threshold,
                                   burnin=burnin, min_num_iter=min_num_iter, max_precision=max_precision,
                                   generator=generator)

    return _regions(blurred, field, solve, margin, window, overlap, callback)



def unsupervised_wiener_skimage_field(
    blurred: torch.Tensor,
    field: PSFField,
    weight: None = None,
    *,
    num_iter: int = 200,
    border: str = "liu_jia",
    callback: Optional[Callback] = None,
    user_params: Optional[dict] = None,
    rng=0,
    margin: Optional[int] = None,
    window: str = "hat",
    overlap: float = 1.0,
) -> torch.Tensor:
    """scikit-image's unsupervised Wiener-Hunt per region, blended with the windows (NumPy, CPU).

    :func:`~torchdeblur.deconv.reference.unsupervised_wiener_skimage` on every region (one call
    per region and channel), weighted by the forward model's windows and added: the reference
    for :func:`unsupervised_wiener_field`.

    Args:
        blurred, field: as :func:`wiener_field`.
        weight, num_iter, border, user_params, rng: as
            :func:`~torchdeblur.deconv.reference.unsupervised_wiener_skimage`.
        callback: ``callback(0, x)`` once, with the blended result.
        margin, window, overlap: as :func:`wiener_field`.

    Returns:
        The restored image in the layout, dtype and device of ``blurred`` (not clipped).
    """
    estimated_weight(weight, "unsupervised_wiener_skimage_field")
    check_border(border, GIBBS_BORDERS, "unsupervised_wiener_skimage_field")
    generator = np.random.default_rng(rng)

    def solve(tiles: torch.Tensor, psfs: torch.Tensor) -> torch.Tensor:
        return unsupervised_wiener_skimage(tiles, psfs, num_iter=num_iter, border=border, user_params=user_params,
                                           rng=generator)

    return _regions(blurred, field, solve, margin, window, overlap, callback)



def seed_stitch(blurred: torch.Tensor, field: PSFField, deconvolve: Callable[[torch.Tensor, torch.Tensor], torch.Tensor]) -> torch.Tensor:
    """The seed's way: the whole image deconvolved once per PSF, hard-edged regions stitched.

    Cell ``(i, j)`` of the output is rows ``ceil(i H / gh) <= v < ceil((i + 1) H / gh)`` (and
    likewise columns) of ``deconvolve(blurred, psf_ij)``. Kept to measure what the windows fix:
    ``gh * gw`` whole-image solves and seams at the region edges.

    Args:
        blurred: ``(B, C, H, W)``, ``(C, H, W)`` or ``(H, W)`` float tensor.
        field: :class:`~torchdeblur.field.PSFField`.
        deconvolve: ``f(image (B, C, H, W), psf (B, k, k)) -> (B, C, H, W)``.

    Returns:
        The stitched image in the layout of ``blurred``.
    """
    x, restore = as_image_batch(blurred, "blurred")
    kernels = field_kernels_for(field, x)
    b, _, h, w = x.shape
    gh, gw = kernels.shape[1:3]
    out = torch.zeros_like(x)
    for i in range(gh):
        v0, v1 = math.ceil(i * h / gh), math.ceil((i + 1) * h / gh)
        for j in range(gw):
            u0, u1 = math.ceil(j * w / gw), math.ceil((j + 1) * w / gw)
            psf = kernels[:, i, j].to(x).expand(b, -1, -1)
            out[..., v0:v1, u0:u1] = deconvolve(x, psf)[..., v0:v1, u0:u1].to(x.dtype)
    return restore(out)



DEFAULT_METHOD = "hyper_laplacian"
"""The default method of :func:`deblur_field`, :func:`torchdeblur.deblur`, :class:`torchdeblur.Deblur`
and the default pipeline: the best measured quality per second (``scripts/results/``)."""



METHODS: Dict[str, Callable[..., torch.Tensor]] = {
    "wiener": wiener_field,
    "richardson_lucy": richardson_lucy_field,
    "total_variation": total_variation_field,
    "unsupervised_wiener": unsupervised_wiener_field,
    "unsupervised_wiener_skimage": unsupervised_wiener_skimage_field,
    "hyper_laplacian": hyper_laplacian_field,
}
"""Deconvolvers of :func:`deblur_field`: name -> ``f(blurred, field, **options)``."""



SINGLE_PSF: Dict[str, Callable[..., torch.Tensor]] = {
    "wiener": wiener,
    "richardson_lucy": richardson_lucy,
    "total_variation": total_variation,
    "unsupervised_wiener": unsupervised_wiener,
    "unsupervised_wiener_skimage": unsupervised_wiener_skimage,
    "hyper_laplacian": hyper_laplacian,
}
"""The same methods for one PSF per image, ``f(image, psf (B, k, k), **options)``: the
``spatial="seed"`` path."""



SPATIAL = ("windows", "seed")
"""How :func:`deblur_field` handles a field: ``"windows"`` (the methods of :data:`METHODS`) or
``"seed"`` (:func:`seed_stitch` over the single-PSF method)."""



def _check_options(fn: Callable, options: dict, method: str) -> None:
    params = inspect.signature(fn).parameters
    allowed = [n for n, p in params.items() if p.kind in (p.KEYWORD_ONLY, p.POSITIONAL_OR_KEYWORD)][2:]
    unknown = sorted(set(options) - set(allowed))
    if unknown:
        raise InputTypeError(f"method {method!r} has no option(s) {unknown}; its options are {allowed}")



def deblur_field(
    blurred: torch.Tensor,
    field: PSFField,
    method: str = DEFAULT_METHOD,
    *,
    spatial: str = "windows",
    **options,
) -> torch.Tensor:
    """Deconvolve an image blurred by a known spatially-variant PSF field.

    Args:
        blurred: ``(B, C, H, W)``, ``(C, H, W)`` or ``(H, W)`` float tensor, values in [0, 1].
        field: :class:`~torchdeblur.field.PSFField` with ``image_size == (H, W)``; kernels
            ``(gh, gw, k, k)`` or ``(B, gh, gw, k, k)``.
        method: a name of :data:`METHODS` (default :data:`DEFAULT_METHOD`, the pipeline's;
            ``"wiener"`` is the fastest).
        spatial: ``"windows"`` (default) or ``"seed"`` (:data:`SPATIAL`): with ``"seed"`` the
            method's single-PSF function (:data:`SINGLE_PSF`) runs on the whole image once per
            cell and the regions are stitched (:func:`seed_stitch`).
        **options: the method's own keyword arguments (e.g. ``num_iter=30``), checked
            against its signature: an unknown name raises, naming the allowed ones.

    Returns:
        The restored image in the layout, dtype and device of ``blurred``.

    Raises:
        InputValueError: unknown ``method`` or ``spatial``; a result that overflows the image's
            dtype (e.g. float16 input far beyond [0, 1]; never Inf/NaN out); InputTypeError:
            unknown option; and whatever the method raises.

    Example:
        >>> field = PSFField.from_kernels(torch.ones(2, 3, 5, 5) / 25, (37, 53))
        >>> deblur_field(torch.rand(3, 37, 53), field, "wiener", weight=1e-2).shape
        torch.Size([3, 37, 53])
    """
    check_choice(spatial, SPATIAL, "spatial")
    if spatial == "seed":
        single = choose(SINGLE_PSF, method, "method")
        _check_options(single, options, method)
        out = seed_stitch(blurred, field, lambda img, psf: single(img, psf, **options))
    else:
        fn = choose(METHODS, method, "method")
        _check_options(fn, options, method)
        out = fn(blurred, field, **options)
    return finite_or_raise(out, "the restored values (`blurred` scaled far beyond [0, 1]?)")
