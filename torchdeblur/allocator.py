"""Keep freed memory in the process, so that large arrays are not faulted in afresh each time.

glibc's ``malloc`` serves every array above its mmap threshold (128 KiB, raised by itself to at
most 32 MiB) with a fresh ``mmap`` and returns it to the system when it is freed. A 12 MP RGB
float32 image is 146 MB: every temporary of that size, in every FFT and element-wise pass, is
then zero-filled by the kernel one 4 KiB page at a time on first touch. That costs as much as
the pass itself. :func:`reuse_freed_memory` raises both thresholds, so freed arrays stay in the
process's heap and are reused.

Measured by ``scripts/bench_allocator.py`` (``scripts/results/bench_allocator.md``), at 12 MP
RGB in fresh processes:

- the per-region hyper-Laplacian on a 2 x 2 field takes 1.3-1.5x less time (1.7-1.8x before
  its loop reused its own arrays);
- the per-window Wiener takes 1.6x less;
- the FFT floor takes 1.7-2.2x less, so the multiples of the floor grow;
- the plan's estimates, calibrated on small arrays, hold at 12 MP: the default restore spends
  30-31 s of its 30 s budget, where without it the same plan spent 9 and 17 s;
- the process's peak resident memory is 2.2-2.8 GB either way (freed arrays it keeps are
  also missing from the available memory that later plans in the process see).

It is process-wide, so the library never calls it on its own. The ``torchdeblur`` command calls
it at start (:func:`torchdeblur.cli.entry`). A program that restores large photos may call it
once before the work.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import sys

__all__ = ["freed_memory_kept", "reuse_freed_memory"]

_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3
_LIMIT = 2**31 - 1
"""Both thresholds, bytes (the largest ``int`` mallopt takes): arrays up to 2 GiB come from the
heap, and free memory at its top is returned to the system once it exceeds 2 GiB."""


_kept = False


def freed_memory_kept() -> bool:
    """Whether :func:`reuse_freed_memory` took effect in this process (the plan's measured
    speeds depend on it, :func:`~torchdeblur.cost.speeds`)."""
    return _kept


def reuse_freed_memory() -> bool:
    """Raise glibc's mmap and trim thresholds for this process (see the module's docstring).

    Returns:
        ``True`` where both were set (Linux with glibc), ``False`` elsewhere (nothing changed).

    Example:
        >>> import torchdeblur as td
        >>> td.reuse_freed_memory()  # doctest: +SKIP
        True
    """
    global _kept
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):  # not glibc (e.g. musl has no mallopt)
        return False
    mallopt.argtypes = (ctypes.c_int, ctypes.c_int)
    mallopt.restype = ctypes.c_int
    set_now = bool(mallopt(_M_MMAP_THRESHOLD, _LIMIT)) and bool(mallopt(_M_TRIM_THRESHOLD, _LIMIT))
    _kept = _kept or set_now
    return set_now
