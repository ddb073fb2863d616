"""The w-step of half-quadratic splitting: ``argmin_w |w|^alpha + (beta / 2) (w - v)^2`` per element.

References:
    D. Krishnan, R. Fergus, "Fast Image Deconvolution using Hyper-Laplacian Priors", NIPS 2009,
    section 3 (the analytic solutions for alpha = 1/2 and 2/3).
"""

from __future__ import annotations

import math

import torch

from .._check import check_int, check_positive, check_type
from ..errors import InputTypeError, InputValueError

__all__ = ["shrink", "threshold"]


def threshold(beta: float, alpha: float) -> float:
    """The smallest ``|v|`` that :func:`shrink` does not set to 0.

    For ``alpha < 1`` the minimiser jumps from 0 to ``w* = (2 (1 - alpha) / beta)^(1 / (2 - alpha))``
    where the non-zero stationary point starts to beat ``w = 0`` (both ``g(w*) = g(0)`` and
    ``g'(w*) = 0``), at ``|v| = w* + (alpha / beta) w*^(alpha - 1)``: for ``alpha = 2/3`` that is
    ``(2/3) 24^(1/4) beta^(-3/4)``, for ``alpha = 1/2`` ``(54^(1/3) / 4) (2 / beta)^(2/3)``
    (the L1/2 and L2/3 thresholds of Xu et al. 2012 and Cao, Sun, Xu 2013, in the
    ``(beta / 2)`` scaling). ``alpha = 1``: ``1 / beta``; ``alpha > 1``: 0.

    Example:
        >>> round(threshold(1.0, 2 / 3), 6), round(threshold(1.0, 0.5), 6), threshold(4.0, 1.0)
        (1.475576, 1.5, 0.25)
    """
    beta = check_positive(beta, "beta")
    alpha = check_positive(alpha, "alpha")
    if abs(alpha - 1.0) < 1e-12:
        return 1.0 / beta
    if alpha > 1.0:
        return 0.0
    jump = (2.0 * (1.0 - alpha) / beta) ** (1.0 / (2.0 - alpha))
    return jump + alpha / beta * jump ** (alpha - 1.0)


def _branch_half(a: torch.Tensor, beta: float) -> torch.Tensor:
    """``alpha = 1/2``, ``a`` above the threshold: with ``w = z^2`` the stationary points solve
    ``z^3 - a z + 1 / (2 beta) = 0``; its largest root (trigonometric form) is the minimum."""
    rho = (-3.0 / (4.0 * beta)) * torch.sqrt(3.0 / a) / a
    z = 2.0 * torch.sqrt(a / 3.0) * torch.cos(torch.acos(rho.clamp(-1.0, 1.0)) / 3.0)
    return z * z


def _branch_two_thirds(a: torch.Tensor, beta: float) -> torch.Tensor:
    """``alpha = 2/3``, ``a`` above the threshold (Krishnan and Fergus' analytic case): with
    ``w = z^3`` the stationary points solve the quartic ``z^4 - a z + c = 0``,
    ``c = 2 / (3 beta)``. Ferrari: ``(z^2 + m)^2 = 2 m (z + a / (4 m))^2`` for the positive
    root ``m`` of the resolvent cubic ``m^3 - c m - a^2 / 8 = 0``; above the threshold it has
    one real root, ``m = sqrt(c / 3) (q + 1 / q)`` with ``q = (rho + sqrt(rho^2 - 1))^(1/3)``,
    ``rho = 3 a^2 / (16 c) sqrt(3 / c) > 1`` (Cardano's cosh form). The minimum is the larger
    root of ``z^2 - sqrt(2m) z + m - a / (2 sqrt(2m)) = 0``."""
    c = 2.0 / (3.0 * beta)
    rho = (3.0 / (16.0 * c) * math.sqrt(3.0 / c)) * a * a
    q = (rho + torch.sqrt((rho * rho - 1.0).clamp(min=0.0))) ** (1.0 / 3.0)
    m = math.sqrt(c / 3.0) * (q + 1.0 / q)
    s = torch.sqrt(2.0 * m)
    z = 0.5 * (s + torch.sqrt((2.0 * (a / s - m)).clamp(min=0.0)))
    return z * z * z


def _shrink_newton(a: torch.Tensor, beta: torch.Tensor, alpha: float, iterations: int) -> torch.Tensor:
    """General ``alpha`` in ``(0, 2)``, ``a >= 0``: Newton on ``h(w) = alpha w^(alpha-1) + beta (w - a)``.

    ``alpha < 1``: ``h`` is convex and increasing right of ``w_bar = (alpha (1 - alpha) / beta)
    ^ (1 / (2 - alpha))``; from ``w = a`` (where ``h > 0``) Newton descends monotonically to the
    local minimum, which is kept where it exists and beats ``w = 0``. ``1 < alpha < 2``: the
    problem is convex, ``h`` concave and increasing from ``h(0) = -beta a``; after one step from
    ``a`` (clamped into ``(0, a]``) the iterates rise monotonically to the root."""
    tiny = torch.finfo(a.dtype).tiny
    if alpha < 1.0:
        w_bar = (alpha * (1.0 - alpha) / beta) ** (1.0 / (2.0 - alpha))
        w_bar = w_bar * torch.ones_like(a)
        w = a.clone()
        for _ in range(iterations):
            wc = w.clamp(min=tiny ** 0.5)
            h = alpha * wc ** (alpha - 1.0) + beta * (wc - a)
            dh = alpha * (alpha - 1.0) * wc ** (alpha - 2.0) + beta
            w = torch.maximum(w - h / dh.clamp(min=tiny), w_bar)
        # no root right of w_bar (or a <= w_bar): g increases on (0, inf) and the test fails
        better = w ** alpha + beta * w * (0.5 * w - a) < 0
        return torch.where(better, w, torch.zeros_like(a))
    w = a.clone()
    for i in range(iterations):
        wc = w.clamp(min=tiny ** 0.5)
        h = alpha * wc ** (alpha - 1.0) + beta * (wc - a)
        dh = alpha * (alpha - 1.0) * wc ** (alpha - 2.0) + beta
        w = (w - h / dh).clamp(min=0.0)
        w = torch.minimum(w, a)
    return torch.where(a > 0, w, torch.zeros_like(a))


