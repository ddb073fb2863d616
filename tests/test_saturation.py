"""Clipped highlights: the saturation mask of every field deconvolver (issue 13)."""

import math

import pytest
import torch

import torchdeblur as td
from torchdeblur.deconv import hyper_laplacian_field, richardson_lucy_field, wiener_field
from torchdeblur.deconv.saturation import SATURATION_LEVEL, dilate, saturation_mask
from torchdeblur.errors import InputValueError

pytestmark = pytest.mark.usefixtures("one_thread")

H, W = 96, 128


def _lamp_scene(k: int = 15, brightness: float = 8.0):
    """A smooth texture with a lamp ``brightness`` times white, blurred by a curved k x k path,
    clipped at 1, with a little noise; and where to measure the ringing (within 30 px of the lamp)."""
    g = torch.Generator().manual_seed(0)
    yy, xx = torch.meshgrid(torch.arange(H, dtype=torch.float64), torch.arange(W, dtype=torch.float64), indexing="ij")
    r2 = (xx - 64) ** 2 + (yy - 48) ** 2
    lamp = (r2 <= 9).double()
    scene = 0.25 + 0.15 * torch.sin(xx / 7) * torch.cos(yy / 9) + brightness * lamp
    psf = torch.zeros(k, k, dtype=torch.float64)
    c = k // 2
    for t in torch.linspace(0, 1, 40):
        u = c + round((c - 1) * math.cos(2.5 * float(t)) - (c - 1) / 2)
        v = c + round((c - 2) * math.sin(3 * float(t)) - (c - 2) / 3)
        psf[v, u] += 1
    field = td.PSFField.from_kernels((psf / psf.sum())[None, None], (H, W))
    blurred = td.spatially_variant_blur(scene[None, None], field, border_type="replicate")
    blurred = (blurred + 0.003 * torch.randn(blurred.shape, generator=g, dtype=torch.float64)).clamp(0, 1)
    near = (r2 <= 30**2) & (r2 > 6**2)
    return scene.clamp(0, 1), blurred, field, near


def _ringing(x, truth, near) -> float:
    return float(((x[0, 0].clamp(0, 1) - truth)[near] ** 2).mean().sqrt())


@pytest.mark.parametrize(
    "deconvolve",
    [
        lambda b, f, s: richardson_lucy_field(b, f, num_iter=50, saturation=s),
        lambda b, f, s: hyper_laplacian_field(b, f, solver="regions", saturation=s),
        lambda b, f, s: hyper_laplacian_field(b, f, solver="operator", saturation=s),
        lambda b, f, s: wiener_field(b, f, 1e-3, saturation=s),
    ],
    ids=["richardson_lucy", "hyper_laplacian_regions", "hyper_laplacian_operator", "wiener"],
)
def test_the_mask_removes_the_ringing_around_a_clipped_highlight(deconvolve):
    truth, blurred, field, near = _lamp_scene()
    assert int((blurred >= SATURATION_LEVEL).sum()) > 50  # the highlight is clipped
    with_mask = _ringing(deconvolve(blurred, field, "auto"), truth, near)
    without = _ringing(deconvolve(blurred, field, "off"), truth, near)
    print(f"ringing (RMS within 30 px): blurred {_ringing(blurred, truth, near):.4f}, "
          f"without the mask {without:.4f}, with {with_mask:.4f}")
    assert with_mask < 0.85 * without


def test_no_clipped_pixel_no_mask_and_the_same_result():
    _, blurred, field, _ = _lamp_scene(brightness=0.0)
    assert saturation_mask(blurred, "auto") is None
    torch.testing.assert_close(richardson_lucy_field(blurred, field, num_iter=5, saturation="auto"),
                               richardson_lucy_field(blurred, field, num_iter=5, saturation="off"))


def test_tensor_default_is_off_photos_get_auto():
    """A tensor's white pixels may be data (a rendered scene): the deconvolvers' default is
    ``"off"``, as :func:`torchdeblur.restore` uses for tensors; photos from files get ``"auto"``."""
    _, blurred, field, _ = _lamp_scene(brightness=8.0)
    assert saturation_mask(blurred, "auto") is not None
    torch.testing.assert_close(hyper_laplacian_field(blurred, field, solver="regions"),
                               hyper_laplacian_field(blurred, field, solver="regions", saturation="off"))


def test_saturation_values():
    y = torch.zeros(1, 3, 9, 11, dtype=torch.float64)
    y[0, 1, 4, 5] = 0.9
    assert saturation_mask(y, "auto") is None and saturation_mask(y, "off") is None and saturation_mask(y, None) is None
    m = saturation_mask(y, 0.85, radius=1)
    assert m.shape == (1, 1, 9, 11) and int((m == 0).sum()) == 9
    for bad in ("on", 0.0, 1.5):
        with pytest.raises(InputValueError, match="saturation"):
            saturation_mask(y, bad)


@pytest.mark.parametrize("radius", [0, 1, 2, 3, 7])
def test_dilation_is_max_pooling(radius):
    """The shifted-OR dilation against its definition (every pixel within ``radius`` in both axes),
    including images narrower than the square and a clipped border pixel."""
    g = torch.Generator().manual_seed(radius)
    for h, w in ((9, 13), (3, 17), (1, 5), (6, 2)):
        m = torch.rand(2, 1, h, w, generator=g) < 0.15
        m[0, 0, 0, -1] = True
        want = torch.zeros_like(m)
        for i in range(h):
            for j in range(w):
                want[..., i, j] = m[..., max(0, i - radius): i + radius + 1, max(0, j - radius): j + radius + 1].flatten(-2).any(-1)
        assert torch.equal(dilate(m, radius), want)
        if radius and 2 * radius + 1 <= min(h, w):
            pooled = torch.nn.functional.max_pool2d(m.double(), 2 * radius + 1, stride=1, padding=radius) > 0
            assert torch.equal(dilate(m, radius), pooled)


def test_the_lower_bound_in_one_pass_is_the_blend():
    """Richardson-Lucy's lower-bound ratio: the in-place path of a 0/1 mask (``max(y / A x,
    1 - trusted)``) and the blend autograd records (``lerp(max(y / A x, 1), y / A x, trusted)``)
    give the same iterates; a soft mask takes the blend in both."""
    _, blurred, field, _ = _lamp_scene(brightness=8.0)
    mask = saturation_mask(blurred, "auto")
    assert mask is not None and bool(((mask == 0) | (mask == 1)).all()) and float(mask.min()) == 0.0
    for trusted in (mask, 0.5 + 0.5 * mask):
        with torch.no_grad():
            fast = richardson_lucy_field(blurred, field, num_iter=8, saturation=trusted)
        recorded = richardson_lucy_field(blurred.clone().requires_grad_(), field, num_iter=8, saturation=trusted)
        torch.testing.assert_close(fast, recorded.detach(), rtol=1e-12, atol=1e-12)
