"""Tests of the forward model: windows, spatially_variant_blur (+ adjoint), projective_blur, module."""

from __future__ import annotations

import math

import hypothesis
import hypothesis.strategies as st
import numpy as np
import pytest
import scipy.ndimage as ndi
import torch
import torch.nn.functional as F

import torchdeblur.blur as blur_mod
from torchdeblur.blur import (
    BORDER_TYPES,
    SpatiallyVariantBlur,
    border_index,
    partition_windows,
    projective_blur,
    spatially_variant_blur,
    spatially_variant_blur_adjoint,
)
from torchdeblur.errors import (
    InputTypeError,
    InputValueError,
    ProjectionError,
    ShapeError,
    TorchDeblurError,
    TorchDeblurWarning,
)
from torchdeblur.field import PSFField, cell_centres
from torchdeblur.psf import rasterize

SIZES = [(37, 53), (32, 48)]
SCIPY_MODE = {"reflect": "mirror", "replicate": "nearest", "circular": "wrap", "constant": "constant"}
NUMPY_MODE = {"reflect": "reflect", "replicate": "edge", "circular": "wrap"}


pytestmark = pytest.mark.usefixtures("one_thread")


def rng(seed=0):
    return torch.Generator().manual_seed(seed)


def rand_kernels(*shape, dtype=torch.float64, seed=0):
    """Asymmetric random kernels, each summing to 1."""
    k = torch.rand(*shape, generator=rng(seed), dtype=dtype) ** 3  # skewed: no symmetry by accident
    return k / k.sum((-2, -1), keepdim=True)


def field_of(kernels, size):
    return PSFField(kernels=kernels, image_size=size)


def translation_kernel(d, k, dtype=torch.float64):
    """Bilinear splat of the path points ``d`` (S, 2) as (du, dv), equal weights (Algorithm 2)."""
    kern = torch.zeros(k, k, dtype=dtype)
    c = k // 2
    for du, dv in d:
        u, v = c + float(du), c + float(dv)
        u0, v0 = math.floor(u), math.floor(v)
        fu, fv = u - u0, v - v0
        for dy, dx, wgt in ((0, 0, (1 - fu) * (1 - fv)), (0, 1, fu * (1 - fv)), (1, 0, (1 - fu) * fv), (1, 1, fu * fv)):
            if wgt:
                kern[v0 + dy, u0 + dx] += wgt / len(d)
    return kern


def translations(d, dtype=torch.float64):
    h = torch.eye(3, dtype=dtype).repeat(len(d), 1, 1)
    h[:, 0, 2] = torch.as_tensor([p[0] for p in d], dtype=dtype)
    h[:, 1, 2] = torch.as_tensor([p[1] for p in d], dtype=dtype)
    return h


# ----------------------------------------------------------------------------------------------
# windows and borders
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("window", ["hat", "cosine"])
@pytest.mark.parametrize("overlap", [0.0, 0.3, 1.0])
@pytest.mark.parametrize("size,cells,margin", [(37, 3, 4), (53, 4, 0), (48, 16, 7), (1, 1, 3), (5, 7, 2), (6, 1, 0)])
def test_windows_are_a_partition_of_unity(window, overlap, size, cells, margin):
    w = partition_windows(size, cells, window=window, overlap=overlap, margin=margin)
    dense = w.dense()
    assert dense.shape == (cells, size + 2 * margin)
    assert torch.allclose(dense.sum(0), torch.ones(size + 2 * margin, dtype=torch.float64), atol=1e-14)
    assert bool((dense >= 0).all())
    for i, (lo, hi) in enumerate(w.support):  # the tile holds the whole support, zero outside it
        pos = torch.arange(-margin, size + margin)
        outside = (pos < lo) | (pos >= hi)
        assert bool((dense[i][outside] == 0).all())
        assert w.starts[i] <= lo and hi <= w.starts[i] + w.length or lo == hi
        assert -margin <= int(w.starts[i]) and int(w.starts[i]) + w.length <= size + margin


def test_hat_windows_are_linear_interpolation_between_centres():
    size, cells, margin = 53, 4, 5
    w = partition_windows(size, cells, window="hat", overlap=1.0, margin=margin)
    centres = (np.arange(cells) + 0.5) * size / cells - 0.5
    pos = np.arange(-margin, size + margin)
    for i in range(cells):  # np.interp of the unit vector: triangles, flat beyond the end centres
        expected = np.interp(pos, centres, np.eye(cells)[i])
        np.testing.assert_allclose(w.dense()[i].numpy(), expected, atol=1e-14)


def test_windows_are_one_at_their_centre_and_hard_edged_without_overlap():
    w = partition_windows(40, 4, overlap=0.0)
    dense = w.dense()
    assert torch.equal(dense, dense.round())  # box windows: 0 or 1
    assert w.support == ((0, 10), (10, 20), (20, 30), (30, 40))
    c = partition_windows(40, 4, window="cosine", overlap=0.5).dense()
    for i in range(4):
        assert float(c[i, 10 * i + 5]) == 1.0


def test_window_errors_name_the_argument():
    with pytest.raises(InputValueError, match="`window`.*'hat'"):
        partition_windows(10, 2, window="gauss")
    with pytest.raises(InputValueError, match="`overlap`"):
        partition_windows(10, 2, overlap=1.5)
    with pytest.raises(InputValueError, match="`cells`"):
        partition_windows(10, 0)


