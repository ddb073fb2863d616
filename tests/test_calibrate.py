"""td.calibrate: time offset, readout and gyro scale from a tiny rendered burst, and from real poses."""

from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import torchdeblur as td
from _bursts import render_burst
from _scenes import camera, photo
from torchdeblur.io import write_image
from torchdeblur.errors import CalibrationError, ExposureError, TorchDeblurWarning
from torchdeblur.rotation import rotation_angle

SIZE, MARGIN, EXPOSURE = (96, 128), 16, 0.01
TRUE = dict(time_offset=0.012, readout_time=0.02, gyro_scale=1.15)


def shake(duration=1.5, rate=200.0, amplitude=1.0):
    """A hand-shake-like gyro log: three sines of 2.5-5 Hz per axis, up to about 0.7 rad/s."""
    t = np.arange(int(duration * rate) + 1) / rate
    w = np.stack([0.5 * np.sin(2 * np.pi * 3.1 * t + 0.4) + 0.2 * np.sin(2 * np.pi * 5.3 * t),
                  0.6 * np.cos(2 * np.pi * 2.6 * t) + 0.15 * np.sin(2 * np.pi * 4.7 * t + 1.0),
                  0.2 * np.sin(2 * np.pi * 3.7 * t + 2.0)], axis=-1)
    return td.ImuLog(time=t, gyro=amplitude * w)


@pytest.fixture(scope="module")
def burst():
    """4 frames of 96 x 128 at 30 fps, 10 ms exposures, 8-bit noise and JPEG 90; the nominal camera."""
    log = shake()
    cam = camera(SIZE, focal_px=300.0)
    times = 0.3 + np.arange(4) / 30.0
    scene = photo((SIZE[0] + 2 * MARGIN, SIZE[1] + 2 * MARGIN), "astronaut").float()
    frames = render_burst(scene, log, replace(cam, **TRUE), times, EXPOSURE, margin=MARGIN, noise_sigma=0.005,
                          jpeg_quality=90, seed=0)
    return log, cam, frames, times


def test_recovers_time_offset_readout_and_gyro_scale(burst, tmp_path):
    log, cam, frames, times = burst
    cal = td.calibrate(log, cam, frames=frames, frame_times=times, exposure_time=EXPOSURE)
    assert cal.improved and cal.fitted == ("time_offset", "readout_time", "gyro_scale")
    assert abs(cal.camera.time_offset - TRUE["time_offset"]) < 1e-3  # measured 11.85 ms
    assert abs(cal.camera.readout_time - TRUE["readout_time"]) < 1.5e-3  # measured 20.10 ms
    assert abs(cal.camera.gyro_scale / TRUE["gyro_scale"] - 1) < 0.01  # measured 1.152
    before, after = cal.residual_px
    assert after < 0.2 * before and after < 1.0  # measured 5.6 -> 0.41 px
    for name in cal.fitted:
        assert 0 < cal.uncertainty[name] < {"gyro_scale": 0.01}.get(name, 1e-3)
    assert [(p["i"], p["j"]) for p in cal.pairs] == [(0, 1), (1, 2), (2, 3)]
    assert all(p["matches"] >= 50 and p["residual_after_px"] < p["residual_before_px"] for p in cal.pairs)
    # the other values are untouched
    assert cal.camera.focal_px == cam.focal_px and np.array_equal(cal.camera.cam_R_imu, cam.cam_R_imu)
    assert cal.plot(tmp_path / "cal.png").stat().st_size > 1000
    assert "readout_time" in cal.summary() and "| 0 | 1 |" in cal.table()


def test_without_the_readout_the_offset_absorbs_half_of_it(burst):
    """A rolling shutter fitted as global: the mid-frame time is what the matches pin down."""
    log, cam, frames, times = burst
    cal = td.calibrate(log, cam, frames=frames, frame_times=times, exposure_time=EXPOSURE, fit=("time_offset", "gyro_scale"))
    mid = TRUE["time_offset"] + TRUE["readout_time"] / 2
    assert abs(cal.camera.time_offset - mid) < 2e-3  # measured 22.8 ms against 22
    assert cal.camera.readout_time == 0.0 and "readout_time" not in cal.values


def test_frames_from_files(burst, tmp_path):
    log, cam, frames, times = burst
    paths = [write_image(tmp_path / f"g{k}.png", f) for k, f in enumerate(frames)]
    cal = td.calibrate(log, cam, frames=[str(p) for p in paths], frame_times=times, exposure_time=EXPOSURE,
                       fit=("time_offset", "gyro_scale"))
    assert cal.improved and cal.residual_px[1] < 1.5


def test_fewer_than_two_frames(burst):
    log, cam, frames, times = burst
    with pytest.raises(CalibrationError, match="at least two frames"):
        td.calibrate(log, cam, frames=frames[:1], frame_times=times[:1], exposure_time=EXPOSURE)


def test_too_few_matches_names_the_frames(burst):
    log, cam, frames, times = burst
    flat = frames.clone()
    flat[2] = 0.5
    with pytest.raises(CalibrationError, match="frames 1 and 2 share too few feature matches"):
        td.calibrate(log, cam, frames=flat, frame_times=times, exposure_time=EXPOSURE)


