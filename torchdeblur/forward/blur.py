"""The forward model: spatially-variant blur (efficient filter flow) and the exact projective blur.

:func:`spatially_variant_blur` applies a :class:`~torchdeblur.field.PSFField` (one PSF per cell
of a ``gh x gw`` grid) to an image by *efficient filter flow* (Hirsch et al. 2010), also known
as product convolution (Nagy and O'Leary 1998): a partition of unity of smooth, overlapping
windows ``w_ij`` centred on the cell centres splits the image into pieces; each piece is
convolved with its cell's PSF and the results are added::

    b = sum_ij K_ij * (w_ij . x)

Inside a window the PSF is its cell's; between two cell centres it is the windows' blend of the
neighbouring PSFs, so the field varies smoothly and no seams appear. The operator is linear;
:func:`spatially_variant_blur_adjoint` is its exact adjoint (a shipped test checks
``<A x, y> = <x, A^T y>`` to rounding). :func:`projective_blur` is the exact model the PSFs
approximate: the average of the sharp image warped by each homography of the exposure.

Both run on :class:`~torchdeblur.engine.FieldOperator`, the package's one tile driver (cost
bounded by chunks of tiles, kernel support measured, spectra cached); the windows live in
:mod:`torchdeblur.windows` and the exact reference in :mod:`torchdeblur.projective` (both
re-exported here).

Accuracy: the windows weight the *input*, so each source pixel spreads by (a blend of) its
cells' PSFs, as its light does; with hat windows the error against :func:`projective_blur`
falls as the square of the cell size. One term does not: kernels that sum to 1 conserve flux,
whereas a warp conserves radiance, so the two differ by the homography's area change
``|det d(H p)/dp| = det H / w(p)^3`` (about 1 % near the edge of a 1024 px image after 0.02
rad about x or y at ``f = 3000`` px). Weighting each path point of a cell's kernel by it
removes that floor (``scripts/blur_fidelity.py``: 57.7 -> 64.4 dB at 6 x 8 cells).

Convention:
    Images are ``(B, C, H, W)``; ``u`` is the column, ``v`` the row, pixel centres at integers.
    Kernels are ``(gh, gw, k, k)`` or ``(B, gh, gw, k, k)``, ``k`` odd, zero displacement on
    ``(k // 2, k // 2)``; blurring is true convolution ``b(x) = sum_d K[c + d] I(x - d)``.
    Cell ``(i, j)`` has its centre at ``((j + 0.5) W / gw - 0.5, (i + 0.5) H / gh - 0.5)``.
    A homography ``H`` maps ``t0`` pixels to ``t`` pixels, so the image recorded at ``t`` is
    ``I_t(x) = I_t0(H^-1 x)``.

References:
    M. Hirsch, S. Sra, B. Schoelkopf, S. Harmeling, "Efficient filter flow for space-variant
    multiframe blind deconvolution", CVPR 2010.
    J. G. Nagy, D. P. O'Leary, "Restoring images degraded by spatially variant blur",
    SIAM J. Sci. Comput. 19(4), 1998.
"""

from __future__ import annotations

import torch

from .._check import check_choice, check_finite
from .._image import compute_dtype, finite_or_raise, image_batch
from .engine import FFT_FROM_KERNEL_SIZE, METHODS, FieldOperator
from ..errors import InputTypeError, InputValueError, ShapeError
from ..psf.field import PSFField
from .projective import projective_blur
from .windows import BORDER_TYPES, WINDOWS, AxisWindows, border_index, partition_windows

__all__ = [
    "BORDER_TYPES",
    "WINDOWS",
    "AxisWindows",
    "partition_windows",
    "border_index",
    "FFT_FROM_KERNEL_SIZE",
    "spatially_variant_blur",
    "spatially_variant_blur_adjoint",
    "projective_blur",
    "SpatiallyVariantBlur",
]


