"""Fourier-domain pieces shared by the deconvolvers: transfer functions, regularisers, FFT sizes.

Convention:
    A PSF ``(..., kh, kw)`` is a true convolution kernel whose zero displacement sits on pixel
    ``(kh // 2, kw // 2)`` (the centre for odd sizes; for even sizes the convention of
    :func:`scipy.ndimage.convolve` and scikit-image's ``uft.ir2tf``). Its transfer function on
    an ``(N0, N1)`` torus is the real FFT of the kernel placed with that pixel on ``(0, 0)``,
    so that ``irfft2(otf * rfft2(x))`` is the circular convolution ``b = K * x``.
"""

from __future__ import annotations

import math
from typing import Tuple, Union

import torch

from .._check import check_choice, check_finite, check_float_tensor
from ..errors import InputTypeError, InputValueError, ShapeError

REGULARISERS = ("laplacian", "gradient", "identity")
"""Quadratic priors of the Wiener filters, by the squared modulus ``|D|^2`` of their transfer function.

``laplacian``: ``D`` the 5-point Laplacian ``[[0, -1, 0], [-1, 4, -1], [0, -1, 0]]``, as
scikit-image's ``wiener`` (``|D|^2 ~ |w|^4`` near zero frequency). ``gradient``: the sum of
the squared forward differences, ``|D|^2 = 4 - 2 cos w0 - 2 cos w1 ~ |w|^2`` (the prior whose
power spectrum ``1 / |w|^2`` natural images follow). ``identity``: ``|D|^2 = 1`` (Tikhonov)."""


