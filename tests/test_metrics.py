import numpy as np
import pytest
import torch
from skimage.metrics import peak_signal_noise_ratio, structural_similarity

from torchdeblur.errors import ShapeError
from torchdeblur.metrics import psf_similarity, psnr, ssim


@pytest.fixture
def pair():
    g = torch.Generator().manual_seed(0)
    x = torch.rand(2, 3, 37, 53, generator=g, dtype=torch.float64)
    y = (x + 0.05 * torch.randn(2, 3, 37, 53, generator=g, dtype=torch.float64)).clamp(0, 1)
    return x, y


def test_psnr_matches_skimage(pair):
    x, y = pair
    ours = psnr(x, y)
    ref = [peak_signal_noise_ratio(a.numpy(), b.numpy(), data_range=1.0) for a, b in zip(x, y)]
    np.testing.assert_allclose(ours.numpy(), ref, rtol=1e-12)
    inner = psnr(x, y, crop=4)
    ref = [peak_signal_noise_ratio(a[:, 4:-4, 4:-4].numpy(), b[:, 4:-4, 4:-4].numpy(), data_range=1.0) for a, b in zip(x, y)]
    np.testing.assert_allclose(inner.numpy(), ref, rtol=1e-12)


def test_ssim_matches_skimage_gaussian_form(pair):
    x, y = pair
    ours = ssim(x, y)
    ref = [
        structural_similarity(a.numpy(), b.numpy(), channel_axis=0, gaussian_weights=True, sigma=1.5,
                              use_sample_covariance=False, data_range=1.0)
        for a, b in zip(x, y)
    ]
    np.testing.assert_allclose(ours.numpy(), ref, rtol=1e-10)
    assert float(ssim(x[0], x[0])[0]) == pytest.approx(1.0)


def test_metric_errors():
    with pytest.raises(ShapeError, match="same shape"):
        psnr(torch.zeros(5, 5), torch.zeros(5, 6))
    with pytest.raises(ShapeError, match="at least 11"):
        ssim(torch.zeros(5, 5), torch.zeros(5, 5))
    with pytest.raises(ShapeError, match="crop"):
        psnr(torch.zeros(5, 5), torch.zeros(5, 5), crop=3)


def test_psf_similarity():
    a = torch.zeros(5, 5)
    a[2, 1:4] = 1 / 3
    b = torch.zeros(5, 5)
    b[1:4, 2] = 1 / 3
    assert float(psf_similarity(a, a)) == pytest.approx(1.0)
    assert float(psf_similarity(a, b)) == pytest.approx(1 / 3)
