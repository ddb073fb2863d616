import numpy as np
import pytest
import torch

from torchdeblur.cli import ASSETS, main
from torchdeblur.data import hand_shake
from torchdeblur.io import read_image, write_image


@pytest.fixture
def photo(tmp_path):
    g = torch.Generator().manual_seed(0)
    path = write_image(tmp_path / "photo.png", torch.rand(3, 48, 64, generator=g))
    return path


@pytest.fixture
def log_csv(tmp_path):
    return hand_shake(duration=1.0, seed=1).to_csv(tmp_path / "log.csv")


def run(capsys, *argv):
    rc = main([str(a) for a in argv])
    out = capsys.readouterr()
    return rc, out.out, out.err


def one_error_line(err: str) -> str:
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err
    assert lines[0].startswith("torchdeblur: error: ")
    return lines[0]


def test_help_lists_the_commands(capsys):
    with pytest.raises(SystemExit) as info:
        main(["--help"])
    assert info.value.code == 0
    out = capsys.readouterr().out
    for command in ("deblur", "degrade", "psf", "bench", "evaluate", "demo"):
        assert command in out


@pytest.mark.parametrize(
    "make_args, match",
    [
        (lambda p, l, t: ["deblur", t / "missing.png", "--imu", l, "--exposure", 0.4, 0.5, "-o", t / "o.png"], "no such image"),
        (lambda p, l, t: ["deblur", l, "--imu", l, "--exposure", 0.4, 0.5, "-o", t / "o.png"], "cannot read image"),
        (lambda p, l, t: ["deblur", p, "--imu", t / "missing.csv", "--exposure", 0.4, 0.5, "-o", t / "o.png"], "missing.csv"),
        (lambda p, l, t: ["deblur", p, "--imu", l, "--exposure", 2.0, 2.1, "-o", t / "o.png"], "exposure"),
        (lambda p, l, t: ["deblur", p, "--imu", l, "--camera", "no-such-phone", "--exposure", 0.4, 0.5, "-o", t / "o.png"], "no-such-phone"),
        (lambda p, l, t: ["deblur", p, "--imu", l, "-o", t / "o.png"], "exposure window is needed"),
        (lambda p, l, t: ["psf", "--imu", l, "--exposure", 0.4, 0.5, "--camera", "generic", "--grid", 0, 2, "-o", t / "f.png"], "grid"),
    ],
)
def test_bad_input_prints_one_line_and_exits_non_zero(capsys, tmp_path, photo, log_csv, make_args, match):
    rc, _, err = run(capsys, *make_args(photo, log_csv, tmp_path))
    assert rc == 2
    assert match in one_error_line(err)


def test_nothing_is_overwritten_without_force(capsys, tmp_path, photo, log_csv):
    target = tmp_path / "field.png"
    target.write_bytes(b"keep me")
    args = ["psf", "--imu", log_csv, "--exposure", 0.4, 0.5, "--image", photo, "--camera", "generic", "-o", target]
    rc, _, err = run(capsys, *args)
    assert rc == 2 and "--force" in one_error_line(err)
    assert target.read_bytes() == b"keep me"
    rc, out, _ = run(capsys, *args, "--force")
    assert rc == 0 and "wrote" in out and target.read_bytes() != b"keep me"


def test_degrade_writes_a_reproducible_blurred_image(capsys, tmp_path, photo, log_csv):
    a, b = tmp_path / "a.png", tmp_path / "b.png"
    for out in (a, b):
        rc, text, _ = run(capsys, "degrade", photo, "--imu", log_csv, "--camera", "generic", "--exposure", 0.4, 0.5,
                          "--seed", 3, "-o", out)
        assert rc == 0, text
    ia, _ = read_image(a)
    ib, _ = read_image(b)
    src, _ = read_image(photo)
    assert torch.equal(ia, ib) and ia.shape == src.shape
    assert not torch.equal(ia, src)


def test_bundled_log_is_shipped():
    assert (ASSETS / "handshake.csv").is_file()
    data = np.genfromtxt(ASSETS / "handshake.csv", delimiter=",", names=True)
    assert data.shape == (101,) and set(data.dtype.names) == {"time", "gyro_x", "gyro_y", "gyro_z"}


def test_exif_exposure_and_focal_length_are_read(tmp_path):
    from PIL import Image

    img = Image.fromarray(np.zeros((48, 64, 3), dtype=np.uint8))
    exif = Image.Exif()
    exif.get_ifd(0x8769).update({33434: 0.05, 37386: 5.1, 41989: 26})
    path = tmp_path / "exif.jpg"
    img.save(path, exif=exif)
    image, info = read_image(path)
    assert image.shape == (3, 48, 64) and image.dtype == torch.float32
    assert info.exposure_time == pytest.approx(0.05) and info.focal_length_mm == pytest.approx(5.1)
    assert info.focal_length_35mm == pytest.approx(26) and info.bits == 8


def test_deblur_uses_the_exif_exposure_time(capsys, tmp_path, log_csv):
    from PIL import Image

    g = np.random.default_rng(0)
    img = Image.fromarray((g.random((48, 64, 3)) * 255).astype(np.uint8))
    exif = Image.Exif()
    exif.get_ifd(0x8769).update({33434: 0.05})
    photo = tmp_path / "p.jpg"
    img.save(photo, exif=exif)
    out = tmp_path / "restored.png"
    rc, text, err = run(capsys, "deblur", photo, "--imu", log_csv, "--camera", "generic", "--exposure-start", 0.4,
                        "--config", "fast", "-o", out)
    assert rc == 0, err
    assert out.is_file() and "plan" in text
