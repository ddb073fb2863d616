"""Tests of the shared FFT helpers: both routes of the inverse real transform."""

import pytest
import torch

from torchdeblur._fft import SCIPY_FROM_PIXELS, fast_size, irfft2


@pytest.mark.parametrize("shape", [(2, 3, 17, 24), (1, 1, 1450, 1451)])  # torch's route, and SciPy's (>= 2 Mpx)
def test_irfft2_inverts_rfft2_on_both_routes(shape):
    x = torch.rand(*shape, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    assert (shape[-2] * shape[-1] >= SCIPY_FROM_PIXELS) == (shape[-1] == 1451)
    spec = torch.fft.rfft2(x)
    torch.testing.assert_close(irfft2(spec, shape[-2:]), x, rtol=0, atol=1e-12)
    torch.testing.assert_close(irfft2(spec, shape[-2:], norm="ortho"), torch.fft.irfft2(spec, s=shape[-2:], norm="ortho"),
                               rtol=0, atol=1e-10)
    torch.testing.assert_close(irfft2(spec.conj(), shape[-2:]), torch.fft.irfft2(spec.conj(), s=shape[-2:]), rtol=0, atol=1e-10)


@pytest.mark.parametrize("shape", [(2, 3, 17, 24), (1, 1, 1450, 1451)])
def test_irfft2_that_may_overwrite_its_spectrum_gives_the_same_inverse(shape):
    x = torch.rand(*shape, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
    spec = torch.fft.rfft2(x)
    kept = spec.clone()
    torch.testing.assert_close(irfft2(spec, shape[-2:], overwrite=True), x, rtol=0, atol=1e-12)
    if shape[-1] == 1451:  # SciPy's route works in place: the spectrum is spent
        assert not torch.equal(spec, kept)
    torch.testing.assert_close(irfft2(kept, shape[-2:]), x, rtol=0, atol=1e-12)
    assert torch.equal(kept, torch.fft.rfft2(x))  # without overwrite the spectrum is left alone


def test_fast_size_is_at_least_n_and_smooth():
    for n in (1, 7, 1009, 4097):
        m = fast_size(n)
        assert m >= n
        for q in (2, 3, 5, 7, 11):
            while m % q == 0:
                m //= q
        assert m == 1
