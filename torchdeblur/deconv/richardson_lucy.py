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

import math
import warnings
from typing import Callable, Optional, Tuple, Union

import torch
import torch.nn.functional as F

from .._check import as_image_batch, check_int, check_positive, recorded
from ..forward.engine import BlurOperator
from .._image import compute_dtype
from ..errors import InputValueError, ShapeError, TorchDeblurWarning
from .._fft import fast_size, irfft2
from ._fourier import batch_psf, psf_to_otf
from .boundary import check_border, reflect_extension
from .differences import TV_CHUNK, TV_EPSILON, forward_differences, forward_differences_adjoint, total_variation_curvature
from .wiener import batched_dot, keep_identity

__all__ = [
    "ACCELERATE_ALPHA_MAX",
    "ACCELERATE_FLOOR",
    "ACCELERATE_TV_DAMPING",
    "COARSEST_ITER",
    "COARSE_ACCELERATE",
    "COARSE_ITER",
    "FINE_ITER",
    "MULTISCALE_MAX_LEVELS",
    "MULTISCALE_MIN_EXTENT",
    "RL_BORDERS",
    "TV_CHUNK",
    "TV_EPSILON",
    "TV_DAMPING",
    "BlurOperator",
    "auto_levels",
    "convolution_operator",
    "downscale_image",
    "downscale_kernels",
    "downscale_mask",
    "forward_differences",
    "multiscale_schedule",
    "forward_differences_adjoint",
    "richardson_lucy",
    "richardson_lucy_iterations",
    "total_variation_curvature",
    "upsample_domain",
]

