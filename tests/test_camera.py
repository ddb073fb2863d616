import numpy as np
import pytest

from torchdeblur.camera import Camera
from torchdeblur.errors import ConfigError, InputValueError, TorchDeblurError


def test_intrinsics_follow_conventions_on_odd_non_square_image():
    cam = Camera(focal_length_mm=5.1, pixel_size_mm=0.0017, image_size=(37, 53))
    k = cam.K
    assert k[0, 0] == pytest.approx(3000.0) and k[1, 1] == pytest.approx(3000.0)
    assert (k[0, 2], k[1, 2]) == (26.0, 18.0)  # ((W - 1) / 2, (H - 1) / 2): u is the column
    np.testing.assert_array_equal(cam.cam_R_imu, np.eye(3))


def test_principal_point_and_skew_reach_k():
    cam = Camera(5.1, 0.0017, (37, 53), principal_point=(10.5, 20.25), skew=0.5)
    np.testing.assert_allclose(cam.K, [[3000.0, 0.5, 10.5], [0.0, 3000.0, 20.25], [0.0, 0.0, 1.0]])


@pytest.mark.parametrize(
    "matrix, match",
    [
        ([[0, 1, 0], [1, 0, 0], [0, 0, 1]], "mirror"),  # a bare axis swap
        (np.diag([1.0, 1.0, -1.0]), "mirror"),
        ([[1, 0.1, 0], [0, 1, 0], [0, 0, 1]], "orthonormal"),
        (np.eye(2), r"\(3, 3\)"),
    ],
)
def test_cam_R_imu_must_be_a_proper_rotation(matrix, match):
    with pytest.raises(InputValueError, match=match) as info:
        Camera(5.1, 0.0017, (37, 53), cam_R_imu=matrix)
    assert "cam_R_imu" in str(info.value)


def test_axis_swap_with_one_axis_negated_is_accepted():
    cam = Camera(5.1, 0.0017, (37, 53), cam_R_imu=[[0, 1, 0], [1, 0, 0], [0, 0, -1]])
    assert np.linalg.det(cam.cam_R_imu) == pytest.approx(1.0)


@pytest.mark.parametrize(
    "kwargs, name",
    [
        (dict(focal_length_mm=0.0), "focal_length_mm"),
        (dict(pixel_size_mm=-1.0), "pixel_size_mm"),
        (dict(image_size=(0, 5)), "image_size"),
        (dict(readout_time=-0.01), "readout_time"),
        (dict(focal_length_mm=float("nan")), "focal_length_mm"),
    ],
)
def test_bad_camera_arguments_name_themselves(kwargs, name):
    args = dict(focal_length_mm=5.1, pixel_size_mm=0.0017, image_size=(37, 53)) | kwargs
    with pytest.raises(TorchDeblurError, match=name):
        Camera(**args)


def test_iphone_profile_uses_physical_focal_length():
    cam = Camera.from_profile("iphone13-wide")
    assert cam.image_size == (3024, 4032)
    assert cam.focal_px == pytest.approx(3000.0)  # 5.1 mm / 1.7 um, not 26 mm / 1.7 um
    assert np.linalg.det(cam.cam_R_imu) == pytest.approx(1.0)
    assert cam.gyro_smoothing == pytest.approx(0.002307) and cam.accel_smoothing == pytest.approx(0.0782)


def test_profile_for_a_downscaled_photo_keeps_the_field_of_view():
    full = Camera.from_profile("iphone13-wide")
    small = Camera.from_profile("iphone13-wide", image_size=(756, 1008))
    assert small.focal_px == pytest.approx(full.focal_px / 4)
    half_fov = lambda c: np.arctan(c.K[0, 2] / c.focal_px)  # noqa: E731
    assert half_fov(small) == pytest.approx(half_fov(full), rel=1e-3)


def test_profile_errors():
    with pytest.raises(ConfigError, match="iphone13-wide"):
        Camera.from_profile("no-such-phone")
    with pytest.raises(ConfigError, match="portrait"):
        Camera.from_profile("iphone13-wide", image_size=(4032, 3024))