def _torus_indices(psf: torch.Tensor, shape: Tuple[int, int]) -> Tuple[torch.Tensor, torch.Tensor]:
    """Where a PSF's rows and columns land on an ``(N0, N1)`` torus: entry ``(i, j)`` goes to
    ``((i - kh // 2) mod N0, (j - kw // 2) mod N1)``, padded and rolled; a kernel larger than the
    torus wraps round onto it (circular convolution is then still exact)."""
    kh, kw = psf.shape[-2:]
    rows = torch.remainder(torch.arange(kh, device=psf.device) - kh // 2, shape[0])
    cols = torch.remainder(torch.arange(kw, device=psf.device) - kw // 2, shape[1])
    return rows, cols


def psf_to_otf(psf: torch.Tensor, shape: Tuple[int, int]) -> torch.Tensor:
    """Transfer function of a PSF on an ``(N0, N1)`` torus (MATLAB's ``psf2otf``, real half).

    Args:
        psf: ``(..., kh, kw)`` real kernel, zero displacement on ``(kh // 2, kw // 2)``; a
            kernel larger than the torus wraps round onto it.
        shape: ``(N0, N1)``.

    Returns:
        ``(..., N0, N1 // 2 + 1)`` complex tensor ``H`` with ``irfft2(H * rfft2(x), s=shape)``
        the circular convolution of ``x`` with ``psf``.

    Example:
        >>> k = torch.zeros(3, 3, dtype=torch.float64); k[1, 2] = 1.0   # shift right by 1
        >>> x = torch.rand(5, 7, dtype=torch.float64)
        >>> y = torch.fft.irfft2(psf_to_otf(k, (5, 7)) * torch.fft.rfft2(x), s=(5, 7))
        >>> bool(torch.allclose(y, torch.roll(x, 1, dims=1)))
        True
    """
    n0, n1 = shape
    rows, cols = _torus_indices(psf, shape)
    folded = psf.new_zeros(*psf.shape[:-2], n0, psf.shape[-1]).index_add(-2, rows, psf)
    padded = psf.new_zeros(*psf.shape[:-2], n0, n1).index_add(-1, cols, folded)
    return torch.fft.rfft2(padded)


def psf_to_otf_transposed(psf: torch.Tensor, shape: Tuple[int, int]) -> torch.Tensor:
    """:func:`psf_to_otf` laid out transposed, ``(..., N1 // 2 + 1, N0)``, contiguous.

    Computed that way round: the transform along the columns runs on the kernel's ``kh`` rows
    only, the one along the rows over contiguous memory (the layout the engine's blocks filter in).

    Example:
        >>> k = torch.rand(2, 5, 3, dtype=torch.float64)
        >>> bool(torch.allclose(psf_to_otf_transposed(k, (9, 8)), psf_to_otf(k, (9, 8)).transpose(-1, -2)))
        True
    """
    n0, n1 = shape
    rows, cols = _torus_indices(psf, shape)
    padded = psf.new_zeros(*psf.shape[:-2], psf.shape[-2], n1).index_add(-1, cols, psf)
    half = torch.fft.rfft(padded, dim=-1).transpose(-1, -2)  # (..., N1 // 2 + 1, kh)
    spread = half.new_zeros(*half.shape[:-1], n0).index_add(-1, rows, half)
    return torch.fft.fft(spread, dim=-1)


def regulariser_power(reg: Union[str, torch.Tensor], shape: Tuple[int, int], dtype: torch.dtype, device) -> torch.Tensor:
    """``|D|^2`` of a regulariser on an ``(N0, N1)`` torus, ``(N0, N1 // 2 + 1)`` real.

    Args:
        reg: one of :data:`REGULARISERS`, or an impulse response ``(rh, rw)`` (a real tensor,
            centred as a PSF) whose ``|otf|^2`` is returned.
        shape: ``(N0, N1)``.
        dtype, device: of the result (a real dtype).

    Example:
        >>> p = regulariser_power("laplacian", (4, 4), torch.float64, "cpu")
        >>> p[0, 0].item(), p[2, 2].item()      # zero at DC, (4 + 4)^2 at the Nyquist corner
        (0.0, 64.0)
    """
    n0, n1 = shape
    if isinstance(reg, torch.Tensor):
        check_float_tensor(reg, "reg")
        return psf_to_otf(reg.to(dtype=dtype, device=device), shape).abs() ** 2
    check_choice(reg, REGULARISERS, "reg")
    if reg == "identity":
        return torch.ones(n0, n1 // 2 + 1, dtype=dtype, device=device)
    w0 = 2 * math.pi * torch.arange(n0, dtype=torch.float64, device=device) / n0
    w1 = 2 * math.pi * torch.arange(n1 // 2 + 1, dtype=torch.float64, device=device) / n1
    lap = 4 - 2 * torch.cos(w0)[:, None] - 2 * torch.cos(w1)[None, :]  # transfer function of the Laplacian
    return (lap**2 if reg == "laplacian" else lap).to(dtype)


def batch_psf(psf: torch.Tensor, batch: int, dtype: torch.dtype, device, name: str = "psf") -> torch.Tensor:
    """Check a PSF argument and return it as ``(B or 1, 1, kh, kw)`` in ``dtype`` on ``device``.

    ``psf`` is ``(kh, kw)`` (one PSF for every image) or ``(B, kh, kw)`` (one per image).
    """
    if not isinstance(psf, torch.Tensor):
        raise InputTypeError(f"`{name}` must be a torch.Tensor, got {type(psf).__name__}")
    if not psf.is_floating_point():
        raise InputTypeError(f"`{name}` must be a floating-point tensor, got dtype {psf.dtype}")
    if psf.ndim == 2:
        psf = psf[None]
    elif psf.ndim != 3:
        raise ShapeError(f"`{name}` must have shape (kh, kw) or (B, kh, kw), got {tuple(psf.shape)}")
    elif psf.shape[0] not in (1, batch):
        raise ShapeError(f"`{name}` must have shape (kh, kw) or (B, kh, kw) with B = {batch}, got {tuple(psf.shape)}")
    check_finite(psf, name)
    if psf.numel() and float(psf.amin()) < 0:
        raise InputValueError(f"`{name}` must be non-negative (a PSF spreads light, it does not take it away), "
                              f"got minimum {float(psf.amin()):.3g}")
    if bool((psf.sum(dim=(-2, -1)) == 0).any()):
        raise InputValueError(f"`{name}` must have a non-zero sum, got an all-zero kernel")
    return psf.to(dtype=dtype, device=device)[:, None]
