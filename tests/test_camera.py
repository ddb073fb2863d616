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
