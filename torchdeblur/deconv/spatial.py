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
from dataclasses import replace
from typing import Callable, Dict, Optional, Sequence, Tuple, Union

import numpy as np
import torch

from .._check import as_image_batch, check_choice, check_int, choose
from .._image import compute_dtype, finite_or_raise
from ..forward.engine import FieldOperator
from ..errors import InputTypeError, InputValueError
from ..psf.field import PSFField, field_kernels_for
from .boundary import check_border
from .hyper_laplacian import hyper_laplacian, hyper_laplacian_field
from .reference import GIBBS_BORDERS, estimated_weight, unsupervised_wiener, unsupervised_wiener_skimage
from .saturation import saturation_mask
from .richardson_lucy import (COARSE_ACCELERATE, check_damping, check_rl_options, downscale_image, downscale_kernels,
                              downscale_mask, multiscale_schedule, non_negative, richardson_lucy,
                              richardson_lucy_iterations, upsample_domain)
from .total_variation import DEFAULT_WEIGHT, TV_SMOOTHING, check_tv_options, total_variation, total_variation_iterations
from .weights import NOISE_WEIGHTS, noise_weights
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
    num_iter: Union[int, str] = 30,
    border: str = "masked",
    callback: Optional[Callback] = None,
    accelerate: bool = False,
    tol: Optional[float] = None,
    init: Optional[Union[float, torch.Tensor]] = None,
    window: str = "hat",
    overlap: float = 1.0,
    saturation: Union[str, float, torch.Tensor, None] = "off",
    levels: Union[int, str] = 0,
    coarse_iter: Union[int, Sequence[int], str] = "auto",
    tv_damping: float = 0.0,
) -> torch.Tensor:
    """Richardson-Lucy with the spatially-variant forward operator and its adjoint.

    ``x <- x . A^T(y / A x) / A^T 1`` with ``A`` the efficient-filter-flow blur of the field
    (:class:`FieldOperator`: the windows and kernels of
    :func:`~torchdeblur.blur.spatially_variant_blur`) on a domain ``k // 2`` pixels wider than
    the photo on every side. One image is estimated, so there are no seams; the border is the
    masked (unknown-outside) model, so there is no dark frame.

    Multiscale start (``levels``): RL needs more iterations the longer the blur (each one moves
    light by about a kernel's width at most), and 30 stop far from convergence on 150 px of
    blur. With ``levels = n > 0`` the image is first halved ``n`` times (2 x 2 means,
    :func:`~torchdeblur.deconv.richardson_lucy.downscale_image`), the kernels with it (each
    offset halved, :func:`~torchdeblur.deconv.richardson_lucy.downscale_kernels`; the same
    grid) and the saturation mask (a coarse pixel trusted where all its pixels are); the
    coarsest level is solved from its blurred image, each finer one from the coarser solution
    resampled onto its domain (:func:`~torchdeblur.deconv.richardson_lucy.upsample_domain`),
    with the same ``weight`` and plain updates (extrapolated ones lost on real frames:
    :data:`~torchdeblur.deconv.richardson_lucy.COARSE_ACCELERATE`), and ``num_iter`` iterations
    run at full resolution last. A coarse level costs a quarter of the one above and its blur is half as
    long, so the low frequencies converge cheaply: on a 1080 x 1920 photo with 156 x 138 px of
    support, 2 levels and 20 iterations reached 29.01 dB where 30 plain iterations reach 28.02
    and 300 27.65, in 0.91-0.97 of the time of 30 (issue 32). The price: like more iterations,
    it follows a wrong PSF further (0.26 dB below 30 plain iterations with a 20%-short gyro).

    Args:
        blurred: ``(B, C, H, W)``, ``(C, H, W)`` or ``(H, W)`` float tensor, non-negative.
        field: :class:`~torchdeblur.field.PSFField` with ``image_size == (H, W)``, kernels
            ``(gh, gw, k, k)`` or ``(B, gh, gw, k, k)``.
        weight, callback, accelerate, tol, init, tv_damping: as
            :func:`~torchdeblur.deconv.richardson_lucy.richardson_lucy` (``callback`` and ``tol``
            see the full-resolution iterations only, ``accelerate`` acts on them only;
            ``tv_damping`` on every level).
        num_iter: full-resolution iterations, ``>= 0``, or ``"auto"``:
            :data:`~torchdeblur.deconv.richardson_lucy.FINE_ITER` (20) after coarse levels, 30
            without.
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
            level in ``(0, 1]``; a mask already made, ``(B or 1, 1, H, W)``; ``"off"`` (default:
            a tensor's white pixels may be data, as in a rendered scene) or ``None``: every pixel is data.
        levels: coarse levels of the multiscale start: ``0`` (default: none, the plain update),
            ``1`` to ``8``, or ``"auto"`` (the photo method's:
            :func:`~torchdeblur.deconv.richardson_lucy.auto_levels` of the kernels' support,
            0 below 64 px, so short blur gets exactly the plain update). Not with ``init``.
        coarse_iter: iterations at each coarse level: ``"auto"`` (30 at the coarsest, 15 at
            every other), a number for every level, or one per level, coarsest first.

    Returns:
        The restored image in the layout, dtype and device of ``blurred``; non-negative.

    Raises:
        InputTypeError, ShapeError: bad image or field; InputValueError: bad options (``levels``
        with ``init``, a ``coarse_iter`` sequence of the wrong length).

    References:
        M. Hirsch, S. Sra, B. Schoelkopf, S. Harmeling, "Efficient filter flow for space-variant
        multiframe blind deconvolution", CVPR 2010. M. Bertero, P. Boccacci, Astron.
        Astrophys. 437, 2005 (the normalised update on an extended domain). The coarse-to-fine
        start as in multigrid and blind-deconvolution pyramids (R. Fergus et al., "Removing
        camera shake from a single photograph", SIGGRAPH 2006).

    Example:
        >>> field = PSFField.from_kernels(torch.ones(2, 3, 5, 5) / 25, (37, 53))
        >>> richardson_lucy_field(torch.rand(1, 3, 37, 53), field, num_iter=5).shape
        torch.Size([1, 3, 37, 53])
        >>> richardson_lucy_field(torch.rand(1, 3, 37, 53), field, levels=1, coarse_iter=4, num_iter=3).shape
        torch.Size([1, 3, 37, 53])
    """
    levels, coarse_iter = _check_levels(levels, init, coarse_iter)
    if isinstance(num_iter, str):
        check_choice(num_iter, ("auto",), "num_iter")
    _, weight, tol = check_rl_options(30 if isinstance(num_iter, str) else num_iter, weight, tol)
    tv_damping = check_damping(tv_damping)
    check_border(border, OPERATOR_BORDERS, "richardson_lucy_field")
    x, restore = as_image_batch(blurred, "blurred")
    kernels = field_kernels_for(field, x)
    if _identity_field(kernels):
        return restore(x)
    dtype = compute_dtype(x.dtype)
    y = non_negative(x.to(dtype), "blurred")
    op = FieldOperator(kernels, (y.shape[-2], y.shape[-1]), window=window, overlap=overlap, dtype=dtype, device=y.device)
    trusted = saturation_mask(y, saturation)
    num_iter, iters = multiscale_schedule(levels, coarse_iter, num_iter, op.extent)
    start = _coarse_start(y, kernels, trusted, op, weight, iters, window, overlap, tv_damping) if iters else init
    out = richardson_lucy_iterations(
        y, op.as_blur_operator(), num_iter, init=start, weight=weight, accelerate=accelerate, tol=tol, callback=callback,
        trusted=trusted, tv_damping=tv_damping,
    )
    return restore(out.to(x.dtype))