@pytest.mark.parametrize("border_type", ["reflect", "replicate", "circular"])
def test_border_index_matches_numpy_pad(border_type):
    n = 7
    for pad in (1, 3, 6, 20):  # also pads wider than the axis
        expected = np.pad(np.arange(n), pad, mode=NUMPY_MODE[border_type])
        got = border_index(torch.arange(-pad, n + pad), n, border_type)
        np.testing.assert_array_equal(got.numpy(), expected)


def test_border_index_constant_uses_the_zero_slot():
    got = border_index(torch.arange(-2, 6), 4, "constant")
    assert got.tolist() == [4, 4, 0, 1, 2, 3, 4, 4]


# ----------------------------------------------------------------------------------------------
# spatially_variant_blur: against plain convolution and against a dense reference
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("size", SIZES)
@pytest.mark.parametrize("border_type", BORDER_TYPES)
@pytest.mark.parametrize("k,method", [(3, "direct"), (7, "fft"), (7, "direct"), (15, "fft")])
def test_uniform_field_equals_one_plain_convolution(size, border_type, k, method):
    h, w = size
    x = torch.rand(2, 3, h, w, generator=rng(1), dtype=torch.float64)
    kern = rand_kernels(k, k, seed=2)
    field = field_of(kern.expand(3, 4, k, k).clone(), size)
    got = spatially_variant_blur(x, field, border_type=border_type, method=method)
    ref = np.stack([[ndi.convolve(x[b, c].numpy(), kern.numpy(), mode=SCIPY_MODE[border_type]) for c in range(3)]
                    for b in range(2)])
    np.testing.assert_allclose(got.numpy(), ref, rtol=0, atol=1e-13)


def dense_reference(size, kernels, border_type, window="hat", overlap=1.0):
    """The matrix of the operator, built from its definition by loops (float64 NumPy).

    ``b[y] = sum_cells sum_d K[c + d] w_cell(y - d) xpad(y - d)``, ``xpad`` the padded image.
    """
    h, w = size
    gh, gw, k, _ = kernels.shape
    r = k // 2
    wr = partition_windows(h, gh, window=window, overlap=overlap, margin=r).dense().numpy()  # (gh, h + 2r)
    wc = partition_windows(w, gw, window=window, overlap=overlap, margin=r).dense().numpy()

    pad = 2 * k + max(h, w)
    maps = {n: (None if border_type == "constant" else np.pad(np.arange(n), pad, mode=NUMPY_MODE[border_type]))
            for n in (h, w)}

    def src(p, n):
        if border_type == "constant":
            return p if 0 <= p < n else None
        return int(maps[n][p + pad])

    kern = kernels.numpy()
    a = np.zeros((h * w, h * w))
    for yv in range(h):
        for yu in range(w):
            for dv in range(-r, r + 1):
                for du in range(-r, r + 1):
                    pv, pu = yv - dv, yu - du
                    sv, su = src(pv, h), src(pu, w)
                    if sv is None or su is None:
                        continue
                    weight = wr[:, pv + r] @ kern[:, :, r + dv, r + du] @ wc[:, pu + r]
                    a[yv * w + yu, sv * w + su] += weight
    return a


def operator_matrix(fn, size, field, **kw):
    h, w = size
    basis = torch.eye(h * w, dtype=torch.float64).reshape(h * w, 1, h, w)
    return fn(basis, field, **kw).reshape(h * w, h * w).T.numpy()  # column j = A e_j


@pytest.mark.parametrize("border_type", BORDER_TYPES)
@pytest.mark.parametrize("size,grid,k,overlap", [((5, 7), (2, 2), 3, 1.0), ((6, 5), (2, 3), 5, 0.5), ((4, 7), (1, 2), 7, 1.0)])
def test_operator_and_adjoint_match_a_dense_reference(border_type, size, grid, k, overlap):
    kernels = rand_kernels(*grid, k, k, seed=3)
    field = field_of(kernels, size)
    ref = dense_reference(size, kernels, border_type, overlap=overlap)
    for method in ("direct", "fft"):
        a = operator_matrix(spatially_variant_blur, size, field, border_type=border_type, overlap=overlap, method=method)
        at = operator_matrix(spatially_variant_blur_adjoint, size, field, border_type=border_type, overlap=overlap, method=method)
        np.testing.assert_allclose(a, ref, atol=1e-14)
        np.testing.assert_allclose(at, ref.T, atol=1e-14)


