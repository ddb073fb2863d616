"""sRGB <-> linear light, and photos deblurred in linear light (issue 13)."""

import struct
import zlib

import numpy as np
import pytest
import torch
from PIL import Image

import torchdeblur as td
from torchdeblur import cli
from torchdeblur.color import linear_to_srgb, resolve_linear, srgb_to_linear
from torchdeblur.errors import InputTypeError, InputValueError, TorchDeblurWarning
from torchdeblur.io import PhotoInfo, read_image

pytestmark = pytest.mark.usefixtures("one_thread")


def _reference_srgb_to_linear(c: np.ndarray) -> np.ndarray:
    """IEC 61966-2-1 written out on [0, 1]."""
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def test_curves_match_the_standard_and_invert_each_other():
    c = np.linspace(0, 1, 1001)
    lin = srgb_to_linear(torch.from_numpy(c))
    np.testing.assert_allclose(lin.numpy(), _reference_srgb_to_linear(c), rtol=0, atol=1e-15)
    assert float(lin[500]) == pytest.approx(0.214041140, abs=1e-9)  # sRGB 0.5
    np.testing.assert_allclose(linear_to_srgb(lin).numpy(), c, rtol=0, atol=1e-12)
    # the two pieces meet (the standard's constants make it continuous to ~1e-8)
    t = torch.tensor([0.04045 - 1e-12, 0.04045 + 1e-12], dtype=torch.float64)
    assert float(srgb_to_linear(t).diff().abs()) < 1e-7
    # odd extension: negative noise around black keeps its sign, and the pair still inverts
    x = torch.tensor([-0.3, -0.01, 1.2], dtype=torch.float64)
    torch.testing.assert_close(srgb_to_linear(linear_to_srgb(x)), x)
    assert float(srgb_to_linear(x)[0]) == pytest.approx(-float(srgb_to_linear(-x)[0]))


@pytest.mark.parametrize("dtype", [torch.float16, torch.float32, torch.float64])
def test_curves_follow_the_dtype(dtype):
    x = torch.rand(2, 3, 5, 7).to(dtype)
    assert srgb_to_linear(x).dtype == dtype and linear_to_srgb(x).dtype == dtype


