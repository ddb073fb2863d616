"""Where a photo's focal length comes from (profile, flag, EXIF), and the set-up report of --explain."""

import warnings

import numpy as np
import pytest

import torchdeblur as td
from torchdeblur.cli import main
from torchdeblur.data import hand_shake
from torchdeblur.errors import InputValueError, TorchDeblurWarning
from torchdeblur.exif import blur_extent, camera_for_photo, setup_lines
from torchdeblur.io import PhotoInfo

SIZE = (108, 192)
CLOCK = 658938.984858125  # the real iPhone log's clock, seconds


def profile(tmp_path, text, name="opencv"):
    path = tmp_path / f"{name}.yaml"
    path.write_text(text + "sensor_size: [108, 192]\n")
    return path


def jpeg(tmp_path, focal_mm=2.95, exposure=0.02):
    from PIL import Image

    img = Image.fromarray((np.random.default_rng(0).random(SIZE + (3,)) * 255).astype(np.uint8))
    exif = Image.Exif()
    exif.get_ifd(0x8769).update({33434: exposure, 37386: focal_mm})
    path = tmp_path / "frame.jpg"
    img.save(path, exif=exif, quality=95)
    return path


def test_a_profile_in_pixels_wins_over_exif_with_a_warning_that_gives_both(tmp_path):
    """The trap: fx = 155.87 px from a calibration, EXIF says 2.95 mm, pitch 0.01 mm (295 px)."""
    path = profile(tmp_path, "focal_length_px: 155.87\npixel_size_mm: 0.01\n")
    log = hand_shake(duration=1.0, seed=1)
    with pytest.warns(TorchDeblurWarning, match=r"155.9 px \(the profile's focal_length_px\), and the photo's EXIF "
                                                 r"FocalLength 2.95 mm = 295.0 px .* differ by 89%; the blur would be"):
        setup = camera_for_photo(path, SIZE, PhotoInfo(focal_length_mm=2.95), log=log, exposure=(0.4, 0.42))
    assert setup.camera.focal_px == 155.87 and setup.exif_focal_px == pytest.approx(295.0)
    assert setup.focal_source == "the profile's focal_length_px"
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # within 2%: no word
        agree = camera_for_photo(path, SIZE, PhotoInfo(focal_length_mm=1.57))
    assert agree.camera.focal_px == 155.87 and agree.other_focal() is None


def test_exif_only_where_asked_or_where_the_profile_gives_none(tmp_path):
    px = profile(tmp_path, "focal_length_px: 155.87\n")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no pixel pitch: EXIF cannot be compared, nothing to warn about
        setup = camera_for_photo(px, SIZE, PhotoInfo(focal_length_mm=2.95))
    assert setup.camera.focal_px == 155.87 and setup.exif_focal_px is None
    with pytest.warns(TorchDeblurWarning, match="differ by 89%"):  # --pixel-size makes them comparable
        camera_for_photo(px, SIZE, PhotoInfo(focal_length_mm=2.95), pixel_size=0.01)
    asked = camera_for_photo(px, SIZE, PhotoInfo(focal_length_mm=2.95), focal_length="exif", pixel_size=0.01)
    assert asked.camera.focal_px == pytest.approx(295.0) and asked.focal_source.startswith("EXIF FocalLength 2.95 mm")
    pitch_only = profile(tmp_path, "pixel_size_mm: 0.01\n", "pitch")
    filled = camera_for_photo(pitch_only, SIZE, PhotoInfo(focal_length_mm=2.95))
    assert filled.camera.focal_px == pytest.approx(295.0) and "gives none" in filled.focal_source
    flag = camera_for_photo(px, SIZE, PhotoInfo(focal_length_mm=2.95), focal_length_px=160.0)
    assert flag.camera.focal_px == 160.0 and flag.focal_source == "--focal-length-px"
    mm = camera_for_photo("generic", (75, 100), PhotoInfo(), focal_length=2.1)
    assert mm.camera.focal_px == pytest.approx(2.1 / mm.camera.pixel_size_mm) and mm.focal_source.startswith("--focal-length")