def _prepare(image, field, border_type, window, overlap, method, name):
    check_choice(border_type, BORDER_TYPES, "border_type")
    check_choice(method, METHODS, "method")
    x, restore = image_batch(image, name)
    if not isinstance(field, PSFField):
        raise InputTypeError(
            f"`field` must be a PSFField, got {type(field).__name__}; build one with PSFField.from_kernels(kernels, image_size)"
        )
    b, _, h, w = x.shape
    if tuple(field.image_size) != (h, w):
        raise ShapeError(
            f"`field` was built for image_size (H, W) = {tuple(field.image_size)}, but `{name}` has (H, W) = {(h, w)}"
        )
    kernels = field.kernels
    check_finite(kernels, "field.kernels")
    if bool((kernels < 0).any()):
        raise InputValueError(f"`field.kernels` must be non-negative, got minimum {float(kernels.min()):.3g}")
    if kernels.ndim == 5:
        if kernels.shape[0] != b:
            raise ShapeError(
                f"`field.kernels` has a batch of {kernels.shape[0]} fields (B, gh, gw, k, k) = {tuple(kernels.shape)}, "
                f"but `{name}` has a batch of {b} images; pass one field per image or an unbatched (gh, gw, k, k) field"
            )
    else:
        kernels = kernels[None]
    cdtype = compute_dtype(x.dtype)
    x = x.to(cdtype)
    kernels = kernels.to(device=x.device, dtype=cdtype)
    if not bool(torch.isfinite(kernels).all()):
        raise InputValueError(
            f"`field.kernels` do not fit in {cdtype} (largest {float(field.kernels.abs().max()):.3g}), the image's "
            "compute dtype; scale them (kernels normally sum to 1) or pass a float64 image"
        )
    partition_windows(1, 1, window=window, overlap=overlap)  # validates window and overlap
    op = FieldOperator(kernels, (h, w), window=window, overlap=overlap, dtype=cdtype, device=x.device, method=method)
    return x, restore, op, image.dtype