def test_profile_overrides_and_paths(tmp_path):
    p = tmp_path / "cam.yaml"
    p.write_text("focal_length_mm: 4.0\npixel_size_mm: 0.002\nsensor_size: [30, 40]\nreadout_time: 0.03\n")
    cam = Camera.from_profile(p, readout_time=0.01)
    assert cam.image_size == (30, 40) and cam.readout_time == 0.01 and cam.name == "cam"
    assert cam.gyro_scale == 1.0 and Camera.from_profile("iphone13-wide").gyro_scale == 1.0
    p.write_text("focal_length_mm: 4.0\npixel_size_mm: 0.002\nsensor_size: [30, 40]\ngyro_scale: 1.19\n")
    assert Camera.from_profile(p).gyro_scale == 1.19
    p.write_text("focal_length_mm: 4.0\nbogus: 1\n")
    with pytest.raises(ConfigError, match="bogus"):
        Camera.from_profile(p, image_size=(30, 40))


def test_row_delay_spans_the_readout():
    cam = Camera(5.1, 0.0017, (37, 53), readout_time=0.036)
    np.testing.assert_allclose(cam.row_delay([0, 18, 36]), [0.0, 0.018, 0.036])


def test_focal_length_in_pixels_as_an_opencv_k_gives():
    cam = Camera(focal_length_px=1441.3475, principal_point=(954.8396, 726.3511), image_size=(1440, 1920))
    np.testing.assert_allclose(cam.K, [[1441.3475, 0, 954.8396], [0, 1441.3475, 726.3511], [0, 0, 1]])
    assert cam.focal_length_mm is None and cam.pixel_size_mm is None
    half = cam.resized((720, 960))  # the field of view is kept: pixels halve
    assert half.focal_px == pytest.approx(1441.3475 / 2) and half.K[0, 2] == pytest.approx((954.8396 + 0.5) / 2 - 0.5)
    both = Camera(focal_length_px=3000.0, focal_length_mm=5.1, pixel_size_mm=0.0017, image_size=(37, 53))
    assert both.focal_px == 3000.0 and both.resized((74, 106)).focal_px == pytest.approx(6000.0)


@pytest.mark.parametrize("kwargs, error, match", [
    (dict(focal_length_px=2950.0, focal_length_mm=1.5587, pixel_size_mm=0.001), InputValueError,
     r"`focal_length_px` = 2950 px and `focal_length_mm` / `pixel_size_mm` = 1.5587 mm / 0.001 mm = 1558.7 px disagree"),
    (dict(focal_length_px=-1441.0), InputValueError, "focal_length_px"),
    (dict(focal_length_px=float("nan")), InputValueError, "focal_length_px"),
    (dict(focal_length_mm=float("nan"), pixel_size_mm=0.001), InputValueError, "focal_length_mm"),
    (dict(focal_length_mm=5.1), InputValueError, "`focal_length_mm` .* needs `pixel_size_mm`"),
    (dict(), InputValueError, "needs its focal length: `focal_length_px`"),
])
def test_bad_focal_lengths_name_the_argument(kwargs, error, match):
    with pytest.raises(error, match=match):
        Camera(image_size=(37, 53), **kwargs)


def test_a_profile_in_pixels_round_trips_and_a_disagreeing_one_is_refused(tmp_path):
    p = tmp_path / "opencv.yaml"
    p.write_text("focal_length_px: 1441.3475\nprincipal_point: [954.8396, 726.3511]\nsensor_size: [1440, 1920]\n")
    cam = Camera.from_profile(p)
    assert cam.focal_px == 1441.3475 and cam.K[1, 2] == 726.3511
    back = Camera.from_profile(cam.to_profile(tmp_path / "back.yaml"))
    np.testing.assert_array_equal(back.K, cam.K)
    assert back.focal_length_px == 1441.3475 and back.focal_length_mm is None and back.pixel_size_mm is None
    p.write_text("focal_length_px: 2950\nfocal_length_mm: 1.5587\npixel_size_mm: 0.001\nsensor_size: [1080, 1920]\n")
    with pytest.raises(ConfigError, match="disagree by 47.2%"):
        Camera.from_profile(p)