@pytest.mark.parametrize("size", SIZES)
@pytest.mark.parametrize("border_type", BORDER_TYPES)
@pytest.mark.parametrize(
    "k,grid,method,batched,window,overlap",
    [
        (3, (3, 4), "direct", False, "hat", 1.0),
        (5, (2, 3), "fft", True, "cosine", 1.0),
        (9, (3, 4), "direct", True, "hat", 0.4),
        (15, (2, 2), "fft", False, "cosine", 0.0),
        (21, (4, 3), "fft", True, "hat", 1.0),
    ],
)
def test_adjointness(size, border_type, k, grid, method, batched, window, overlap):
    """<A x, y> = <x, A^T y> to a relative 1e-12 in float64, for signed random x and y."""
    h, w = size
    b = 2
    kernels = rand_kernels(*((b,) if batched else ()), *grid, k, k, seed=4)
    field = field_of(kernels, size)
    x = torch.randn(b, 3, h, w, generator=rng(5), dtype=torch.float64)
    y = torch.randn(b, 3, h, w, generator=rng(6), dtype=torch.float64)
    kw = dict(border_type=border_type, window=window, overlap=overlap, method=method)
    ax = spatially_variant_blur(x, field, **kw)
    aty = spatially_variant_blur_adjoint(y, field, **kw)
    lhs, rhs = float((ax * y).sum()), float((x * aty).sum())
    scale = float(ax.norm() * y.norm() + x.norm() * aty.norm())
    assert abs(lhs - rhs) <= 1e-12 * scale
    # the test can fail: the forward operator is not its own adjoint for asymmetric kernels
    wrong = float((x * spatially_variant_blur(y, field, **kw)).sum())
    assert abs(lhs - wrong) > 1e-6 * scale


@pytest.mark.parametrize("border_type", BORDER_TYPES)
def test_fft_and_direct_agree_on_a_varying_field(border_type):
    x = torch.rand(2, 3, 37, 53, generator=rng(7), dtype=torch.float64)
    field = field_of(rand_kernels(2, 3, 4, 9, 9, seed=8), (37, 53))
    a = spatially_variant_blur(x, field, border_type=border_type, method="fft")
    d = spatially_variant_blur(x, field, border_type=border_type, method="direct")
    auto = spatially_variant_blur(x, field, border_type=border_type)
    torch.testing.assert_close(a, d, rtol=0, atol=1e-13)
    torch.testing.assert_close(auto, d, rtol=0, atol=1e-13)


def test_shift_kernels_move_the_image_the_documented_way():
    """A kernel with its mass at (c + dv, c + du) moves the image by (du, dv): b(x) = I(x - d)."""
    x = torch.rand(1, 1, 37, 53, generator=rng(9), dtype=torch.float64)
    k = torch.zeros(1, 1, 7, 7, dtype=torch.float64)
    k[0, 0, 3 - 1, 3 + 2] = 1.0  # du = +2, dv = -1
    b = spatially_variant_blur(x, field_of(k, (37, 53)), border_type="circular")
    torch.testing.assert_close(b, torch.roll(x, shifts=(-1, 2), dims=(2, 3)), rtol=0, atol=1e-13)


def test_each_cell_uses_its_own_kernel():
    """Deep inside a cell (window 1, sources too), the blur is that cell's kernel alone."""
    h, w = 40, 60
    x = torch.rand(1, 1, h, w, generator=rng(10), dtype=torch.float64)
    k = torch.zeros(2, 3, 5, 5, dtype=torch.float64)
    shifts = [[(1, 0), (0, 2), (-1, -1)], [(2, 1), (0, 0), (-2, 2)]]  # (du, dv) per cell
    for i in range(2):
        for j in range(3):
            du, dv = shifts[i][j]
            k[i, j, 2 + dv, 2 + du] = 1.0
    b = spatially_variant_blur(x, field_of(k, (h, w)), overlap=0.25)
    for i in range(2):
        for j in range(3):
            du, dv = shifts[i][j]
            v, u = 20 * i + 10, 20 * j + 10
            assert float(b[0, 0, v, u]) == pytest.approx(float(x[0, 0, v - dv, u - du]), abs=1e-13)


def test_batched_field_applies_one_field_per_image_and_unbatched_to_all():
    x = torch.rand(3, 2, 37, 53, generator=rng(11), dtype=torch.float64)
    kern = rand_kernels(3, 2, 3, 7, 7, seed=12)
    out = spatially_variant_blur(x, field_of(kern, (37, 53)))
    for b in range(3):
        single = spatially_variant_blur(x[b:b + 1], field_of(kern[b], (37, 53)))
        torch.testing.assert_close(out[b:b + 1], single, rtol=0, atol=1e-14)
    shared = spatially_variant_blur(x, field_of(kern[1], (37, 53)))
    torch.testing.assert_close(shared[0], spatially_variant_blur(x[0], field_of(kern[1], (37, 53))), rtol=0, atol=1e-14)


@pytest.mark.parametrize("shape", [(37, 53), (3, 37, 53), (2, 3, 37, 53)])
def test_accepted_layouts_are_restored(shape):
    x = torch.rand(*shape, generator=rng(13))
    field = field_of(rand_kernels(2, 2, 5, 5, dtype=torch.float32), (37, 53))
    out = spatially_variant_blur(x, field)
    assert out.shape == x.shape
    assert spatially_variant_blur_adjoint(x, field).shape == x.shape
    full = spatially_variant_blur(x.reshape(-1, *shape[-3:]) if x.ndim == 4 else x.reshape(1, -1, 37, 53), field)
    torch.testing.assert_close(out.reshape(full.shape), full)


@pytest.mark.parametrize("method", ["direct", "fft"])
def test_float32_agrees_with_float64_and_dtype_follows_the_image(method):
    x = torch.rand(2, 3, 37, 53, generator=rng(14), dtype=torch.float64)
    kern = rand_kernels(3, 4, 9, 9, seed=15)  # float64 kernels, cast to the image's dtype
    f = field_of(kern, (37, 53))
    b64 = spatially_variant_blur(x, f, method=method)
    b32 = spatially_variant_blur(x.float(), f, method=method)
    assert b32.dtype == torch.float32 and b64.dtype == torch.float64
    torch.testing.assert_close(b32.double(), b64, rtol=0, atol=2e-6)
    b16 = spatially_variant_blur(x.half(), f, method=method)
    assert b16.dtype == torch.float16
    torch.testing.assert_close(b16.double(), b64, rtol=0, atol=2e-3)