RL_BORDERS = ("masked", "zero", "circular")
"""The borders of :data:`~torchdeblur.deconv.boundary.BORDERS` that :func:`richardson_lucy` (and
:func:`~torchdeblur.deconv.total_variation.total_variation`) support; see its docstring."""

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
    domain: bool = False,
    tv_damping: float = 0.0,
) -> torch.Tensor:
    """The Richardson-Lucy loop over a :class:`BlurOperator` (the engine of every RL here).

    ``x <- x . A^T(y / A x) / (A^T 1 (1 - weight div(grad x / |grad x|)))``, optionally extrapolated
    (Biggs and Andrews 1997; see ``accelerate`` in :func:`richardson_lucy`). See
    :func:`richardson_lucy` for the arguments.

    Args:
        y: ``(B, C, H, W)`` observed image, non-negative, float32/float64.
        op: the blur and its adjoint.
        num_iter: number of iterations (the regularisation of plain RL).
        init: ``None`` (the observed image extended to the domain by mirroring), a constant,
            a ``(B, C, H, W)`` tensor (extended the same way), or a ``(B, C, *domain)`` tensor
            (the shape of ``op.adjoint(y)``: a whole estimate, e.g. a coarser level's, used as it is).
        normalize: divide by ``A^T 1`` (``False`` is the textbook update of scikit-image).
        weight, accelerate, tol, callback, tv_damping: as :func:`richardson_lucy`.
        trusted: ``(B or 1, 1, H, W)`` weights of the observations (1 = trusted, 0 =
            clipped, e.g. :func:`~torchdeblur.deconv.saturation.saturation_mask`): a clipped
            observation is a lower bound, its ratio ``y / A x`` taken as ``max(y / A x, 1)``
            (the EM step for data known only to be at least ``y``).
        domain: return the whole ``(B, C, *domain)`` estimate instead of the photo's part.

    Returns:
        ``(B, C, H, W)`` restored image (the domain cropped to the photo), or with ``domain`` the
        ``(B, C, *domain)`` estimate.

    Raises:
        ShapeError: an ``init`` tensor of neither the image's nor the domain's shape.
    """
    eps = torch.finfo(y.dtype).eps
    norm = op.adjoint(torch.ones_like(y)) if normalize or isinstance(init, torch.Tensor) else None
    if init is None:
        x = op.extend(y)
    elif isinstance(init, torch.Tensor):
        if tuple(init.shape) == tuple(y.shape):
            x = op.extend(init.to(y))
        elif tuple(init.shape) == tuple(norm.shape):
            x = init.to(y)
        else:
            raise ShapeError(f"`init` must have the shape of the image {tuple(y.shape)} or of the operator's domain "
                             f"{tuple(norm.shape)}, got {tuple(init.shape)}")
    else:
        x = torch.full_like(op.extend(y), float(init))
    x = x.clamp_min(eps)
    if normalize:
        # A^T 1: how much of each unknown pixel the photo sees. Pixels it sees less than
        # sqrt(eps) of (beyond the PSF's reach, or only rounding) are left at zero: nothing
        # constrains them, and dividing by their rounding noise would make them explode.
        seen = norm > eps**0.5 * norm.amax(dim=(-2, -1), keepdim=True)
        norm = torch.where(seen, norm, torch.ones_like(norm))
        x = torch.where(seen, x, torch.zeros_like(x))
        inv_norm = 1.0 / norm if weight == 0 else None
        half_norm = 0.5 * norm
    else:
        norm = None
    x_prev = g1 = g2 = curv_prev = None
    damping = tv_damping or (ACCELERATE_TV_DAMPING if accelerate else 0.0)
    # a mask of 0 and 1 (every mask the package makes): max(y / A x, 1 - trusted) is the lower
    # bound's ratio in one pass, where the blend below takes two and a fresh array
    floor = 1.0 - trusted if trusted is not None and bool(((trusted == 0) | (trusted == 1)).all()) else None
    for it in range(num_iter):
        point = _extrapolated(x, x_prev, g1, g2) if accelerate and g2 is not None else x
        ratio = op.forward(point).clamp_min_(eps)
        # in place on this iteration's own temporaries, unless autograd records the loop: the same
        # operations, fewer full-size arrays (each a page-faulted 150 MB at 12 MP)
        inplace = not recorded(ratio)
        ratio = torch.div(y, ratio, out=ratio) if inplace else y / ratio
        if floor is not None and inplace:
            ratio = torch.maximum(ratio, floor, out=ratio)
        elif trusted is not None:
            # a clipped observation says only "at least y": it pulls up where A x falls below it
            ratio = torch.lerp(ratio.clamp_min(1.0), ratio, trusted, **({"out": ratio} if inplace else {}))
        step = op.adjoint(ratio).clamp_min_(0.0)  # FFT rounding can dip below zero where the ratio is 0
        del ratio
        if norm is None:
            new = step.mul_(point) if inplace else point * step
        elif weight > 0:
            curv = total_variation_curvature(point)
            if damping and curv_prev is not None:  # the explicit TV step's chatter averaged away
                curv = torch.lerp(curv, curv_prev, damping)
            curv_prev = None if not damping else curv.clone() if inplace else curv
            if inplace:
                denom = curv.mul_(-weight).add_(1.0).mul_(norm)  # norm (1 - weight curv)
                new = step.mul_(point).div_(torch.maximum(denom, half_norm, out=denom))
            else:
                new = point * step / torch.maximum(norm * (1.0 - weight * curv), half_norm)
            del curv
        else:
            new = (point * inv_norm).mul_(step)
        del step
        if accelerate:
            g2, g1 = g1, new - point
        x_prev, x = (x if accelerate or tol is not None else None), new
        if callback is not None:
            callback(it, op.crop(x))
        if tol is not None:
            change = (x - x_prev).norm(dim=(-2, -1)) / x_prev.norm(dim=(-2, -1)).clamp_min(eps)
            if bool((change < tol).all()):
                break
    return x if domain else op.crop(x)


ACCELERATE_FLOOR = 0.1
"""The extrapolated point is kept at least this fraction of the current estimate (Biggs and Andrews
project onto ``x >= 0``, as MATLAB's ``deconvlucy`` does; a multiplicative update can never lift a
pixel set to exactly 0 again: 2% of a photo's values were stuck so after 3 iterations)."""

ACCELERATE_ALPHA_MAX = 0.95
"""Upper bound of the extrapolation factor (the paper asks ``< 1``)."""

ACCELERATE_TV_DAMPING = 0.5
"""With ``accelerate`` and the total-variation term, the curvature used is the mean of this step's
and the previous step's (the fixed point is unchanged): the explicit step flips sign every
iteration on flat noisy pixels, which drove the extrapolation factor to 0 from the 4th iteration
on (measured by the issue-32 prototype: ``accelerate=True`` was then plain RL)."""

