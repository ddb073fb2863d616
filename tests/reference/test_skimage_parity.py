"""Parity of the torch deconvolvers with scikit-image, with asymmetric PSFs (fixed seeds).

- ``wiener(border="circular")`` vs ``skimage.restoration.wiener(clip=False)``: relative 1e-5
  (measured about 1e-15 in float64), odd and even PSF sizes, Laplacian and identity priors.
- ``richardson_lucy(border="zero", init=0.5)`` vs ``skimage.restoration.richardson_lucy(clip=False)``:
  relative 1e-4 (measured about 1e-12), odd asymmetric kernels. Even kernels cannot match:
  scikit-image blurs with ``scipy.signal.convolve(psf, mode="same")`` (centre ``(k - 1) // 2``)
  but back-projects with the flipped kernel the same way (centre ``k // 2`` of the original),
  so its two steps are centred one pixel apart; ours uses ``k // 2`` for both (as its ``wiener``).
- ``unsupervised_wiener`` (torch Gibbs sampler) vs ``skimage.restoration.unsupervised_wiener``:
  different random streams, so the posterior means agree within the Monte-Carlo error. Stated
  tolerance, 3 seeds each: the mean relative L2 distance between ours and scikit-image's is at
  most 1.2 times scikit-image's own seed-to-seed distance (measured: 0.0307 and 0.0307), and the
  mean noise and prior precisions after burn-in agree within 3 % (measured over 6 seeds: 0.04 %
  and 0.2 %).
"""

import numpy as np
import pytest
import torch
from skimage.restoration import richardson_lucy as sk_richardson_lucy
from skimage.restoration import unsupervised_wiener as sk_unsupervised_wiener
from skimage.restoration import wiener as sk_wiener

from torchdeblur.deconv import richardson_lucy, unsupervised_wiener, unsupervised_wiener_skimage, wiener
from torchdeblur.deconv._fourier import psf_to_otf


pytestmark = pytest.mark.usefixtures("one_thread")


def _asymmetric_psf(rng, shape):
    psf = rng.random(shape)
    psf[: shape[0] // 2] *= 0.1  # mass towards the bottom and right: a flip or a shift shows
    psf[:, : shape[1] // 2] *= 0.3
    return psf / psf.sum()


def _rel(a, b):
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


@pytest.mark.parametrize("shape, psf_shape", [((37, 53), (5, 7)), ((40, 31), (9, 9)), ((33, 48), (6, 4)), ((32, 32), (3, 8))])
@pytest.mark.parametrize("balance", [1e-3, 0.1])
def test_wiener_matches_skimage_on_circular_data(shape, psf_shape, balance):
    rng = np.random.default_rng(0)
    img = rng.random(shape)
    psf = _asymmetric_psf(rng, psf_shape)
    ref = sk_wiener(img, psf, balance, clip=False)
    out = wiener(torch.from_numpy(img), torch.from_numpy(psf), balance, border="circular").numpy()
    assert _rel(out, ref) < 1e-5


def test_wiener_identity_prior_and_clip_match_skimage():
    rng = np.random.default_rng(1)
    img = rng.random((37, 53)) * 1.6 - 0.3  # some values beyond [-1, 1] after deconvolution
    psf = _asymmetric_psf(rng, (7, 5))
    ref = sk_wiener(img, psf, 1e-2, reg=np.ones((1, 1)))  # identity regulariser; clip=True
    out = wiener(torch.from_numpy(img), torch.from_numpy(psf), 1e-2, reg="identity", border="circular")
    assert _rel(out.clamp(-1, 1).numpy(), ref) < 1e-5  # scikit-image's clip is to [-1, 1]


def test_wiener_recovers_a_circularly_blurred_image():
    """Ours deconvolves what our convention blurs: blur with the OTF, restore, compare to the sharp image."""
    rng = np.random.default_rng(2)
    x = torch.from_numpy(rng.random((37, 53)))
    psf = torch.from_numpy(_asymmetric_psf(rng, (5, 7)))
    y = torch.fft.irfft2(psf_to_otf(psf, (37, 53)) * torch.fft.rfft2(x), s=(37, 53))
    out = wiener(y, psf, 1e-9, reg="identity", border="circular")
    assert _rel(out.numpy(), x.numpy()) < 1e-4


@pytest.mark.parametrize("shape, psf_shape", [((37, 53), (5, 7)), ((40, 31), (9, 9)), ((33, 40), (3, 11))])
def test_richardson_lucy_matches_skimage_zero_border(shape, psf_shape):
    rng = np.random.default_rng(3)
    img = rng.random(shape)
    psf = _asymmetric_psf(rng, psf_shape)
    ref = sk_richardson_lucy(img, psf, num_iter=20, clip=False)
    out = richardson_lucy(torch.from_numpy(img), torch.from_numpy(psf), num_iter=20, border="zero", init=0.5).numpy()
    assert _rel(out, ref) < 1e-4


def _gibbs_problem(width=127):
    from skimage import color, data, transform

    img = transform.resize(color.rgb2gray(data.astronaut()), (96, width), anti_aliasing=True)
    rng = np.random.default_rng(0)
    psf = _asymmetric_psf(rng, (7, 5))
    blurred = torch.fft.irfft2(psf_to_otf(torch.from_numpy(psf), img.shape) * torch.fft.rfft2(torch.from_numpy(img)), s=img.shape)
    return blurred.numpy() + 0.01 * rng.standard_normal(img.shape), psf


def test_unsupervised_wiener_posterior_mean_matches_skimage():
    """Odd width: there scikit-image's ``image_quad_norm`` is the exact Parseval sum, as ours
    (for even widths it counts the Nyquist column twice, which lowers its ``gx`` by ~2 %)."""
    y, psf = _gibbs_problem()
    seeds = range(3)
    refs = [sk_unsupervised_wiener(y, psf, clip=False, rng=seed) for seed in seeds]
    ours = [unsupervised_wiener(torch.from_numpy(y), torch.from_numpy(psf), border="circular", generator=seed,
                                return_chains=True) for seed in seeds]
    spread = np.mean([_rel(refs[i][0], refs[j][0]) for i in seeds for j in seeds if i != j])
    distance = np.mean([_rel(o[0].numpy(), r[0]) for o in ours for r in refs])
    assert distance < 1.2 * spread  # measured: 0.0307 against 0.0307
    burn = 16
    for key in ("noise", "prior"):
        theirs = np.mean([np.mean(r[1][key][burn:]) for r in refs])
        mine = np.mean([float(o[1][key][burn:, 0, 0].mean()) for o in ours])
        assert abs(mine - theirs) < 0.03 * theirs, key  # measured over 6 seeds: 0.04 % and 0.2 %


def test_unsupervised_wiener_skimage_wrapper_is_skimage_on_circular_data():
    y, psf = _gibbs_problem()
    ref, _ = sk_unsupervised_wiener(y, psf, clip=False, rng=5)
    out = unsupervised_wiener_skimage(torch.from_numpy(y), torch.from_numpy(psf), border="circular", rng=5)
    np.testing.assert_allclose(out.numpy(), ref, rtol=0, atol=1e-12)