@pytest.mark.parametrize("kwargs, info, match", [
    (dict(focal_length="exif"), PhotoInfo(), "gives none and the photo has no EXIF FocalLength"),
    (dict(), PhotoInfo(), "gives none and the photo has no EXIF FocalLength"),
    (dict(focal_length=2.95), PhotoInfo(), "needs the pixel pitch"),
    (dict(focal_length=-2.0), PhotoInfo(), "`focal_length` must be"),
    (dict(focal_length="35mm"), PhotoInfo(), "`focal_length` must be millimetres or 'exif'"),
    (dict(focal_length_px=float("nan")), PhotoInfo(), "`focal_length_px` must be"),
    (dict(pixel_size=0.0), PhotoInfo(), "`pixel_size` must be"),
])
def test_a_focal_length_that_cannot_be_had_is_an_error_naming_it(tmp_path, kwargs, info, match):
    empty = profile(tmp_path, "readout_time: 0.0\n", "empty")
    with pytest.raises(InputValueError, match=match):
        camera_for_photo(empty, SIZE, info, **kwargs)


def test_blur_extent_is_the_corners_longest_path():
    t = np.arange(101) * 0.01
    log = td.ImuLog(time=t, gyro=np.tile([0.0, 1.0, 0.0], (101, 1)))  # 1 rad/s pan
    cam = td.Camera(focal_length_px=1000.0, image_size=SIZE)
    extent = blur_extent(log, cam, (0.2, 0.22))  # 0.02 rad at f = 1000 px: about 20 px at the centre, more at the sides
    centre = 1000.0 * np.tan(0.02)
    assert centre < extent < 1.02 * centre  # measured 20.22 px against 20.00


def test_setup_lines_say_where_each_value_came_from(tmp_path):
    log = hand_shake(duration=1.0, seed=1).shifted(CLOCK)
    path = profile(tmp_path, "focal_length_px: 155.87\npixel_size_mm: 0.01\nprincipal_point: [95.0, 53.0]\n")
    with pytest.warns(TorchDeblurWarning):
        setup = camera_for_photo(path, SIZE, PhotoInfo(focal_length_mm=2.95))
    lines = setup_lines(setup, log, (CLOCK + 0.4, CLOCK + 0.42))
    text = "\n".join(lines)
    assert "focal length 155.9 px from the profile's focal_length_px" in text
    assert "EXIF focal length gives 295.0 px: disagrees" in text and "principal point (95.0, 53.0) px from the profile" in text
    assert f"[{CLOCK + 0.4:.6f}".rstrip("0") in text and "inside the log (0.400 s after its start" in text
    assert lines[-1].startswith("blur: the image's corners and centre travel up to")
    outside = setup_lines(setup, log, (0.4, 0.42))  # an exposure on a re-based clock: said before any work
    assert "NOT usable" in outside[-1] and "is not covered by the IMU log" in outside[-1]


def test_cli_deblur_explain_prints_the_setup_and_stops(tmp_path, capsys):
    """The real capture's set-up: a CSV with its own columns on the camera clock, a profile in px, EXIF mm."""
    log = hand_shake(duration=1.0, seed=1)
    rows = np.c_[log.time + CLOCK, np.zeros((len(log), 3)), log.gyro]
    csv = tmp_path / "imu.csv"
    np.savetxt(csv, rows, delimiter=", ", header="timestamp, a_x, a_y, a_z, alpha_x, alpha_y, alpha_z", comments="",
               fmt="%.17g")
    path = profile(tmp_path, "focal_length_px: 155.87\npixel_size_mm: 0.01\n")
    out = tmp_path / "restored.png"
    argv = ["deblur", str(jpeg(tmp_path)), "--imu", str(csv), "--columns", "time=timestamp,gyro=alpha_x:alpha_y:alpha_z",
            "--camera", str(path), "--exposure-start", str(CLOCK + 0.4), "-o", str(out), "--explain"]
    with pytest.warns(TorchDeblurWarning, match="differ by 89%"):
        rc = main(argv)
    text = capsys.readouterr().out
    assert rc == 0 and not out.exists()
    assert "focal length 155.9 px from the profile's focal_length_px" in text and "20 ms" in text
    assert "inside the log (0.400 s after its start" in text
    rc = main(argv[:4] + argv[6:])  # without --columns: refused, naming the columns and the flag
    err = capsys.readouterr().err
    assert rc == 2 and "'timestamp', 'a_x'" in err and "--columns time=NAME,gyro=X:Y:Z" in err