TV_DAMPING = 0.8
"""``tv_damping`` of the tensors' default weight (:data:`~torchdeblur.deconv.weights.NOISE_WEIGHTS`):
the curvature used is ``(1 - d)`` times this step's plus ``d`` times the one used last step, an
exponential mean over about ``1 / (1 - d) = 5`` steps (the fixed point is unchanged). The explicit
step is chaotic on flat pixels whose gradients are far above ``TV_EPSILON`` (a clipped plateau):
``scripts/stability_report.py``'s 37 x 53 clipped tensor at weight 0.0055 ends with float32 and
float64 0.0115 apart undamped, 0.0091 at 0.5, 0.0050 at 0.65 and 0.0025 at 0.8; damped at 0.8, the
1 MP sweep of ``scripts/tensor_weights.py`` peaks higher (at 8 / 255: 30.90 dB at weight 0.025,
against 29.08 undamped). Photos keep the undamped step their weights were tuned with (``scripts/realism.py``:
damping 0.8 moved the default by -0.03 to +0.03 dB)."""


def _extrapolated(x: torch.Tensor, x_prev: torch.Tensor, g1: torch.Tensor, g2: torch.Tensor) -> torch.Tensor:
    """Biggs-Andrews' point ``x + a m (x - x_prev)``, measured and applied only where the last two
    RL changes ``g1``, ``g2`` agree in sign (``m``), ``a`` in ``[0, ACCELERATE_ALPHA_MAX]`` per image
    and channel, kept at least :data:`ACCELERATE_FLOOR` ``x``. All ``(B, C, *domain)``.

    Where autograd does not record, the same values (bit for bit) from two new arrays where the
    written-out formula makes eleven: at 12 MP every one is fresh memory (a 1512 x 2016 RGB level
    of the multiscale start: 36 MB)."""
    tiny = torch.finfo(x.dtype).tiny
    if recorded(x, x_prev, g1, g2):
        m = (g1 * g2 > 0).to(x.dtype)
        alpha = batched_dot(g1 * m, g2) / batched_dot(g2 * m, g2).clamp_min(tiny)
        point = x + (alpha.clamp(0.0, ACCELERATE_ALPHA_MAX) * m) * (x - x_prev)
        return torch.maximum(point, ACCELERATE_FLOOR * x)
    work = g1 * g2
    m = work > 0
    agree = work.clamp_min_(0.0).sum(dim=(-2, -1), keepdim=True)  # g1 g2 where they agree in sign
    alpha = agree / torch.mul(g2, g2, out=work).mul_(m).sum(dim=(-2, -1), keepdim=True).clamp_min(tiny)
    point = torch.sub(x, x_prev, out=work).mul_(m).mul_(alpha.clamp(0.0, ACCELERATE_ALPHA_MAX)).add_(x)
    return torch.maximum(point, ACCELERATE_FLOOR * x, out=point)


# -- the multiscale start (issue 32) -------------------------------------------------------------

MULTISCALE_MIN_EXTENT = 32
"""``levels="auto"`` of :func:`~torchdeblur.deconv.spatial.richardson_lucy_field`: the image is halved
while the kernels' support (the longer side of their union's bounding box, px) stays at least this
long at the coarsest level: 0 levels below 64 px, 1 for 64-127, 2 for 128-255, 3 from 256 px
(:data:`MULTISCALE_MAX_LEVELS`). The realism scenes' 45 px support gets 0 levels: the plain update
of 30 iterations, as before."""

MULTISCALE_MAX_LEVELS = 3
"""Most levels ``levels="auto"`` takes."""

COARSEST_ITER, COARSE_ITER, FINE_ITER = 30, 15, 20
"""``coarse_iter="auto"``: the coarsest level runs :data:`COARSEST_ITER` iterations, every finer
coarse level :data:`COARSE_ITER`; ``num_iter="auto"``: :data:`FINE_ITER` at full resolution after
coarse levels, 30 where none ran. Measured by the issue-32 prototype on a 1080 x 1920 photo of
real shake (156 x 138 px support, 2 levels; lamps, ISO 200, JPEG 90, exact field): 29.01 dB
against 28.02 for 30 plain iterations, 28.96 for 100 and 27.65 for 300, in 0.91-0.97 of the time
of 30; 10 fine iterations 28.76 dB in 0.6 of it."""