def test_a_burst_without_rotation_names_what_cannot_be_determined(burst):
    log, cam, frames, times = burst
    still = td.ImuLog(time=log.time, gyro=np.zeros_like(log.gyro))
    same = frames[:1].expand(4, -1, -1, -1)  # the scene does not move either
    with pytest.raises(CalibrationError, match="`time_offset` cannot be determined"):
        td.calibrate(still, cam, frames=same, frame_times=times, exposure_time=EXPOSURE)
    with pytest.raises(CalibrationError, match="`gyro_scale` cannot be determined"):
        td.calibrate(still, cam, frames=same, frame_times=times, exposure_time=EXPOSURE, fit=("gyro_scale",))


def test_frame_times_outside_the_log(burst):
    log, cam, frames, times = burst
    with pytest.raises(ExposureError, match="outside the log"):
        td.calibrate(log, cam, frames=frames, frame_times=times + 5.0, exposure_time=EXPOSURE)


def test_a_fit_that_does_not_lower_the_residual_keeps_the_input(burst):
    log, cam, frames, times = burst
    fit = ("time_offset", "gyro_scale")
    first = td.calibrate(log, cam, frames=frames, frame_times=times, exposure_time=EXPOSURE, fit=fit)
    with pytest.warns(TorchDeblurWarning, match="did not lower the residual"):
        again = td.calibrate(log, first.camera, frames=frames, frame_times=times, exposure_time=EXPOSURE, fit=fit)
    assert not again.improved and again.camera == first.camera
    assert again.residual_px[0] == again.residual_px[1]


def test_bad_arguments_are_named(burst):
    log, cam, frames, times = burst
    with pytest.raises(td.errors.InputValueError, match="`fit`"):
        td.calibrate(log, cam, frames=frames, frame_times=times, exposure_time=EXPOSURE, fit=("focal",))
    with pytest.raises(td.errors.ShapeError, match="`frame_times`"):
        td.calibrate(log, cam, frames=frames, frame_times=times[:3], exposure_time=EXPOSURE)
    with pytest.raises(td.errors.InputValueError, match="either `frames`"):
        td.calibrate(log, cam)
    with pytest.raises(td.errors.ShapeError, match="Camera.from_profile"):
        td.calibrate(log, camera((97, 128), 300.0), frames=frames, frame_times=times, exposure_time=EXPOSURE)
    poses = np.tile(np.eye(3), (10, 1, 1))
    with pytest.raises(CalibrationError, match="readout_time"):
        td.calibrate(log, cam, poses=poses, pose_times=np.arange(10) / 30.0, fit=("readout_time",))


def test_poses_recover_a_time_shift_and_axis_mapping_exactly():
    """Poses made from the gyro itself (through a known cam_R_imu, 40 ms late, scale 0.9)."""
    log = shake(duration=4.0, amplitude=0.8)
    x_true = Rotation.from_euler("zyx", [90, 0, 180], degrees=True).as_matrix()
    true = replace(camera(SIZE, 300.0), cam_R_imu=x_true, time_offset=0.04, gyro_scale=0.9)
    pose_times = np.arange(0.3, 3.5, 1 / 30.0)
    poses = td.Motion(log, true, (0.0, 4.0)).trajectory(pose_times + true.time_offset).rotations
    cal = td.calibrate(log, camera(SIZE, 300.0), poses=poses, pose_times=pose_times)
    assert abs(cal.camera.time_offset - 0.04) < 1e-4
    assert abs(cal.camera.gyro_scale - 0.9) < 1e-3
    assert np.degrees(rotation_angle(cal.camera.cam_R_imu.T @ x_true)) < 0.05
    assert cal.residual_px[1] < 0.01 * cal.residual_px[0]


def test_android_poses_give_the_oracles_time_shift_and_axis_mapping(shared_data):
    """scripts/orientation_oracles.py found gyro_time = pose_time + 0.0671 s and X within 1.3 deg of
    the signed permutation below; the calibration finds the same, with uncertainties."""
    root = shared_data / "handheld_android" / "D1"
    g, p = np.loadtxt(root / "gyroscope.txt"), np.loadtxt(root / "poses.txt")
    log = td.ImuLog(time=g[:, 0] * 1e-9, gyro=g[:, 1:4])
    world_R_cam = np.swapaxes(Rotation.from_quat(p[:, [5, 6, 7, 4]]).as_matrix(), 1, 2)  # the file: world-to-camera
    cal = td.calibrate(log, camera((480, 640), 500.0), poses=world_R_cam, pose_times=p[:, 0] * 1e-9, search=0.3)
    assert abs(cal.camera.time_offset - 0.0671) < 0.002, cal.summary()  # measured 67.8 +- 0.13 ms
    assert 0 < cal.uncertainty["time_offset"] < 1e-3
    perm = np.array([[0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
    assert np.degrees(rotation_angle(perm.T @ cal.camera.cam_R_imu)) < 3.0  # measured 1.2 deg
    assert abs(cal.camera.gyro_scale - 1.0) < 0.03  # measured 1.008 +- 0.0003
    assert cal.residual_px[1] < 0.1 * cal.residual_px[0]
