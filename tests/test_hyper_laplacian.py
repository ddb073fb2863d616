"""Tests of torchdeblur.deconv.hyper_laplacian: x-step, w-step, limits, boundaries, errors."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from torchdeblur.errors import InputTypeError, InputValueError, ShapeError, TorchDeblurWarning
from torchdeblur.field import PSFField
from torchdeblur.deconv.half_quadratic import _Fourier, _grad, _solve
from torchdeblur.deconv.hyper_laplacian import (
    LAMBDA_POWER,
    LAMBDA_SCALE,
    LONG_PSF,
    NOISE_FLOOR,
    beta_schedule,
    default_lambda,
    deconvolve_regions,
    estimate_noise,
    hyper_laplacian,
    hyper_laplacian_field,
    shrink,
    threshold,
)

F64 = torch.float64


pytestmark = pytest.mark.usefixtures("one_thread")


def _gen(seed: int = 0) -> torch.Generator:
    return torch.Generator().manual_seed(seed)


def _asymmetric_psf(k: int, seed: int = 0, dtype=F64) -> torch.Tensor:
    """A random, clearly asymmetric kernel (mass towards the top-left), sums to 1."""
    p = torch.rand(k, k, generator=_gen(seed), dtype=F64)
    p = p * torch.linspace(2.0, 0.2, k, dtype=F64)[:, None] * torch.linspace(1.5, 0.3, k, dtype=F64)[None, :]
    return (p / p.sum()).to(dtype)


def _circular_conv_matrix(psf: torch.Tensor, h: int, w: int) -> torch.Tensor:
    """Dense ``(HW, HW)`` matrix of true circular convolution with a centred kernel."""
    k = psf.shape[-1]
    c = k // 2
    mat = torch.zeros(h * w, h * w, dtype=F64)
    for v in range(h):
        for u in range(w):
            for i in range(k):
                for j in range(k):
                    # b(v, u) += K[i, j] x(v - (i - c), u - (j - c))
                    src = ((v - (i - c)) % h) * w + (u - (j - c)) % w
                    mat[v * w + u, src] += psf[i, j]
    return mat


def _difference_matrices(h: int, w: int):
    eye_h, eye_w = torch.eye(h, dtype=F64), torch.eye(w, dtype=F64)
    fw = torch.roll(eye_w, 1, dims=1) - eye_w  # (x[u + 1] - x[u]) periodic, as a (W, W) matrix
    fh = torch.roll(eye_h, 1, dims=1) - eye_h
    return torch.kron(eye_h, fw), torch.kron(fh, eye_w)


def _smooth_image(h: int, w: int, seed: int = 0, dtype=F64, noise: float = 0.01) -> torch.Tensor:
    """A piecewise-smooth test image in [0.1, 0.9] with edges, (1, 1, H, W)."""
    g = _gen(seed)
    v = torch.arange(h, dtype=F64)[:, None]
    u = torch.arange(w, dtype=F64)[None, :]
    img = 0.5 + 0.2 * torch.sin(u / 5.0) * torch.cos(v / 7.0)
    img = img + 0.2 * ((u - w / 3) ** 2 + (v - h / 2) ** 2 < (min(h, w) / 4) ** 2).to(F64)
    img = img - 0.15 * (u > 0.7 * w).to(F64) * (v < 0.4 * h).to(F64)
    return (img + noise * torch.randn(h, w, generator=g, dtype=F64)).clamp(0.1, 0.9)[None, None].to(dtype)


def _circular_blur(x: torch.Tensor, psf: torch.Tensor) -> torch.Tensor:
    h, w = x.shape[-2:]
    return torch.fft.irfft2(_Fourier(psf[None, None], (h, w), torch.ones(1, 1, 1, 1, dtype=x.dtype)).k * torch.fft.rfft2(x), s=(h, w))


# ----------------------------------------------------------------------------------------------
# x-step and the Gaussian (alpha = 2) limit
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("k", [3, 5, 13])  # 13 > 9 rows: the kernel folds onto the periodic grid
def test_x_step_equals_dense_solve(k):
    h, w = 9, 11
    psf = _asymmetric_psf(k, seed=k)
    lam, beta = 37.0, 5.5
    g = _gen(1)
    y = torch.rand(1, 1, h, w, generator=g, dtype=F64)
    wx = torch.randn(1, 1, h, w, generator=g, dtype=F64)
    wy = torch.randn(1, 1, h, w, generator=g, dtype=F64)
    ops = _Fourier(psf[None, None], (h, w), torch.full((1, 1, 1, 1), lam, dtype=F64))
    x = torch.fft.irfft2(ops.x_step(ops.data_term(y), wx, wy, beta), s=(h, w)).reshape(-1)

    kmat = _circular_conv_matrix(psf, h, w)
    dx, dy = _difference_matrices(h, w)
    normal = lam * kmat.T @ kmat + beta * (dx.T @ dx + dy.T @ dy)
    rhs = lam * kmat.T @ y.reshape(-1) + beta * (dx.T @ wx.reshape(-1) + dy.T @ wy.reshape(-1))
    expected = torch.linalg.solve(normal, rhs)
    assert torch.allclose(x, expected, rtol=1e-10, atol=1e-12)
    # the gradient used by the w-step is the same difference operator
    gx, gy = _grad(y)
    assert torch.allclose(gx.reshape(-1), dx @ y.reshape(-1))
    assert torch.allclose(gy.reshape(-1), dy @ y.reshape(-1))


def test_forward_differences_adjoint():
    from torchdeblur.deconv.richardson_lucy import forward_differences, forward_differences_adjoint

    g = _gen(2)
    x = torch.randn(2, 3, 9, 11, generator=g, dtype=F64)
    wx, wy = torch.randn(2, 2, 3, 9, 11, generator=g, dtype=F64)
    gx, gy = forward_differences(x)
    lhs = (gx * wx).sum() + (gy * wy).sum()
    rhs = (x * forward_differences_adjoint(wx, wy)).sum()
    assert torch.isclose(lhs, rhs, rtol=1e-12)


def test_alpha_two_is_wiener_with_gradient_prior():
    """With alpha = 2 the splitting at a fixed beta converges to the Fourier closed form with
    prior weight 2 beta / (beta + 2) (the w-step's exact minimum at that beta)."""
    h, w = 37, 53
    psf = _asymmetric_psf(7, seed=3)
    y = _circular_blur(_smooth_image(h, w), psf) + 0.01 * torch.randn(1, 1, h, w, generator=_gen(4), dtype=F64)
    lam, beta = 200.0, 1.0
    x = hyper_laplacian(y, psf, weight=lam, alpha=2.0, border="circular", beta_start=beta, beta_max=beta, inner_iterations=60)
    ops = _Fourier(psf[None, None], (h, w), torch.full((1, 1, 1, 1), lam, dtype=F64))
    weight = 2.0 * beta / (beta + 2.0)
    expected = torch.fft.irfft2(ops.data_term(y) / (ops.lam_k2 + weight * ops.d2), s=(h, w))
    assert torch.allclose(x, expected, rtol=0, atol=1e-11)


# ----------------------------------------------------------------------------------------------
# w-step
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("alpha", [0.5, 2.0 / 3.0, 1.0, 0.8, 1.5])
@pytest.mark.parametrize("beta", [0.5, 4.0, 181.0])
def test_shrink_matches_brute_force(alpha, beta):
    v = torch.linspace(-2.5, 2.5, 101, dtype=F64)
    w = shrink(v, beta, alpha)

    def objective(cand, vv):
        return cand.abs() ** alpha + 0.5 * beta * (cand - vv[:, None]) ** 2

    coarse = torch.linspace(-2.6, 2.6, 5201, dtype=F64)  # step 1e-3, then 1e-6 around the best
    start = coarse[objective(coarse[None], v).argmin(dim=1)]
    fine = start[:, None] + torch.linspace(-2e-3, 2e-3, 4001, dtype=F64)
    best_on_grid = torch.minimum(objective(fine, v).min(dim=1).values, objective(torch.zeros(1, 1, dtype=F64), v)[:, 0])
    ours = objective(w[:, None], v)[:, 0]
    # an exact minimiser is never worse than the grid's best, which is within beta h^2 / 2 of it
    assert bool((ours <= best_on_grid + 1e-12).all())
    assert bool((best_on_grid - ours <= 0.5 * beta * 1e-12 + 1e-10).all())
    assert bool((torch.sign(w) * torch.sign(v) >= 0).all()) and bool((w.abs() <= v.abs()).all())


@pytest.mark.parametrize("alpha", [0.5, 2.0 / 3.0, 1.0, 0.8])
def test_threshold_is_where_shrink_leaves_zero(alpha):
    for beta in (1.0, 8.0, 256.0):
        tau = threshold(beta, alpha)
        near = torch.tensor([tau * (1 - 1e-6), tau * (1 + 1e-6)], dtype=F64)
        out = shrink(near, beta, alpha)
        assert out[0] == 0 and out[1] > 0


def test_shrink_float32_matches_float64():
    v = torch.randn(10_000, generator=_gen(5), dtype=F64) * 0.3
    for alpha in (0.5, 2.0 / 3.0):
        for beta in (2.83, 181.0):
            a = shrink(v, beta, alpha)
            b = shrink(v.float(), beta, alpha).double()
            tau = threshold(beta, alpha)
            away = (v.abs() - tau).abs() > 1e-5  # float32 may round across the threshold itself
            assert torch.allclose(a[away], b[away], rtol=2e-5, atol=2e-6)


def test_shrink_refuses_bad_arguments():
    v = torch.zeros(3)
    with pytest.raises(InputValueError, match="alpha"):
        shrink(v, 1.0, alpha=2.5)
    with pytest.raises(InputValueError, match="beta"):
        shrink(v, 0.0)
    with pytest.raises(InputValueError, match="NaN"):
        shrink(torch.tensor([float("nan")]), 1.0)
    with pytest.raises(InputTypeError, match="floating-point"):
        shrink(torch.zeros(3, dtype=torch.int64), 1.0)


# ----------------------------------------------------------------------------------------------
# the solver
# ----------------------------------------------------------------------------------------------


def test_delta_psf_with_weak_prior_returns_input():
    """A delta PSF and a weak prior (large data weight lam; the paper's lam multiplies the data
    term) give back the input."""
    x = _smooth_image(37, 53)
    delta = torch.zeros(5, 5, dtype=F64)
    delta[2, 2] = 1.0
    out = hyper_laplacian(x, delta, weight=1e7)
    assert (out - x).abs().max() < 2e-3
    assert (out - x).abs().mean() < 2e-4


def test_delta_psf_returns_the_input_whatever_the_prior():
    """No blur, nothing to remove: every deconvolver returns its input for a centred delta
    (DESIGN section 9), the hyper-Laplacian included (it would otherwise denoise)."""
    x = _smooth_image(37, 53)
    delta = torch.zeros(3, 3, dtype=F64)
    delta[1, 1] = 1.0
    torch.testing.assert_close(hyper_laplacian(x, delta), x, rtol=0, atol=1e-12)


def test_restores_sharper_than_blurred_on_odd_non_square():
    h, w = 37, 53
    sharp = _smooth_image(h, w)
    psf = _asymmetric_psf(7, seed=6)
    blurred = _circular_blur(sharp, psf)
    out = hyper_laplacian(blurred, psf, weight=1e4, border="circular")
    err_out = float(((out - sharp) ** 2).mean())
    err_in = float(((blurred - sharp) ** 2).mean())
    assert err_out < 0.2 * err_in
    assert out.shape == (1, 1, h, w)


@pytest.mark.parametrize("border", ["masked", "liu_jia", "circular"])
def test_transpose_equivariance(border):
    """Transposing image and PSF transposes the result: H and W are never swapped."""
    x = torch.rand(2, 3, 37, 53, generator=_gen(7), dtype=F64)
    psf = _asymmetric_psf(5, seed=8)
    a = hyper_laplacian(x, psf, weight=500.0, border=border)
    b = hyper_laplacian(x.transpose(-1, -2), psf.T, weight=500.0, border=border)
    assert torch.allclose(a, b.transpose(-1, -2), atol=1e-10)


@pytest.mark.parametrize(
    "image",
    [torch.zeros(1, 3, 37, 53, dtype=F64), torch.ones(1, 3, 37, 53, dtype=F64)],
    ids=["black", "white"],
)
def test_constant_images_are_kept(image):
    box = torch.ones(7, 7, dtype=F64) / 49  # zeros in its transfer function
    out = hyper_laplacian(image, box)
    assert bool(torch.isfinite(out).all())
    assert torch.allclose(out, image, atol=1e-9)


def test_noisy_black_image_with_negative_values_is_finite():
    """Noise around 0 gives negative pixels and negative gradients: no fractional power of a
    negative number is taken (the w-step works on |v|)."""
    x = 0.01 * torch.randn(1, 3, 37, 53, generator=_gen(25), dtype=torch.float32)
    for alpha in (0.5, 2.0 / 3.0, 0.8, 1.0):
        out = hyper_laplacian(x, torch.ones(5, 5) / 25, alpha=alpha)
        assert bool(torch.isfinite(out).all())
        assert float(out.abs().mean()) < float(x.abs().mean())


@pytest.mark.parametrize("border", ["masked", "liu_jia", "circular"])
def test_box_psf_noise_free_input_is_finite_and_bounded(border):
    r = 4
    scene = _smooth_image(37 + 2 * r, 53 + 2 * r)
    box = torch.zeros(9, 9, dtype=F64)
    box[4, :] = 1 / 9  # a 1-D box: exact zeros in its transfer function
    blurred = _circular_blur(scene, box)[..., r:-r, r:-r]  # what lies beyond the border is unknown
    sharp = scene[..., r:-r, r:-r]
    out = hyper_laplacian(blurred, box, border=border)  # noise-free: sigma at the floor
    assert bool(torch.isfinite(out).all())
    if border != "circular":
        assert float(out.min()) > -0.1 and float(out.max()) < 1.1  # the periodic model rings at the (non-periodic) border: finite only
        inner = (..., slice(r, -r), slice(2 * r, -2 * r))
        assert float(((out - sharp)[inner] ** 2).mean()) < 0.5 * float(((blurred - sharp)[inner] ** 2).mean())


def test_float32_matches_float64():
    sharp = _smooth_image(37, 53)
    psf = _asymmetric_psf(7, seed=9)
    blurred = _circular_blur(sharp, psf) + 0.005 * torch.randn(1, 1, 37, 53, generator=_gen(10), dtype=F64)
    a = hyper_laplacian(blurred, psf)
    b = hyper_laplacian(blurred.float(), psf.float())
    assert b.dtype == torch.float32 and a.dtype == F64
    diff = (a - b.double()).abs()
    assert float(diff.mean()) < 2e-5 and float(diff.max()) < 5e-3


def test_batch_channels_and_per_image_psfs_match_single_calls():
    g = _gen(11)
    x = torch.rand(2, 3, 21, 26, generator=g, dtype=F64)
    psfs = torch.stack([_asymmetric_psf(5, seed=12), _asymmetric_psf(5, seed=13)])
    both = hyper_laplacian(x, psfs, weight=torch.tensor([300.0, 900.0], dtype=F64))
    for i, lam in enumerate((300.0, 900.0)):
        one = hyper_laplacian(x[i], psfs[i], weight=lam)  # (C, H, W) layout
        assert torch.allclose(both[i], one, atol=1e-12)
    chan = hyper_laplacian(x[0, 1], psfs[0], weight=300.0)  # (H, W) layout
    assert torch.allclose(both[0, 1], chan, atol=1e-12)


def test_layouts_non_contiguous_and_channels_last():
    x = torch.rand(1, 3, 37, 53, generator=_gen(14), dtype=torch.float32)
    psf = _asymmetric_psf(5, dtype=torch.float32)
    ref = hyper_laplacian(x, psf, weight=400.0)
    assert torch.allclose(hyper_laplacian(x.contiguous(memory_format=torch.channels_last), psf, weight=400.0), ref, atol=1e-6)
    wide = torch.rand(1, 3, 37, 106, dtype=torch.float32)
    wide[..., ::2] = x
    assert torch.allclose(hyper_laplacian(wide[..., ::2], psf, weight=400.0), ref, atol=1e-6)
    assert hyper_laplacian(x[0, 0].half(), psf, weight=400.0).dtype == torch.float16


def test_default_lambda_follows_the_noise_estimate():
    x = _smooth_image(40, 60) + 0.02 * torch.randn(1, 1, 40, 60, generator=_gen(15), dtype=F64)
    sigma = float(estimate_noise(x))
    a = hyper_laplacian(x, torch.ones(1, 1, dtype=F64))
    b = hyper_laplacian(x, torch.ones(1, 1, dtype=F64), weight=LAMBDA_SCALE * sigma**-LAMBDA_POWER)
    c = hyper_laplacian(x, torch.ones(1, 1, dtype=F64), noise_sigma=sigma)
    assert torch.allclose(a, b) and torch.allclose(a, c)
    assert default_lambda(0.0) == pytest.approx(LAMBDA_SCALE * NOISE_FLOOR**-LAMBDA_POWER)


def test_callback_sees_every_step():
    seen = []
    hyper_laplacian(torch.rand(9, 11), torch.ones(3, 3) / 9, inner_iterations=2, callback=lambda s, x: seen.append((s, x.shape)))
    assert [s for s, _ in seen] == list(range(2 * len(beta_schedule())))
    assert seen[0][1] == (1, 1, 9, 11)


def test_num_iter_sets_the_number_of_levels():
    seen = []
    hyper_laplacian(torch.rand(9, 11), torch.ones(3, 3) / 9, num_iter=3, callback=lambda s, x: seen.append(s))
    assert seen == [0, 1, 2]


# ----------------------------------------------------------------------------------------------
# errors
# ----------------------------------------------------------------------------------------------


def test_nan_and_inf_refused():
    x = torch.rand(1, 1, 9, 11)
    x[0, 0, 3, 4] = float("nan")
    with pytest.raises(InputValueError, match="image"):
        hyper_laplacian(x, torch.ones(3, 3) / 9)
    psf = torch.ones(3, 3) / 9
    psf[1, 1] = float("inf")
    with pytest.raises(InputValueError, match="psf"):
        hyper_laplacian(torch.rand(9, 11), psf)
    with pytest.raises(InputValueError, match="image"):
        estimate_noise(x)


def test_bad_arguments_refused():
    x = torch.rand(1, 3, 9, 11)
    psf = torch.ones(3, 3) / 9
    with pytest.raises(ShapeError, match="odd"):
        hyper_laplacian(x, torch.ones(4, 4) / 16)
    with pytest.raises(ShapeError, match="psf"):
        hyper_laplacian(x, torch.ones(2, 3, 3) / 9)  # two PSFs for one image
    with pytest.raises(InputValueError, match="non-negative"):
        hyper_laplacian(x, -psf)
    with pytest.raises(InputValueError, match="weight"):
        hyper_laplacian(x, psf, weight=0.0)
    with pytest.raises(InputValueError, match="alpha"):
        hyper_laplacian(x, psf, alpha=3.0)
    with pytest.raises(InputValueError, match="border"):
        hyper_laplacian(x, psf, border="wrap")
    with pytest.raises(InputValueError, match="beta_max"):
        hyper_laplacian(x, psf, beta_start=10.0, beta_max=1.0)
    with pytest.raises(InputTypeError, match="floating-point"):
        hyper_laplacian(torch.zeros(9, 11, dtype=torch.uint8), psf)
    with pytest.warns(TorchDeblurWarning, match="sum to 1"):
        hyper_laplacian(x, psf * 2)


# ----------------------------------------------------------------------------------------------
# noise estimate
# ----------------------------------------------------------------------------------------------


def test_estimate_noise_recovers_known_sigma_and_layouts():
    g = _gen(16)
    base = _smooth_image(96, 128, noise=0.0)
    sig = torch.tensor([[0.01, 0.03], [0.005, 0.02]], dtype=F64)
    noisy = base.expand(2, 2, 96, 128) + sig[..., None, None] * torch.randn(2, 2, 96, 128, generator=g, dtype=F64)
    est = estimate_noise(noisy)
    assert est.shape == (2, 2)
    assert torch.allclose(est, sig, rtol=0.12)  # the image's own edges add a little at low sigma
    assert estimate_noise(noisy[0]).shape == (2,)
    assert estimate_noise(noisy[0, 0]).shape == ()
    row = 0.5 + 0.01 * torch.randn(1, 4001, generator=g, dtype=F64)
    assert float(estimate_noise(row)) == pytest.approx(0.01, rel=0.08)
    assert float(estimate_noise(torch.ones(1, 1))) == 0.0


def test_estimate_noise_agrees_with_skimage():
    pytest.importorskip("pywt")
    from skimage.restoration import estimate_sigma

    g = np.random.default_rng(17)
    img = _smooth_image(128, 160, noise=0.0)[0, 0].numpy() + 0.02 * g.normal(size=(128, 160))
    ours = float(estimate_noise(torch.from_numpy(img)))
    assert ours == pytest.approx(estimate_sigma(img), rel=0.1)


# ----------------------------------------------------------------------------------------------
# spatially variant
# ----------------------------------------------------------------------------------------------


def test_deconvolve_regions_identity_and_cell_order():
    b, c, h, w = 2, 3, 38, 51  # cell centres on integer pixels, where a window is exactly 1
    x = torch.rand(b, c, h, w, generator=_gen(18), dtype=F64)
    kernels = torch.zeros(b, 2, 3, 3, 3, dtype=F64)
    codes = torch.arange(b * 6, dtype=F64).reshape(b, 2, 3) + 1.0
    kernels[..., 1, 1] = 1.0
    field = PSFField(kernels=kernels, image_size=(h, w))
    assert torch.allclose(deconvolve_regions(x, field, lambda t, p: t), x, atol=1e-12)

    # each tile gets its own cell's kernel: code the cell in the kernel's corner and read it back
    coded = kernels.clone()
    coded[..., 0, 0] = codes * 1e-3
    field = PSFField(kernels=coded, image_size=(h, w))
    out = deconvolve_regions(torch.ones(b, c, h, w, dtype=F64), field, lambda t, p: t * p[:, None, :1, :1] * 1e3)
    centres = field.centres()  # (gh, gw, 2) as (u, v)
    for i in range(2):
        for j in range(3):
            u, v = centres[i, j]
            assert torch.allclose(out[:, :, int(round(float(v))), int(round(float(u)))], codes[:, i, j, None].expand(b, c))


def test_field_uniform_matches_single_psf():
    h, w = 45, 61
    sharp = _smooth_image(h, w)
    psf = _asymmetric_psf(5, seed=19)
    blurred = _circular_blur(sharp, psf)
    field = PSFField(kernels=psf.expand(2, 2, 5, 5).clone(), image_size=(h, w))
    single = hyper_laplacian(blurred, psf, weight=2000.0)
    regions = hyper_laplacian_field(blurred, field, weight=2000.0)
    operator = hyper_laplacian_field(blurred, field, weight=2000.0, solver="operator", cg_iterations=4)
    inner = (slice(None), slice(None), slice(8, -8), slice(8, -8))
    assert float((regions - single)[inner].abs().mean()) < 2e-3
    err = lambda z: float(((z - sharp)[inner] ** 2).mean())  # noqa: E731
    assert err(regions) < 0.3 * err(blurred) and err(operator) < 0.3 * err(blurred)


def _smooth_field(h: int, w: int, grid=(2, 3), length: float = 5.0) -> PSFField:
    """Linear motion whose angle turns smoothly across the grid (as camera rotation does)."""
    from torchdeblur.psf import rasterize

    gh, gw = grid
    t = torch.linspace(0.0, 1.0, 41, dtype=F64)
    paths = []
    for i in range(gh):
        for j in range(gw):
            angle = math.radians(20.0 * i + 15.0 * j)
            paths.append(torch.stack([length * t * math.cos(angle), length * t * math.sin(angle) - 1.0 * t], -1))
    kernels = rasterize(torch.stack(paths))
    k = kernels.shape[-1]
    return PSFField(kernels=kernels.reshape(gh, gw, k, k), image_size=(h, w))


def test_field_variant_restores_and_refuses_bad_input():
    from torchdeblur.blur import spatially_variant_blur

    h, w = 45, 61
    sharp = _smooth_image(h, w, noise=0.0).expand(1, 3, h, w)
    field = _smooth_field(h, w)
    blurred = spatially_variant_blur(sharp, field)
    inner = (slice(None), slice(None), slice(6, -6), slice(6, -6))
    err = lambda z: float(((z.double() - sharp)[inner] ** 2).mean())  # noqa: E731
    regions = hyper_laplacian_field(blurred.float(), field, weight=3000.0)
    assert regions.dtype == torch.float32 and regions.shape == (1, 3, h, w)
    assert err(regions) < 0.5 * err(blurred)
    operator = hyper_laplacian_field(blurred, field, weight=3000.0, solver="operator", cg_iterations=3)
    assert err(operator) < 0.5 * err(blurred)
    with pytest.raises(ShapeError, match="image_size"):
        hyper_laplacian_field(blurred[..., :-1], field)
    with pytest.raises(InputTypeError, match="PSFField"):
        hyper_laplacian_field(blurred, field.kernels)
    with pytest.raises(InputValueError, match="solver"):
        hyper_laplacian_field(blurred, field, solver="global")


def test_field_operator_estimates_the_light_from_outside_the_photo():
    """A long PSF near the photo's border: the blurred photo holds light from outside it. The
    operator variant estimates that light on its extended domain; the regions' fixed
    extensions guess it, and the guess rings into the photo."""
    from torchdeblur.blur import spatially_variant_blur

    h, w, pad = 48, 64, 12
    streak = _smooth_field(h + 2 * pad, w + 2 * pad, grid=(1, 1), length=16.0).kernels  # k = 35
    field = PSFField(kernels=streak.expand(2, 2, -1, -1).clone(), image_size=(h + 2 * pad, w + 2 * pad))
    big = _smooth_image(h + 2 * pad, w + 2 * pad, noise=0.0)
    blurred = spatially_variant_blur(big, field)[..., pad:-pad, pad:-pad]
    sharp = big[..., pad:-pad, pad:-pad]
    small = PSFField(kernels=field.kernels, image_size=(h, w))
    band = torch.ones(h, w, dtype=torch.bool)
    band[8:-8, 8:-8] = False  # the 8 px next to the border
    err = lambda z: float(((z - sharp)[..., band] ** 2).mean())  # noqa: E731
    regions = hyper_laplacian_field(blurred, small, weight=3000.0, solver="regions")
    operator = hyper_laplacian_field(blurred, small, weight=3000.0, solver="operator")
    assert err(operator) < 0.5 * err(regions)  # measured: 0.26
    assert err(operator) < 0.1 * err(blurred)  # measured: 0.036
    # solver="auto": the operator from LONG_PSF on, the regions below
    long = PSFField(kernels=torch.ones(2, 2, LONG_PSF, LONG_PSF, dtype=F64) / LONG_PSF**2, image_size=(h, w))
    assert torch.equal(hyper_laplacian_field(blurred, long, weight=3000.0),
                       hyper_laplacian_field(blurred, long, weight=3000.0, solver="operator"))
    short = PSFField(kernels=torch.ones(2, 2, LONG_PSF - 2, LONG_PSF - 2, dtype=F64) / (LONG_PSF - 2) ** 2, image_size=(h, w))
    assert torch.equal(hyper_laplacian_field(blurred, short, weight=3000.0),
                       hyper_laplacian_field(blurred, short, weight=3000.0, solver="regions"))
    # the solver reaches it through deblur_field's options (whose own `method` names the deconvolver)
    from torchdeblur.deconv import deblur_field

    assert torch.equal(deblur_field(blurred, small, "hyper_laplacian", weight=3000.0, solver="regions"), regions)


# ----------------------------------------------------------------------------------------------
# gradients
# ----------------------------------------------------------------------------------------------


def test_gradcheck_gaussian_prior():
    x = torch.rand(1, 1, 7, 9, generator=_gen(21), dtype=F64, requires_grad=True)
    psf = _asymmetric_psf(3, seed=22).requires_grad_()
    fn = lambda img, k: hyper_laplacian(img, k, weight=50.0, alpha=2.0, beta_max=8.0)  # noqa: E731
    assert torch.autograd.gradcheck(fn, (x, psf), eps=1e-6, atol=1e-6)


@pytest.mark.parametrize("border", ["masked", "liu_jia", "circular"])
@pytest.mark.parametrize("alpha", [2.0 / 3.0, 1.0, 0.8, 1.5, 2.0])
@pytest.mark.parametrize("clipped", [False, True])
def test_solver_loop_that_reuses_its_arrays_matches_the_autograd_loop(monkeypatch, border, alpha, clipped):
    # without autograd the loop shrinks in place, reuses its scratch arrays and lets SciPy's
    # inverse transform overwrite the spectra (its route forced here for small images); the
    # autograd loop allocates every array afresh and takes torch's transforms
    monkeypatch.setattr("torchdeblur._fft.SCIPY_FROM_PIXELS", 0)
    y = torch.rand(2, 3, 23, 30, generator=_gen(31), dtype=F64)
    psf = _asymmetric_psf(5, seed=32)[None, None]
    lam = torch.tensor([300.0, 800.0], dtype=F64).reshape(2, 1, 1, 1)
    trusted = (torch.rand(2, 1, 23, 30, generator=_gen(33), dtype=F64) > 0.2).to(F64) if clipped else None
    betas = beta_schedule(1.0, 64.0)
    out = _solve(y, psf, lam, alpha, betas, 1, border, None, None, trusted)
    ref = _solve(y.clone().requires_grad_(), psf, lam, alpha, betas, 1, border, None, None, trusted).detach()
    assert torch.allclose(out, ref, rtol=0, atol=1e-10)
    assert not torch.equal(out, y)


@pytest.mark.parametrize("alpha", [0.5, 2.0 / 3.0, 1.0])
def test_gradients_flow_and_are_finite(alpha):
    x = torch.rand(1, 2, 17, 23, generator=_gen(23), dtype=F64, requires_grad=True)
    psf = _asymmetric_psf(5, seed=24).requires_grad_()
    gx, gk = torch.autograd.grad(hyper_laplacian(x, psf, weight=300.0, alpha=alpha).square().sum(), (x, psf))
    assert bool(torch.isfinite(gx).all()) and bool(torch.isfinite(gk).all())
    assert float(gx.abs().sum()) > 0 and float(gk.abs().sum()) > 0


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")
def test_cuda_matches_cpu():
    x = torch.rand(2, 3, 37, 53, generator=_gen(26), dtype=torch.float32)
    psf = _asymmetric_psf(7, dtype=torch.float32)
    cpu = hyper_laplacian(x, psf)
    gpu = hyper_laplacian(x.cuda(), psf.cuda())
    assert gpu.device.type == "cuda"
    assert float((gpu.cpu() - cpu).abs().mean()) < 1e-5
    field = _smooth_field(37, 53)
    a = hyper_laplacian_field(x, field.to(torch.float32))
    b = hyper_laplacian_field(x.cuda(), field.to(device="cuda", dtype=torch.float32))
    assert float((b.cpu() - a).abs().mean()) < 1e-5
