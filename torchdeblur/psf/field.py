"""`PSFField`: one blur kernel per cell of a grid over the image.

Convention:
    ``kernels`` has shape ``(gh, gw, k, k)`` (one field) or ``(B, gh, gw, k, k)`` (one field per
    image of a batch); ``k`` is odd and zero displacement sits on the centre pixel
    ``(k // 2, k // 2)``. Cell ``(i, j)`` of the ``gh x gw`` grid has its centre at
    ``(u, v) = ((j + 0.5) W / gw - 0.5, (i + 0.5) H / gh - 0.5)``: ``u`` is the column, ``v``
    the row, pixel centres at integers. Blurring with a kernel is true convolution:
    ``b(x) = sum_d K[c + d] I(x - d)``, so a kernel holds weight ``w`` at ``c + d`` where the
    camera motion moved the scene by ``d`` pixels.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field as dc_field, replace
from typing import Optional, Tuple

import torch

from .._check import check_finite, check_pair, check_type
from ..errors import InputTypeError, InputValueError, ShapeError, TorchDeblurWarning

SUM_TOLERANCE = 1e-3
"""Largest ``|sum - 1|`` of a kernel or of a set of time weights that passes without a warning.
Kernels and weights are used as given; one whose sum is off by more is warned about, as its
blur changes the image's brightness (by that fraction)."""


def cell_centres(image_size: Tuple[int, int], grid: Tuple[int, int], dtype=torch.float64, device=None) -> torch.Tensor:
    """Centres of the cells of a ``grid`` over an image, in pixels.

    Args:
        image_size: ``(H, W)``.
        grid: ``(gh, gw)``.

    Returns:
        ``(gh, gw, 2)`` tensor of ``(u, v)``: column then row.

    Example:
        >>> cell_centres((4, 6), (1, 2))[0].tolist()
        [[1.0, 1.5], [4.0, 1.5]]
    """
    (h, w), (gh, gw) = image_size, grid
    u = (torch.arange(gw, dtype=dtype, device=device) + 0.5) * w / gw - 0.5
    v = (torch.arange(gh, dtype=dtype, device=device) + 0.5) * h / gh - 0.5
    vv, uu = torch.meshgrid(v, u, indexing="ij")
    return torch.stack([uu, vv], dim=-1)


