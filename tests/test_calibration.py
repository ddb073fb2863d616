"""td.calibrate: time offset, readout and gyro scale from a tiny rendered burst, matches of a moving camera, and poses."""

from dataclasses import replace

import re

import numpy as np
import pytest
import torch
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


@pytest.fixture(scope="module")
def offset_and_scale(burst):
    """The burst calibrated for time offset and gyro scale only (several tests inspect it)."""
    log, cam, frames, times = burst
    return td.calibrate(log, cam, frames=frames, frame_times=times, exposure_time=EXPOSURE, fit=("time_offset", "gyro_scale"))


def test_recovers_time_offset_readout_and_gyro_scale(burst, tmp_path):
    log, cam, frames, times = burst
    cal = td.calibrate(log, cam, frames=frames, frame_times=times, exposure_time=EXPOSURE)
    assert cal.improved and cal.fitted == ("time_offset", "readout_time", "gyro_scale")
    assert abs(cal.camera.time_offset - TRUE["time_offset"]) < 1e-3  # measured 12.15 +- 0.10 ms
    assert abs(cal.camera.readout_time - TRUE["readout_time"]) < 1.5e-3  # measured 19.68 +- 0.18 ms
    assert abs(cal.camera.gyro_scale / TRUE["gyro_scale"] - 1) < 0.01  # measured 1.1499 +- 0.0008
    before, after = cal.residual_px
    assert after < 0.2 * before and after < 1.0  # measured 3.00 -> 0.08 px
    for name in cal.fitted:
        assert 0 < cal.uncertainty[name] < {"gyro_scale": 0.01}.get(name, 1e-3)
    assert [(p["i"], p["j"]) for p in cal.pairs] == [(0, 1), (1, 2), (2, 3)]
    assert all(p["matches"] >= 50 and p["residual_after_px"] < p["residual_before_px"] for p in cal.pairs)
    # the other values are untouched
    assert cal.camera.focal_px == cam.focal_px and np.array_equal(cal.camera.cam_R_imu, cam.cam_R_imu)
    assert cal.plot(tmp_path / "cal.png").stat().st_size > 1000
    assert "readout_time" in cal.summary() and "| 0 | 1 |" in cal.table()


def test_without_the_readout_the_offset_absorbs_half_of_it(offset_and_scale):
    """A rolling shutter fitted as global: the mid-frame time is what the matches pin down."""
    cal = offset_and_scale
    mid = TRUE["time_offset"] + TRUE["readout_time"] / 2
    assert abs(cal.camera.time_offset - mid) < 2e-3  # measured 21.2 ms against 22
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


def _unmatchable(frames, index, kind):
    """``frames`` with frame ``index`` replaced by flat grey or by uniform noise (no shared features)."""
    out = frames.clone()
    g = torch.Generator().manual_seed(index)
    out[index] = 0.5 if kind == "grey" else torch.rand(out[index].shape, generator=g, dtype=out.dtype)
    return out


@pytest.mark.parametrize("index, kind, skipped", [(2, "grey", [(1, 2), (2, 3)]), (0, "noise", [(0, 1)])])
def test_a_pair_with_too_few_matches_is_left_out_with_a_warning(burst, index, kind, skipped):
    """Frame 2 grey: only pair 0-1 is left; frame 0 noise (as study case 2's first pair): pairs 1-2 and 2-3."""
    log, cam, frames, times = burst
    with pytest.warns(TorchDeblurWarning) as record:
        cal = td.calibrate(log, cam, frames=_unmatchable(frames, index, kind), frame_times=times, exposure_time=EXPOSURE)
    messages = [str(w.message) for w in record if issubclass(w.category, TorchDeblurWarning)]
    assert len(messages) == len(skipped)
    for (i, j), text in zip(skipped, messages):
        assert text.startswith(f"frames {i} and {j} share too few feature matches: 0 matched, 0 consistent"), text
        assert f"left out of the fit ({3 - len(skipped)} of 3 pairs used)" in text
    assert cal.improved and cal.meta["skipped_pairs"] == skipped
    # measured (grey / noise): 11.84 / 12.40 ms, 20.04 / 19.56 ms, 1.1513 / 1.1496
    assert abs(cal.camera.time_offset - TRUE["time_offset"]) < 1.5e-3
    assert abs(cal.camera.readout_time - TRUE["readout_time"]) < 3e-3
    assert abs(cal.camera.gyro_scale / TRUE["gyro_scale"] - 1) < 0.01
    assert [(p["i"], p["j"]) for p in cal.pairs] == [(0, 1), (1, 2), (2, 3)]
    for p in cal.pairs:
        if (p["i"], p["j"]) in skipped:
            assert p["skipped"].startswith("0 matched") and p["matches"] == 0 and np.isnan(p["measured_px"])
            assert f"| {p['i']} | {p['j']} | 0 | skipped: 0 matched" in cal.table()
        else:
            assert p["skipped"] is None and p["matches"] >= 50 and p["residual_after_px"] < p["residual_before_px"]