MAX_LEVELS = 8
"""Most coarse levels :func:`richardson_lucy_field` takes when told a number (a 12 MP photo halved
8 times is 12 x 16 px)."""


def _check_levels(levels, init, coarse_iter) -> tuple:
    """``(levels, coarse_iter)`` of :func:`richardson_lucy_field`, checked: ``levels`` ``"auto"`` or an int
    in ``[0, MAX_LEVELS]`` (``"auto"`` is 0 with ``init``, a number refused with it), ``coarse_iter``
    ``"auto"``, an int ``>= 0`` or a sequence of them."""
    if isinstance(levels, str):
        check_choice(levels, ("auto",), "levels")
        levels = 0 if init is not None else levels
    else:
        levels = check_int(levels, "levels", minimum=0)
        if levels > MAX_LEVELS:
            raise InputValueError(f"`levels` must be at most {MAX_LEVELS} (or 'auto'), got {levels}")
        if levels and init is not None:
            raise InputValueError(f"`levels` ({levels}) and `init` exclude each other: the coarse levels make the start")
    if isinstance(coarse_iter, str):
        check_choice(coarse_iter, ("auto",), "coarse_iter")
    elif isinstance(coarse_iter, (list, tuple)):
        coarse_iter = tuple(check_int(n, "coarse_iter", minimum=0) for n in coarse_iter)
    else:
        coarse_iter = check_int(coarse_iter, "coarse_iter", minimum=0)
    return levels, coarse_iter


