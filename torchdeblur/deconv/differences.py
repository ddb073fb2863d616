"""Finite differences of images and the total variation's curvature, band by band.

Forward differences with a Neumann border and their exact transpose (the total-variation and
hyper-Laplacian solvers' gradients), and ``div(grad x / |grad x|)``, the curvature that
Richardson-Lucy's total-variation term puts in its update's denominator (Dey et al. 2006;
:mod:`~torchdeblur.deconv.richardson_lucy`, a burst's :mod:`~torchdeblur.pipeline.burst`).
"""

from __future__ import annotations

from typing import Tuple

import torch
import torch.nn.functional as F

from .._check import recorded

__all__ = ["TV_CHUNK", "TV_EPSILON", "forward_differences", "forward_differences_adjoint", "total_variation_curvature"]

TV_EPSILON = 1e-3
"""Smoothing of ``|grad x|`` in Richardson-Lucy's total-variation term, in image units (a model
parameter, like a Huber threshold, not a rounding guard): ``|grad x| = sqrt(dx^2 + dy^2 +
TV_EPSILON^2)``. Not the same model as :data:`~torchdeblur.deconv.total_variation.TV_SMOOTHING`:
here the curvature enters a multiplicative update's denominator (Dey et al. 2006 use a value
near zero), there the weights of a quadratic majoriser, which a larger smoothing keeps
well conditioned."""

TV_CHUNK = 2**20
"""Pixels per channel (a band of whole rows) at a time in :func:`total_variation_curvature`."""


def forward_differences(z: torch.Tensor) -> Tuple[torch.Tensor, torch.Tensor]:
    """``(dx, dy)``: forward differences along the last two dimensions, zero on the last column/row (Neumann)."""
    dx = torch.zeros_like(z)
    dy = torch.zeros_like(z)
    dx[..., :, :-1] = z[..., :, 1:] - z[..., :, :-1]
    dy[..., :-1, :] = z[..., 1:, :] - z[..., :-1, :]
    return dx, dy


def forward_differences_adjoint(px: torch.Tensor, py: torch.Tensor) -> torch.Tensor:
    """``D^T (px, py)``, the transpose of :func:`forward_differences` (minus the divergence).

    Example:
        >>> z, p, q = torch.rand(3, 5, 6, dtype=torch.float64).unbind(0)
        >>> dx, dy = forward_differences(z)
        >>> lhs = (dx * p).sum() + (dy * q).sum()
        >>> bool(torch.isclose(lhs, (z * forward_differences_adjoint(p, q)).sum()))
        True
    """
    px = px.clone()
    py = py.clone()
    px[..., :, -1] = 0
    py[..., -1, :] = 0
    out = -px - py
    out[..., :, 1:] += px[..., :, :-1]
    out[..., 1:, :] += py[..., :-1, :]
    return out


def total_variation_curvature(x: torch.Tensor, epsilon: float = TV_EPSILON) -> torch.Tensor:
    """``div(grad x / |grad x|)`` over the last two dimensions (forward differences, Neumann border).

    Example:
        >>> x = torch.zeros(1, 1, 5, 6, dtype=torch.float64); x[..., 2:, :] = 1.0   # a step
        >>> total_variation_curvature(x).abs().sum(-1).squeeze().round(decimals=3)   # on the step
        tensor([0., 6., 6., 0., 0.], dtype=torch.float64)
    """
    # -D^T (dx / |grad|, dy / |grad|) written out: the last column of px and row of py are zero
    if recorded(x):
        dx = F.pad(torch.diff(x, dim=-1), (0, 1))
        dy = F.pad(torch.diff(x, dim=-2), (0, 0, 0, 1))
        inv = torch.rsqrt(dx * dx + dy * dy + epsilon**2)
        px, py = dx * inv, dy * inv
        out = px + py
        out[..., :, 1:] -= px[..., :, :-1]
        out[..., 1:, :] -= py[..., :-1, :]
        return out
    # the same operations, band of rows by band of rows (:data:`TV_CHUNK`): the output and four
    # band-sized temporaries, where whole ones were four more full-size arrays (150 MB each for a
    # 12 MP photo, each page-faulted in); a band reads one row above and below it
    h = x.shape[-2]
    rows = max(1, TV_CHUNK // max(1, x.shape[-1]))
    if rows >= h:
        return _curvature_of(x, epsilon)
    out = torch.empty_like(x)
    for r0 in range(0, h, rows):
        r1 = min(r0 + rows, h)
        lo = max(r0 - 1, 0)  # the band's own last row is right only where it is the image's (Neumann)
        out[..., r0:r1, :] = _curvature_of(x[..., lo:min(r1 + 1, h), :], epsilon)[..., r0 - lo:r1 - lo, :]
    return out


def _curvature_of(x: torch.Tensor, epsilon: float) -> torch.Tensor:
    """:func:`total_variation_curvature` of ``x`` as a whole, four arrays of its size."""
    dx = torch.zeros_like(x)
    torch.sub(x[..., :, 1:], x[..., :, :-1], out=dx[..., :, :-1])
    dy = torch.zeros_like(x)
    torch.sub(x[..., 1:, :], x[..., :-1, :], out=dy[..., :-1, :])
    inv = dx * dx
    inv.add_(torch.mul(dy, dy, out=torch.empty_like(x))).add_(epsilon**2).rsqrt_()
    dx.mul_(inv)
    dy.mul_(inv)
    out = torch.add(dx, dy, out=inv)
    out[..., :, 1:] -= dx[..., :, :-1]
    out[..., 1:, :] -= dy[..., :-1, :]
    return out