@dataclass(frozen=True)
class PSFField:
    """A spatially-variant PSF: one kernel per cell of a ``gh x gw`` grid.

    Attributes:
        kernels: ``(gh, gw, k, k)`` or ``(B, gh, gw, k, k)``, ``k`` odd, each kernel sums to 1.
        image_size: ``(H, W)`` of the image the field belongs to.
        paths: optional ``(gh, gw, S, 2)`` displacements ``(du, dv)`` in pixels of each cell
            centre over the exposure (``None`` for kernels that came from elsewhere).
        weights: optional ``(gh, gw, S)`` time weights of the path points (each row sums to 1).
        times: optional ``(gh, gw, S)`` time of each path point, seconds (rolling shutter shifts
            each row of cells).
        exposure: optional ``(t_start, t_end)`` in seconds.
        homographies: optional ``(gh, S, 3, 3)`` float64: per row of cells, the homographies
            ``H(t_s)`` its paths were made from (``t0`` = the row's window start, ``t0`` pixels
            to pixels at each of its ``times``); what the exact projective blur of the same
            motion warps by (:func:`~torchdeblur.forward.projective.field_projective_blur`).

    Convention:
        See the module docstring: odd ``k``, zero displacement on ``(k // 2, k // 2)``, true
        convolution, cell centres at ``((j + 0.5) W / gw - 0.5, (i + 0.5) H / gh - 0.5)``.
    """

    kernels: torch.Tensor
    image_size: Tuple[int, int]
    paths: Optional[torch.Tensor] = None
    weights: Optional[torch.Tensor] = None
    times: Optional[torch.Tensor] = None
    exposure: Optional[Tuple[float, float]] = None
    meta: dict = dc_field(default_factory=dict, compare=False, repr=False)
    homographies: Optional[torch.Tensor] = dc_field(default=None, compare=False, repr=False)

    def __post_init__(self):
        check_type(self.kernels, torch.Tensor, "kernels")
        object.__setattr__(self, "image_size", check_pair(self.image_size, "image_size"))
        k = self.kernels.detach()
        if k.ndim not in (4, 5):
            raise ShapeError(f"`kernels` must have shape (gh, gw, k, k) or (B, gh, gw, k, k), got {tuple(k.shape)}")
        if not k.is_floating_point():
            raise InputTypeError(f"`kernels` must be a floating-point tensor, got dtype {k.dtype}")
        if k.shape[-1] != k.shape[-2]:
            raise ShapeError(f"`kernels` must be square (k, k), got {tuple(k.shape[-2:])}")
        if k.shape[-1] % 2 == 0:
            raise ShapeError(
                f"`kernels` must have odd size k so that zero displacement sits on the centre pixel, got k={k.shape[-1]}; "
                "pad an even kernel with `PSFField.from_kernels`, which says where its centre goes"
            )
        # Two passes over the kernels: NaN and Inf propagate into the sums.
        sums = k.sum(dim=(-2, -1))
        if not bool(torch.isfinite(sums).all()):
            check_finite(k, "kernels")
        low = float(k.detach().amin()) if k.numel() else 0.0
        if low < 0:
            raise InputValueError(f"`kernels` must be non-negative, got minimum {low:.3g}")
        if bool((sums <= 0).any()):
            raise InputValueError("`kernels` must each have a positive sum, got an all-zero kernel")

    @classmethod
    def from_kernels(
        cls, kernels: torch.Tensor, image_size: Tuple[int, int], *, normalize: bool = False
    ) -> "PSFField":
        """Build a field from kernels that come from elsewhere (a measured PSF, a benchmark's).

        Args:
            kernels: ``(k, k)`` (one PSF for the whole image), ``(gh, gw, k, k)`` or
                ``(B, gh, gw, k, k)``. An even ``k`` is padded by one row and column at the
                bottom and right, which puts its centre at ``(k // 2, k // 2)``, the convention
                of :func:`scipy.ndimage.convolve` and scikit-image.
            image_size: ``(H, W)``.
            normalize: divide each kernel by its sum. Without it a kernel whose sum is off by
                more than :data:`SUM_TOLERANCE` (``1e-3``) is warned about and kept as it is (its blur
                changes brightness).

        Returns:
            PSFField.

        Raises:
            ShapeError, InputValueError: wrong shape; NaN, Inf or negative entries; all-zero kernel.

        Example:
            >>> f = PSFField.from_kernels(torch.ones(3, 3) / 9, (37, 53))
            >>> f.grid, f.kernel_size
            ((1, 1), 3)
        """
        check_type(kernels, torch.Tensor, "kernels")
        if kernels.ndim == 2:
            kernels = kernels[None, None]
        if kernels.ndim not in (4, 5):
            raise ShapeError(
                f"`kernels` must have shape (k, k), (gh, gw, k, k) or (B, gh, gw, k, k), got {tuple(kernels.shape)}"
            )
        if kernels.shape[-1] != kernels.shape[-2]:
            raise ShapeError(f"`kernels` must be square (k, k), got {tuple(kernels.shape[-2:])}")
        if kernels.shape[-1] % 2 == 0:
            kernels = torch.nn.functional.pad(kernels, (0, 1, 0, 1))
        if kernels.is_floating_point():
            check_finite(kernels, "kernels")
            # refuse before warning about the sums: a negative or all-zero kernel is an error,
            # and the "do not sum to 1" warning would only mislead (or, as an error, hide it)
            low = float(kernels.detach().amin()) if kernels.numel() else 0.0
            if low < 0:
                raise InputValueError(f"`kernels` must be non-negative, got minimum {low:.3g}")
            sums = kernels.sum(dim=(-2, -1), keepdim=True)
            if not bool(torch.isfinite(sums).all()):
                raise InputValueError(
                    f"`kernels` must have finite sums, got a sum that overflows {kernels.dtype}; normalise in float32 or float64"
                )
            if bool((sums <= 0).any()):
                raise InputValueError("`kernels` must each have a positive sum, got an all-zero kernel")
            if normalize:
                kernels = kernels / sums
            elif bool(((sums - 1).abs() > SUM_TOLERANCE).any()):
                worst = float((sums - 1).abs().max())
                warnings.warn(
                    f"`kernels` do not sum to 1 (largest deviation {worst:.3g}); the blur changes brightness. "
                    "Pass normalize=True to divide each kernel by its sum.",
                    TorchDeblurWarning,
                    stacklevel=2,
                )
        return cls(kernels=kernels, image_size=image_size)

    @property
    def grid(self) -> Tuple[int, int]:
        """``(gh, gw)``: rows and columns of the cell grid."""
        return tuple(self.kernels.shape[-4:-2])

    @property
    def kernel_size(self) -> int:
        """``k``, odd."""
        return int(self.kernels.shape[-1])

    @property
    def batched(self) -> bool:
        """Whether ``kernels`` carries a batch dimension ``(B, gh, gw, k, k)``."""
        return self.kernels.ndim == 5

    def centres(self) -> torch.Tensor:
        """Cell centres, ``(gh, gw, 2)`` as ``(u, v)`` pixels (float64)."""
        return cell_centres(self.image_size, self.grid, device=self.kernels.device)

    def to(self, *args, **kwargs) -> "PSFField":
        """A copy with ``kernels`` moved/cast as :meth:`torch.Tensor.to` (paths stay float64)."""
        return replace(self, kernels=self.kernels.to(*args, **kwargs))

    def is_uniform(self, tol: float = 0.0) -> bool:
        """Whether every kernel equals the first to within ``tol`` (largest absolute difference)."""
        k = self.kernels.reshape(*self.kernels.shape[:-4], -1, self.kernel_size, self.kernel_size)
        return bool((k - k[..., :1, :, :]).abs().max() <= tol)

    def plot(self, image: Optional[torch.Tensor] = None, path: Optional[str] = None, title: Optional[str] = None):
        """Draw the field: paths coloured by time over the image, and the kernel grid.

        Args:
            image: optional ``(C, H, W)`` or ``(H, W)`` tensor drawn under the paths.
            path: where to save the figure (PNG, PDF, ...); the figure is returned either way.
            title: figure title.

        Returns:
            matplotlib ``Figure`` with two axes: paths (left) and kernels (right).
        """
        from ..viz import plot_field

        return plot_field(self, image=image, path=path, title=title)


