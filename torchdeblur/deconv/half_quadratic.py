"""The half-quadratic splitting solver of the hyper-Laplacian deconvolver, on one FFT domain.

Alternates the x-step (one FFT solve with the transfer functions computed once per call) and
the w-step (a per-pixel shrinkage, :mod:`~torchdeblur.deconv.shrinkage`) while ``beta`` grows
along :func:`beta_schedule`; :func:`_solve` runs it on a batch of extended images, masking the
observations outside the image (or clipped inside it) where asked. The entry points and the
model are :mod:`~torchdeblur.deconv.hyper_laplacian`'s.

References:
    D. Krishnan, R. Fergus, "Fast Image Deconvolution using Hyper-Laplacian Priors", NIPS 2009.
    Y. Wang, J. Yang, W. Yin, Y. Zhang, "A new alternating minimization algorithm for total
    variation image reconstruction", SIAM J. Imaging Sci. 1(3), 2008 (continuation on beta).
"""

from __future__ import annotations

import math
import warnings
from typing import List, Optional, Sequence, Tuple

import torch

from .._check import check_finite, check_positive, check_type, recorded
from .._fft import fast_size, irfft2
from ..errors import InputTypeError, InputValueError, ShapeError, TorchDeblurWarning
from ..psf.field import SUM_TOLERANCE
from .boundary import liu_jia_extension
from .shrinkage import _shrink
from .wiener import Callback, is_identity_psf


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
    if recorded(x):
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
        return spec * self.lam_kconj if recorded(spec, self.lam_kconj) else spec.mul_(self.lam_kconj)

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
    reuse = not recorded(y, lam, psf)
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


__all__ = ["MASK_REFRESHES", "beta_schedule"]
