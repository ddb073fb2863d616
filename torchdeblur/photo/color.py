"""sRGB encoding and linear light (IEC 61966-2-1).

Blur is a sum of light: ``b(x) = sum_s w_s I(x - d_s)`` holds for the light that reached the
sensor, not for the encoded values of a JPEG or PNG. A photo read from such a file is
linearised (:func:`srgb_to_linear`), deblurred, and re-encoded (:func:`linear_to_srgb`).

Both curves are the exact piecewise ones of the standard (a linear toe, then a 2.4 power),
elementwise, differentiable, in the dtype and on the device of their input.
"""

from __future__ import annotations

from typing import Optional, Union

import torch

from .._check import check_float_tensor, recorded
from ..errors import InputValueError

__all__ = ["LINEAR_CHOICES", "SRGB_THRESHOLD", "describe_linear", "linear_to_srgb", "resolve_linear", "srgb_to_linear"]

SRGB_THRESHOLD = 0.04045
"""Encoded value where the sRGB curve leaves its linear toe (``12.92 * 0.0031308``)."""

_LINEAR_THRESHOLD = 0.0031308
_A = 0.055
_GAMMA = 2.4
_TOE = 12.92

LINEAR_CHOICES = ("auto", True, False)
"""Values of ``linear`` in :func:`torchdeblur.restore`, :func:`torchdeblur.deblur` and
:class:`torchdeblur.Deblur` (see :func:`resolve_linear`)."""


def srgb_to_linear(encoded: torch.Tensor) -> torch.Tensor:
    """Linear light from sRGB-encoded values (IEC 61966-2-1), elementwise.

    ``c / 12.92`` for ``c <= 0.04045``, ``((c + 0.055) / 1.055) ** 2.4`` above. Values below 0
    follow the odd extension (``-f(-c)``) so that noise around black stays unbiased and the
    curve is invertible on the whole line; above 1 the power goes on.

    Args:
        encoded: any shape, floating point.

    Returns:
        Linear values, the shape, dtype and device of ``encoded``.

    Raises:
        InputTypeError: not a floating-point tensor.

    Example:
        >>> srgb_to_linear(torch.tensor([0.0, 0.04045, 0.5, 1.0], dtype=torch.float64)).round(decimals=6)
        tensor([0.0000, 0.0031, 0.2140, 1.0000], dtype=torch.float64)
    """
    check_float_tensor(encoded, "encoded")
    mag = encoded.abs()
    # unrecorded: the same values, bit for bit, in place, three new arrays where the graph makes eight
    # (a 12 MP RGB photo: 0.82 -> 0.32 s to linear, 0.67 -> 0.32 s back, 2 threads; each is fresh memory)
    if not recorded(encoded):
        toe = mag <= SRGB_THRESHOLD
        out = mag.clamp_min(SRGB_THRESHOLD).add_(_A).div_(1.0 + _A).pow_(_GAMMA)
        return torch.where(toe, mag.div_(_TOE), out, out=out).copysign_(encoded)
    # the power branch is evaluated on max(mag, threshold) so its gradient stays finite in the toe
    power = ((mag.clamp_min(SRGB_THRESHOLD) + _A) / (1.0 + _A)) ** _GAMMA
    out = torch.where(mag <= SRGB_THRESHOLD, mag / _TOE, power)
    return torch.copysign(out, encoded)


def linear_to_srgb(linear: torch.Tensor) -> torch.Tensor:
    """sRGB-encoded values from linear light (IEC 61966-2-1), the inverse of :func:`srgb_to_linear`.

    ``12.92 l`` for ``l <= 0.0031308``, ``1.055 l ** (1 / 2.4) - 0.055`` above; odd below 0.

    Args:
        linear: any shape, floating point.

    Returns:
        Encoded values, the shape, dtype and device of ``linear`` (not clipped).

    Raises:
        InputTypeError: not a floating-point tensor.

    Example:
        >>> x = torch.linspace(-0.1, 1.1, 7, dtype=torch.float64)
        >>> bool(torch.allclose(srgb_to_linear(linear_to_srgb(x)), x))
        True
    """
    check_float_tensor(linear, "linear")
    mag = linear.abs()
    if not recorded(linear):  # in place, the same values bit for bit (see srgb_to_linear)
        toe = mag <= _LINEAR_THRESHOLD
        out = mag.clamp_min(_LINEAR_THRESHOLD).pow_(1.0 / _GAMMA).mul_(1.0 + _A).sub_(_A)
        return torch.where(toe, mag.mul_(_TOE), out, out=out).copysign_(linear)
    power = (1.0 + _A) * mag.clamp_min(_LINEAR_THRESHOLD) ** (1.0 / _GAMMA) - _A
    out = torch.where(mag <= _LINEAR_THRESHOLD, mag * _TOE, power)
    return torch.copysign(out, linear)


def resolve_linear(linear: Union[str, bool], info=None) -> bool:
    """Whether to linearise an image before deblurring (and re-encode it after).

    Args:
        linear: ``True`` (the values are sRGB-encoded: linearise them), ``False`` (deblur the
            values as they are), or ``"auto"``: linearise where ``info`` (the
            :class:`~torchdeblur.io.PhotoInfo` of :func:`~torchdeblur.io.read_image`) says the
            file is sRGB-encoded (8- or 16-bit JPEG, PNG, TIFF without a linear tag); a tensor
            given without ``info`` is taken as linear already (a raw image, a rendered or
            synthetic one), so ``"auto"`` leaves it as it is.
        info: the photo's :class:`~torchdeblur.io.PhotoInfo`, or ``None``.

    Returns:
        ``True`` to linearise.

    Raises:
        InputValueError: ``linear`` not one of :data:`LINEAR_CHOICES`.

    Example:
        >>> from torchdeblur.io import PhotoInfo
        >>> resolve_linear("auto", PhotoInfo(bits=8)), resolve_linear("auto", None), resolve_linear(True)
        (True, False, True)
    """
    if isinstance(linear, bool):
        return linear
    if linear != "auto":
        raise InputValueError(f"`linear` must be 'auto', True or False, got {linear!r}")
    return info is not None and not getattr(info, "linear", False)


def describe_linear(linearised: bool, info: Optional[object] = None) -> str:
    """One line for a plan or a report: in which values the image was deblurred."""
    if linearised:
        return "colour: sRGB-encoded input linearised (IEC 61966-2-1), deblurred in linear light, re-encoded"
    if info is not None and getattr(info, "linear", False):
        return "colour: the file is tagged linear; deblurred as read"
    return "colour: values deblurred as given (taken as linear light; pass linear=True for sRGB-encoded tensors)"
