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

from typing import Optional, Sequence, Union

import torch

from .._check import as_image_batch, check_choice, check_int, check_positive
from .._fft import irfft2
from .._image import compute_dtype
from ..errors import InputValueError
from ..forward.engine import FieldOperator
from ..forward.regions import deconvolve_regions
from ..psf.field import PSFField, field_kernels_for
from .boundary import check_border
from .half_quadratic import _DEFAULT_RATE, MASK_REFRESHES, _Fourier, _prepare_psf, _solve, beta_schedule
from .differences import forward_differences, forward_differences_adjoint
from .shrinkage import _shrink, shrink, threshold
from .saturation import saturation_mask
from .weights import LAMBDA_POWER, LAMBDA_SCALE, NOISE_FLOOR, data_weight, default_lambda, estimate_noise
from .wiener import Callback, conjugate_gradient, is_identity_psf


__all__ = [
    "LAMBDA_SCALE",
    "LAMBDA_POWER",
    "NOISE_FLOOR",
    "HL_BORDERS",
    "MASK_REFRESHES",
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