COARSE_ACCELERATE = False
"""Whether the multiscale start's coarse levels are extrapolated (Biggs and Andrews, as ``accelerate``;
with the total-variation term its curvature damped by :data:`ACCELERATE_TV_DAMPING` unless
``tv_damping`` is given). Off: it wins on synthetic photos with their exact field and loses on the
real video. Measured on ``scripts/_long_blur.py``'s photos (the default weight from the effective
noise, the saturation mask, 12 x 16 fields, 20 full-resolution iterations after, 2 threads), plain
against extrapolated:

- 1080p-long (311 px kernels, 2 levels of 30 and 15): 29.02 dB in 22.7 s against 29.43 in 24.1 s;
  with 15 and 8 extrapolated, 29.03 in 18.6 s (plain with 15 and 8: 28.56).
- 1080p-medium (191 px, 1 level of 30): 30.84 dB in 21.8 s against 31.32 in 17.8 s.
- After an extrapolated start, 10 full-resolution iterations were as good as 20 (29.41 and 31.36 dB).

On the real billiards video (``scripts/burst_real.py``'s frames, the fitted camera, ``td.restore``,
scored by :func:`~torchdeblur.consistency` on the frame two ahead) the extrapolated start with 10
full-resolution iterations scored lower on 7 of 8 frames (16, 19, 21, 24, 28, 32, 37, 42: -0.24,
-0.05, -0.05, -0.31, -0.50, -0.01, -0.24, +0.01 dB); on frame 28 with the plan's schedule alone
changed, 32.59 dB / 0.342 gradient correlation plain against 32.08 / 0.267 extrapolated. Like more
iterations, a faster start follows the PSFs' errors further: the synthetic 1080p-long photo on a
6 x 8 grid (24.2 px of worst path error) fell 26.64 -> 25.88 dB with it."""


def auto_levels(extent: Tuple[int, int]) -> int:
    """The coarse levels for kernels whose union's support is ``extent = (rows, cols)`` px
    (:data:`MULTISCALE_MIN_EXTENT`).

    Example:
        >>> [auto_levels((e, 20)) for e in (45, 64, 127, 156, 256, 900)]
        [0, 1, 1, 2, 3, 3]
    """
    n, e = 0, max(extent)
    while n < MULTISCALE_MAX_LEVELS and e / 2 ** (n + 1) >= MULTISCALE_MIN_EXTENT:
        n += 1
    return n


def multiscale_schedule(levels, coarse_iter, num_iter, extent: Tuple[int, int]) -> Tuple[int, Tuple[int, ...]]:
    """``(full-resolution iterations, iterations per coarse level, coarsest first)`` of the multiscale
    start for kernels whose union's support is ``extent`` (``levels``, ``coarse_iter``, ``num_iter``
    as :func:`~torchdeblur.deconv.spatial.richardson_lucy_field` takes them, ``"auto"`` included).

    Raises:
        InputValueError: a ``coarse_iter`` sequence whose length is not the number of levels.

    Example:
        >>> multiscale_schedule("auto", "auto", "auto", (156, 138)), multiscale_schedule("auto", "auto", "auto", (45, 40))
        ((20, (30, 15)), (30, ()))
    """
    levels = auto_levels(extent) if isinstance(levels, str) else int(levels)
    if isinstance(num_iter, str):
        num_iter = FINE_ITER if levels else 30
    if levels == 0:
        return int(num_iter), ()
    if isinstance(coarse_iter, str):
        return int(num_iter), (COARSEST_ITER,) + (COARSE_ITER,) * (levels - 1)
    if isinstance(coarse_iter, (tuple, list)):
        if len(coarse_iter) != levels:
            raise InputValueError(f"`coarse_iter` must give one count per coarse level ({levels}), got {tuple(coarse_iter)}")
        return int(num_iter), tuple(int(n) for n in coarse_iter)
    return int(num_iter), (int(coarse_iter),) * levels


def _splat_matrix(k: int, factor: int) -> torch.Tensor:
    """``(k', k)`` float64: the bilinear split of each offset ``d`` (index ``k // 2 + d``) to ``d / factor``
    (index ``k' // 2 + d / factor``), ``k' = 2 ceil((k // 2) / factor) + 3``; its columns sum to 1."""
    c = k // 2
    kc = math.ceil(c / factor) + 1
    pos = (torch.arange(k, dtype=torch.float64) - c) / factor + kc
    j = torch.arange(2 * kc + 1, dtype=torch.float64)
    return (1 - (j[:, None] - pos[None, :]).abs()).clamp_min(0)


