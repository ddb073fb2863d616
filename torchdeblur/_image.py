"""Image-batch checks shared by the forward models, each one pass over the data."""

from __future__ import annotations

import torch

from ._check import as_image_batch, check_type
from .errors import InputValueError


def compute_dtype(dtype: torch.dtype) -> torch.dtype:
    """float32 and float64 are kept; half precisions are computed in float32."""
    return dtype if dtype in (torch.float32, torch.float64) else torch.float32


def all_finite(x: torch.Tensor) -> bool:
    """Whether a floating-point tensor holds no NaN/Inf, in one pass: its minimum and maximum
    (``torch.aminmax`` propagates NaN). At 12 MP RGB float32 on 2 CPU threads it takes 24 ms,
    against 320 ms for a float64 sum and 510 ms for ``torch.isfinite(x).all()``."""
    if x.numel() == 0:
        return True
    lo, hi = torch.aminmax(x)
    return bool(torch.isfinite(lo) & torch.isfinite(hi))


def image_batch(x, name: str):
    """:func:`as_image_batch` with a one-pass finiteness test (:func:`all_finite`); only when it
    fails does the full count of :func:`check_finite` run for the message."""
    check_type(x, torch.Tensor, name)
    if x.is_floating_point() and x.ndim in (2, 3, 4) and all_finite(x):
        if x.ndim == 4:
            return x, lambda y: y
        if x.ndim == 3:
            return x.unsqueeze(0), lambda y: y.squeeze(0)
        return x[None, None], lambda y: y[0, 0]
    return as_image_batch(x, name)


def finite_or_raise(y: torch.Tensor, what: str) -> torch.Tensor:
    """Return ``y`` if it is finite (:func:`all_finite`), else raise naming what made it overflow."""
    if all_finite(y):
        return y
    raise InputValueError(
        f"the result overflowed {y.dtype} (Inf/NaN): {what} too large for this dtype; scale them down "
        "(kernels and time weights normally sum to 1) or use float64"
    )