def spatially_variant_blur(
    image: torch.Tensor,
    field: PSFField,
    border_type: str = "reflect",
    window: str = "hat",
    overlap: float = 1.0,
    method: str = "auto",
) -> torch.Tensor:
    """Blur an image with a spatially-variant PSF field by efficient filter flow.

    ``b = sum_ij K_ij * (w_ij . P x)``: ``P`` extends the image beyond its border
    (``border_type``, once for the whole image), ``w_ij`` are the products of the 1-D windows
    of :func:`partition_windows` (a smooth partition of unity centred on the cell centres),
    ``*`` is true convolution with cell ``(i, j)``'s kernel, and the sum is cropped to the
    image. Each window's support is cut out as a tile and convolved with its kernel: directly
    (kornia ``filter2d``) for small kernels, by FFT at fast sizes for large ones; the results
    are overlap-added. Tiles of the same FFT size (the interior ones; edge tiles are shorter) of
    all images go through one batched call.

    Cost: the tiles cover ``(1 + overlap) ** 2`` times the image (plus the kernel margins), so
    at ``overlap=1`` the FFT work is about 3.5x one whole-image FFT convolution, at 0.5 about
    2x (``scripts/bench_blur.py``); accuracy against the exact projective blur is best at
    ``overlap=1`` with hat windows (``scripts/blur_fidelity.py``).

    A uniform field gives exactly one plain convolution of the padded image. Kernels are used
    as given: a kernel not summing to 1 changes the brightness (``PSFField.from_kernels`` warns).

    Args:
        image: ``(B, C, H, W)``, ``(C, H, W)`` or ``(H, W)`` float tensor; non-contiguous and
            channels-last layouts are accepted.
        field: :class:`~torchdeblur.field.PSFField` with ``image_size == (H, W)`` and kernels
            ``(gh, gw, k, k)`` (applied to every image) or ``(B, gh, gw, k, k)`` (one per image).
        border_type: one of :data:`BORDER_TYPES`.
        window: window ramp, one of :data:`WINDOWS`.
        overlap: window ramp width in cell widths, ``[0, 1]`` (see :func:`partition_windows`).
            ``1`` (default) is the most accurate; smaller is cheaper (tiles ``(1 + overlap)``
            cells wide per axis).
        method: ``"auto"`` (as measured on CPU: direct convolution with kornia's ``filter2d``
            for float32 kernels up to ``k = 9`` (float64: ``k = 3``), FFT for larger ones, see
            :data:`FFT_FROM_KERNEL_SIZE`), ``"fft"`` or ``"direct"``; all give the same
            result to rounding.

    Returns:
        Blurred image in the layout of ``image``, on its device and with its dtype (float16 and
        bfloat16 are computed in float32). Kernels are cast to the image's dtype and device.

    Raises:
        InputTypeError: ``image`` not a float tensor, ``field`` not a PSFField.
        ShapeError: ``field.image_size`` differs from the image's ``(H, W)``; batched field with
            a different batch size.
        InputValueError: NaN/Inf in ``image`` or kernels, negative kernels, unknown
            ``border_type``/``window``/``method``, ``overlap`` outside ``[0, 1]``; kernels
            that do not fit the image's dtype, or a result that overflows it (never Inf/NaN out).

    Convention:
        True convolution: a kernel with all its mass at ``(k // 2 + dv, k // 2 + du)`` moves
        the image by ``(du, dv)``: ``b(u, v) = x(u - du, v - dv)``. Window centres are the cell
        centres ``((j + 0.5) W / gw - 0.5, (i + 0.5) H / gh - 0.5)``. The windows weight the
        *input* (each source pixel spreads with the blend of its neighbouring cells' PSFs, as
        light from a scene point does), the Hirsch et al. form.

    References:
        Hirsch, Sra, Schoelkopf, Harmeling, "Efficient filter flow for space-variant multiframe
        blind deconvolution", CVPR 2010. Nagy, O'Leary, "Restoring images degraded by spatially
        variant blur", SIAM J. Sci. Comput. 1998.

    Example:
        >>> k = torch.zeros(2, 3, 5, 5); k[..., 2, 3] = 1.0      # every cell: shift right by 1
        >>> field = PSFField.from_kernels(k, (37, 53))
        >>> x = torch.rand(37, 53)
        >>> b = spatially_variant_blur(x, field, border_type="circular")
        >>> bool(torch.allclose(b, torch.roll(x, 1, dims=1), atol=1e-6))
        True
    """
    x, restore, op, dtype = _prepare(image, field, border_type, window, overlap, method, "image")
    y = op.forward(op.pad(x, border_type))
    return restore(finite_or_raise(y.to(dtype), "`image` values or `field.kernels`"))