def downscale_kernels(kernels: torch.Tensor, factor: int = 2) -> torch.Tensor:
    """The PSFs of the image downscaled ``factor`` times: every offset ``d`` moved to ``d / factor``.

    Each kernel's mass at offset ``d`` is split bilinearly (Algorithm 2's splat) over the four
    pixels around ``d / factor``; every kernel keeps its sum, and zero displacement stays on the
    centre pixel.

    Args:
        kernels: ``(..., k, k)``, ``k`` odd, non-negative.
        factor: ``>= 1``.

    Returns:
        ``(..., k', k')`` in the dtype and device of ``kernels``, ``k' = 2 ceil((k // 2) / factor) + 3``.

    Example:
        >>> k = torch.zeros(9, 9); k[4, 4:9] = 0.2                  # a 5 px streak to the right
        >>> small = downscale_kernels(k)
        >>> small.shape, round(float(small.sum()), 6), [round(v, 2) for v in small[3].tolist()]
        (torch.Size([7, 7]), 1.0, [0.0, 0.0, 0.0, 0.3, 0.4, 0.3, 0.0])
    """
    factor = check_int(factor, "factor", minimum=1)
    s = _splat_matrix(kernels.shape[-1], factor).to(kernels.device)
    k64 = kernels.double()
    out = s @ k64 @ s.T
    mass = k64.sum(dim=(-2, -1), keepdim=True)
    out = out * (mass / out.sum(dim=(-2, -1), keepdim=True).clamp_min(torch.finfo(torch.float64).tiny))
    return out.to(kernels.dtype)


def downscale_image(y: torch.Tensor) -> torch.Tensor:
    """``(B, C, H, W) -> (B, C, ceil(H / 2), ceil(W / 2))``: the mean of each 2 x 2 block (an odd edge's
    block of its own pixels); coarse pixel ``i`` is centred on fine position ``2 i + 0.5``."""
    return F.avg_pool2d(y, 2, ceil_mode=True)


def downscale_mask(trusted: Optional[torch.Tensor]) -> Optional[torch.Tensor]:
    """A coarse pixel is trusted only where all of its fine pixels are: the minimum of each 2 x 2 block."""
    return None if trusted is None else -F.max_pool2d(-trusted, 2, ceil_mode=True)


def upsample_domain(xc: torch.Tensor, coarse_margins: Tuple[int, int, int, int], fine_margins: Tuple[int, int, int, int],
                    fine_domain: Tuple[int, int]) -> torch.Tensor:
    """A coarse level's estimate resampled onto the next finer level's domain (its start).

    Args:
        xc: ``(B, C, Hc', Wc')`` the coarse domain array (the image and its margins
            ``coarse_margins = (top, bottom, left, right)``).
        coarse_margins, fine_margins: the two domains' margins (``FieldOperator.margins``).
        fine_domain: ``(H', W')`` of the fine domain.

    Returns:
        ``(B, C, H', W')``, non-negative: bilinear in the geometry of :func:`downscale_image`
        (fine image row ``r`` at coarse row ``(r - 0.5) / 2``), the coarse edge repeated beyond it.
    """
    # fine domain index i sits at coarse domain index (i - tf - 0.5) / 2 + tc: index i + (2 tc - tf) of
    # the coarse array doubled by bilinear interpolation (half-pixel centres, the edge repeated), so
    # one interpolation and a crop; the coarse edge is repeated first where the crop reaches past it
    # (a 12 MP RGB start: 0.73 -> 0.26 s, where indexing rows and columns made six full-size arrays)
    shift = (2 * coarse_margins[0] - fine_margins[0], 2 * coarse_margins[2] - fine_margins[2])
    pads = [(max(0, math.ceil(-d / 2)), max(0, math.ceil((d + n - 2 * c) / 2)))
            for d, n, c in zip(shift, fine_domain, xc.shape[-2:])]
    if any(any(p) for p in pads):
        xc = F.pad(xc, (*pads[1], *pads[0]), mode="replicate")
    up = F.interpolate(xc, scale_factor=2, mode="bilinear", align_corners=False)
    r0, c0 = shift[0] + 2 * pads[0][0], shift[1] + 2 * pads[1][0]
    return up[..., r0:r0 + fine_domain[0], c0:c0 + fine_domain[1]].clamp_min(0.0)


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
            f"`weight` (of the total-variation term) must be < 0.25 (the curvature reaches 4 in magnitude and "
            f"`weight` times it must stay below 1), got {weight}"
        )
    if tol is not None:
        tol = check_positive(tol, "tol")
    return num_iter, weight, tol


