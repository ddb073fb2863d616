"""Behaviour of the deconvolvers: identities, stiff inputs, errors, dtypes, layouts, the field operator."""

import math
import sys

import numpy as np
import pytest
import torch

from torchdeblur.blur import BORDER_TYPES, spatially_variant_blur, spatially_variant_blur_adjoint
from torchdeblur.deconv import (
    BORDERS,
    DEFAULT_METHOD,
    METHODS,
    RL_BORDERS,
    SINGLE_PSF,
    WIENER_BORDERS,
    FieldOperator,
    deblur_field,
    liu_jia_extension,
    richardson_lucy,
    richardson_lucy_field,
    seed_stitch,
    total_variation,
    total_variation_field,
    unsupervised_wiener,
    wiener,
    wiener_field,
)
from torchdeblur.deconv._fourier import psf_to_otf
from torchdeblur.deconv.richardson_lucy import FINE_ITER
from torchdeblur.deconv.boundary import harmonic_fill
from torchdeblur.errors import InputTypeError, InputValueError, ShapeError, TorchDeblurWarning
from torchdeblur.field import PSFField


pytestmark = pytest.mark.usefixtures("one_thread")

H, W = 37, 53  # odd, non-square: an H/W swap shows


def _gen(seed=0):
    return torch.Generator().manual_seed(seed)


def _motion_psf(k=7, dtype=torch.float64):
    """An asymmetric, L-shaped motion PSF (k odd): flips and transposes show."""
    psf = torch.zeros(k, k, dtype=dtype)
    c = k // 2
    psf[c, c:] = 1.0
    psf[c:, -1] = 0.5
    return psf / psf.sum()