def test_non_contiguous_and_channels_last_inputs():
    x = torch.rand(2, 3, 53, 37, generator=rng(16), dtype=torch.float64).transpose(-1, -2)  # (2, 3, 37, 53) view
    assert not x.is_contiguous()
    field = field_of(rand_kernels(2, 3, 11, 11, seed=17), (37, 53))
    ref = spatially_variant_blur(x.contiguous(), field)
    torch.testing.assert_close(spatially_variant_blur(x, field), ref, rtol=0, atol=0)
    cl = x.contiguous(memory_format=torch.channels_last)
    torch.testing.assert_close(spatially_variant_blur(cl, field), ref, rtol=0, atol=1e-15)
    torch.testing.assert_close(spatially_variant_blur_adjoint(cl, field), spatially_variant_blur_adjoint(ref * 0 + x, field))


@pytest.mark.parametrize("size", [(1, 1), (1, 9), (9, 1), (3, 4)])
@pytest.mark.parametrize("border_type", BORDER_TYPES)
def test_tiny_images_and_kernels_larger_than_the_image(size, border_type):
    x = torch.rand(1, 1, *size, generator=rng(18), dtype=torch.float64)
    kern = rand_kernels(2, 2, 9, 9, seed=19)
    field = field_of(kern, size)
    b = spatially_variant_blur(x, field, border_type=border_type)
    assert b.shape == x.shape and bool(torch.isfinite(b).all())
    y = torch.rand_like(x)
    lhs = float((b * y).sum())
    rhs = float((x * spatially_variant_blur_adjoint(y, field, border_type=border_type)).sum())
    assert lhs == pytest.approx(rhs, rel=1e-12, abs=1e-15)
    if border_type != "constant":  # a uniform field keeps a constant image constant (kernels sum to 1)
        uniform = field_of(kern[:1, :1].expand(2, 2, 9, 9).clone(), size)
        one = spatially_variant_blur(torch.ones_like(x), uniform, border_type=border_type)
        torch.testing.assert_close(one, torch.ones_like(x), rtol=0, atol=1e-13)


def test_delta_field_returns_the_input():
    k = torch.zeros(3, 4, 5, 5, dtype=torch.float64)
    k[..., 2, 2] = 1
    x = torch.rand(2, 3, 37, 53, generator=rng(20), dtype=torch.float64)
    for method in ("direct", "fft"):
        torch.testing.assert_close(spatially_variant_blur(x, field_of(k, (37, 53)), method=method), x, rtol=0, atol=1e-14)


def test_kernels_not_summing_to_one_warn_and_are_used_as_given():
    kern = 2.0 * rand_kernels(2, 2, 5, 5, seed=21)
    with pytest.warns(TorchDeblurWarning, match="sum to 1"):
        field = PSFField.from_kernels(kern, (37, 53))
    x = torch.rand(1, 1, 37, 53, generator=rng(22), dtype=torch.float64)
    unit = field_of(kern / 2, (37, 53))
    torch.testing.assert_close(spatially_variant_blur(x, field), 2 * spatially_variant_blur(x, unit), rtol=1e-14, atol=0)


# ----------------------------------------------------------------------------------------------
# errors
# ----------------------------------------------------------------------------------------------


def test_size_mismatch_names_field_and_image():
    field = field_of(rand_kernels(2, 2, 3, 3), (37, 53))
    with pytest.raises(ShapeError, match=r"`field`.*\(37, 53\).*`image`.*\(53, 37\)"):
        spatially_variant_blur(torch.rand(1, 1, 53, 37, dtype=torch.float64), field)


def test_batch_mismatch_names_field_kernels():
    field = field_of(rand_kernels(3, 2, 2, 3, 3), (37, 53))
    with pytest.raises(ShapeError, match="`field.kernels`.*3.*batch of 2"):
        spatially_variant_blur(torch.rand(2, 1, 37, 53, dtype=torch.float64), field)


def test_bad_kernels_are_refused():
    kern = rand_kernels(2, 2, 3, 3)
    bad = kern.clone()
    bad[0, 0, 1, 1] = float("nan")
    with pytest.raises(InputValueError, match="`kernels` must be finite"):
        PSFField(kernels=bad, image_size=(37, 53))
    neg = kern.clone()
    neg[1, 1, 0, 0] = -0.1
    with pytest.raises(InputValueError, match="non-negative"):
        PSFField(kernels=neg, image_size=(37, 53))
    field = field_of(kern.clone(), (37, 53))
    field.kernels[0, 1, 2, 2] = float("nan")  # changed after the field checked it
    with pytest.raises(InputValueError, match="`field.kernels` must be finite"):
        spatially_variant_blur(torch.rand(37, 53, dtype=torch.float64), field)
    field.kernels[0, 1, 2, 2] = -1.0
    with pytest.raises(InputValueError, match="`field.kernels` must be non-negative"):
        spatially_variant_blur_adjoint(torch.rand(37, 53, dtype=torch.float64), field)


