"""The FFT sizes and the inverse real FFT that every Fourier-domain stage shares."""

from __future__ import annotations

from typing import Optional, Tuple

import scipy.fft
import torch


def irfft2(spec: torch.Tensor, s: Tuple[int, int], norm: Optional[str] = None) -> torch.Tensor:
    """``torch.fft.irfft2(spec, s=s, norm=norm)``, by :func:`scipy.fft.irfft2` where that is safe.

    On the CPU torch's inverse real FFT (MKL's, in the builds we use) takes about 1.5 times
    pocketfft's: 150 ms against 103 ms for a 3072 x 4050 image on 2 threads, while the
    forward transforms are equally fast; every iterative deconvolver spends about half its FFT
    time there. So a CPU spectrum that needs no gradient goes through scipy (on
    ``torch.get_num_threads()`` workers); one that needs a gradient, or lives on another
    device, takes torch's own.

    Example:
        >>> spec = torch.fft.rfft2(torch.rand(2, 9, 12, dtype=torch.float64))
        >>> bool(torch.allclose(irfft2(spec, (9, 12)), torch.fft.irfft2(spec, s=(9, 12))))
        True
    """
    if spec.device.type != "cpu" or spec.dtype not in (torch.complex64, torch.complex128) or (
        spec.requires_grad and torch.is_grad_enabled()
    ):
        return torch.fft.irfft2(spec, s=s, norm=norm)
    out = scipy.fft.irfft2(spec.detach().resolve_conj().numpy(), s=tuple(s), norm=norm, workers=torch.get_num_threads())
    return torch.from_numpy(out)


def fast_size(n: int) -> int:
    """The smallest length ``>= n`` for which real FFTs are fast (:func:`scipy.fft.next_fast_len`).

    Example:
        >>> fast_size(1009), fast_size(1024)
        (1024, 1024)
    """
    return int(scipy.fft.next_fast_len(max(int(n), 1), real=True))
