"""Image-batch checks shared by the forward models, each one pass over the data."""

from __future__ import annotations

import torch

from ._check import as_image_batch, check_type
from .errors import InputValueError


def compute_dtype(dtype: torch.dtype) -> torch.dtype:
    """float32 and float64 are kept; half precisions are computed in float32."""
    return dtype if dtype in (torch.float32, torch.float64) else torch.float32


def image_batch(x, name: str):
    """:func:`as_image_batch` with a one-pass finiteness test: NaN/Inf make the sum non-finite;
    only then (or on overflow) the full count of :func:`check_finite` runs for the message."""
    check_type(x, torch.Tensor, name)
    if x.is_floating_point() and x.ndim in (2, 3, 4) and bool(torch.isfinite(x.sum(dtype=torch.float64))):
        if x.ndim == 4:
            return x, lambda y: y
        if x.ndim == 3:
            return x.unsqueeze(0), lambda y: y.squeeze(0)
        return x[None, None], lambda y: y[0, 0]
    return as_image_batch(x, name)


def finite_or_raise(y: torch.Tensor, what: str) -> torch.Tensor:
    """Return ``y`` if it is finite (one-pass test), else raise naming what made it overflow."""
    if bool(torch.isfinite(y.sum(dtype=torch.float64))) or bool(torch.isfinite(y).all()):
        return y
    raise InputValueError(
        f"the result overflowed {y.dtype} (Inf/NaN): {what} too large for this dtype; scale them down "
        "(kernels and time weights normally sum to 1) or use float64"
    )
