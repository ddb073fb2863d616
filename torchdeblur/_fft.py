"""The FFT sizes and the inverse real FFT that every Fourier-domain stage shares."""

from __future__ import annotations

from typing import Optional, Tuple

import scipy.fft
import torch

from ._check import recorded


SCIPY_FROM_PIXELS = 2_000_000
"""Transform size (pixels of one 2-D transform) from which :func:`irfft2` takes SciPy's pocketfft."""


def irfft2(
    spec: torch.Tensor,
    s: Tuple[int, int],
    norm: Optional[str] = None,
    *,
    overwrite: bool = False,
) -> torch.Tensor:
    """``torch.fft.irfft2(spec, s=s, norm=norm)``, by the faster of two two-step routes on the CPU.

    The inverse real transform is the slow half of every FFT convolution here (the forward one
    is torch's ``rfft2`` everywhere). Measured on 2 threads, 3 channels, medians of 5
    (``scripts/results/``; a 3072 x 4096 image): torch's ``irfft2`` 0.83 s, SciPy's 0.57 s,
    SciPy's complex inverse along the rows then ``irfft`` along the columns 0.45 s (against
    0.34 s for the forward ``rfft2``); for transforms below :data:`SCIPY_FROM_PIXELS` (tiles of
    1024 x 1280) torch's own two steps are fastest (0.049 s against 0.069 s for either
    ``irfft2``). So: torch's two steps for small transforms, for spectra that need a gradient
    and on other devices; SciPy's two steps (on ``torch.get_num_threads()`` workers) for large
    CPU ones.

    ``overwrite=True``: ``spec`` may be destroyed, and SciPy's complex step then works in place
    instead of faulting in a fresh array of the spectrum's size page by page (an iterative
    solver's loop: torch's own out= variants copy internally and were slower still).

    Example:
        >>> spec = torch.fft.rfft2(torch.rand(2, 9, 12, dtype=torch.float64))
        >>> bool(torch.allclose(irfft2(spec, (9, 12)), torch.fft.irfft2(spec, s=(9, 12))))
        True
    """
    n0, n1 = int(s[0]), int(s[1])
    if (spec.device.type != "cpu" or n0 * n1 < SCIPY_FROM_PIXELS or spec.dtype not in (torch.complex64, torch.complex128)
            or recorded(spec)):
        return torch.fft.irfft(torch.fft.ifft(spec, n=n0, dim=-2, norm=norm), n=n1, dim=-1, norm=norm)
    workers = torch.get_num_threads()
    rows = scipy.fft.ifft(spec.detach().resolve_conj().numpy(), n=n0, axis=-2, norm=norm, workers=workers, overwrite_x=overwrite)
    return torch.from_numpy(scipy.fft.irfft(rows, n=n1, axis=-1, norm=norm, workers=workers, overwrite_x=True))


def fast_size(n: int) -> int:
    """The smallest length ``>= n`` for which real FFTs are fast (:func:`scipy.fft.next_fast_len`).

    Example:
        >>> fast_size(1009), fast_size(1024)
        (1024, 1024)
    """
    return int(scipy.fft.next_fast_len(max(int(n), 1), real=True))