def test_overflow_is_refused_never_passed_on():
    big = field_of(torch.full((1, 1, 5, 5), 1e39, dtype=torch.float64), (9, 11))  # finite in float64 only
    with pytest.raises(InputValueError, match="do not fit in torch.float32"):
        spatially_variant_blur(torch.rand(1, 1, 9, 11), big)
    with pytest.raises(InputValueError, match="do not fit in torch.float32"):
        spatially_variant_blur_adjoint(torch.rand(1, 1, 9, 11), big)
    torch.testing.assert_close(spatially_variant_blur(torch.ones(1, 1, 9, 11, dtype=torch.float64), big),
                               torch.full((1, 1, 9, 11), 25e39, dtype=torch.float64), rtol=1e-12, atol=0)
    loud = field_of(torch.full((1, 1, 3, 3), 1e4, dtype=torch.float64), (9, 11))  # sums to 9e4 > float16 max
    with pytest.raises(InputValueError, match="overflowed torch.float16"):
        spatially_variant_blur(torch.ones(1, 1, 9, 11, dtype=torch.float16), loud)
    with pytest.raises(InputValueError, match="`weights` do not fit"):
        projective_blur(torch.rand(1, 1, 9, 11), np.eye(3)[None], np.array([1e300]))
    with pytest.warns(TorchDeblurWarning), pytest.raises(InputValueError, match="overflowed"):
        projective_blur(torch.full((1, 1, 9, 11), 1e30), np.eye(3)[None].repeat(2, 0), np.array([3e38, 3e38]))


def test_bad_arguments_raise_library_errors():
    field = field_of(rand_kernels(2, 2, 3, 3), (37, 53))
    x = torch.rand(37, 53, dtype=torch.float64)
    with pytest.raises(InputValueError, match="`border_type`.*'reflect'"):
        spatially_variant_blur(x, field, border_type="mirror")
    with pytest.raises(InputValueError, match="`method`"):
        spatially_variant_blur(x, field, method="fast")
    with pytest.raises(InputTypeError, match="`field` must be a PSFField"):
        spatially_variant_blur(x, field.kernels)
    with pytest.raises(InputTypeError, match="uint8"):
        spatially_variant_blur((x * 255).to(torch.uint8), field)
    with pytest.raises(InputValueError, match="`image` must be finite"):
        spatially_variant_blur(x * float("nan"), field)
    with pytest.raises(ShapeError, match="`image`"):
        spatially_variant_blur(x[None, None, None], field)
    with pytest.raises(InputValueError, match="`overlap`"):
        spatially_variant_blur(x, field, overlap=-0.1)
    with pytest.raises(TorchDeblurError):
        spatially_variant_blur(x, field, window="triangle")


# ----------------------------------------------------------------------------------------------
# gradients and the module
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("method", ["direct", "fft"])
def test_gradcheck_image_and_kernels(method):
    x = torch.rand(1, 2, 7, 9, generator=rng(23), dtype=torch.float64, requires_grad=True)
    k = (0.1 + torch.rand(2, 2, 3, 3, generator=rng(24), dtype=torch.float64)).requires_grad_(True)

    def fn(img, ker):
        return spatially_variant_blur(img, PSFField(kernels=ker, image_size=(7, 9)), method=method)

    def fn_adj(img, ker):
        return spatially_variant_blur_adjoint(img, PSFField(kernels=ker, image_size=(7, 9)), method=method)

    assert torch.autograd.gradcheck(fn, (x, k), fast_mode=True)
    assert torch.autograd.gradcheck(fn_adj, (x, k), fast_mode=True)


def test_finite_gradients_at_zero_motion():
    k = torch.zeros(2, 2, 5, 5, dtype=torch.float64)
    k[..., 2, 2] = 1
    k.requires_grad_(True)
    x = torch.rand(1, 1, 37, 53, generator=rng(25), dtype=torch.float64, requires_grad=True)
    spatially_variant_blur(x, PSFField(kernels=k, image_size=(37, 53))).square().sum().backward()
    assert bool(torch.isfinite(x.grad).all()) and bool(torch.isfinite(k.grad).all())


def test_module_forward_adjoint_buffer_and_dtype():
    kern = rand_kernels(3, 4, 7, 7, dtype=torch.float32, seed=26)
    field = field_of(kern, (37, 53))
    m = SpatiallyVariantBlur(field, border_type="circular", window="cosine", overlap=0.5)
    x = torch.rand(2, 3, 37, 53, generator=rng(27))
    torch.testing.assert_close(m(x), spatially_variant_blur(x, field, "circular", "cosine", 0.5))
    torch.testing.assert_close(m.adjoint(x), spatially_variant_blur_adjoint(x, field, "circular", "cosine", 0.5))
    assert "kernels" in m.state_dict() and not list(m.parameters())
    m64 = m.to(torch.float64)
    assert m64.kernels.dtype == torch.float64
    assert "grid=(3, 4)" in repr(m)


def test_module_gradient_reaches_the_kernels():
    m = SpatiallyVariantBlur(field_of(rand_kernels(2, 2, 3, 3, seed=28), (7, 9)), method="direct")
    m.kernels.requires_grad_(True)
    x = torch.rand(1, 1, 7, 9, generator=rng(29), dtype=torch.float64, requires_grad=True)

    def fn(img, ker):
        m.kernels = ker
        return m(img)

    assert torch.autograd.gradcheck(fn, (x, (0.1 + m.kernels.detach()).requires_grad_(True)), fast_mode=True)


