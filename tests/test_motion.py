import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.spatial.transform import Rotation

from torchdeblur.camera import Camera
from torchdeblur.errors import ExposureError, InputValueError
from torchdeblur.imu import ImuLog
from torchdeblur.motion import STANDARD_GRAVITY, Motion, estimate_gyro_bias, homography_matrices
from torchdeblur.rotation import hat, matrix_to_rotvec, rotation_angle, rotvec_to_matrix

CAM = Camera(focal_length_mm=5.1, pixel_size_mm=0.0017, image_size=(37, 53))


def smooth_gyro(rate: float, n: int = 401, duration: float = 2.0, seed: int = 0):
    """A smooth angular-velocity curve about all three axes, peak ``rate`` rad/s."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, duration, n)
    freq = rng.uniform(0.5, 3.0, (1, 3))
    phase = rng.uniform(0, 2 * np.pi, (1, 3))
    w = rate * np.sin(2 * np.pi * freq * t[:, None] + phase)
    return t, w


def reference_rotations(motion: Motion, times: np.ndarray) -> np.ndarray:
    """R(t) from dR/dt = R [w]x by an adaptive high-order ODE solver on the same spline."""

    def rhs(t, y):
        r = y.reshape(3, 3)
        return (r @ hat(motion.angular_velocity(np.array([t]))[0])).ravel()

    sol = solve_ivp(rhs, (times[0], times[-1]), np.eye(3).ravel(), t_eval=times, rtol=1e-12, atol=1e-12, method="DOP853")
    return sol.y.T.reshape(-1, 3, 3)


@pytest.mark.parametrize("rate", [0.5, 10.0])
def test_so3_integrator_matches_a_high_order_ode_solve(rate):
    t, w = smooth_gyro(rate)
    motion = Motion(ImuLog(time=t, gyro=w), CAM, (0.1, 1.9))
    times = np.linspace(0.1, 1.9, 37)
    ours = motion.trajectory(times).rotations
    ref = reference_rotations(motion, times)
    err = rotation_angle(np.swapaxes(ours, -1, -2) @ ref)
    assert err.max() < 1e-7
    # stays on SO(3) even at 10 rad/s (about 18 rad turned over the window)
    np.testing.assert_allclose(ours @ np.swapaxes(ours, -1, -2), np.broadcast_to(np.eye(3), ours.shape), atol=1e-11)


def test_constant_rate_gives_the_exponential_exactly():
    t = np.linspace(0, 1, 101)
    omega = np.array([0.3, -1.2, 2.0])
    motion = Motion(ImuLog(time=t, gyro=np.tile(omega, (101, 1))), CAM, (0.0, 1.0))
    times = np.array([0.2, 0.25, 0.7])
    rot = motion.trajectory(times).rotations
    for r, dt in zip(rot, times - times[0]):
        np.testing.assert_allclose(r, rotvec_to_matrix(omega * dt), atol=1e-12)


def test_cam_R_imu_rotates_the_body_rate():
    t = np.linspace(0, 1, 101)
    cam_R_imu = Rotation.from_rotvec([0.3, -0.5, 1.1]).as_matrix()
    omega_imu = np.array([0.0, 0.0, 1.5])
    cam = Camera(5.1, 0.0017, (37, 53), cam_R_imu=cam_R_imu)
    motion = Motion(ImuLog(time=t, gyro=np.tile(omega_imu, (101, 1))), cam, (0.0, 1.0))
    r = motion.trajectory(np.array([0.0, 0.4])).rotations[-1]
    np.testing.assert_allclose(matrix_to_rotvec(r), cam_R_imu @ omega_imu * 0.4, atol=1e-12)


def test_gyro_scale_multiplies_the_rotation_angle():
    t = np.linspace(0, 1, 101)
    w = np.stack([0.3 * np.sin(4 * t), 0.5 * np.cos(3 * t), 0.2 + 0.0 * t], axis=-1)  # a varying axis
    log = ImuLog(time=t, gyro=w)
    times = np.array([0.1, 0.3, 0.6])
    double = Motion(log, Camera(5.1, 0.0017, (37, 53), gyro_scale=2.0), (0.0, 1.0)).trajectory(times).rotations
    doubled_log = Motion(ImuLog(time=t, gyro=2 * w), Camera(5.1, 0.0017, (37, 53)), (0.0, 1.0)).trajectory(times).rotations
    np.testing.assert_allclose(double, doubled_log, atol=1e-12)
    # about a fixed axis the angle is exactly twice
    fixed = ImuLog(time=t, gyro=np.tile([0.1, -0.4, 0.2], (101, 1)))
    a1 = rotation_angle(Motion(fixed, CAM, (0.0, 1.0)).trajectory(times).rotations)
    a2 = rotation_angle(Motion(fixed, Camera(5.1, 0.0017, (37, 53), gyro_scale=2.0), (0.0, 1.0)).trajectory(times).rotations)
    np.testing.assert_allclose(a2, 2 * a1, rtol=1e-12)
    assert a1[-1] > 0.2
    with pytest.raises(InputValueError, match="gyro_scale"):
        Camera(5.1, 0.0017, (37, 53), gyro_scale=0.0)


# Difference between the seed's per-axis integration and SO(3), for a rotation of total angle
# theta whose axis turns from x to y during the exposure (a pan that becomes a tilt).
SEED_VS_SO3 = {0.01: (1e-6, 1e-4), 0.1: (1e-4, 1e-2), 1.0: (1e-2, 0.5)}


@pytest.mark.parametrize("theta", sorted(SEED_VS_SO3))
def test_seed_integrator_differs_from_so3_by_an_amount_that_grows_with_angle(theta):
    t = np.linspace(0, 1, 201)
    w = theta * np.stack([np.cos(np.pi / 2 * t), np.sin(np.pi / 2 * t), 0.5 * np.ones_like(t)], axis=1) / 1.1
    motion = Motion(ImuLog(time=t, gyro=w), CAM, (0.0, 1.0))
    times = np.linspace(0, 1, 11)
    so3 = motion.trajectory(times, integrator="so3").rotations
    seed = motion.trajectory(times, integrator="seed").rotations
    diff = float(rotation_angle(np.swapaxes(so3, -1, -2) @ seed).max())
    low, high = SEED_VS_SO3[theta]
    assert low < diff < high, f"theta={theta}: seed vs SO(3) differ by {diff:.3g} rad"


def test_seed_integrator_is_exact_about_one_axis():
    t = np.linspace(0, 1, 101)
    w = np.stack([np.zeros_like(t), 0.8 + 0.5 * np.sin(3 * t), np.zeros_like(t)], axis=1)
    motion = Motion(ImuLog(time=t, gyro=w), CAM, (0.0, 1.0))
    times = np.linspace(0.1, 0.9, 9)
    a = motion.trajectory(times, integrator="so3").rotations
    b = motion.trajectory(times, integrator="seed").rotations
    assert rotation_angle(np.swapaxes(a, -1, -2) @ b).max() < 1e-9


def _translating_log(acc_cam: np.ndarray, gravity_g=None):
    t = np.linspace(0, 1, 101)
    accel = np.tile(acc_cam, (101, 1))
    grav = None
    if gravity_g is not None:
        grav = np.tile(gravity_g, (101, 1))
        accel = accel + STANDARD_GRAVITY * grav
    return ImuLog(time=t, gyro=np.zeros((101, 3)), accel=accel, gravity=grav)


def test_translation_integrates_linear_acceleration_twice_with_gravity_removed():
    log = _translating_log(np.array([0.2, -0.1, 0.05]), gravity_g=np.array([0.0, 1.0, 0.0]))
    motion = Motion(log, CAM, (0.2, 0.8), translation=True)
    times = np.linspace(0.2, 0.8, 13)
    traj = motion.trajectory(times, translation=True)
    dt = (times - times[0])[:, None]
    np.testing.assert_allclose(traj.positions, 0.5 * np.array([0.2, -0.1, 0.05]) * dt**2, atol=1e-12)


def test_zero_mean_velocity_removes_the_drift():
    log = _translating_log(np.array([0.3, 0.0, 0.0]), gravity_g=np.array([0.0, 0.0, -1.0]))
    motion = Motion(log, CAM, (0.0, 1.0), translation=True)
    times = np.linspace(0.0, 1.0, 101)
    pos = motion.trajectory(times, translation=True, initial_velocity="zero-mean").positions
    vel = np.gradient(pos[:, 0], times)
    assert abs(np.sum(0.5 * (vel[1:] + vel[:-1]) * np.diff(times))) < 1e-6
    assert pos[0, 0] == 0.0


def test_without_a_gravity_channel_gravity_is_estimated_in_the_t0_frame():
    t = np.linspace(0, 1, 101)
    accel = np.tile([0.0, 9.81, 0.0], (101, 1))  # still camera: only gravity
    motion = Motion(ImuLog(time=t, gyro=np.zeros((101, 3)), accel=accel), CAM, (0.1, 0.9), translation=True)
    pos = motion.trajectory(np.linspace(0.1, 0.9, 9), translation=True).positions
    assert motion.gravity_estimated
    np.testing.assert_allclose(pos, 0.0, atol=1e-12)


def test_translation_needs_an_accelerometer():
    t = np.linspace(0, 1, 11)
    with pytest.raises(InputValueError, match="accel"):
        Motion(ImuLog(time=t, gyro=np.zeros((11, 3))), CAM, (0.0, 1.0), translation=True)


def test_homography_of_a_sideways_translation_shifts_the_image_the_other_way():
    log = _translating_log(np.array([2.0, 0.0, 0.0]), gravity_g=np.array([0.0, 1.0, 0.0]))
    motion = Motion(log, CAM, (0.0, 0.5), translation=True)
    traj = motion.trajectory(np.array([0.0, 0.5]), translation=True)
    c = traj.positions[-1, 0]  # 0.25 m to the right
    h = homography_matrices(CAM.K, traj, distance=2.0)
    p = h[-1] @ np.array([26.0, 18.0, 1.0])
    assert p[0] / p[2] - 26.0 == pytest.approx(-CAM.focal_px * c / 2.0)
    np.testing.assert_allclose(homography_matrices(CAM.K, traj, distance=None)[-1], np.eye(3), atol=1e-12)


@pytest.mark.parametrize(
    "times, error, match",
    [
        ([0.5, 0.4], InputValueError, "sorted"),
        ([], InputValueError, "at least one"),
        ([0.1, 2.0], ExposureError, "span"),
        ([0.1, float("nan")], InputValueError, "finite"),
    ],
)
def test_bad_times_name_the_argument(times, error, match):
    t, w = smooth_gyro(1.0)
    motion = Motion(ImuLog(time=t, gyro=w), CAM, (0.1, 1.0))
    with pytest.raises(error, match=match):
        motion.trajectory(np.array(times, dtype=float))


def test_span_outside_the_log_is_an_exposure_error():
    t, w = smooth_gyro(1.0)
    with pytest.raises(ExposureError, match="exposure"):
        Motion(ImuLog(time=t, gyro=w), CAM, (1.5, 2.5))


def test_gyro_bias_from_a_still_interval():
    rng = np.random.default_rng(1)
    t = np.linspace(0, 2, 201)
    bias = np.array([0.01, -0.02, 0.005])
    w = bias + 1e-4 * rng.standard_normal((201, 3))
    est = estimate_gyro_bias(ImuLog(time=t, gyro=w), (0.0, 1.0))
    np.testing.assert_allclose(est, bias, atol=1e-4)
    motion = Motion(ImuLog(time=t, gyro=w), CAM, (0.0, 2.0), gyro_bias=est)
    assert rotation_angle(motion.trajectory(np.array([0.0, 2.0])).rotations[-1]) < 1e-3
    with pytest.raises(ExposureError, match="still"):
        estimate_gyro_bias(ImuLog(time=t, gyro=w), (5.0, 6.0))


def test_single_sample_window_and_tiny_exposure():
    t, w = smooth_gyro(1.0, n=21)  # 0.1 s between samples
    motion = Motion(ImuLog(time=t, gyro=w), CAM, (0.31, 0.32))  # shorter than one IMU interval
    traj = motion.trajectory(np.array([0.31, 0.315, 0.32]))
    ref = reference_rotations(motion, np.array([0.31, 0.315, 0.32]))
    assert rotation_angle(np.swapaxes(traj.rotations, -1, -2) @ ref).max() < 1e-10
    one = motion.trajectory(np.array([0.31]))
    np.testing.assert_array_equal(one.rotations[0], np.eye(3))