def shrink(v: torch.Tensor, beta: float, alpha: float = 2.0 / 3.0, *, iterations: int = 12) -> torch.Tensor:
    """The w-step: ``argmin_w |w|^alpha + (beta / 2) (w - v)^2`` for every element of ``v``.

    Closed forms: ``alpha = 1``: soft threshold ``sign(v) max(|v| - 1 / beta, 0)``;
    ``alpha = 1/2``: the largest root of a cubic (trigonometric form); ``alpha = 2/3``: the
    larger positive root of the quartic ``z^4 - |v| z + 2 / (3 beta)`` (``w = z^3``) by
    Ferrari's resolvent (Krishnan and Fergus' analytic solution); ``alpha = 2``:
    ``beta v / (beta + 2)``. For ``alpha < 1`` the non-zero stationary point is compared with
    ``w = 0`` (the problem is not convex; the minimiser jumps from 0 at a threshold). Other
    ``alpha`` in ``(0, 2]``: ``iterations`` safeguarded Newton steps, then the same choice.

    Args:
        v: tensor of any shape, float32 or float64 (the gradients ``dx * x``).
        beta: penalty weight ``> 0`` (a number).
        alpha: exponent of the prior, ``0 < alpha <= 2``.
        iterations: Newton steps for ``alpha`` without a closed form.

    Returns:
        ``w`` like ``v``, with ``sign(w) = sign(v)`` and ``|w| <= |v|``.

    Raises:
        InputValueError: ``alpha`` outside ``(0, 2]``, ``beta <= 0``, NaN in ``v``.

    References:
        D. Krishnan, R. Fergus, "Fast Image Deconvolution using Hyper-Laplacian Priors",
        NIPS 2009, section 3.

    Example:
        >>> v = torch.tensor([-2.0, -0.1, 0.0, 0.3, 2.0], dtype=torch.float64)
        >>> shrink(v, 4.0, alpha=1.0).tolist()
        [-1.75, -0.0, 0.0, 0.04999999999999999, 1.75]
        >>> shrink(v, 4.0, alpha=2/3)[[1, 4]].tolist()  # small values go to 0, large ones shrink
        [0.0, 1.8645888620646502]
    """
    check_type(v, torch.Tensor, "v")
    if not v.is_floating_point():
        raise InputTypeError(f"`v` must be a floating-point tensor, got dtype {v.dtype}")
    alpha = check_positive(alpha, "alpha")
    if alpha > 2.0:
        raise InputValueError(f"`alpha` must be in (0, 2] (a sparse prior has alpha < 1; 2 is Gaussian), got {alpha}")
    beta = check_positive(beta, "beta")
    iterations = check_int(iterations, "iterations", minimum=1)
    if bool(torch.isnan(v).any()):
        raise InputValueError("`v` must not hold NaN")
    return _shrink(v, beta, alpha, iterations)


def _shrink(v: torch.Tensor, beta: float, alpha: float, iterations: int = 12, out=None) -> torch.Tensor:
    """:func:`shrink` without the checks (the solver's inner loop); ``out``: a tensor like ``v``
    (``v`` itself included) to write the result into, so that the loop reuses its memory
    (a fresh 12 MP array costs more in page faults than the shrinkage itself)."""
    if abs(alpha - 1.0) < 1e-12:
        sign = torch.sign(v)
        return torch.abs(v, out=out).sub_(1.0 / beta).clamp_(min=0.0).mul_(sign)
    if abs(alpha - 2.0) < 1e-12:
        return torch.mul(v, beta / (beta + 2.0), out=out)
    beta_t = torch.tensor(beta, dtype=v.dtype, device=v.device)
    if alpha > 1.0:
        return torch.mul(torch.sign(v), _shrink_newton(v.abs(), beta_t, alpha, iterations), out=out)
    t = threshold(beta, alpha)
    keep = torch.gt(v, t).logical_or_(torch.lt(v, -t))  # |v| > t, without a full-size float |v|
    sub = v[keep]
    if abs(alpha - 0.5) < 1e-12 or abs(alpha - 2.0 / 3.0) < 1e-12:
        # closed form on the elements above the threshold only (the rest are 0): most image
        # gradients are below it, so this is several times faster than evaluating everywhere
        values = (_branch_half if alpha < 0.6 else _branch_two_thirds)(sub.abs(), beta) * torch.sign(sub)
    else:
        values = _shrink_newton(sub.abs(), beta_t, alpha, iterations) * torch.sign(sub)
    out = torch.zeros_like(v) if out is None else out.zero_()
    out[keep] = values
    return out