def check_damping(tv_damping) -> float:
    """``tv_damping`` of the Richardson-Lucy entry points, checked: a number in ``[0, 1)``."""
    tv_damping = check_positive(tv_damping, "tv_damping", strict=False)
    if tv_damping >= 1.0:
        raise InputValueError(f"`tv_damping` must be < 1 (at 1 the curvature never follows the estimate), got {tv_damping}")
    return tv_damping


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
    low = float(y.detach().min()) if y.numel() else 0.0
    if low < 0 and low >= -ROUNDING_NEGATIVE * torch.finfo(y.dtype).eps * max(1.0, float(y.detach().abs().max())):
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
    tv_damping: float = 0.0,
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
            ``A^T 1 (1 - weight div(grad x / |grad x|))`` is kept at least ``A^T 1 / 2``. (Dey et
            al.'s ``A^T 1 - weight div(...)`` where the photo sees a pixel fully, ``A^T 1 = 1``; in
            the domain's margins, which the photo sees less, the prior weakens with the data: there
            the term dominated the denominator, and float32 and float64 runs on clipped highlights
            drifted 0.06 apart within 3 iterations, 0.005 now; issue 32.)
        num_iter: iterations, ``>= 0``.
        border: one of :data:`RL_BORDERS`.
        accelerate: Biggs-Andrews vector extrapolation: each iteration starts from
            ``max(x_k + a m (x_k - x_k-1), 0.1 x_k)``, ``g`` the previous RL steps, ``m`` the
            pixels where the last two agree in sign, ``a = <m g_k-1, g_k-2> / <m g_k-2, g_k-2>``
            clipped to ``[0, 0.95]``; with ``weight`` the curvature is averaged over two steps
            (:data:`ACCELERATE_TV_DAMPING`). About twice the progress per iteration where the
            PSF is right; it amplifies noise and PSF errors as fast (0.4-1.5 dB below plain
            RL-TV under a 20% gyro error, issue 32): an option for trusted PSFs.
        tol: optional relative-change threshold (see the stopping rule).
        init: starting estimate: ``None`` (the blurred image), a constant (scikit-image
            uses 0.5) or a ``(B, C, H, W)`` tensor.
        tv_damping: ``d`` in ``[0, 1)``: with ``weight``, the curvature each step uses is ``(1 - d)``
            times its own plus ``d`` times the last step's (:data:`TV_DAMPING`, what the tensors'
            default weight comes with); ``0`` (default) is Dey et al.'s explicit step, or with
            ``accelerate`` :data:`ACCELERATE_TV_DAMPING`.
        callback: ``callback(iteration, x)`` with the current ``(B, C, H, W)`` estimate after
            every iteration.

    Returns:
        The restored image in the layout, dtype and device of ``image`` (float16/bfloat16 are
        computed in float32); non-negative, not clipped above.

    Raises:
        InputTypeError, ShapeError: bad ``image``/``psf`` types or shapes.
        InputValueError: NaN/Inf, negative or all-zero PSF, negative ``num_iter``/``weight``/``tol``,
            ``weight >= 0.25``, ``tv_damping`` outside ``[0, 1)``, unknown ``border``.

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
    tv_damping = check_damping(tv_damping)
    x, restore = as_image_batch(image, "image")
    dtype = compute_dtype(x.dtype)
    y = non_negative(x.to(dtype), "image")
    kern = batch_psf(psf, y.shape[0], dtype, y.device)
    op = convolution_operator(y.shape[-2:], kern, border)
    out = richardson_lucy_iterations(
        y, op, num_iter, init=init, normalize=border != "zero", weight=weight, accelerate=accelerate, tol=tol, callback=callback,
        tv_damping=tv_damping,
    )
    out = keep_identity(out, y, kern)
    return restore(out.to(x.dtype))