def test_curves_are_differentiable_everywhere_on_the_range():
    # away from the breakpoint, where the standard's curve has a kink (slopes 0.0774 and 0.0792)
    smooth = torch.tensor([0.001, 0.03, 0.3, 0.9, 1.0], dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(srgb_to_linear, (smooth,))
    assert torch.autograd.gradcheck(linear_to_srgb, (smooth * 0.5,))
    x = torch.tensor([0.0, 0.04045, 1.0], dtype=torch.float64, requires_grad=True)
    srgb_to_linear(x).sum().backward()
    assert bool(torch.isfinite(x.grad).all())


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_the_in_place_curves_are_the_differentiable_ones_bit_for_bit(dtype):
    # without autograd the curves work in place on their temporaries: the same values exactly,
    # on both branches, below 0 and above 1, and the input left as it was
    g = torch.Generator().manual_seed(3)
    x = (torch.rand(4, 3, 33, 65, generator=g, dtype=torch.float64) * 1.4 - 0.2).to(dtype)
    x[0, 0, 0, :6] = torch.tensor([0.0, -0.0, 0.04045, 0.0031308, -0.0031308, 1.0], dtype=dtype)
    kept = x.clone()
    for curve in (srgb_to_linear, linear_to_srgb):
        fast = curve(x)
        recorded = curve(x.clone().requires_grad_(True)).detach()
        assert torch.equal(fast, recorded) and torch.equal(x, kept), curve.__name__
        assert torch.equal(torch.signbit(fast), torch.signbit(recorded))


def test_curves_refuse_integer_tensors():
    with pytest.raises(InputTypeError, match="floating"):
        srgb_to_linear(torch.zeros(3, dtype=torch.uint8))


def test_resolve_linear():
    assert resolve_linear("auto", PhotoInfo(bits=16)) is True
    assert resolve_linear("auto", PhotoInfo(linear=True)) is False
    assert resolve_linear("auto", None) is False  # a tensor: taken as linear light
    assert resolve_linear(True) is True and resolve_linear(False, PhotoInfo()) is False
    with pytest.raises(InputValueError, match="'auto', True or False"):
        resolve_linear("srgb")


@pytest.mark.parametrize("method", ["wiener", "richardson_lucy", "hyper_laplacian"])
def test_linearise_deblur_encode_returns_an_unblurred_image(method):
    x = torch.rand(1, 3, 37, 53, generator=torch.Generator().manual_seed(3), dtype=torch.float64)
    delta = torch.zeros(2, 2, 5, 5, dtype=torch.float64)
    delta[..., 2, 2] = 1.0
    field = td.PSFField.from_kernels(delta, (37, 53))
    torch.testing.assert_close(td.deblur(x, field, method, linear=True), x, rtol=0, atol=1e-12)
    torch.testing.assert_close(td.Deblur(field, method=method, linear=True)(x), x, rtol=0, atol=1e-12)


def test_deblurring_in_linear_light_differs_from_the_encoded_values():
    """A blur made in linear light (as light adds) is undone in linear light: the linear
    path restores more than the path that deconvolves the encoded values."""
    g = torch.Generator().manual_seed(0)
    blocks = torch.rand(1, 1, 6, 8, generator=g, dtype=torch.float64) ** 2
    sharp_lin = torch.nn.functional.interpolate(blocks, scale_factor=8, mode="nearest")  # 48 x 64 flat patches
    psf = torch.zeros(1, 1, 7, 7, dtype=torch.float64)
    psf[..., 3, :] = 1 / 7
    field = td.PSFField.from_kernels(psf, (48, 64))
    blurred = linear_to_srgb(td.spatially_variant_blur(sharp_lin, field, border_type="replicate"))
    sharp = linear_to_srgb(sharp_lin)
    opts = {"num_iter": 200}
    inner = (..., slice(8, -8), slice(8, -8))
    err_lin = (td.deblur(blurred, field, "richardson_lucy", options=opts, linear=True) - sharp)[inner].abs().mean()
    err_enc = (td.deblur(blurred, field, "richardson_lucy", options=opts, linear=False) - sharp)[inner].abs().mean()
    assert float(err_lin) < 0.7 * float(err_enc)


def test_restore_says_in_which_values_it_deblurred():
    t = np.linspace(0, 1, 101)
    cam = td.Camera(focal_length_mm=5.1, pixel_size_mm=0.0017 * 40, image_size=(45, 60))
    moving = td.ImuLog(time=t, gyro=np.tile([0.0, 0.3, 0.1], (101, 1)))
    x = torch.rand(1, 1, 45, 60, generator=torch.Generator().manual_seed(1))
    as_given = td.restore(x, moving, cam, (0.2, 0.3), config="fast")
    from_file = td.restore(x, moving, cam, (0.2, 0.3), config="fast", info=PhotoInfo(bits=8))
    colour = {r.linearised: next(d for d in r.plan.decisions if d.name == "colour") for r in (as_given, from_file)}
    assert colour[True].choice == "linear" and "linearised" in colour[True].reason
    assert colour[False].choice == "as given" and "linear=True" in colour[False].reason
    assert "colour" in str(from_file.plan)
    assert not torch.allclose(as_given.image, from_file.image)


def _png16(path, a: np.ndarray, gamma: bool = False, filters=(0,)) -> None:
    """A 16-bit PNG written by hand (Pillow cannot write 16-bit RGB); ``gamma``: a gAMA chunk of
    1.0; row ``i`` filtered with PNG filter ``filters[i % len(filters)]`` (0 none, 1 sub, 2 up,
    4 Paeth)."""
    h, w, c = a.shape
    lines = a.astype(">u2").reshape(h, w * c).view(np.uint8).astype(np.int64)  # (h, 2 w c) bytes
    bpp = 2 * c
    left = np.pad(lines, ((0, 0), (bpp, 0)))[:, :-bpp]
    up = np.pad(lines, ((1, 0), (0, 0)))[:-1]
    up_left = np.pad(up, ((0, 0), (bpp, 0)))[:, :-bpp]
    p = left + up - up_left
    pa, pb, pc = np.abs(p - left), np.abs(p - up), np.abs(p - up_left)
    paeth = np.where((pa <= pb) & (pa <= pc), left, np.where(pb <= pc, up, up_left))
    predicted = {0: 0 * lines, 1: left, 2: up, 4: paeth}
    raw = b"".join(
        bytes([f]) + ((lines[i] - predicted[f][i]) % 256).astype(np.uint8).tobytes()
        for i, f in ((i, filters[i % len(filters)]) for i in range(h))
    )

    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    colour_type = {1: 0, 3: 2}[c]
    header = struct.pack(">IIBBBBB", w, h, 16, colour_type, 0, 0, 0)
    tag = chunk(b"gAMA", struct.pack(">I", 100000)) if gamma else b""
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header) + tag + chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b""))