def _coarse_start(y, kernels, trusted, op: FieldOperator, weight: float, iters: Tuple[int, ...], window: str,
                  overlap: float, tv_damping: float = 0.0) -> torch.Tensor:
    """The multiscale start of :func:`richardson_lucy_field` on ``op``'s domain: ``len(iters)``
    levels, each half the one above, solved coarsest first (``iters``: iterations per level,
    coarsest first), each from the coarser solution (extrapolated where :data:`COARSE_ACCELERATE`)."""
    pyramid = []  # (image, mask, kernels) from the first coarse level down to the coarsest
    for _ in iters:
        y = downscale_image(y)
        trusted = downscale_mask(trusted)
        kernels = downscale_kernels(kernels)
        pyramid.append((y, trusted, kernels))
    x = geometry = None
    for (yc, tc, kc), n in zip(reversed(pyramid), iters):
        # blocks: "auto" tiling took window tiles at some coarse levels where blocks were 1.2-4.9x faster
        # (540 x 960, 12 x 16 cells, 64 x 57 px kernels: 0.52-0.68 against 0.14 s an iteration; issue 32)
        opc = FieldOperator(kc, (yc.shape[-2], yc.shape[-1]), window=window, overlap=overlap, dtype=y.dtype,
                            device=y.device, tiling="blocks")
        start = None if x is None else upsample_domain(x, geometry, opc.margins, opc.domain)
        x = richardson_lucy_iterations(yc, opc.as_blur_operator(), n, init=start, weight=weight, trusted=tc, domain=True,
                                       tv_damping=tv_damping, accelerate=COARSE_ACCELERATE)
        geometry = opc.margins
        del opc
    return upsample_domain(x, geometry, op.margins, op.domain)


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



def _noise_weights(method: str, blurred: torch.Tensor, options: dict) -> list:
    """The options of each image of ``blurred`` ``(B, C, H, W)``: ``weight="auto"`` (or no ``weight``)
    replaced by the method's default for that image's noise
    (:func:`~torchdeblur.deconv.weights.noise_weights`); a number is the caller's, for every image."""
    weight = options.get("weight", "auto")
    if not isinstance(weight, str):
        return [options]
    check_choice(weight, ("auto",), "weight")
    rest = {k: v for k, v in options.items() if k != "weight"}
    if method not in NOISE_WEIGHTS or (method == "hyper_laplacian" and "noise_sigma" in rest):
        return [rest]
    per_image = [{**noise_weights(method, blurred[i:i + 1]), **rest} for i in range(blurred.shape[0])]
    return per_image if any(o != per_image[0] for o in per_image) else per_image[:1]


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
            against its signature: an unknown name raises, naming the allowed ones. ``weight``:
            a number (the method's own units, e.g. its 8-bit tuned ``DEFAULT_WEIGHT``), or
            ``"auto"`` (the default where it is left out): the method's weight for the noise
            ``blurred`` carries (:data:`~torchdeblur.deconv.weights.NOISE_WEIGHTS`, each image of a
            batch at its own noise's; the hyper-Laplacian's own ``noise_sigma`` rule; the
            unsupervised samplers estimate theirs).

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
    fn = choose(SINGLE_PSF if spatial == "seed" else METHODS, method, "method")
    _check_options(fn, {k: v for k, v in options.items() if k != "weight"}, method)

    def run(image: torch.Tensor, fld: PSFField, opts: dict) -> torch.Tensor:
        if spatial == "seed":
            return seed_stitch(image, fld, lambda img, psf: fn(img, psf, **opts))
        return fn(image, fld, **opts)

    x, restore = as_image_batch(blurred, "blurred")
    per_image = _noise_weights(method, x, options) if isinstance(blurred, torch.Tensor) else [options]
    if len(per_image) == 1:
        out = run(blurred, field, per_image[0])
    else:  # each image at its own noise's weight: the batch as one call per image
        kernels = field_kernels_for(field, x)
        out = restore(torch.cat([run(x[i:i + 1], replace(field, kernels=kernels[i if kernels.shape[0] > 1 else 0]),
                                     opts) for i, opts in enumerate(per_image)]))
    return finite_or_raise(out, "the restored values (`blurred` scaled far beyond [0, 1]?)")
