"""Clipped pixels: which observations a deconvolver may trust.

A lamp or a window is brighter than the sensor's white; its blurred streak is clipped at the
largest value the file holds. A clipped pixel is not the blur of the scene (``k * x`` is larger
than what was recorded), so a data term that fits it pulls the estimate down around every
highlight and the error spreads as ringing. Whyte, Sivic and Zisserman (IJCV 2014) show that
discarding the clipped pixels is not enough: the latent pixels brighter than white are then
estimated from the few unclipped observations around them, badly, and *their* error rings
through every observation they reach. The mask here discards the clipped observations and a
thin rim around them (:data:`SATURATION_DILATION`: JPEG's ringing and the soft shoulder of a
clipped edge); the remaining data constrain the rest of the image, the prior fills the
highlights. Dilating by the PSF's whole reach, as their analysis suggests, measured worse on
the synthetic highlight of ``tests/test_saturation.py`` (a lamp 8x white, Richardson-Lucy, 50
iterations; RMS error within 30 px of it, blurred input 0.081): k = 15: no mask 0.096, rim 0
px 0.085, 2 px 0.052, 4 px 0.063, the support radius (7 px) 0.078; k = 41: no mask 0.061,
2 px 0.063, 8 px 0.163, 20 px 0.213 (those with the mask dropping the observations; the lower
bounds, now used, give 0.069 at k = 15, 2 px). Their smooth clipped model ``R(A x)`` alone
reached 0.068 at k = 15.

Each deconvolver uses the mask in its own data term. The per-region hyper-Laplacian and
Wiener drop the masked observations (``sum_i m_i (k * x - y)_i^2``; the hyper-Laplacian by the
missing-data rule: a dropped observation is replaced by the blur of the current estimate, as
the unknown border beyond the photo is). Richardson-Lucy and the hyper-Laplacian's operator
solver keep them as what they are, lower bounds (Whyte et al.'s clipped forward model with a
hard clip): in the data term only where the estimate's blur falls below the clipped value
(Richardson-Lucy's ratio ``max(y / A x, 1)`` there). Dropped outright, they left the operator
solver's bright areas unconstrained and wrong on a scene whose pixels at 0.975 were white, not
clipped (``torchdeblur demo``: 24.6 against 31.0 dB without the mask, 30.9 with the bounds).

References:
    O. Whyte, J. Sivic, A. Zisserman, "Deblurring shaken and partially saturated images",
    International Journal of Computer Vision 110(2), 2014.
"""

from __future__ import annotations

from typing import Optional, Union

import torch

from .._check import check_int, check_positive
from ..errors import InputValueError

__all__ = ["SATURATION_DILATION", "SATURATION_LEVEL", "SATURATION_CHOICES", "dilate", "saturation_mask"]

SATURATION_DILATION = 2
"""Pixels around every clipped pixel that are discarded with it (see the module docstring)."""

SATURATION_LEVEL = 0.975
"""Value from which ``saturation="auto"`` takes a pixel as clipped, in the deconvolver's units
(``[0, 1]``): sRGB-encoded 0.99 is 0.977 in linear light, so one level serves encoded and
linearised images (JPEG's ringing near a clipped edge stays within the dilation)."""

SATURATION_CHOICES = ("auto", "off")
"""Names ``saturation`` takes besides a level in ``(0, 1]``: ``"auto"`` (:data:`SATURATION_LEVEL`)
or ``"off"`` (every pixel trusted, the plain data term)."""


def saturation_mask(
    y: torch.Tensor,
    saturation: Union[str, float, None, torch.Tensor],
    radius: int = SATURATION_DILATION,
) -> Optional[torch.Tensor]:
    """The observations to trust: ``(B, 1, H, W)`` of 1 and 0, or ``None`` where none is clipped.

    A pixel is clipped where any channel reaches the level; the clipped pixels are dilated by
    ``radius`` (a square of side ``2 radius + 1``) and set to 0.

    Args:
        y: ``(B, C, H, W)`` observed image.
        saturation: ``"auto"`` (:data:`SATURATION_LEVEL`), a level in ``(0, 1]``, ``"off"``
            / ``None`` (no mask), or a mask already made of ``y`` (``(B, 1, H, W)``, 1 =
            trusted): returned as it is, cast to ``y``'s dtype and device (a caller that needs
            the mask more than once makes it once).
        radius: dilation, pixels, ``>= 0`` (default :data:`SATURATION_DILATION`).

    Returns:
        ``(B, 1, H, W)`` in the dtype of ``y`` (1 = trusted), or ``None`` when nothing is
        clipped or ``saturation`` is off.

    Raises:
        InputValueError: an unknown name or a level outside ``(0, 1]``.

    Example:
        >>> y = torch.zeros(1, 1, 5, 7); y[..., 2, 3] = 1.0
        >>> saturation_mask(y, "auto", 1)[0, 0].int()
        tensor([[1, 1, 1, 1, 1, 1, 1],
                [1, 1, 0, 0, 0, 1, 1],
                [1, 1, 0, 0, 0, 1, 1],
                [1, 1, 0, 0, 0, 1, 1],
                [1, 1, 1, 1, 1, 1, 1]], dtype=torch.int32)
    """
    if isinstance(saturation, torch.Tensor):
        b, _, h, w = y.shape
        if tuple(saturation.shape) != (b, 1, h, w):
            raise InputValueError(f"a `saturation` mask must have shape (B, 1, H, W) = {(b, 1, h, w)}, got "
                                  f"{tuple(saturation.shape)}")
        return saturation.to(dtype=y.dtype, device=y.device)
    if saturation is None or saturation == "off":
        return None
    if isinstance(saturation, str):
        if saturation != "auto":
            raise InputValueError(f"`saturation` must be 'auto', 'off', None or a level in (0, 1], got {saturation!r}")
        level = SATURATION_LEVEL
    else:
        level = check_positive(saturation, "saturation")
        if level > 1.0:
            raise InputValueError(f"`saturation` (the clipping level) must be in (0, 1], got {level}")
    radius = check_int(radius, "radius", minimum=0)
    clipped = (y >= level).any(dim=1, keepdim=True)
    if not bool(clipped.any()):
        return None
    return (~dilate(clipped, radius)).to(y.dtype)


def dilate(mask: torch.Tensor, radius: int) -> torch.Tensor:
    """``mask`` ``(..., H, W)`` bool grown by a square of side ``2 radius + 1`` (nothing beyond the
    border): max pooling at stride 1, as shifted ORs of bytes, along the rows and then the columns.
    At 12 MP and radius 2, 0.012 s where :func:`torch.nn.functional.max_pool2d` on floats took 0.42 s.

    Example:
        >>> m = torch.zeros(1, 1, 3, 6, dtype=torch.bool); m[..., 1, 0] = True
        >>> dilate(m, 1)[0, 0].int()
        tensor([[1, 1, 0, 0, 0, 0],
                [1, 1, 0, 0, 0, 0],
                [1, 1, 0, 0, 0, 0]], dtype=torch.int32)
    """
    for dim in (-1, -2):
        grown = mask.clone()
        n = mask.shape[dim]
        for s in range(1, min(radius, n - 1) + 1):
            grown.narrow(dim, s, n - s).logical_or_(mask.narrow(dim, 0, n - s))
            grown.narrow(dim, 0, n - s).logical_or_(mask.narrow(dim, s, n - s))
        mask = grown
    return mask
