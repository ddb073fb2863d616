"""Tests of the noise models: image noise and PSF timing noise."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from torchdeblur.errors import InputTypeError, InputValueError, ShapeError
from torchdeblur.noise import (
    IMAGE_NOISE,
    add_noise,
    TIMING_NOISE,
    as_generator,
    gaussian_noise,
    per_axis_time_shift,
    poisson_gaussian_noise,
    quantize,
    seed_noise,
    shared_time_offset,
    timing_noise,
)

pytestmark = pytest.mark.usefixtures("one_thread")

IMAGE_MODELS = [
    ("seed", {}),
    ("gaussian", {"sigma": 0.05}),
    ("poisson_gaussian", {"photons": 200.0, "read_sigma": 0.01}),
]


def image(shape=(2, 3, 37, 53), seed=0, dtype=torch.float64):
    return torch.rand(*shape, generator=torch.Generator().manual_seed(seed), dtype=dtype)


@pytest.mark.parametrize("name,params", IMAGE_MODELS)
def test_image_noise_is_reproducible_and_leaves_global_state_alone(name, params):
    fn = IMAGE_NOISE[name]
    x = image()
    before = x.clone()
    state = torch.random.get_rng_state()
    a = fn(x, **params, generator=5)
    b = fn(x, **params, generator=torch.Generator().manual_seed(5))
    c = fn(x, **params, generator=6)
    assert torch.equal(torch.random.get_rng_state(), state)  # nothing drawn from the global generator
    assert torch.equal(x, before)  # the input is not changed
    assert torch.equal(a, b)
    assert not torch.equal(a, c)
    g = torch.Generator().manual_seed(5)
    first, second = fn(x, **params, generator=g), fn(x, **params, generator=g)
    assert torch.equal(first, a) and not torch.equal(first, second)  # a generator passed in advances
    assert a.shape == x.shape and a.dtype == x.dtype


@pytest.mark.parametrize("name,params", IMAGE_MODELS)
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64, torch.float16])
def test_image_noise_keeps_dtype_and_layouts(name, params, dtype):
    fn = IMAGE_NOISE[name]
    for shape in [(37, 53), (3, 37, 53)]:
        y = fn(image(shape, dtype=dtype), **params, generator=1)
        assert y.shape == shape and y.dtype == dtype and bool(torch.isfinite(y).all())
    nc = image((3, 53, 37), dtype=dtype).transpose(-1, -2)
    torch.testing.assert_close(fn(nc, **params, generator=2), fn(nc.contiguous(), **params, generator=2), rtol=0, atol=0)


def test_seed_noise_is_the_thesis_8_bit_model():
    x = image((400, 500), seed=3)
    y = seed_noise(x, generator=7)
    levels = y * 255
    torch.testing.assert_close(levels, levels.round(), rtol=0, atol=1e-9)
    assert float(y.min()) >= 0 and float(y.max()) <= 1
    n = (levels - torch.round(x * 255)).round()
    inside = (torch.round(x * 255) > 4) & (torch.round(x * 255) < 251)  # away from clipping
    n = n[inside]
    # rint(N(0, 1)): P(0) = P(|z| < 0.5) = 0.3829, P(+-1) = 0.2417 each, P(|n| >= 3) tiny
    assert float((n == 0).double().mean()) == pytest.approx(0.3829, abs=0.005)
    assert float((n == 1).double().mean()) == pytest.approx(0.2417, abs=0.005)
    assert float((n == -1).double().mean()) == pytest.approx(0.2417, abs=0.005)
    assert float(n.mean()) == pytest.approx(0.0, abs=0.01)
    # the literal formula: 255 x + rint(n) without rounding the image first
    z = seed_noise(x, generator=7, round_input=False)
    diff = z * 255 - x * 255
    frac = diff[inside] - diff[inside].round()
    assert float(frac.abs().max()) < 1e-9
    # clipping at the ends of the range
    assert float(seed_noise(torch.zeros(1000, dtype=torch.float64), generator=0).min()) == 0.0
    assert float(seed_noise(torch.ones(1000, dtype=torch.float64), generator=0).max()) == 1.0


def test_gaussian_noise_statistics_and_no_clipping_by_default():
    x = torch.full((300_000,), 0.02, dtype=torch.float64)
    y = gaussian_noise(x, 0.05, generator=11)
    assert float((y - x).mean()) == pytest.approx(0.0, abs=4 * 0.05 / math.sqrt(3e5))
    assert float((y - x).std()) == pytest.approx(0.05, rel=0.01)
    assert float(y.min()) < 0  # not clipped
    assert float(gaussian_noise(x, 0.05, generator=11, clip=True).min()) == 0.0
    torch.testing.assert_close(gaussian_noise(x, 0.0, generator=1), x, rtol=0, atol=0)


def test_poisson_gaussian_mean_and_variance():
    x = torch.cat([torch.full((200_000,), 0.1), torch.full((200_000,), 0.6)]).double()
    photons, read = 150.0, 0.02
    y = poisson_gaussian_noise(x, photons, read, generator=12)
    for value, part in ((0.1, y[:200_000]), (0.6, y[200_000:])):
        var = value / photons + read**2
        assert float(part.mean()) == pytest.approx(value, abs=5 * math.sqrt(var / 2e5))
        assert float(part.var()) == pytest.approx(var, rel=0.02)
    shot = poisson_gaussian_noise(x[:1000], photons, generator=13)  # no read noise: on the 1/photons grid
    torch.testing.assert_close(shot * photons, (shot * photons).round(), rtol=0, atol=1e-9)


def test_poisson_round_off_negative_values_count_as_zero_and_real_negatives_are_refused():
    x = torch.tensor([-1e-6, 0.0, 0.5], dtype=torch.float64)
    y = poisson_gaussian_noise(x, 100.0, generator=0)
    assert float(y[0]) == 0.0 and float(y[1]) == 0.0
    with pytest.raises(InputValueError, match="non-negative"):
        poisson_gaussian_noise(torch.tensor([-0.1, 0.5]), 100.0, generator=0)


def test_quantize():
    x = image((37, 53), seed=4)
    q = quantize(x, bits=8)
    torch.testing.assert_close(q * 255, (q * 255).round(), rtol=0, atol=1e-9)
    assert float((q - x).abs().max()) <= 0.5 / 255 + 1e-12
    torch.testing.assert_close(quantize(q, bits=8), q, rtol=0, atol=0)  # idempotent
    assert quantize(torch.tensor([-0.5, 1.5]), bits=1).tolist() == [0.0, 1.0]  # clipped to [0, 1]
    with pytest.raises(InputValueError, match="`bits`"):
        quantize(x, bits=0)
    with pytest.raises(InputValueError, match="`bits`"):
        quantize(x, bits=32)


def test_image_noise_errors():
    x = image((4, 5))
    with pytest.raises(InputTypeError, match="`generator`"):
        gaussian_noise(x, 0.1, generator=None)
    with pytest.raises(InputTypeError, match="`generator`"):
        seed_noise(x, generator="7")
    with pytest.raises(InputValueError, match="`sigma`"):
        gaussian_noise(x, -0.1, generator=0)
    with pytest.raises(InputValueError, match="`photons`"):
        poisson_gaussian_noise(x, 0.0, generator=0)
    with pytest.raises(InputTypeError, match="uint8"):
        seed_noise((x * 255).to(torch.uint8), generator=0)
    with pytest.raises(InputValueError, match="finite"):
        gaussian_noise(x * float("nan"), 0.1, generator=0)


def test_as_generator():
    g = torch.Generator().manual_seed(3)
    assert as_generator(g) is g
    assert torch.equal(torch.rand(4, generator=as_generator(np.int64(9))), torch.rand(4, generator=as_generator(9)))
    with pytest.raises(InputTypeError):
        as_generator(True)


# ----------------------------------------------------------------------------------------------
# timing noise
# ----------------------------------------------------------------------------------------------


def test_per_axis_time_shift_each_axis_its_own_uniform_offset():
    t = np.linspace(2.0, 2.1, 50)
    out = per_axis_time_shift(t, 0.01, generator=4)
    assert isinstance(out, np.ndarray) and out.shape == (3, 50) and out.dtype == np.float64
    shift = out - t[None]
    np.testing.assert_allclose(shift, shift[:, :1].repeat(50, 1), atol=1e-14)  # a constant shift per axis
    assert len(set(np.round(shift[:, 0], 15))) == 3  # the axes are out of step
    assert float(np.abs(shift).max()) <= 0.01
    np.testing.assert_array_equal(out, per_axis_time_shift(t, 0.01, generator=4))
    six = per_axis_time_shift(t, 0.01, generator=4, axes=6)
    assert six.shape == (6, 50)
    shifts = np.stack([per_axis_time_shift(t[:2], 1.0, generator=s)[:, 0] - t[0] for s in range(400)])
    assert shifts.min() >= -1 and shifts.max() <= 1
    assert float(shifts.mean()) == pytest.approx(0.0, abs=0.06)
    assert float(shifts.var()) == pytest.approx(1 / 3, rel=0.1)  # U(-1, 1)


def test_per_axis_time_shift_seed_sign_rule_near_the_end_of_the_log():
    t = np.linspace(9.95, 10.0, 5)
    free = per_axis_time_shift(t, 0.1, generator=8) - t
    flipped = per_axis_time_shift(t, 0.1, generator=8, bounds=(0.0, 10.0)) - t  # t[-1] + a > 10: flip
    np.testing.assert_allclose(flipped, -free, atol=1e-14)
    kept = per_axis_time_shift(t, 0.1, generator=8, bounds=(0.0, 11.0)) - t
    np.testing.assert_allclose(kept, free, atol=1e-14)


def test_shared_time_offset_moves_every_sample_together():
    t = torch.linspace(0.0, 0.1, 20, dtype=torch.float64)
    out = shared_time_offset(t, 0.005, generator=9)
    assert isinstance(out, torch.Tensor) and out.shape == (20,) and out.dtype == torch.float64
    d = out - t
    torch.testing.assert_close(d, d[:1].expand(20), rtol=0, atol=1e-15)
    assert abs(float(d[0])) <= 0.005
    normal = np.array([float(shared_time_offset([0.0], 2.0, generator=s, distribution="normal")[0]) for s in range(400)])
    assert normal.std() == pytest.approx(2.0, rel=0.12)
    with pytest.raises(InputValueError, match="`distribution`"):
        shared_time_offset(t, 0.1, generator=0, distribution="laplace")


def test_timing_noise_registry_and_errors():
    t = np.linspace(0, 0.1, 7)
    assert set(TIMING_NOISE) == {"seed", "offset"}
    assert timing_noise(t, "seed", 0.01, generator=1).shape == (3, 7)
    assert timing_noise(t, "offset", 0.01, generator=1).shape == (7,)
    np.testing.assert_array_equal(timing_noise(t, "offset", 0.01, generator=1), shared_time_offset(t, 0.01, generator=1))
    with pytest.raises(InputValueError, match="`model`.*'seed'"):
        timing_noise(t, "jitter", 0.01, generator=1)
    with pytest.raises(ShapeError, match="`times`"):
        per_axis_time_shift(np.zeros((2, 3)), 0.01, generator=0)
    with pytest.raises(InputValueError, match="`amplitude`"):
        shared_time_offset(t, -1.0, generator=0)
    with pytest.raises(InputValueError, match="`times` must be finite"):
        shared_time_offset(np.array([0.0, np.nan]), 0.1, generator=0)
    with pytest.raises(InputTypeError, match="`generator`"):
        shared_time_offset(t, 0.1, generator=None)
    state = torch.random.get_rng_state()
    per_axis_time_shift(t, 0.01, generator=2)
    assert torch.equal(torch.random.get_rng_state(), state)


def test_add_noise_dispatches_with_the_models_parameters():
    x = image((37, 53), seed=5)
    torch.testing.assert_close(add_noise(x, "seed", generator=3), seed_noise(x, generator=3), rtol=0, atol=0)
    torch.testing.assert_close(add_noise(x, "gaussian", generator=3, sigma=0.2), gaussian_noise(x, 0.2, generator=3),
                               rtol=0, atol=0)
    for name in ("poisson-gaussian", "poisson_gaussian"):
        torch.testing.assert_close(add_noise(x, name, generator=3, photons=50.0, read_sigma=0.01),
                                   poisson_gaussian_noise(x, 50.0, 0.01, generator=3), rtol=0, atol=0)
    torch.testing.assert_close(add_noise(x, "quantize", generator=3, bits=4), quantize(x, 4), rtol=0, atol=0)
    with pytest.raises(InputValueError, match="`model`.*'gaussian'"):
        add_noise(x, "salt", generator=0)
    with pytest.raises(InputTypeError, match="`generator`"):
        add_noise(x, "quantize", generator=None)