def spatially_variant_blur_adjoint(
    image: torch.Tensor,
    field: PSFField,
    border_type: str = "reflect",
    window: str = "hat",
    overlap: float = 1.0,
    method: str = "auto",
) -> torch.Tensor:
    """The exact adjoint (transpose) of :func:`spatially_variant_blur` with the same arguments.

    ``A^T y = P^T sum_ij w_ij . (K_ij (star) y)``: each output tile (the window's support grown
    by the kernel radius, zero outside the image) is correlated with its kernel ("valid"),
    weighted by its window and added back; ``P^T`` folds what lies beyond the border back onto
    the pixels it was copied from (``reflect``, ``replicate``, ``circular``) or drops it
    (``constant``). So ``<A x, y> = <x, A^T y>`` holds to rounding for every border type, which
    gradient-based deconvolution (Richardson-Lucy, Landweber, CG) relies on.

    Args:
        image: ``(B, C, H, W)``, ``(C, H, W)`` or ``(H, W)`` float tensor (``y``, in the output
            space of the blur).
        field, border_type, window, overlap, method: as in :func:`spatially_variant_blur`.

    Returns:
        ``A^T y`` in the layout, dtype and device of ``image``.

    Raises:
        As :func:`spatially_variant_blur`.

    Convention:
        As :func:`spatially_variant_blur`; for a uniform field in ``circular`` mode the adjoint
        is correlation with the kernel (convolution with the kernel flipped).

    Example:
        >>> k = torch.rand(2, 2, 5, 5); field = PSFField(k / k.sum((-2, -1), keepdim=True), (9, 11))
        >>> x, y = torch.rand(9, 11, dtype=torch.float64), torch.rand(9, 11, dtype=torch.float64)
        >>> lhs = (spatially_variant_blur(x, field) * y).sum()
        >>> rhs = (x * spatially_variant_blur_adjoint(y, field)).sum()
        >>> bool(torch.isclose(lhs, rhs, rtol=1e-12))
        True
    """
    y, restore, op, dtype = _prepare(image, field, border_type, window, overlap, method, "image")
    x = op.pad_adjoint(op.adjoint(y), border_type)
    return restore(finite_or_raise(x.to(dtype), "`image` values or `field.kernels`"))


# ----------------------------------------------------------------------------------------------
# module
# ----------------------------------------------------------------------------------------------


class SpatiallyVariantBlur(torch.nn.Module):
    """:func:`spatially_variant_blur` as a module, with its adjoint.

    The field's kernels are a buffer (they follow ``.to()``, are saved in the ``state_dict``);
    gradients flow to the image and, when ``kernels.requires_grad`` is set, to the kernels.

    Args:
        field: :class:`~torchdeblur.field.PSFField`, ``(gh, gw, k, k)`` or ``(B, gh, gw, k, k)``.
        border_type, window, overlap, method: as :func:`spatially_variant_blur`.

    Example:
        >>> blur = SpatiallyVariantBlur(PSFField.from_kernels(torch.ones(2, 2, 3, 3) / 9, (37, 53)))
        >>> blur(torch.rand(1, 3, 37, 53)).shape
        torch.Size([1, 3, 37, 53])
    """

    kernels: torch.Tensor

    def __init__(
        self,
        field: PSFField,
        border_type: str = "reflect",
        window: str = "hat",
        overlap: float = 1.0,
        method: str = "auto",
    ):
        super().__init__()
        if not isinstance(field, PSFField):
            raise InputTypeError(f"`field` must be a PSFField, got {type(field).__name__}")
        check_choice(border_type, BORDER_TYPES, "border_type")
        check_choice(method, METHODS, "method")
        partition_windows(1, 1, window=window, overlap=overlap)  # validates window and overlap now
        self.register_buffer("kernels", field.kernels)
        self.image_size = tuple(field.image_size)
        self.border_type = border_type
        self.window = window
        self.overlap = overlap
        self.method = method

    @property
    def field(self) -> PSFField:
        """The field of the current kernels."""
        return PSFField(kernels=self.kernels, image_size=self.image_size)

    def _options(self) -> dict:
        return dict(border_type=self.border_type, window=self.window, overlap=self.overlap, method=self.method)

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        """Blur ``image`` ``(B, C, H, W)``; see :func:`spatially_variant_blur`."""
        return spatially_variant_blur(image, self.field, **self._options())

    def adjoint(self, image: torch.Tensor) -> torch.Tensor:
        """Apply the transpose; see :func:`spatially_variant_blur_adjoint`."""
        return spatially_variant_blur_adjoint(image, self.field, **self._options())

    def extra_repr(self) -> str:
        gh, gw = self.kernels.shape[-4:-2]
        return (f"grid=({gh}, {gw}), kernel_size={self.kernels.shape[-1]}, image_size={self.image_size}, "
                f"border_type={self.border_type!r}, window={self.window!r}, overlap={self.overlap}, method={self.method!r}")