def test_every_constructor_argument_reaches_the_function(monkeypatch):
    calls = []

    def record(name):
        def fake(image, field, **kw):
            calls.append((name, field, kw))
            return image

        return fake

    monkeypatch.setattr(blur_mod, "spatially_variant_blur", record("forward"))
    monkeypatch.setattr(blur_mod, "spatially_variant_blur_adjoint", record("adjoint"))
    kern = rand_kernels(2, 3, 5, 5)
    args = dict(border_type="constant", window="cosine", overlap=0.3, method="fft")
    m = SpatiallyVariantBlur(field_of(kern, (37, 53)), **args)
    x = torch.rand(1, 1, 37, 53, dtype=torch.float64)
    m(x)
    m.adjoint(x)
    assert [c[0] for c in calls] == ["forward", "adjoint"]
    for _, field, kw in calls:
        assert kw == args
        assert torch.equal(field.kernels, kern) and field.image_size == (37, 53)
    # and behaviourally: each argument changes the result
    monkeypatch.undo()
    x = torch.rand(1, 1, 37, 53, generator=rng(30), dtype=torch.float64)
    base = SpatiallyVariantBlur(field_of(rand_kernels(2, 3, 5, 5, seed=31), (37, 53)))
    for name, value in (("border_type", "constant"), ("window", "cosine"), ("overlap", 0.2)):
        other = SpatiallyVariantBlur(base.field, **{name: value})
        assert float((other(x) - base(x)).abs().max()) > 1e-6, name


def test_module_refuses_bad_arguments_at_construction():
    field = field_of(rand_kernels(2, 2, 3, 3), (37, 53))
    with pytest.raises(InputValueError, match="`border_type`"):
        SpatiallyVariantBlur(field, border_type="wrap")
    with pytest.raises(InputValueError, match="`window`"):
        SpatiallyVariantBlur(field, window="gauss")
    with pytest.raises(InputTypeError, match="`field`"):
        SpatiallyVariantBlur(field.kernels)


# ----------------------------------------------------------------------------------------------
# projective_blur
# ----------------------------------------------------------------------------------------------


def mild_homography(dtype=torch.float64):
    return torch.tensor([[1.01, 0.02, 1.3], [-0.015, 0.99, -0.7], [1e-4, -2e-4, 1.0]], dtype=dtype)


@pytest.mark.parametrize("border_type,padding_mode", [("constant", "zeros"), ("reflect", "reflection"), ("replicate", "border")])
def test_single_warp_matches_kornia_warp_perspective(border_type, padding_mode):
    kornia = pytest.importorskip("kornia")
    x = torch.rand(2, 3, 37, 53, generator=rng(32), dtype=torch.float64)
    h = mild_homography()
    ours = projective_blur(x, h[None], border_type=border_type)
    ref = kornia.geometry.transform.warp_perspective(x, h[None].expand(2, 3, 3), (37, 53), padding_mode=padding_mode,
                                                     align_corners=True)
    torch.testing.assert_close(ours, ref, rtol=0, atol=1e-12)


@pytest.mark.parametrize("border_type", BORDER_TYPES)
@pytest.mark.parametrize("size", SIZES)
def test_translation_homographies_equal_the_psf_convention(border_type, size):
    """H = [[1, 0, du], [0, 1, dv], [0, 0, 1]] gives b(x) = mean_s I(x - d_s): the bilinear PSF, everywhere."""
    d = [(0.0, 0.0), (0.3, 0.1), (1.7, -0.4), (2.2, -1.6), (-0.8, 2.5)]
    x = torch.rand(1, 2, *size, generator=rng(33), dtype=torch.float64)
    exact = projective_blur(x, translations(d), border_type=border_type, chunk=2)
    field = field_of(translation_kernel(d, 7)[None, None], size)
    for method in ("direct", "fft"):
        approx = spatially_variant_blur(x, field, border_type=border_type, method=method)
        torch.testing.assert_close(exact, approx, rtol=0, atol=1e-13)


def test_translation_with_rasterize_from_psf_module():
    d = torch.tensor([[[0.0, 0.0], [0.6, 0.2], [1.5, -0.7], [2.4, -1.2]]], dtype=torch.float64)
    x = torch.rand(1, 1, 37, 53, generator=rng(34), dtype=torch.float64)
    kern = rasterize(d, kernel_size=7)
    approx = spatially_variant_blur(x, field_of(kern[None], (37, 53)))
    exact = projective_blur(x, translations(d[0].tolist()))
    torch.testing.assert_close(approx, exact, rtol=0, atol=1e-13)


def test_integer_translation_is_a_shift_beyond_the_image():
    x = torch.rand(1, 1, 37, 53, generator=rng(35), dtype=torch.float64)
    b = projective_blur(x, translations([(60.0, -41.0)]), border_type="circular")
    torch.testing.assert_close(b, torch.roll(x, shifts=(-41, 60), dims=(2, 3)), rtol=0, atol=1e-12)
    r = projective_blur(x, translations([(60.0, -41.0)]), border_type="reflect")  # reflections of any size
    rows = border_index(torch.arange(37) + 41, 37, "reflect")
    cols = border_index(torch.arange(53) - 60, 53, "reflect")
    torch.testing.assert_close(r, x[:, :, rows][:, :, :, cols], rtol=0, atol=1e-12)