def field_kernels_for(field, x: torch.Tensor, name: str = "blurred") -> torch.Tensor:
    """The kernels of ``field`` as ``(B or 1, gh, gw, k, k)``, checked against an image batch.

    Args:
        field: should be a :class:`PSFField`.
        x: ``(B, C, H, W)`` the image it is applied to.
        name: the image's argument name, for the messages.

    Raises:
        InputTypeError: ``field`` is not a :class:`PSFField`.
        ShapeError: ``field.image_size != (H, W)``, or a batch of fields that is not ``B``.

    Example:
        >>> f = PSFField.from_kernels(torch.ones(2, 3, 5, 5) / 25, (37, 53))
        >>> field_kernels_for(f, torch.rand(4, 3, 37, 53)).shape
        torch.Size([1, 2, 3, 5, 5])
    """
    if not isinstance(field, PSFField):
        raise InputTypeError(
            f"`field` must be a PSFField, got {type(field).__name__}; build one with PSFField.from_kernels(kernels, image_size)"
        )
    b, _, h, w = x.shape
    if tuple(field.image_size) != (h, w):
        raise ShapeError(f"`field` was built for image_size (H, W) = {tuple(field.image_size)}, but `{name}` has (H, W) = {(h, w)}")
    kernels = field.kernels
    if kernels.ndim == 5 and kernels.shape[0] != b:
        raise ShapeError(f"`field.kernels` has a batch of {kernels.shape[0]} fields but `{name}` has {b} images")
    return kernels if kernels.ndim == 5 else kernels[None]