def test_no_pair_with_enough_matches_names_every_pair(burst):
    log, cam, frames, times = burst
    grey = _unmatchable(_unmatchable(frames, 1, "grey"), 3, "noise")  # every pair holds a grey or a noise frame
    with pytest.raises(CalibrationError, match="none of the 3 frame pairs can be used: frames 0 and 1 share too few "
                                               "feature matches: 0 matched") as info:
        td.calibrate(log, cam, frames=grey, frame_times=times, exposure_time=EXPOSURE)
    assert "frames 1 and 2 share too few" in str(info.value) and "frames 2 and 3 share too few" in str(info.value)
    with pytest.raises(CalibrationError, match="^frames 0 and 1 share too few feature matches: 0 matched, 0 consistent "
                                               "with the motion \\(need MIN_MATCHES = 12\\)"):
        td.calibrate(log, cam, frames=grey[:2], frame_times=times[:2], exposure_time=EXPOSURE)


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


def test_a_fit_that_does_not_lower_the_residual_keeps_the_input(burst, offset_and_scale):
    log, cam, frames, times = burst
    fit = ("time_offset", "gyro_scale")
    first = offset_and_scale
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
    with pytest.warns(TorchDeblurWarning, match=r"pose\(s\) 0, 1 of 1800 lie outside the IMU log .* left out of the fit"):
        cal = td.calibrate(log, camera((480, 640), 500.0), poses=world_R_cam, pose_times=p[:, 0] * 1e-9, search=0.3)
    assert abs(cal.camera.time_offset - 0.0671) < 0.002, cal.summary()  # measured 67.8 +- 0.13 ms
    assert 0 < cal.uncertainty["time_offset"] < 1e-3
    perm = np.array([[0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
    assert np.degrees(rotation_angle(perm.T @ cal.camera.cam_R_imu)) < 3.0  # measured 1.2 deg
    assert abs(cal.camera.gyro_scale - 1.0) < 0.03  # measured 1.008 +- 0.0003
    assert cal.residual_px[1] < 0.1 * cal.residual_px[0]


# ----- command line -----


def test_cli_calibrate_writes_a_profile_that_camera_accepts(burst, tmp_path, capsys):
    from torchdeblur.cli import main

    log, cam, frames, times = burst
    paths = [str(write_image(tmp_path / f"f{k}.png", f)) for k, f in enumerate(frames)]
    csv = log.to_csv(tmp_path / "log.csv")
    profile = cam.to_profile(tmp_path / "nominal.yaml")
    (tmp_path / "times.txt").write_text("# exposure starts, s\n" + "\n".join(f"{t:.9f}" for t in times) + "\n")
    out = tmp_path / "fitted.yaml"
    rc = main(["calibrate", *paths, "--imu", str(csv), "--camera", str(profile), "--frame-times", str(tmp_path / "times.txt"),
               "--exposure-time", str(EXPOSURE), "-o", str(out), "--plot", str(tmp_path / "cal.png")])
    printed = capsys.readouterr().out
    assert rc == 0, printed
    assert "residual:" in printed and "time_offset:" in printed and "+-" in printed and "| 0 | 1 |" in printed
    scores = {m.group(1): float(m.group(2)) for m in re.finditer(r"^(before|after) \(.*?: (-?[0-9.]+) dB", printed, re.M)}
    assert set(scores) == {"before", "after"} and scores["after"] > scores["before"], printed  # the fit helps the restore
    fitted = td.Camera.from_profile(out, image_size=SIZE)
    assert abs(fitted.time_offset - TRUE["time_offset"]) < 1e-3
    assert abs(fitted.readout_time - TRUE["readout_time"]) < 1.5e-3
    assert abs(fitted.gyro_scale / TRUE["gyro_scale"] - 1) < 0.01
    assert fitted.focal_px == pytest.approx(cam.focal_px) and (tmp_path / "cal.png").is_file()
    assert out.read_text().startswith("# fitted by `torchdeblur calibrate`")
    rc = main(["calibrate", *paths, "--imu", str(csv), "--camera", str(profile), "--frame-times", str(tmp_path / "times.txt"),
               "--exposure-time", str(EXPOSURE), "-o", str(out), "--no-score"])
    assert rc == 2 and "exists" in capsys.readouterr().err


def test_cli_calibrate_with_one_frame_is_one_error_line(burst, tmp_path, capsys):
    from torchdeblur.cli import main

    log, cam, frames, times = burst
    path = str(write_image(tmp_path / "f.png", frames[0]))
    (tmp_path / "t.txt").write_text(f"{times[0]}\n")
    rc = main(["calibrate", path, "--imu", str(log.to_csv(tmp_path / "log.csv")), "--camera", str(cam.to_profile(tmp_path / "c.yaml")),
               "--frame-times", str(tmp_path / "t.txt"), "--exposure-time", "0.01", "-o", str(tmp_path / "o.yaml")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "at least two frames" in err[0]


# ----- EXIF capture times -----


def _jpeg_with_exif(path, wall: str, subsec: str, offset):
    from PIL import Image

    exif = Image.Exif()
    sub = exif.get_ifd(0x8769)
    sub[36867], sub[37521], sub[33434] = wall, subsec, 0.01
    if offset is not None:
        sub[36881] = offset
    Image.fromarray(np.full((8, 8), 128, np.uint8)).save(path, exif=exif)
    return path


def test_exif_capture_time_on_a_unix_time_log(tmp_path):
    from datetime import datetime, timezone

    from torchdeblur.exif import exif_frame_times
    from torchdeblur.io import read_image

    origin = datetime(2024, 5, 1, 8, 0, 0, tzinfo=timezone.utc).timestamp()  # t = 0 of the log (Sensor Logger's)
    log = td.ImuLog(time=np.linspace(0, 10, 101), gyro=np.zeros((101, 3)), meta={"clock": "seconds_elapsed",
                                                                                  "unix_origin": origin})
    p = _jpeg_with_exif(tmp_path / "a.jpg", "2024:05:01 10:00:03", "250", "+02:00")  # 08:00:03.25 UTC
    info = read_image(p)[1]
    assert info.utc_offset == 7200 and info.exposure_time == 0.01
    np.testing.assert_allclose(exif_frame_times([p], log), [3.25], atol=1e-6)
    np.testing.assert_allclose(exif_frame_times([p], log.shifted(0.5)), [3.75], atol=1e-6)
    zoneless = _jpeg_with_exif(tmp_path / "b.jpg", "2024:05:01 10:00:03", "25", None)
    with pytest.raises(td.errors.InputValueError, match="OffsetTimeOriginal"):
        exif_frame_times([zoneless], log)
    wall_log = td.ImuLog(time=origin + 7200 + log.time, gyro=log.gyro, meta={
        "clock": "MATLAB datetime without time zone, seconds since 1970-01-01 (as logged)"})  # the wall clock itself
    np.testing.assert_allclose(exif_frame_times([zoneless], wall_log), [origin + 7200 + 3.25], rtol=0, atol=1e-6)
    with pytest.raises(td.errors.InputValueError, match="not absolute"):
        exif_frame_times([p], td.ImuLog(time=log.time, gyro=log.gyro))


def test_deblur_exposure_start_exif_reads_the_window(tmp_path):
    import argparse
    from datetime import datetime, timezone

    from torchdeblur.cli import _exposure
    from torchdeblur.io import read_image

    origin = datetime(2024, 5, 1, 8, 0, 0, tzinfo=timezone.utc).timestamp()
    log = td.ImuLog(time=np.linspace(0, 10, 101), gyro=np.zeros((101, 3)), meta={"clock": "seconds_elapsed",
                                                                                  "unix_origin": origin})
    p = _jpeg_with_exif(tmp_path / "a.jpg", "2024:05:01 08:00:04", "5", "+00:00")
    args = argparse.Namespace(exposure=None, exposure_start="exif", exposure_time=None, image=str(p))
    start, end = _exposure(args, read_image(p)[1], log)
    assert start == pytest.approx(4.5) and end == pytest.approx(4.51)


def test_frames_the_log_does_not_cover_are_left_out_with_a_warning():
    """Real logs start after the first frame and stop before the last: the others still calibrate."""
    log, cam, search = shake(), camera(SIZE, focal_px=300.0), 0.05
    times = 0.3 + np.arange(6) / 30.0
    scene = photo((SIZE[0] + 2 * MARGIN, SIZE[1] + 2 * MARGIN), "astronaut").float()
    frames = render_burst(scene, log, replace(cam, **TRUE), times, EXPOSURE, margin=MARGIN, noise_sigma=0.005, seed=1)
    # the log covers frames 1-4 at every offset the fit tries (+-search, readout up to 50 ms), not 0 and 5
    inner = log.slice(times[1] - search - 0.004, times[4] + search + EXPOSURE + 0.05 + 0.004)
    assert inner.time[0] > times[0] - search and inner.time[-1] < times[5] + search + EXPOSURE + 0.05
    with pytest.warns(TorchDeblurWarning, match=r"frame\(s\) 0, 5 of 6 are left out of the calibration"):
        cal = td.calibrate(inner, cam, frames=frames, frame_times=times, exposure_time=EXPOSURE, search=search)
    assert cal.meta["frames_used"] == [1, 2, 3, 4] and [(p["i"], p["j"]) for p in cal.pairs] == [(1, 2), (2, 3), (3, 4)]
    assert cal.improved and abs(cal.camera.time_offset - TRUE["time_offset"]) < 2e-3  # measured 12.11 ms
    assert abs(cal.camera.readout_time - TRUE["readout_time"]) < 2e-3  # measured 19.99 ms
    assert abs(cal.camera.gyro_scale / TRUE["gyro_scale"] - 1) < 0.02  # measured 1.1501
    with pytest.raises(ExposureError, match=r"5 of the 6 frames lie outside the log"):
        td.calibrate(log.slice(times[1] - search, times[1] + search + 0.07), cam, frames=frames, frame_times=times,
                     exposure_time=EXPOSURE, search=search)


# ----- issue 29: blurred frames, the parallax-free fit, video stamps, bad input -----


def test_the_default_fit_of_a_turning_camera_is_rotation_only(offset_and_scale):
    """``residual="auto"``: the rendered bursts only turn, so the rotation-only fit is kept (the
    parallax-free one's median residual is lower: one component of the two)."""
    cal = offset_and_scale
    assert cal.meta["residual"] == "rotation" and cal.meta["residual_asked"] == "auto"
    med = cal.meta["median_errors_px"]
    assert med["rotation"] < 1.0 and med["epipolar"] < med["rotation"]  # measured 0.05 and 0.03 px
    assert "(prediction error)" in cal.summary().splitlines()[0]


def _moving_camera_matches(scale=1.1, noise=0.3, seed=0):
    """Matches of a camera that turns about a point 30 cm behind it (a wrist, an elbow: it moves
    about 0.3 m per radian, as the real iPhone video's 0.4 m) with the gyro read ``1 / scale``
    short, scene 1.5-4 m away: ``(model, params, pairs)`` for the frame fit."""
    from torchdeblur.calibration.fit import _Params
    from torchdeblur.calibration.model import _FrameModel

    rng = np.random.default_rng(seed)
    log = shake(duration=1.5, amplitude=6.0)  # up to about 4 rad/s: 5-8 deg between frames
    cam = camera((480, 640), focal_px=500.0)
    times = 0.3 + np.arange(6) / 30.0
    model = _FrameModel(log, cam, times, 0.0)
    hs = model.homographies(replace(cam, gyro_scale=scale))[:, 0, 0]  # (N, 3, 3): no exposure, no readout
    kinv = np.linalg.inv(cam.K)
    rot_t = [kinv @ h @ cam.K for h in hs]  # R_k^T
    pivot = np.array([0.0, 0.0, -0.3])
    centres = [pivot - rt.T @ pivot for rt in rot_t]  # c_k = P - R_k P: the pivot stays put
    pairs = []
    for i in range(len(times) - 1):
        src = rng.uniform([60, 60], [580, 420], (150, 2))
        ray = (rot_t[i].T @ (kinv @ np.c_[src, np.ones(len(src))].T)).T
        points = centres[i] + rng.uniform(1.5, 4.0, (len(src), 1)) * ray / ray[:, 2:3]
        q = (cam.K @ rot_t[i + 1] @ (points - centres[i + 1]).T).T
        dst = q[:, :2] / q[:, 2:3] + rng.normal(0, noise, (len(src), 2))
        pairs.append((i, i + 1, src, dst, np.ones(len(src)), np.tile(np.eye(2), (len(src), 1, 1))))
    return model, _Params(cam, ("time_offset", "gyro_scale")), pairs


def test_a_moving_camera_needs_the_parallax_free_fit():
    """The rotation-only fit reads the parallax of a moving camera as gyro scale; the epipolar one
    recovers it, and ``"auto"`` keeps the epipolar one."""
    from torchdeblur.calibration.frames import _Fit

    model, params, pairs = _moving_camera_matches(scale=1.1)
    fitter = _Fit(model, params, 500.0)
    found = {}
    for residual in ("rotation", "epipolar", "auto"):
        res, kept, counts, used, med = fitter.choose(pairs, [params.x0()], residual)
        found[residual] = (params.camera_at(res.x), used, med)
    assert abs(found["epipolar"][0].gyro_scale / 1.1 - 1) < 0.01, found["epipolar"]  # measured 1.0968
    assert abs(found["epipolar"][0].time_offset) < 1e-3
    assert abs(found["rotation"][0].gyro_scale / 1.1 - 1) > 0.02, found["rotation"]  # measured 1.209
    assert found["auto"][1] == "epipolar" and found["auto"][0] == found["epipolar"][0]


def test_frame_times_at_the_middle_of_the_exposure(burst, offset_and_scale):
    """Stamps half an exposure late, read as the middle: the same calibration as the starts."""
    log, cam, frames, times = burst
    fit = ("time_offset", "gyro_scale")
    start = offset_and_scale
    middle = td.calibrate(log, cam, frames=frames, frame_times=times + EXPOSURE / 2, exposure_time=EXPOSURE, fit=fit,
                          frame_times_at="middle")
    assert middle.meta["frame_times_at"] == "middle"
    assert abs(middle.camera.time_offset - start.camera.time_offset) < 1e-6
    assert abs(middle.camera.gyro_scale - start.camera.gyro_scale) < 1e-6
    with pytest.raises(td.errors.InputValueError, match="`frame_times_at` must be one of 'start', 'middle', got 'end'"):
        td.calibrate(log, cam, frames=frames, frame_times=times, exposure_time=EXPOSURE, frame_times_at="end")
    with pytest.raises(td.errors.InputValueError, match="`residual` must be one of"):
        td.calibrate(log, cam, frames=frames, frame_times=times, exposure_time=EXPOSURE, residual="homography")


def test_frames_out_of_time_order_are_refused(burst):
    log, cam, frames, times = burst
    order = [0, 2, 1, 3]
    with pytest.raises(td.errors.InputValueError, match=r"`frame_times` must be strictly increasing, but frame_times\[2\] .* "
                                                        r"\(unsorted.*the frames must be given in the order they were taken"):
        td.calibrate(log, cam, frames=frames[order], frame_times=times[order], exposure_time=EXPOSURE)


def test_a_burst_without_rotation_is_refused_naming_the_parameter(burst):
    _, cam, _, times = burst
    still = td.ImuLog(time=np.arange(301) / 200.0, gyro=np.zeros((301, 3)))
    scene = photo((SIZE[0] + 2 * MARGIN, SIZE[1] + 2 * MARGIN), "astronaut").float()
    frames = render_burst(scene, still, cam, times, EXPOSURE, margin=MARGIN, noise_sigma=0.005, jpeg_quality=90, seed=0)
    with pytest.raises(CalibrationError, match=r"`time_offset` cannot be determined from these frames: .* moves the "
                                               r"predictions by 0 px .* record a burst with camera rotation"):
        td.calibrate(still, cam, frames=frames, frame_times=times, exposure_time=EXPOSURE)


def test_frames_of_different_sizes_are_refused(burst, tmp_path):
    log, cam, frames, times = burst
    listed = [frames[0], frames[1], frames[2][:, :, :-1], frames[3]]
    with pytest.raises(td.errors.ShapeError, match=r"`frames` must all have one size .* got \(3, 96, 128\) for frame 0 and "
                                                   r"\(3, 96, 127\) for frame 2"):
        td.calibrate(log, cam, frames=listed, frame_times=times, exposure_time=EXPOSURE)
    paths = [str(write_image(tmp_path / f"s{k}.png", f)) for k, f in enumerate(listed)]
    with pytest.raises(td.errors.ShapeError, match="`frames` must all have one size"):
        td.calibrate(log, cam, frames=paths, frame_times=times, exposure_time=EXPOSURE)
    cal = td.calibrate(log, cam, frames=list(frames), frame_times=times, exposure_time=EXPOSURE, fit=("time_offset",))
    assert cal.improved  # a list of equal (C, H, W) tensors is a burst


def test_poses_on_an_absolute_clock_recover_the_time_offset():
    """A log on a clock at 6.6e5 s (the iPhone video's), the offset 0.4 ms: the scan lands on 0
    exactly, where a relative finite-difference step (1.5e-11 s) is below the clock's resolution
    and froze the offset at 0.000 +- 0.000 ms."""
    base = 658938.98
    rel = shake(duration=4.0, amplitude=0.8)
    log = td.ImuLog(time=rel.time + base, gyro=rel.gyro)
    true = replace(camera(SIZE, 300.0), time_offset=0.0004, gyro_scale=0.97)
    pose_times = base + np.arange(0.3, 3.5, 1 / 30.0)
    poses = td.Motion(log, true, (base, base + 4.0)).trajectory(pose_times + true.time_offset).rotations
    noise = Rotation.from_rotvec(np.random.default_rng(0).normal(0, 2e-4, (len(poses), 3))).as_matrix()
    cal = td.calibrate(log, camera(SIZE, 300.0), poses=poses @ noise, pose_times=pose_times, fit=("time_offset", "gyro_scale"))
    assert abs(cal.meta["coarse_offset"]) < 1e-12
    assert abs(cal.camera.time_offset - 0.0004) < 5e-5, cal.summary()
    assert 0 < cal.uncertainty["time_offset"] < 1e-4
    assert abs(cal.camera.gyro_scale - 0.97) < 1e-3


def test_matching_helpers():
    from torchdeblur.calibration import matching as M
    from skimage.feature import match_template

    assert M.match_levels((1440, 1920), 250.0) == (16, 8, 4)
    assert M.match_levels((1080, 1920), 150.0) == (16, 8, 4)
    assert M.match_levels((360, 480), 10.0) == (4, 2, 1)
    assert M.match_levels((96, 128), 3.0) == (1, 1, None)
    assert M.match_levels((360, 480), 300.0) == (8, 4, 2)  # a long blur makes the first level coarser
    # a PSF's mass lies where the path goes: (du, dv) = (3, -1) at index [r - 1, r + 3], not mirrored
    k = M.psf_kernel(np.array([[0.0, 0.0], [3.0, -1.0]]))
    r = k.shape[0] // 2
    assert abs(k.sum() - 1) < 1e-12 and k[r - 1, r + 3] > 0.1 and k[r + 1, r - 3] == 0
    rng = np.random.default_rng(0)
    window, template = rng.random((23, 23)).astype(np.float32), rng.random((9, 9)).astype(np.float32)
    assert np.abs(M._ncc(window, template) - match_template(window, template)).max() < 1e-4
    uv = np.array([[10.0, 20.0], [3.5, 7.25]])
    assert np.allclose(M.to_full(M.to_level(uv, 8), 8), uv)
    assert M.downscale(np.arange(20.0).reshape(4, 5), 2).tolist() == [[3.0, 5.0], [13.0, 15.0]]