def test_weights_chunks_and_identity():
    x = torch.rand(1, 3, 37, 53, generator=rng(36), dtype=torch.float64)
    hs = translations([(0.5, 0.0), (0.0, 1.25), (-2.0, 0.5)])
    w = torch.tensor([0.5, 0.3, 0.2], dtype=torch.float64)
    each = [projective_blur(x, hs[i:i + 1]) for i in range(3)]
    torch.testing.assert_close(projective_blur(x, hs, w, chunk=2), sum(wi * e for wi, e in zip(w, each)), rtol=0, atol=1e-14)
    torch.testing.assert_close(projective_blur(x, hs, chunk=1), projective_blur(x, hs, chunk=3), rtol=0, atol=1e-14)
    torch.testing.assert_close(projective_blur(x, torch.eye(3).repeat(4, 1, 1)), x, rtol=0, atol=1e-6)
    with pytest.warns(TorchDeblurWarning, match="`weights` do not sum to 1"):
        projective_blur(x, hs, 2 * w)
    with pytest.raises(InputValueError, match="`weights` must be non-negative"):
        projective_blur(x, hs, torch.tensor([0.5, -0.1, 0.6]))
    with pytest.raises(ShapeError, match="`weights`"):
        projective_blur(x, hs, torch.ones(4) / 4)


def test_rolling_shutter_bands_use_their_own_homographies():
    x = torch.rand(1, 2, 37, 53, generator=rng(37), dtype=torch.float64)
    sets = torch.stack([translations([(0.0, 0.0), (1.0, 0.5)]), translations([(2.0, -1.0), (0.5, 0.5)]),
                        translations([(-1.5, 0.25), (0.0, 3.0)])])  # (R=3, S=2, 3, 3)
    out = projective_blur(x, sets)
    edges = [0, 13, 25, 37]  # r H / R <= v < (r + 1) H / R with H = 37
    for r in range(3):
        whole = projective_blur(x, sets[r])
        torch.testing.assert_close(out[:, :, edges[r]:edges[r + 1]], whole[:, :, edges[r]:edges[r + 1]], rtol=0, atol=0)
    custom = projective_blur(x, sets, rows=[0, 5, 30, 37])
    torch.testing.assert_close(custom[:, :, 5:30], projective_blur(x, sets[1])[:, :, 5:30], rtol=0, atol=0)
    with pytest.raises(InputValueError, match="`rows`"):
        projective_blur(x, sets, rows=[0, 20, 10, 37])


def test_projective_blur_errors():
    x = torch.rand(1, 1, 37, 53, dtype=torch.float64)
    behind = torch.tensor([[[1.0, 0, 0], [0, 1.0, 0], [-0.05, 0, 1.0]]], dtype=torch.float64)  # w < 0 for u > 20
    with pytest.raises(ProjectionError, match="behind the camera"):
        projective_blur(x, torch.linalg.inv(behind))
    with pytest.raises(ProjectionError, match="invertible"):
        projective_blur(x, torch.zeros(1, 3, 3))
    with pytest.raises(ShapeError, match="`homographies`"):
        projective_blur(x, torch.eye(3))
    with pytest.raises(InputValueError, match="`homographies` must be finite"):
        projective_blur(x, torch.full((1, 3, 3), float("nan")))
    with pytest.raises(InputValueError, match="`border_type`"):
        projective_blur(x, torch.eye(3)[None], border_type="wrap")
    with pytest.raises(InputTypeError, match="uint8"):
        projective_blur(x.to(torch.uint8), torch.eye(3)[None])


def test_projective_blur_dtype_layout_and_gradient():
    x = torch.rand(37, 53, generator=rng(38), dtype=torch.float64)
    hs = torch.stack([mild_homography(), torch.eye(3, dtype=torch.float64)])
    b64 = projective_blur(x, hs)
    b32 = projective_blur(x.float(), hs)
    assert b64.shape == (37, 53) and b32.dtype == torch.float32
    torch.testing.assert_close(b32.double(), b64, rtol=0, atol=1e-5)
    xs = torch.rand(1, 1, 6, 7, generator=rng(39), dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda img: projective_blur(img, hs), (xs,), fast_mode=True)


def test_field_approximates_projective_blur_better_with_a_finer_grid():
    """Approximate vs exact: a small in-plane rotation; the 4 x 4 field beats a single PSF by far."""
    h, w = 48, 64
    x = torch.rand(1, 1, h, w, generator=rng(40), dtype=torch.float64)
    x = F.avg_pool2d(F.pad(x, (1, 1, 1, 1), mode="reflect"), 3, 1)  # some smoothness
    angles = torch.linspace(0, 0.06, 60, dtype=torch.float64)
    c = torch.tensor([(w - 1) / 2, (h - 1) / 2], dtype=torch.float64)
    hs = []
    for a in angles:
        rot = torch.tensor([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]], dtype=torch.float64)
        m = torch.eye(3, dtype=torch.float64)
        m[:2, :2] = rot
        m[:2, 2] = c - rot @ c
        hs.append(m)
    hs = torch.stack(hs)
    exact = projective_blur(x, hs)
    errors = {}
    for grid in [(1, 1), (4, 4)]:
        centres = cell_centres((h, w), grid).reshape(-1, 2)
        ph = torch.cat([centres, torch.ones(len(centres), 1, dtype=torch.float64)], 1)
        d = torch.einsum("sij,pj->psi", hs, ph)[..., :2] - centres[:, None]
        kern = torch.stack([translation_kernel(p, 7) for p in d]).reshape(*grid, 7, 7)
        approx = spatially_variant_blur(x, field_of(kern, (h, w)))
        errors[grid] = float((approx - exact)[..., 4:-4, 4:-4].square().mean().sqrt())
    assert errors[(4, 4)] < 0.3 * errors[(1, 1)]