def test_16_bit_png(tmp_path):
    grey = (np.arange(5 * 7).reshape(5, 7, 1) * 1871).astype(np.uint16)
    _png16(tmp_path / "grey.png", grey)
    image, info = read_image(tmp_path / "grey.png")
    assert info.bits == 16 and not info.linear and resolve_linear("auto", info)
    np.testing.assert_allclose(image[0].numpy(), grey[..., 0] / 65535.0, rtol=0, atol=1e-7)
    rgb = np.random.default_rng(0).integers(0, 65536, (6, 7, 3)).astype(np.uint16)
    _png16(tmp_path / "rgb.png", rgb, filters=(0, 1, 2, 2, 1))  # exact at 16 bits
    image, info = read_image(tmp_path / "rgb.png")
    assert info.bits == 16 and image.shape == (3, 6, 7)
    np.testing.assert_allclose(image.permute(1, 2, 0).numpy(), rgb / 65535.0, rtol=0, atol=1e-7)
    _png16(tmp_path / "paeth.png", rgb, filters=(0, 4))  # Paeth rows: Pillow's 8 bits, said
    with pytest.warns(TorchDeblurWarning, match="16-bit RGB.*8 bits"):
        image, info = read_image(tmp_path / "paeth.png")
    assert info.bits == 8 and image.shape == (3, 6, 7)
    np.testing.assert_allclose(image.permute(1, 2, 0).numpy(), rgb / 65535.0, rtol=0, atol=1 / 255)


def test_greyscale_jpeg_and_linear_tag(tmp_path):
    Image.fromarray((np.arange(20 * 30).reshape(20, 30) % 256).astype(np.uint8), mode="L").save(tmp_path / "g.jpg")
    image, info = read_image(tmp_path / "g.jpg")
    assert image.shape == (1, 20, 30) and info.bits == 8 and resolve_linear("auto", info)
    _png16(tmp_path / "lin.png", np.zeros((4, 6, 1), np.uint16), gamma=True)
    image, info = read_image(tmp_path / "lin.png")
    assert info.linear and not resolve_linear("auto", info)


def test_alpha_opaque_is_dropped_transparent_is_refused(tmp_path):
    rgba = np.full((6, 8, 4), 255, np.uint8)
    rgba[..., :3] = 100
    Image.fromarray(rgba, mode="RGBA").save(tmp_path / "opaque.png")
    image, _ = read_image(tmp_path / "opaque.png")
    assert image.shape == (3, 6, 8)
    rgba[0, 0, 3] = 0
    Image.fromarray(rgba, mode="RGBA").save(tmp_path / "hole.png")
    with pytest.raises(InputValueError, match="transparent.*flatten"):
        read_image(tmp_path / "hole.png")


def test_cli_deblur_has_the_linear_switch():
    args = cli.build_parser().parse_args(["deblur", "x.jpg", "--imu", "x.csv", "-o", "y.jpg", "--linear", "off"])
    assert args.linear == "off"
    with pytest.raises(SystemExit):
        cli.build_parser().parse_args(["deblur", "x.jpg", "--imu", "x.csv", "-o", "y.jpg", "--linear", "srgb"])
