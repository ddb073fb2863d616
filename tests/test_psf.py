import math

import numpy as np
import pytest
import torch

from torchdeblur.camera import Camera
from torchdeblur.errors import ExposureError, InputValueError, ProjectionError
from torchdeblur.field import PSFField, cell_centres
from torchdeblur.imu import STANDARD_GRAVITY, ImuLog, read_imu
from torchdeblur.psf import displacements, homographies, psf_field, rasterize

F_MM, PIX_MM = 5.1, 0.0017  # f = 3000 px
H, W = 37, 53


def constant_rate_log(omega, duration=1.0, n=101, accel=None):
    t = np.linspace(0.0, duration, n)
    grav = None if accel is None else np.tile([0.0, 1.0, 0.0], (n, 1))  # 1 g along camera y (down)
    acc = None if accel is None else np.tile(accel, (n, 1)) + STANDARD_GRAVITY * grav
    return ImuLog(time=t, gyro=np.tile(np.asarray(omega, dtype=float), (n, 1)), accel=acc, gravity=grav)


def camera(size=(H, W), **kw):
    return Camera(focal_length_mm=F_MM, pixel_size_mm=PIX_MM, image_size=size, **kw)


def mass_centre(kernel: torch.Tensor):
    """(column, row) offset of a kernel's mass from its centre pixel."""
    k = kernel.shape[-1]
    idx = torch.arange(k, dtype=kernel.dtype) - k // 2
    return float((kernel.sum(0) * idx).sum()), float((kernel.sum(1) * idx).sum())


def test_pan_right_puts_the_psf_mass_left_of_centre():
    # positive rate about the camera's y axis: the optical axis turns towards +x (pan right)
    field = psf_field(constant_rate_log([0.0, 0.2, 0.0]), camera(), exposure=(0.1, 0.12), grid=(1, 1))
    du, dv = mass_centre(field.kernels[0, 0].double())
    assert du < -5.0 and abs(dv) < 0.05
    assert float(field.paths[0, 0, -1, 0]) < 0  # the scene moved towards -u


def test_tilt_up_moves_the_scene_down():
    # positive rate about x turns the optical axis towards -y (up, y points down): the scene moves to +v
    field = psf_field(constant_rate_log([0.2, 0.0, 0.0]), camera(), exposure=(0.1, 0.12), grid=(1, 1))
    du, dv = mass_centre(field.kernels[0, 0].double())
    assert dv > 5.0 and abs(du) < 0.05


def test_constant_pan_gives_straight_paths_of_length_f_tan_theta():
    rate, dur = 0.3, 0.05
    field = psf_field(constant_rate_log([0.0, rate, 0.0]), camera(), exposure=(0.2, 0.2 + dur), grid=(3, 4))
    f = F_MM / PIX_MM
    paths = field.paths
    # the centre of the image moves by exactly -f tan(theta); every path is straight
    centre = psf_field(constant_rate_log([0.0, rate, 0.0]), camera((37, 53)), exposure=(0.2, 0.2 + dur), grid=(1, 1))
    assert float(centre.paths[0, 0, -1, 0]) == pytest.approx(-f * math.tan(rate * dur), rel=1e-9)
    # cells on the principal point's row move on straight lines; the others on slight conics
    for row, bound in ((1, 1e-9), (0, 1e-2), (2, 1e-2)):
        for path in paths[row]:
            chord = path[-1] - path[0]
            normal = torch.stack([-chord[1], chord[0]]) / chord.norm()
            assert float((path @ normal).abs().max()) < bound * float(chord.norm())
    # and the PSF is (almost) the same everywhere in a narrow field of view
    assert float((field.kernels - field.kernels[:1, :1]).abs().max()) < 0.02


def test_roll_about_the_optical_axis_traces_arcs_about_the_principal_point():
    rate, dur = 2.0, 0.01
    cam = camera((301, 401))
    field = psf_field(constant_rate_log([0.0, 0.0, rate]), cam, exposure=(0.3, 0.3 + dur), grid=(3, 4))
    pp = torch.tensor([200.0, 150.0], dtype=torch.float64)
    centres = field.centres().reshape(-1, 1, 2)
    points = centres + field.paths.reshape(-1, field.paths.shape[-2], 2)
    radius = (centres - pp).norm(dim=-1)
    np.testing.assert_allclose((points - pp).norm(dim=-1), radius.expand(-1, points.shape[1]), rtol=1e-12)
    start = torch.atan2(*(centres - pp)[..., [1, 0]].unbind(-1))
    end = torch.atan2(*(points[:, -1:] - pp)[..., [1, 0]].unbind(-1))
    np.testing.assert_allclose((end - start).numpy(), -rate * dur, atol=1e-12)  # the scene turns the other way
    # arc length r * theta
    length = (points[:, 1:] - points[:, :-1]).norm(dim=-1).sum(-1)
    np.testing.assert_allclose(length, (radius[:, 0] * rate * dur), rtol=1e-5)