def _scene(b=1, c=2, h=H, w=W, dtype=torch.float64, seed=0):
    """A smooth random image with edges, in [0.1, 0.9]."""
    g = _gen(seed)
    x = torch.rand(b, c, h // 4 + 2, w // 4 + 2, generator=g, dtype=dtype)
    x = torch.nn.functional.interpolate(x, size=(h, w), mode="bilinear", align_corners=False)
    x[..., h // 3 : h // 2, w // 4 : w // 2] += 0.3
    return 0.1 + 0.8 * (x - x.min()) / (x.max() - x.min())


def _valid_blur(x_big, psf, margin):
    """Blur an image larger than the photo and crop: a real, non-periodic blur."""
    k = psf.shape[-1]
    out = torch.nn.functional.conv2d(x_big.reshape(-1, 1, *x_big.shape[-2:]), psf.flip(-1, -2)[None, None])
    out = out.reshape(*x_big.shape[:-2], *out.shape[-2:])
    m = margin - k // 2
    return out[..., m : out.shape[-2] - m, m : out.shape[-1] - m]


def _delta(k=5, dtype=torch.float64):
    psf = torch.zeros(k, k, dtype=dtype)
    psf[k // 2, k // 2] = 1.0
    return psf


# the methods of this package's registry (hyper_laplacian is tested in its own module); the
# scikit-image per-region reference is slow (one NumPy call per region and channel): one test
OURS = sorted(m for m in METHODS if m not in ("hyper_laplacian", "unsupervised_wiener_skimage"))
DETERMINISTIC = ["richardson_lucy", "total_variation", "wiener"]

SINGLE = {
    "wiener": lambda y, p: wiener(y, p),
    "richardson_lucy": lambda y, p: richardson_lucy(y, p, num_iter=10),
    "total_variation": lambda y, p: total_variation(y, p, num_iter=3),
    "unsupervised_wiener": lambda y, p: unsupervised_wiener(y, p, generator=0, num_iter=40),
}


# ----------------------------------------------------------------------------------------------
# identities
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", sorted(SINGLE))
def test_delta_psf_returns_the_input_single(name):
    y = _scene()
    out = SINGLE[name](y, _delta())
    torch.testing.assert_close(out, y, rtol=0, atol=1e-12)


@pytest.mark.parametrize("border", WIENER_BORDERS)
def test_delta_psf_returns_the_input_every_wiener_border(border):
    y = _scene()
    torch.testing.assert_close(wiener(y, _delta(), border=border), y, rtol=0, atol=1e-12)


@pytest.mark.parametrize("border", RL_BORDERS)
def test_delta_psf_returns_the_input_every_rl_border(border):
    y = _scene()
    torch.testing.assert_close(richardson_lucy(y, _delta(), num_iter=5, border=border, weight=1e-3), y, rtol=0, atol=1e-12)


@pytest.mark.parametrize("method", OURS + ["unsupervised_wiener_skimage"])
def test_delta_field_returns_the_input(method):
    y = _scene()
    field = PSFField.from_kernels(_delta()[None, None].expand(2, 3, 5, 5).clone(), (H, W))
    out = deblur_field(y, field, method, **({"num_iter": 3} if method == "richardson_lucy" else {}))
    torch.testing.assert_close(out, y, rtol=0, atol=1e-6)


def test_delta_in_a_mixed_batch_only_touches_its_image():
    y = _scene(b=2)
    psf = torch.stack([_delta(7), _motion_psf(7)])
    out = wiener(y, psf, border="liu_jia")
    torch.testing.assert_close(out[0], y[0], rtol=0, atol=1e-12)
    assert (out[1] - y[1]).abs().max() > 1e-3


# ----------------------------------------------------------------------------------------------
# quality and conventions
# ----------------------------------------------------------------------------------------------


def test_psf_to_otf_is_true_convolution_with_the_centre_convention():
    psf = torch.zeros(3, 5, dtype=torch.float64)
    psf[1, 3] = 1.0  # displacement (dv, du) = (0, +1): the image moves right by one
    x = torch.rand(H, W, dtype=torch.float64, generator=_gen())
    y = torch.fft.irfft2(psf_to_otf(psf, (H, W)) * torch.fft.rfft2(x), s=(H, W))
    torch.testing.assert_close(y, torch.roll(x, 1, dims=1))


@pytest.mark.parametrize("border", ["masked", "liu_jia"])
def test_wiener_restores_a_non_periodic_blur(border):
    psf = _motion_psf(7)
    big = _scene(h=H + 16, w=W + 16)
    sharp = big[..., 8:-8, 8:-8]
    y = _valid_blur(big, psf, 8)
    out = wiener(y, psf, 1e-4, border=border)
    inner = (slice(None), slice(None), slice(4, -4), slice(4, -4))
    assert (out - sharp)[inner].abs().mean() < 0.3 * (y - sharp)[inner].abs().mean()


def test_masked_border_beats_circular_on_a_non_periodic_blur():
    psf = _motion_psf(9)
    big = _scene(h=H + 20, w=W + 20, c=1)
    sharp = big[..., 10:-10, 10:-10]
    y = _valid_blur(big, psf, 10)
    err = {b: float(((wiener(y, psf, 1e-3, border=b) - sharp) ** 2).mean()) for b in ("circular", "masked")}
    assert err["masked"] < 0.5 * err["circular"]


def test_richardson_lucy_masked_border_has_no_dark_frame():
    """scikit-image issue #3859: zero padding without A^T 1 darkens a PSF-wide frame."""
    psf = torch.ones(9, 9, dtype=torch.float64) / 81
    y = torch.full((1, 1, H, W), 0.6, dtype=torch.float64)
    ours = richardson_lucy(y, psf, num_iter=30)
    zero = richardson_lucy(y, psf, num_iter=30, border="zero", init=0.5)
    torch.testing.assert_close(ours, y, rtol=0, atol=1e-9)
    assert float(zero[..., 0, 0]) < 0.55  # the dark corner of the textbook update


def test_richardson_lucy_restores_and_stays_non_negative():
    psf = _motion_psf(7)
    big = _scene(h=H + 16, w=W + 16)
    sharp = big[..., 8:-8, 8:-8]
    y = _valid_blur(big, psf, 8)
    for kwargs in ({}, {"accelerate": True}, {"weight": 2e-3}):
        out = richardson_lucy(y, psf, num_iter=40, **kwargs)
        assert float(out.min()) >= 0
        assert (out - sharp).abs().mean() < 0.5 * (y - sharp).abs().mean(), kwargs


def test_total_variation_restores_a_non_periodic_blur_and_denoises():
    psf = _motion_psf(7)
    big = _scene(h=H + 16, w=W + 16, c=1)
    sharp = big[..., 8:-8, 8:-8]
    y = _valid_blur(big, psf, 8) + 0.01 * torch.randn(1, 1, H, W, generator=_gen(4), dtype=torch.float64)
    inner = (slice(None), slice(None), slice(4, -4), slice(4, -4))
    tv = total_variation(y, psf, 2e-3)
    ls = total_variation(y, psf, 0.0)  # least squares, stopped early: keeps more noise
    assert (tv - sharp)[inner].abs().mean() < 0.5 * (y - sharp)[inner].abs().mean()
    assert (tv - sharp)[inner].abs().mean() < (ls - sharp)[inner].abs().mean()


def test_total_variation_field_restores_a_spatially_variant_blur():
    field = _field(grid=(2, 2), k=7)
    sharp = _scene(c=1)
    y = spatially_variant_blur(sharp, field, border_type="reflect")
    out = total_variation_field(y, field, 1e-4)
    inner = (slice(None), slice(None), slice(6, -6), slice(6, -6))
    assert (out - sharp)[inner].abs().mean() < 0.4 * (y - sharp)[inner].abs().mean()


def test_richardson_lucy_tol_stops_early_and_callback_sees_each_iteration():
    seen = []
    y = _scene()
    richardson_lucy(y, _motion_psf(5), num_iter=200, tol=1e-2, callback=lambda i, x: seen.append(i))
    assert 0 < len(seen) < 200


def test_liu_jia_extension_is_periodic_and_smooth():
    v = torch.linspace(0, 1, H, dtype=torch.float64)[:, None]
    u = torch.linspace(0, 1, W, dtype=torch.float64)[None, :]
    x = (torch.sin(3 * v) * torch.cos(2 * u))[None, None]
    e = liu_jia_extension(x, (H + 20, W + 24))
    torch.testing.assert_close(e[..., :H, :W], x, rtol=0, atol=0)
    step = max(float((e - torch.roll(e, 1, -2)).abs().max()), float((e - torch.roll(e, 1, -1)).abs().max()))
    inside = max(float((x[..., 1:, :] - x[..., :-1, :]).abs().max()), float((x[..., 1:] - x[..., :-1]).abs().max()))
    assert step < 2 * inside  # no jump anywhere on the torus, the wrap included


def test_harmonic_fill_solves_laplace():
    f = torch.zeros(9, 12, dtype=torch.float64)
    f[0] = torch.linspace(0, 1, 12, dtype=torch.float64)
    f[:, -1] = 1.0
    u = harmonic_fill(f)
    lap = 4 * u[1:-1, 1:-1] - u[2:, 1:-1] - u[:-2, 1:-1] - u[1:-1, 2:] - u[1:-1, :-2]
    assert float(lap.abs().max()) < 1e-12


@pytest.mark.parametrize("shape", [(3, 3), (3, 8), (7, 4), (2, 3, 10, 13), (1, 2, 16, 9)])
def test_harmonic_fill_matches_a_direct_solve_of_the_five_point_laplacian(shape):
    frame = torch.rand(*shape, dtype=torch.float64, generator=torch.Generator().manual_seed(7))
    m, n = shape[-2:]
    p, q = m - 2, n - 2

    def second_difference(k):
        return 2 * np.eye(k) - np.eye(k, k=1) - np.eye(k, k=-1)

    lap = np.kron(second_difference(p), np.eye(q)) + np.kron(np.eye(p), second_difference(q))
    out = harmonic_fill(frame)
    for f, u in zip(frame.reshape(-1, m, n).numpy(), out.reshape(-1, m, n).numpy()):
        rhs = np.zeros((p, q))
        rhs[0] += f[0, 1:-1]
        rhs[-1] += f[-1, 1:-1]
        rhs[:, 0] += f[1:-1, 0]
        rhs[:, -1] += f[1:-1, -1]
        np.testing.assert_allclose(u[1:-1, 1:-1], np.linalg.solve(lap, rhs.ravel()).reshape(p, q), rtol=0, atol=1e-12)
        np.testing.assert_array_equal(u[[0, -1]], f[[0, -1]])
        np.testing.assert_array_equal(u[:, [0, -1]], f[:, [0, -1]])


# ----------------------------------------------------------------------------------------------
# stiff inputs: zeros in the transfer function, no noise, flat images, tiny images
# ----------------------------------------------------------------------------------------------

BOX = torch.ones(1, 9, dtype=torch.float64) / 9  # on 36 x 54, exact zeros at multiples of 54 / 9


@pytest.mark.parametrize("name", sorted(SINGLE))
def test_box_psf_with_exact_zeros_stays_finite(name):
    y = _scene(h=36, w=54)
    assert float(psf_to_otf(BOX, (36, 54)).abs().min()) < 1e-12
    out = SINGLE[name](y, BOX)
    assert bool(torch.isfinite(out).all())
    out = wiener(y, BOX, border="circular")
    assert bool(torch.isfinite(out).all())


def test_noise_free_input_stays_finite_and_close():
    sharp = _scene(c=1)
    psf = _motion_psf(5)
    y = torch.fft.irfft2(psf_to_otf(psf, (H, W)) * torch.fft.rfft2(sharp), s=(H, W))  # circular, no noise
    out, chains = unsupervised_wiener(y, psf, border="circular", generator=0, num_iter=120, min_num_iter=100,
                                      return_chains=True)
    assert bool(torch.isfinite(out).all()) and bool(torch.isfinite(chains["noise"]).all())
    assert float(chains["noise"].max()) <= 1 / torch.finfo(torch.float64).eps ** 2
    assert float((out - sharp).abs().mean()) < 0.02
    for fn in (lambda: wiener(y, psf), lambda: richardson_lucy(y, psf, num_iter=30)):
        assert bool(torch.isfinite(fn()).all())


def test_noise_precision_is_bounded():
    y = torch.full((1, 1, 24, 30), 0.5, dtype=torch.float32)  # flat and noise-free: both precisions grow
    out, chains = unsupervised_wiener(y, _motion_psf(5, torch.float32), generator=1, num_iter=60,
                                      max_precision=1e6, return_chains=True)
    assert float(chains["noise"].max()) <= 1e6 and float(chains["prior"].max()) <= 1e6
    assert bool(torch.isfinite(out).all())


@pytest.mark.parametrize("value", [0.0, 1.0])
@pytest.mark.parametrize("name", sorted(SINGLE))
def test_black_and_white_images_stay_finite(name, value):
    y = torch.full((1, 3, H, W), value, dtype=torch.float64)
    out = SINGLE[name](y, _motion_psf(5))
    assert bool(torch.isfinite(out).all())
    assert float((out - value).abs().max()) < 0.05


@pytest.mark.parametrize("method", OURS)
def test_black_and_white_fields_stay_finite(method):
    field = PSFField.from_kernels(_motion_psf(5)[None, None].expand(2, 2, 5, 5).clone(), (H, W))
    for value in (0.0, 1.0):
        out = deblur_field(torch.full((1, 1, H, W), value, dtype=torch.float64), field, method)
        assert bool(torch.isfinite(out).all())


@pytest.mark.parametrize("shape", [(1, 1), (1, 17), (17, 1), (2, 3)])
def test_tiny_images(shape):
    y = torch.rand(1, 1, *shape, dtype=torch.float64, generator=_gen())
    psf = _motion_psf(5)
    for border in WIENER_BORDERS:
        assert bool(torch.isfinite(wiener(y, psf, border=border)).all()), border
    assert bool(torch.isfinite(richardson_lucy(y, psf, num_iter=5)).all())
    assert bool(torch.isfinite(unsupervised_wiener(y, psf, generator=0, num_iter=20)).all())


def test_psf_larger_than_the_image():
    y = torch.rand(1, 1, 9, 11, dtype=torch.float64, generator=_gen())
    psf = _motion_psf(15)
    assert bool(torch.isfinite(wiener(y, psf)).all())
    assert bool(torch.isfinite(richardson_lucy(y, psf, num_iter=5)).all())


# ----------------------------------------------------------------------------------------------
# errors
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", sorted(SINGLE))
def test_nan_input_refused(name):
    y = _scene()
    y[0, 0, 3, 4] = float("nan")
    with pytest.raises(InputValueError, match="image"):
        SINGLE[name](y, _motion_psf(5))


def test_nan_field_input_refused():
    y = _scene()
    y[0, 1, 5, 5] = float("inf")
    field = PSFField.from_kernels(_motion_psf(5)[None, None].expand(2, 2, 5, 5).clone(), (H, W))
    for method in OURS:
        with pytest.raises(InputValueError, match="blurred"):
            deblur_field(y, field, method)


def test_bad_arguments_are_refused_with_the_library_errors():
    y, psf = _scene(), _motion_psf(5)
    with pytest.raises(InputTypeError, match="uint8"):
        wiener((y * 255).to(torch.uint8), psf)
    with pytest.raises(InputValueError, match="border"):
        wiener(y, psf, border="mirror")
    with pytest.raises(InputValueError, match="weight"):
        wiener(y, psf, 0.0)
    with pytest.raises(ShapeError, match="psf"):
        wiener(y, psf[None, None])
    with pytest.raises(ShapeError, match="psf"):
        wiener(y, psf.expand(3, 5, 5))  # batch of 3 PSFs for 1 image
    with pytest.raises(InputValueError, match="psf"):
        richardson_lucy(y, torch.zeros(5, 5, dtype=torch.float64))
    with pytest.raises(InputValueError, match="weight"):
        richardson_lucy(y, psf, weight=0.5)
    with pytest.raises(InputValueError, match="psf"):
        richardson_lucy(y, -psf)
    with pytest.raises(InputTypeError, match="generator"):
        unsupervised_wiener(y, psf, generator="seed")


def test_registry_errors_name_the_choices():
    field = PSFField.from_kernels(_motion_psf(5), (H, W))
    with pytest.raises(InputValueError, match="'richardson_lucy'"):
        deblur_field(_scene(), field, "lucy")
    with pytest.raises(InputTypeError, match="num_iter"):
        deblur_field(_scene(), field, "richardson_lucy", iterations=3)
    with pytest.raises(ShapeError, match="image_size"):
        deblur_field(_scene(h=H + 1), field, "wiener")
    with pytest.raises(InputValueError, match="spatial"):
        deblur_field(_scene(), field, "wiener", spatial="tiles")


def test_negative_input_to_richardson_lucy_is_warned_about():
    y = _scene() - 0.2
    with pytest.warns(TorchDeblurWarning, match="negative"):
        out = richardson_lucy(y, _motion_psf(5), num_iter=3)
    assert float(out.min()) >= 0


# ----------------------------------------------------------------------------------------------
# dtypes and layouts
# ----------------------------------------------------------------------------------------------

FLOAT_CASES = {
    "wiener masked": lambda y, p: wiener(y, p),
    "wiener liu_jia": lambda y, p: wiener(y, p, border="liu_jia"),
    "richardson_lucy": lambda y, p: richardson_lucy(y, p, num_iter=15, accelerate=True),
    "total_variation": lambda y, p: total_variation(y, p, num_iter=3),
    "unsupervised_wiener": lambda y, p: unsupervised_wiener(y, p, generator=0, num_iter=40),
}


@pytest.mark.parametrize("name", sorted(FLOAT_CASES))
def test_float32_agrees_with_float64(name):
    psf = _motion_psf(7)
    y = _valid_blur(_scene(h=H + 16, w=W + 16), psf, 8)
    out64 = FLOAT_CASES[name](y, psf)
    out32 = FLOAT_CASES[name](y.float(), psf.float())
    assert out32.dtype == torch.float32
    tol = 5e-2 if name == "unsupervised_wiener" else 2e-3  # Monte Carlo: different draws per dtype
    assert float((out32.double() - out64).abs().mean()) < tol * float(out64.abs().mean())


def test_float16_is_computed_in_float32_and_returned_as_float16():
    y = _scene().half()
    out = wiener(y, _motion_psf(5).half(), border="liu_jia")
    assert out.dtype == torch.float16 and bool(torch.isfinite(out).all())


@pytest.mark.parametrize("layout", ["2d", "3d", "channels_last", "non_contiguous"])
def test_layouts(layout):
    y = _scene(b=1, c=3)
    psf = _motion_psf(5)
    ref = wiener(y, psf, border="liu_jia")
    if layout == "2d":
        out = wiener(y[0, 0], psf, border="liu_jia")
        torch.testing.assert_close(out, ref[0, 0])
    elif layout == "3d":
        torch.testing.assert_close(wiener(y[0], psf, border="liu_jia"), ref[0])
    elif layout == "channels_last":
        torch.testing.assert_close(wiener(y.to(memory_format=torch.channels_last), psf, border="liu_jia"), ref)
    else:
        t = y.transpose(-1, -2).contiguous().transpose(-1, -2)
        assert not t.is_contiguous()
        torch.testing.assert_close(wiener(t, psf, border="liu_jia"), ref)


def test_batched_psfs_equal_one_call_per_image():
    y = _scene(b=2)
    psf = torch.stack([_motion_psf(7), _motion_psf(7).flip(-1)])
    for fn in (lambda a, p: wiener(a, p), lambda a, p: richardson_lucy(a, p, num_iter=5)):
        both = fn(y, psf)
        torch.testing.assert_close(both[0:1], fn(y[0:1], psf[0]))
        torch.testing.assert_close(both[1:2], fn(y[1:2], psf[1]))


@pytest.mark.parametrize("border", ["liu_jia", "masked"])
def test_wiener_gradcheck(border):
    y = _scene(b=1, c=1, h=5, w=6).requires_grad_(True)
    psf = _motion_psf(3)
    assert torch.autograd.gradcheck(lambda a: wiener(a, psf, 1e-2, border=border, num_iter=2), (y,), fast_mode=True)


# ----------------------------------------------------------------------------------------------
# spatially variant
# ----------------------------------------------------------------------------------------------


def _field(b=None, grid=(2, 3), k=7, seed=0, dtype=torch.float64):
    shape = (grid[0], grid[1], k, k) if b is None else (b, grid[0], grid[1], k, k)
    kern = torch.rand(*shape, generator=_gen(seed), dtype=dtype) ** 4
    return PSFField(kern / kern.sum((-2, -1), keepdim=True), (H, W))


@pytest.mark.parametrize("grid, k, window, overlap", [((2, 3), 7, "hat", 1.0), ((3, 2), 6 + 3, "cosine", 0.5), ((1, 1), 5, "hat", 1.0),
                                                      ((4, 5), 11, "hat", 0.0)])
def test_field_operator_is_adjoint_and_equals_the_blur(grid, k, window, overlap):
    field = _field(b=2, grid=grid, k=k)
    op = FieldOperator(field.kernels, (H, W), window=window, overlap=overlap, dtype=torch.float64)
    g = _gen(3)
    x = torch.rand(2, 3, *op.domain, generator=g, dtype=torch.float64)
    y = torch.rand(2, 3, H, W, generator=g, dtype=torch.float64)
    lhs, rhs = (op.forward(x) * y).sum(), (x * op.adjoint(y)).sum()
    assert abs(float(lhs - rhs)) <= 1e-12 * abs(float(lhs))
    img = torch.rand(2, 3, H, W, generator=g, dtype=torch.float64)
    for border in BORDER_TYPES:
        ref = spatially_variant_blur(img, field, border_type=border, window=window, overlap=overlap)
        torch.testing.assert_close(op.forward(op.pad(img, border)), ref)
    # the adjoint of blur.py is ours folded back by the border rule: check on the photo's own pixels
    ref_adj = spatially_variant_blur_adjoint(y, field, border_type="constant", window=window, overlap=overlap)
    torch.testing.assert_close(op.crop(op.adjoint(y)), ref_adj)


def test_uniform_field_per_region_equals_single_psf_inside():
    psf = _motion_psf(5)
    y = _scene(h=H + 30, w=W + 40)
    field = PSFField.from_kernels(psf[None, None].expand(2, 2, 5, 5).clone(), tuple(y.shape[-2:]))
    ref = wiener(y, psf)
    out = wiener_field(y, field, border="masked", margin=15)
    inner = (slice(None), slice(None), slice(12, -12), slice(12, -12))
    assert float((out - ref)[inner].abs().max()) < 2e-3


def test_uniform_field_richardson_lucy_equals_single_psf():
    psf = _motion_psf(5)
    y = _scene()
    field = PSFField.from_kernels(psf[None, None].expand(3, 2, 5, 5).clone(), (H, W))
    torch.testing.assert_close(richardson_lucy_field(y, field, num_iter=10), richardson_lucy(y, psf, num_iter=10), rtol=1e-8, atol=1e-8)


def test_richardson_lucy_field_restores_a_spatially_variant_blur():
    field = _field(grid=(2, 2), k=7)
    sharp = _scene(c=1)
    y = spatially_variant_blur(sharp, field, border_type="reflect")
    out = richardson_lucy_field(y, field, num_iter=30)
    inner = (slice(None), slice(None), slice(6, -6), slice(6, -6))
    assert (out - sharp)[inner].abs().mean() < 0.6 * (y - sharp)[inner].abs().mean()


def test_batched_field_equals_one_call_per_image():
    field = _field(b=2)
    y = _scene(b=2)
    for method in DETERMINISTIC:
        both = deblur_field(y, field, method)
        for i in range(2):
            one = deblur_field(y[i:i + 1], PSFField(field.kernels[i], (H, W)), method)
            torch.testing.assert_close(both[i:i + 1], one, rtol=1e-7, atol=1e-7)


def test_seed_stitch_uses_each_cells_psf_in_its_region():
    field = _field(grid=(2, 3), k=5)
    y = _scene()
    calls = []

    def fake(img, psf):
        calls.append(psf.shape)
        return torch.full_like(img, float(len(calls)))

    out = seed_stitch(y, field, fake)
    assert len(calls) == 6
    assert float(out[0, 0, 0, 0]) == 1 and float(out[0, 0, -1, -1]) == 6
    assert float(out[0, 0, 0, math.ceil(W / 3)]) == 2  # the second region starts at ceil(W / 3)
    seeded = deblur_field(y, field, "wiener", spatial="seed", border="circular")
    assert seeded.shape == y.shape


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")
@pytest.mark.parametrize("method", DETERMINISTIC)
def test_cuda_agrees_with_cpu(method):
    field = _field(grid=(2, 2), k=7)
    y = _scene()
    cpu = deblur_field(y, field, method)
    gpu = deblur_field(y.cuda(), field.to("cuda"), method)
    assert gpu.device.type == "cuda"
    torch.testing.assert_close(gpu.cpu(), cpu, rtol=1e-6, atol=1e-6)


def test_irfft2_matches_torch_and_keeps_gradients():
    from torchdeblur._fft import irfft2

    x = torch.rand(2, 3, 17, 24, generator=_gen(40), dtype=torch.float64)
    spec = torch.fft.rfft2(x)
    for s in (spec, spec.transpose(-1, -2).contiguous().transpose(-1, -2), spec.conj().conj(), spec.to(torch.complex64)):
        out = irfft2(s, (17, 24))
        assert out.dtype == (torch.float32 if s.dtype == torch.complex64 else torch.float64)
        assert torch.allclose(out.double(), x, atol=1e-6)
    assert torch.allclose(irfft2(spec, (17, 24), norm="ortho"), torch.fft.irfft2(spec, s=(17, 24), norm="ortho"))
    leaf = x.clone().requires_grad_(True)
    irfft2(torch.fft.rfft2(leaf) * 2.0, (17, 24)).sum().backward()  # needs a gradient: torch's own transform
    assert torch.allclose(leaf.grad, torch.full_like(x, 2.0))


# ----------------------------------------------------------------------------------------------
# one signature for every deconvolver
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", sorted(METHODS))
def test_every_deconvolver_has_the_one_signature(name):
    import inspect

    for fn in (SINGLE_PSF[name], METHODS[name]):
        params = inspect.signature(fn).parameters
        names = list(params)
        assert names[2] == "weight" and params["weight"].kind is inspect.Parameter.POSITIONAL_OR_KEYWORD, fn.__name__
        for key in ("num_iter", "border", "callback"):
            assert params[key].kind is inspect.Parameter.KEYWORD_ONLY, (fn.__name__, key)
        assert params["callback"].default is None
        assert params["border"].default in BORDERS
    single, field = (inspect.signature(f).parameters for f in (SINGLE_PSF[name], METHODS[name]))
    assert single["weight"].default == field["weight"].default
    assert single["num_iter"].default == field["num_iter"].default
    if name != "wiener":  # per region, Wiener's tiles default to liu_jia (one FFT pair, see wiener_field)
        assert single["border"].default == field["border"].default


def test_one_default_method_everywhere():
    import inspect

    import torchdeblur as td
    from torchdeblur.pipeline import PipelineConfig

    assert inspect.signature(td.deblur).parameters["method"].default == DEFAULT_METHOD
    assert inspect.signature(td.Deblur).parameters["method"].default == DEFAULT_METHOD
    assert inspect.signature(deblur_field).parameters["method"].default == DEFAULT_METHOD
    assert PipelineConfig.load("default").method == DEFAULT_METHOD == PipelineConfig().method


@pytest.mark.parametrize("name", sorted(METHODS))
def test_callback_is_called_with_an_image(name):
    field = _field(grid=(2, 2), k=5)
    y = _scene()
    seen = []
    options = {"num_iter": 2} if name not in ("unsupervised_wiener", "unsupervised_wiener_skimage") else {"num_iter": 20}
    deblur_field(y, field, name, callback=lambda i, x: seen.append((i, tuple(x.shape))), **options)
    assert seen and all(shape == tuple(y.shape) for _, shape in seen)
    assert [i for i, _ in seen] == sorted(i for i, _ in seen)


@pytest.mark.parametrize("chunk", [None, 17, 2 * 17, 12 * 17])
def test_total_variation_curvature_is_the_divergence_of_the_unit_gradient(chunk, monkeypatch):
    """Whole, and in bands of 1, 2 and 12 rows (the last band short): the bands read the rows beside them."""
    import importlib

    from torchdeblur.deconv.richardson_lucy import TV_EPSILON, forward_differences, forward_differences_adjoint, \
        total_variation_curvature

    if chunk is not None:
        monkeypatch.setattr(importlib.import_module("torchdeblur.deconv.differences"), "TV_CHUNK", chunk)
    x = torch.rand(2, 3, 13, 17, generator=torch.Generator().manual_seed(2), dtype=torch.float64)
    dx, dy = forward_differences(x)
    mag = torch.sqrt(dx * dx + dy * dy + TV_EPSILON**2)
    torch.testing.assert_close(total_variation_curvature(x), -forward_differences_adjoint(dx / mag, dy / mag),
                               rtol=0, atol=1e-12)


def test_richardson_lucy_clamps_rounding_silently_and_warns_on_negative_data():
    """The library's own FFT blur leaves values like -3.5e-7 in float32: rounding, not data."""
    import warnings

    from torchdeblur.deconv.richardson_lucy import ROUNDING_NEGATIVE

    psf = torch.ones(5, 5) / 25
    y = torch.rand(1, 1, 21, 23, generator=torch.Generator().manual_seed(0))
    y[0, 0, 3, 4] = -3.5e-7
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        richardson_lucy(y, psf, num_iter=2)
    assert 3.5e-7 < ROUNDING_NEGATIVE * torch.finfo(torch.float32).eps
    y[0, 0, 3, 4] = -0.01
    with pytest.warns(TorchDeblurWarning, match=r"negative values \(minimum -0.01\)"):
        richardson_lucy(y, psf, num_iter=2)


# ----------------------------------------------------------------------------------------------
# Richardson-Lucy's multiscale start and extrapolation (issue 32)
# ----------------------------------------------------------------------------------------------


def _streak_field(h, w, length, grid=(2, 2), dtype=torch.float64):
    """A field of curved streaks ``length`` px long, each cell's bent another way (asymmetric)."""
    k = 2 * length + 1
    kern = torch.zeros(*grid, k, k, dtype=dtype)
    for i in range(grid[0]):
        for j in range(grid[1]):
            for t in range(length):
                kern[i, j, length + round((t / length) ** 2 * length * 0.4 * (1 + i)), length + t - j * length // 3] += 1.0
    return PSFField.from_kernels(kern / kern.sum((-2, -1), keepdim=True), (h, w))


def _psnr(a, b, crop):
    err = (a - b)[..., crop:-crop, crop:-crop].pow(2).mean()
    return float(10 * torch.log10(1.0 / err))


def test_downscale_kernels_halves_every_offset_and_keeps_the_mass():
    from torchdeblur.deconv.richardson_lucy import downscale_kernels

    k = torch.rand(2, 3, 21, 21, generator=_gen(7), dtype=torch.float64) ** 4 * 3  # asymmetric, unnormalised
    small = downscale_kernels(k)
    assert small.shape[-1] % 2 == 1 and small.shape[-1] == 2 * math.ceil(10 / 2) + 3
    torch.testing.assert_close(small.sum((-2, -1)), k.sum((-2, -1)))
    d, ds = torch.arange(21, dtype=torch.float64) - 10, torch.arange(small.shape[-1], dtype=torch.float64) - small.shape[-1] // 2
    for axis, (dd, dds) in enumerate(((d[:, None], ds[:, None]), (d[None, :], ds[None, :]))):
        moment = (k * dd).sum((-2, -1)) / k.sum((-2, -1))
        torch.testing.assert_close((small * dds).sum((-2, -1)) / small.sum((-2, -1)), moment / 2)  # the centroid halves
    delta = downscale_kernels(_delta(9)[None])
    assert float(delta[0, delta.shape[-1] // 2, delta.shape[-1] // 2]) == 1.0  # no blur stays no blur


def test_upsample_domain_is_exact_on_a_plane():
    from torchdeblur.deconv.richardson_lucy import downscale_image, upsample_domain

    fine_margins, coarse_margins, (h, w) = (6, 2, 3, 8), (3, 1, 2, 4), (37, 53)
    rows = torch.arange(-fine_margins[0], h + fine_margins[1], dtype=torch.float64)[:, None]
    cols = torch.arange(-fine_margins[2], w + fine_margins[3], dtype=torch.float64)[None, :]
    plane = (0.3 * rows - 0.7 * cols + 50.0).expand(1, 2, -1, -1)
    # the coarse estimate of the plane: its value at fine position 2 j + 0.5, margins included
    ci = torch.arange(-coarse_margins[0], math.ceil(h / 2) + coarse_margins[1], dtype=torch.float64)[:, None]
    cj = torch.arange(-coarse_margins[2], math.ceil(w / 2) + coarse_margins[3], dtype=torch.float64)[None, :]
    coarse = (0.3 * (2 * ci + 0.5) - 0.7 * (2 * cj + 0.5) + 50.0).expand(1, 2, -1, -1)
    up = upsample_domain(coarse, coarse_margins, fine_margins, tuple(plane.shape[-2:]))
    assert up.shape == plane.shape
    inner = (slice(None), slice(None), slice(2, -2), slice(2, -6))  # beyond the coarse domain it is repeated
    torch.testing.assert_close(up[inner], plane[inner])
    image = plane[..., fine_margins[0]: fine_margins[0] + h, fine_margins[2]: fine_margins[2] + w]
    torch.testing.assert_close(downscale_image(image)[..., :-1, :-1], coarse[..., 3:-2, 2:-5])  # 2 x 2 means


@pytest.mark.parametrize("coarse_margins, fine_margins, size", [
    ((3, 1, 2, 4), (6, 2, 3, 8), (37, 53)),      # fine margins about twice the coarse
    ((0, 0, 0, 0), (5, 5, 9, 9), (20, 31)),      # the fine domain reaches past the coarse one: its edge repeated
    ((7, 0, 10, 3), (13, 0, 19, 5), (40, 44)),   # one-sided streaks, as the 12 MP photo's
    ((4, 4, 4, 4), (1, 0, 2, 1), (9, 12)),       # coarse margins wider than the fine ones
])
def test_upsample_domain_is_bilinear_at_the_fine_positions(coarse_margins, fine_margins, size):
    # each fine domain pixel from the bilinear weights of its coarse position (i - tf - 0.5) / 2 + tc,
    # clamped to the coarse domain: written out axis by axis, in float64
    from torchdeblur.deconv.richardson_lucy import upsample_domain

    h, w = size
    coarse_domain = (math.ceil(h / 2) + coarse_margins[0] + coarse_margins[1],
                     math.ceil(w / 2) + coarse_margins[2] + coarse_margins[3])
    fine_domain = (h + fine_margins[0] + fine_margins[1], w + fine_margins[2] + fine_margins[3])
    xc = torch.rand(2, 3, *coarse_domain, dtype=torch.float64, generator=torch.Generator().manual_seed(5)) - 0.1

    def weights(n_fine, before_f, before_c, n_coarse):
        pos = ((torch.arange(n_fine, dtype=torch.float64) - before_f - 0.5) / 2 + before_c).clamp(0, n_coarse - 1)
        m = torch.zeros(n_fine, n_coarse, dtype=torch.float64)
        lo = pos.floor().long()
        hi = (lo + 1).clamp(max=n_coarse - 1)
        m[torch.arange(n_fine), lo] += 1 - (pos - lo)
        m[torch.arange(n_fine), hi] += pos - lo
        return m

    rows = weights(fine_domain[0], fine_margins[0], coarse_margins[0], coarse_domain[0])
    cols = weights(fine_domain[1], fine_margins[2], coarse_margins[2], coarse_domain[1])
    expected = (rows @ xc @ cols.T).clamp_min(0.0)
    got = upsample_domain(xc, coarse_margins, fine_margins, fine_domain)
    assert got.shape == expected.shape
    torch.testing.assert_close(got, expected, rtol=0, atol=1e-12)


def test_levels_zero_and_auto_on_short_kernels_are_the_plain_update():
    x = _scene(c=3, h=45, w=61)
    field = PSFField.from_kernels(torch.stack([_motion_psf(9)] * 2).reshape(1, 2, 9, 9), (45, 61))
    plain = richardson_lucy_field(x, field, 2e-3, num_iter=7, saturation="auto")
    for options in ({"levels": 0}, {"levels": "auto"}, {"levels": "auto", "coarse_iter": 3}):
        torch.testing.assert_close(richardson_lucy_field(x, field, 2e-3, num_iter=7, saturation="auto", **options),
                                   plain, rtol=0, atol=0)
    # num_iter="auto" is 30 where no coarse level runs
    torch.testing.assert_close(richardson_lucy_field(x, field, 2e-3, num_iter="auto", levels="auto"),
                               richardson_lucy_field(x, field, 2e-3, num_iter=30), rtol=0, atol=0)


def _bent_streaks():
    """``(sharp, field, blurred)``: the camera man blurred by streaks 70 px long, bent another way in
    each cell of a 2 x 2 field (1 coarse level)."""
    import skimage.data

    sharp = 0.05 + 0.9 * torch.from_numpy(skimage.data.camera()[:384:2, :512:2] / 255.0)[None, None]
    h, w = sharp.shape[-2:]
    length = 70
    kern = torch.zeros(2, 2, 2 * length + 1, 2 * length + 1, dtype=torch.float64)
    for i in range(2):
        for j in range(2):
            for t in range(length):
                kern[i, j, length + round(0.15 * (1 + i) * t), length + t - 3 * j] += 1.0 / length
    field = PSFField.from_kernels(kern, (h, w))
    return sharp, field, spatially_variant_blur(sharp, field, border_type="reflect")


def test_the_multiscale_start_converges_on_long_blur_where_plain_rl_stops_short():
    sharp, field, blurred = _bent_streaks()
    plain = richardson_lucy_field(blurred, field, num_iter=30)
    seen = []
    multi = richardson_lucy_field(blurred, field, num_iter="auto", levels="auto", callback=lambda i, x: seen.append(i))
    assert seen == list(range(FINE_ITER))  # the callback sees the full-resolution iterations only
    # measured 19.37 against 19.06 dB (100 plain iterations: 19.90; with the coarse level extrapolated
    # and 10 full-resolution iterations after it, 20.07)
    assert _psnr(multi, sharp, 16) > _psnr(plain, sharp, 16) + 0.15
    assert bool((multi >= 0).all()) and bool(torch.isfinite(multi).all())


def test_the_extrapolated_coarse_levels_converge_further_than_plain_ones(monkeypatch):
    # the start alone (no full-resolution iteration) on the 70 px bent streaks, noise and the
    # total-variation term: measured 18.84 / 19.81 / 20.34 dB extrapolated after 10 / 20 / 30
    # coarse iterations, 18.14 / 18.68 / 19.00 plain
    spatial = sys.modules["torchdeblur.deconv.spatial"]
    sharp, field, blurred = _bent_streaks()
    noisy = (blurred + 0.01 * torch.randn(blurred.shape, generator=_gen(5), dtype=torch.float64)).clamp_min(0)

    def start(count, extrapolated):
        monkeypatch.setattr(spatial, "COARSE_ACCELERATE", extrapolated)
        out = richardson_lucy_field(noisy, field, 3e-3, num_iter=0, levels=1, coarse_iter=count)
        assert float(out.min()) >= 0.0 and bool(torch.isfinite(out).all())
        return _psnr(out, sharp, 16)

    fast = start(10, True)
    assert fast > start(20, False)  # half the iterations, further
    assert start(30, True) > start(30, False) + 0.8


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_the_extrapolated_point_in_place_is_the_recorded_one_bit_for_bit(dtype):
    rl = sys.modules["torchdeblur.deconv.richardson_lucy"]
    g = _gen(8)
    x, x_prev = (torch.rand(2, 3, 31, 45, generator=g, dtype=torch.float64).to(dtype) for _ in range(2))
    g1, g2 = ((torch.rand(2, 3, 31, 45, generator=g, dtype=torch.float64) - 0.5).to(dtype) for _ in range(2))
    g2[1, 2] = -g1[1, 2]  # a channel where the changes never agree: no extrapolation there
    kept = [t.clone() for t in (x, x_prev, g1, g2)]
    fast = rl._extrapolated(x, x_prev, g1, g2)
    recorded = rl._extrapolated(x.clone().requires_grad_(True), x_prev, g1, g2).detach()
    assert torch.equal(fast, recorded)
    assert torch.equal(fast[1, 2], x[1, 2])
    assert all(torch.equal(a, b) for a, b in zip((x, x_prev, g1, g2), kept))  # the inputs left as they were


def test_multiscale_options_are_checked():
    x = _scene()
    field = _streak_field(H, W, 8)
    with pytest.raises(InputValueError, match="`levels`.*`init`"):
        richardson_lucy_field(x, field, levels=1, init=x)
    with pytest.raises(InputValueError, match="levels"):
        richardson_lucy_field(x, field, levels=9)
    with pytest.raises(InputValueError, match="levels"):
        richardson_lucy_field(x, field, levels="many")
    with pytest.raises(InputValueError, match="coarse_iter"):
        richardson_lucy_field(x, field, levels=2, coarse_iter=(3, 4, 5))
    with pytest.raises(InputValueError, match="num_iter"):
        richardson_lucy_field(x, field, num_iter="lots")
    # "auto" with a start given: the start is the caller's, no coarse level
    torch.testing.assert_close(richardson_lucy_field(x, field, levels="auto", init=x, num_iter=3),
                               richardson_lucy_field(x, field, init=x, num_iter=3), rtol=0, atol=0)


def test_extrapolation_works_with_the_total_variation_term_and_never_zeroes_a_pixel():
    """Issue 32: ``accelerate=True`` was plain RL once the total-variation term was on (its factor fell
    to 0 from the 4th iteration), and its projection set pixels to exactly 0, where a multiplicative
    update leaves them for good."""
    h, w = 64, 80
    sharp = _scene(c=1, h=h, w=w, seed=4)
    field = _streak_field(h, w, 12)
    g = _gen(5)
    blurred = (spatially_variant_blur(sharp, field, border_type="reflect") + 0.01 * torch.randn(1, 1, h, w, generator=g,
                                                                                                 dtype=torch.float64)).clamp_min(0)
    plain = richardson_lucy_field(blurred, field, 3e-3, num_iter=10)
    fast = richardson_lucy_field(blurred, field, 3e-3, num_iter=10, accelerate=True)
    assert _psnr(fast, sharp, 12) > _psnr(plain, sharp, 12) + 0.3
    assert float(fast.min()) > 0.0 and bool(torch.isfinite(fast).all())


def test_the_in_place_loop_is_the_recorded_one():
    """Richardson-Lucy works in place on its temporaries unless autograd records it: the same numbers."""
    from torchdeblur.deconv.richardson_lucy import total_variation_curvature

    x = _scene(c=2, h=29, w=41)
    field = _streak_field(29, 41, 6)
    sat = x.clone()
    sat[..., 5:9, 10:14] = 1.0
    for options in ({}, {"weight": 4e-3}, {"weight": 4e-3, "saturation": "auto"}, {"weight": 4e-3, "accelerate": True}):
        quiet = richardson_lucy_field(sat, field, num_iter=5, **options)
        recorded = richardson_lucy_field(sat.clone().requires_grad_(True), field, num_iter=5, **options)
        torch.testing.assert_close(recorded.detach(), quiet, rtol=1e-12, atol=1e-12)
    y = x.clone().requires_grad_(True)
    richardson_lucy_field(y, field, 4e-3, num_iter=3).sum().backward()
    assert bool(torch.isfinite(y.grad).all())
    torch.testing.assert_close(total_variation_curvature(x), total_variation_curvature(x.clone().requires_grad_(True)).detach(),
                               rtol=0, atol=0)


def test_richardson_lucy_tv_agrees_in_float32_and_float64_on_clipped_highlights():
    """Issue 32: in the domain's margins, which the photo sees little of, the total-variation term ran
    the multiplicative update's denominator, and float32 and float64 drifted 0.06 apart within three
    iterations on a clipped scene; the prior now weakens with ``A^T 1`` there."""
    sharp = (1.6 * _scene(c=1, h=H, w=W, seed=9)).clamp(max=1.0)
    psf = _motion_psf(9)
    field = PSFField.from_kernels(psf[None, None], (H, W))
    blurred = (1.3 * spatially_variant_blur(sharp, field, border_type="reflect")).clamp(max=1.0)
    out64 = richardson_lucy_field(blurred, field, 3e-3, num_iter=30)
    out32 = richardson_lucy_field(blurred.float(), PSFField.from_kernels(psf.float()[None, None], (H, W)), 3e-3,
                                  num_iter=30)
    assert float((out32.double() - out64).abs().max()) < 0.01


def test_the_damped_tv_step_keeps_float32_with_float64_on_a_clipped_plateau():
    """Issue 32: the tensors' default weight for 2.6 / 255 and more (from 0.005) left the explicit
    total-variation step chaotic on the stability report's clipped tensor (a plateau whose estimate
    ripples far above ``TV_EPSILON``): float32 and float64 ended more than 0.01 apart. The damped
    step (:data:`TV_DAMPING`, what that weight comes with) keeps them together; ``tv_damping`` is checked."""
    from _scenes import asym_kernel, tiled_photo
    from torchdeblur.deconv.richardson_lucy import TV_DAMPING

    sharp = (1.6 * tiled_photo(H, W)).clamp(max=1.0)
    k = asym_kernel(9)
    blurred = (1.3 * spatially_variant_blur(sharp, PSFField.from_kernels(k, (H, W)), border_type="reflect")).clamp(max=1.0)

    def apart(**options) -> float:
        out64 = richardson_lucy_field(blurred, PSFField.from_kernels(k, (H, W)), 0.007, **options)
        out32 = richardson_lucy_field(blurred.float(), PSFField.from_kernels(k.float(), (H, W)), 0.007, **options)
        return float((out32.double() - out64).abs().max())

    assert apart() > 0.01
    assert apart(tv_damping=TV_DAMPING) < 0.005
    for bad in (1.0, -0.1):
        with pytest.raises(InputValueError, match="tv_damping"):
            richardson_lucy_field(blurred, PSFField.from_kernels(k, (H, W)), 0.007, tv_damping=bad)
    with pytest.raises(InputValueError, match="tv_damping"):
        richardson_lucy(blurred, k, 0.007, tv_damping=2.0)