# ----------------------------------------------------------------------------------------------
# properties over random shapes, and CPU vs CUDA
# ----------------------------------------------------------------------------------------------

@hypothesis.settings(max_examples=40, deadline=None, derandomize=True)
@hypothesis.given(
    h=st.integers(1, 23), w=st.integers(1, 23), gh=st.integers(1, 5), gw=st.integers(1, 5),
    k=st.sampled_from([1, 3, 5, 9]), border_type=st.sampled_from(BORDER_TYPES),
    window=st.sampled_from(["hat", "cosine"]), overlap=st.floats(0.0, 1.0), batched=st.booleans(),
)
def test_property_adjoint_and_methods_agree(h, w, gh, gw, k, border_type, window, overlap, batched):
    kernels = rand_kernels(*((2,) if batched else ()), gh, gw, k, k, seed=h * 31 + w)
    field = field_of(kernels, (h, w))
    x = torch.randn(2, 2, h, w, generator=rng(h), dtype=torch.float64)
    y = torch.randn(2, 2, h, w, generator=rng(w + 100), dtype=torch.float64)
    kw = dict(border_type=border_type, window=window, overlap=overlap)
    ax = spatially_variant_blur(x, field, method="fft", **kw)
    aty = spatially_variant_blur_adjoint(y, field, method="direct", **kw)
    scale = float(ax.norm() * y.norm() + x.norm() * aty.norm())
    assert abs(float((ax * y).sum()) - float((x * aty).sum())) <= 1e-12 * scale
    torch.testing.assert_close(spatially_variant_blur(x, field, method="direct", **kw), ax, rtol=0, atol=1e-13)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")
def test_cpu_and_cuda_agree():
    x = torch.rand(2, 3, 37, 53, generator=rng(41), dtype=torch.float64)
    field = field_of(rand_kernels(2, 3, 4, 9, 9, seed=42), (37, 53))
    for border_type in BORDER_TYPES:
        cpu = spatially_variant_blur(x, field, border_type=border_type)
        gpu = spatially_variant_blur(x.cuda(), field, border_type=border_type)  # kernels follow the image
        assert gpu.device.type == "cuda"
        torch.testing.assert_close(gpu.cpu(), cpu, rtol=0, atol=1e-12)
        torch.testing.assert_close(spatially_variant_blur_adjoint(x.cuda(), field, border_type=border_type).cpu(),
                                   spatially_variant_blur_adjoint(x, field, border_type=border_type), rtol=0, atol=1e-12)
    hs = torch.stack([mild_homography(), torch.eye(3, dtype=torch.float64)])
    torch.testing.assert_close(projective_blur(x.cuda(), hs).cpu(), projective_blur(x, hs), rtol=0, atol=1e-10)


def test_field_projective_blur_warps_by_the_fields_own_homographies():
    """The exact blur of a psf_field field, rolling shutter included, is the one the dataset and
    degrade used to build by integrating each row window's homographies again."""
    import numpy as np

    from torchdeblur.camera import Camera
    from torchdeblur.data import hand_shake
    from torchdeblur.errors import InputValueError
    from torchdeblur.projective import field_projective_blur, projective_blur
    from torchdeblur.psf import homographies, psf_field

    log = hand_shake(duration=0.5, rms=(0.5, 0.5, 0.2), seed=3)
    cam = Camera(focal_length_px=120.0, image_size=(37, 53), readout_time=0.02)
    field = psf_field(log, cam, (0.2, 0.24), grid=(3, 2))
    x = torch.rand(2, 3, 37, 53, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
    rows = torch.stack([homographies(log, cam, field.times[i, 0].numpy() - cam.time_offset) for i in range(3)])
    again = projective_blur(x, rows, field.weights[:, 0])
    # each row's own integration fits its splines over another stretch of samples: 3.6e-6 apart
    torch.testing.assert_close(field_projective_blur(x, field), again, rtol=0, atol=1e-5)
    assert field.homographies.shape == (3, field.times.shape[-1], 3, 3)
    global_cam = Camera(focal_length_px=120.0, image_size=(37, 53))
    flat = psf_field(log, global_cam, (0.2, 0.24), grid=(2, 2))
    one = homographies(log, global_cam, flat.times[0, 0].numpy())
    torch.testing.assert_close(field_projective_blur(x, flat), projective_blur(x, one, flat.weights[0, 0]), rtol=0, atol=1e-5)
    with pytest.raises(InputValueError, match="has no homographies"):
        field_projective_blur(x, PSFField.from_kernels(flat.kernels, (37, 53)))
    assert np.isfinite(field.homographies.numpy()).all()