def test_zero_motion_gives_a_delta_in_every_cell():
    field = psf_field(constant_rate_log([0.0, 0.0, 0.0]), camera(), exposure=(0.2, 0.3), grid=(3, 4))
    k = field.kernel_size
    delta = torch.zeros(k, k)
    delta[k // 2, k // 2] = 1.0
    torch.testing.assert_close(field.kernels, delta.expand(3, 4, k, k), rtol=0, atol=0)


def test_sampling_is_dense_enough_and_no_denser():
    rng = np.random.default_rng(3)
    t = np.linspace(0, 1, 101)
    w = 0.3 * np.sin(2 * np.pi * rng.uniform(2, 6, (1, 3)) * t[:, None] + rng.uniform(0, 6, (1, 3)))
    field = psf_field(ImuLog(time=t, gyro=w), camera((301, 401)), exposure=(0.3, 0.4), grid=(3, 4))
    steps = (field.paths[..., 1:, :] - field.paths[..., :-1, :]).norm(dim=-1)
    assert float(steps.max()) <= 0.25
    assert float(steps.max()) > 0.15  # not needlessly many samples
    np.testing.assert_allclose(field.weights.sum(-1), 1.0, rtol=1e-12)


def seed_pixelate(x, y, x_origin, y_origin):
    """The thesis' Listing 11, transcribed."""
    x_disp = x - x_origin
    y_disp = y - y_origin
    encroached = dict()
    if x_disp > 0 and y_disp > 0:
        encroached.update({"north": None, "northeast": None, "east": None})
    elif x_disp > 0 and y_disp < 0:
        encroached.update({"east": None, "southeast": None, "south": None})
    elif x_disp < 0 and y_disp < 0:
        encroached.update({"south": None, "southwest": None, "west": None})
    elif x_disp < 0 and y_disp > 0:
        encroached.update({"west": None, "northwest": None, "north": None})
    elif x_disp > 0 and y_disp == 0:
        encroached["east"] = None
    elif x_disp < 0 and y_disp == 0:
        encroached["west"] = None
    elif x_disp == 0 and y_disp > 0:
        encroached["north"] = None
    elif x_disp == 0 and y_disp < 0:
        encroached["south"] = None
    for pixel in encroached:
        if pixel in ("west", "east"):
            encroached[pixel] = abs(x_disp) * (1 - abs(y_disp))
        elif pixel in ("north", "south"):
            encroached[pixel] = abs(y_disp) * (1 - abs(x_disp))
        else:
            encroached[pixel] = abs(x_disp) * abs(y_disp)
    encroached["self"] = 1 - sum(encroached.values())
    return encroached


SEED_NEIGHBOURS = {
    "north": (1, 0), "northeast": (1, 1), "east": (0, 1), "southeast": (-1, 1), "south": (-1, 0),
    "southwest": (-1, -1), "west": (0, -1), "northwest": (1, -1), "self": (0, 0),
}  # fmt: skip


def seed_matrix(points: np.ndarray, size: int) -> np.ndarray:
    """The placement loop of the thesis' Listing 12 (before its final flip), point by point.

    The thesis puts pixel centres at +0.5 and indexes rows by y ("north" = row + 1).
    """
    matrix = np.zeros((size, size))
    for x, y in points:
        x_origin, y_origin = math.floor(x) + 0.5, math.floor(y) + 0.5  # find_origin: nearest centre
        area = seed_pixelate(x, y, x_origin, y_origin)
        row, col = math.floor(y), math.floor(x)
        for k, value in area.items():
            dr, dc = SEED_NEIGHBOURS[k]
            matrix[row + dr, col + dc] += value
    return matrix / matrix.sum()


def test_rasterize_equals_the_seeds_pixelate_on_random_points():
    rng = np.random.default_rng(0)
    k = 15
    d = rng.uniform(-6.0, 6.0, (1, 500, 2))
    d[0, :20] = np.round(d[0, :20])  # exact pixel centres and half-integer edges too
    d[0, 20:40] = np.round(d[0, 20:40] * 2) / 2
    ours = rasterize(torch.from_numpy(d), kernel_size=k)[0].numpy()
    # our integer-centre coordinates -> the seed's +0.5 convention, at the boundary only
    seed = seed_matrix(d[0] + k // 2 + 0.5, k)
    np.testing.assert_allclose(ours, seed, rtol=0, atol=1e-14)


def test_rasterize_size_weights_and_errors():
    d = torch.tensor([[[0.0, 0.0], [2.5, -1.25]]], dtype=torch.float64)
    k = rasterize(d, weights=torch.tensor([3.0, 1.0], dtype=torch.float64))
    assert k.shape == (1, 7, 7) and float(k.sum()) == pytest.approx(1.0)
    assert float(k[0, 3, 3]) == pytest.approx(0.75)
    with pytest.raises(InputValueError, match="odd"):
        rasterize(d, kernel_size=6)
    with pytest.raises(InputValueError, match="too small"):
        rasterize(d, kernel_size=5)
    with pytest.raises(InputValueError, match="non-negative"):
        rasterize(d, weights=torch.tensor([1.0, -1.0], dtype=torch.float64))


def test_float32_and_float64_fields_agree():
    log = constant_rate_log([0.1, 0.25, -0.4])
    a = psf_field(log, camera(), (0.2, 0.25), grid=(3, 4), dtype=torch.float32)
    b = psf_field(log, camera(), (0.2, 0.25), grid=(3, 4), dtype=torch.float64)
    assert a.kernels.dtype == torch.float32 and b.kernels.dtype == torch.float64
    torch.testing.assert_close(a.kernels.double(), b.kernels, rtol=0, atol=1e-7)


def test_odd_non_square_image_keeps_rows_and_columns_apart():
    field = psf_field(constant_rate_log([0.0, 0.0, 3.0]), camera((37, 53)), (0.2, 0.21), grid=(3, 4))
    assert field.image_size == (37, 53) and field.grid == (3, 4)
    centres = cell_centres((37, 53), (3, 4))
    np.testing.assert_allclose(centres[0, :, 0], (np.arange(4) + 0.5) * 53 / 4 - 0.5)
    np.testing.assert_allclose(centres[:, 0, 1], (np.arange(3) + 0.5) * 37 / 3 - 0.5)
    # a roll moves the left-most cells vertically, the top-most cells horizontally
    left = field.paths[1, 0, -1]
    top = field.paths[0, 1, -1]
    assert abs(float(left[1])) > abs(float(left[0])) and abs(float(top[0])) > abs(float(top[1]))


def test_rolling_shutter_gives_each_row_of_cells_its_own_window():
    t = np.linspace(0, 1, 101)
    w = np.stack([np.zeros_like(t), 0.5 * t, np.zeros_like(t)], axis=1)  # a pan that speeds up
    cam = camera((301, 401), readout_time=0.03)
    field = psf_field(ImuLog(time=t, gyro=w), cam, (0.5, 0.52), grid=(3, 1))
    starts = field.times[:, 0, 0].numpy()
    np.testing.assert_allclose(starts - 0.5, cam.row_delay(field.centres()[:, 0, 1].numpy()), atol=1e-12)
    lengths = field.paths[:, 0, -1, 0].abs()
    assert lengths[0] < lengths[1] < lengths[2]  # later rows see the faster part of the pan
    still = psf_field(ImuLog(time=t, gyro=np.tile([0.0, 0.3, 0.0], (101, 1))), cam, (0.5, 0.52), grid=(3, 1))
    torch.testing.assert_close(still.kernels[0], still.kernels[2], rtol=0, atol=1e-4)


def test_near_scene_adds_translation_far_scene_ignores_the_accelerometer():
    log = constant_rate_log([0.0, 0.0, 0.0], accel=[1.0, 0.0, 0.0])  # 1 m/s^2 to the right
    cam = camera()
    near = psf_field(log, cam, (0.0, 0.1), grid=(1, 1), distance=0.5)
    c = 0.5 * 1.0 * 0.1**2
    assert float(near.paths[0, 0, -1, 0]) == pytest.approx(-cam.focal_px * c / 0.5, rel=1e-6)
    far = psf_field(log, cam, (0.0, 0.1), grid=(1, 1), distance=None)
    assert far.meta["translation"] is False and float(far.paths.abs().max()) == 0.0
    same = psf_field(log, cam, (0.0, 0.1), grid=(1, 1), distance=float("inf"))
    assert same.meta["translation"] is False


def test_homographies_start_at_identity_and_map_t0_to_t():
    log = constant_rate_log([0.0, 0.2, 0.0])
    cam = camera()
    hs = homographies(log, cam, np.linspace(0.2, 0.3, 5))
    assert hs.shape == (5, 3, 3) and hs.dtype == torch.float64
    torch.testing.assert_close(hs[0], torch.eye(3, dtype=torch.float64))
    d = displacements(hs, torch.tensor([[26.0, 18.0]], dtype=torch.float64))
    assert float(d[0, -1, 0]) == pytest.approx(-cam.focal_px * math.tan(0.02), rel=1e-9)


@pytest.mark.parametrize(
    "exposure, error, match",
    [
        ((0.5, 1.5), ExposureError, "exposure"),
        ((-0.5, 0.1), ExposureError, "exposure"),
        ((0.3, 0.2), InputValueError, "t_end >= t_start"),
        ((0.3,), InputValueError, "exposure"),
    ],
)
def test_bad_exposure_is_refused_with_a_message(exposure, error, match):
    with pytest.raises(error, match=match):
        psf_field(constant_rate_log([0.0, 0.1, 0.0]), camera(), exposure, grid=(1, 1))


def test_a_point_sent_behind_the_camera_is_refused():
    cam = Camera(focal_length_mm=1.0, pixel_size_mm=0.1, image_size=(37, 53))  # f = 10 px: 140 degree view
    with pytest.raises(ProjectionError, match="behind the camera"):
        psf_field(constant_rate_log([0.0, 2.0, 0.0]), cam, (0.0, 0.9), grid=(3, 4))


def test_kernel_size_argument_and_grid_errors():
    log = constant_rate_log([0.0, 0.1, 0.0])
    field = psf_field(log, camera(), (0.2, 0.21), grid=(2, 2), kernel_size=21)
    assert field.kernel_size == 21
    with pytest.raises(InputValueError, match="too small"):
        psf_field(log, camera(), (0.2, 0.3), grid=(2, 2), kernel_size=3)
    with pytest.raises(InputValueError, match="grid"):
        psf_field(log, camera(), (0.2, 0.21), grid=(0, 2))


def test_psf_field_is_a_psf_field_with_consistent_metadata():
    field = psf_field(constant_rate_log([0.05, 0.1, 0.2]), camera(), (0.2, 0.25), grid=(3, 4))
    assert isinstance(field, PSFField)
    gh, gw, s, _ = field.paths.shape
    assert (gh, gw) == (3, 4) and field.weights.shape == (3, 4, s) and field.times.shape == (3, 4, s)
    np.testing.assert_allclose(field.kernels.double().sum((-2, -1)), 1.0, rtol=1e-6)
    assert field.exposure == (0.2, 0.25) and field.meta["samples"] == s


@pytest.mark.parametrize("clock, tolerance", [(658938.984858125, 1e-6), (1.7e9, 2e-3)])
def test_the_same_log_on_another_clock_gives_the_same_psfs(tmp_path, clock, tolerance):
    """Times stay on the log's own clock: the log and the exposure shifted alike give the same field.

    On the real iPhone clock (658938.98 s) the kernels agree to 1.7e-8 (paths to 1e-6 px); Unix
    seconds (1.7e9) hold the samples' times only to 0.24 us in float64, which moves the kernels by
    2e-3 of their mass in all (the count of path samples may differ by a few).
    """
    rng = np.random.default_rng(0)
    t = np.arange(100) * 0.01
    w = rng.normal(0.0, 2.0, (100, 3))  # up to 170 px of blur at f = 1441 px
    cam = Camera(focal_length_px=1441.35, image_size=(1440, 1920), readout_time=0.02)
    base = psf_field(ImuLog(time=t, gyro=w), cam, (0.4, 0.45), grid=(3, 4))
    path = ImuLog(time=t + clock, gyro=w).to_csv(tmp_path / "imu.csv")  # the file as the logger wrote it
    moved = psf_field(read_imu(path), cam, (0.4 + clock, 0.45 + clock), grid=(3, 4))
    assert moved.kernel_size == base.kernel_size and base.meta["max_displacement_px"] > 150
    mass = float((moved.kernels - base.kernels).abs().sum() / base.kernels.sum())
    assert mass < tolerance, mass
    assert moved.exposure == (0.4 + clock, 0.45 + clock)
