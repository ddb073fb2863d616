"""td.restore_burst: one sharp frame from several blurred frames of a burst on one gyro log."""

import numpy as np
import pytest

import torchdeblur as td
from _bursts import shaken_burst
from torchdeblur.cli import main
from torchdeblur.errors import InputValueError, ShapeError, TorchDeblurWarning
from torchdeblur.forward.views import BurstViews
from torchdeblur.pipeline.burst import restore_burst

EXPOSURE = 0.04
TIMES = 0.5 + np.arange(3) / 30.0  # 30 fps


@pytest.fixture(scope="module")
def burst():
    """3 frames of 96 x 128 blurred 10-25 px in changing directions, noise 0.01, JPEG 90; frame 1's truth."""
    return shaken_burst((96, 128), TIMES, EXPOSURE, focal_px=180.0, readout_time=0.01, rms=(1.2, 1.2, 0.3), seed=1,
                        noise_sigma=0.01)


pytestmark = pytest.mark.usefixtures("one_thread")


def _psnr(x, truth):
    return float(td.psnr(x.clamp(0, 1)[None], truth[None], crop=12))


def test_the_burst_restores_better_than_its_reference_alone(burst):
    log, cam, frames, truth = burst
    field = td.psf_field(log, cam, (TIMES[1], TIMES[1] + EXPOSURE), grid=(3, 4))
    single = max(_psnr(td.deblur(frames[1], field, "richardson_lucy", options={"num_iter": n, "weight": 0.005}), truth)
                 for n in (10, 20, 30, 50))  # the single frame at its best iteration count
    res = restore_burst(frames, log, cam, frame_times=TIMES, exposure_time=EXPOSURE, reference=1, num_iter=20)
    assert res.frames == [1, 0, 2] and res.image.shape == frames[1].shape
    assert _psnr(res.image, truth) > single + 0.5, (_psnr(res.image, truth), single)  # measured 30.65 against 27.85 dB
    assert "reference" in str(res) and all(0 < w <= 1 for w in res.weights.values())


def test_the_reference_defaults_to_the_shortest_blur(burst):
    log, cam, frames, _ = burst
    res = restore_burst(frames, log, cam, frame_times=TIMES, exposure_time=EXPOSURE, num_iter=2)
    views = BurstViews(log, cam, TIMES, EXPOSURE, 0, grid=(1, 1))
    blur = {j: views.view(j).blur_px for j in range(3)}
    assert res.reference == min(blur, key=blur.get)
    assert res.decisions[0].name == "reference" and "shortest blur" in res.decisions[0].reason


def test_a_frame_the_log_does_not_cover_is_left_out(burst):
    log, cam, frames, _ = burst
    inner = log.slice(TIMES[0] - 0.01, TIMES[1] + EXPOSURE + 0.03)
    with pytest.warns(TorchDeblurWarning, match=r"frame\(s\) 2 are left out of the burst"):
        res = restore_burst(frames, inner, cam, frame_times=TIMES, exposure_time=EXPOSURE, reference=1, num_iter=2)
    assert res.frames == [1, 0] and 2 in res.left_out


def test_a_frame_with_a_wrong_time_stamp_loses_its_weight(burst):
    log, cam, frames, truth = burst
    wrong = TIMES.copy()
    wrong[2] += 0.01  # 10 ms off
    good = restore_burst(frames, log, cam, frame_times=TIMES, exposure_time=EXPOSURE, reference=1, num_iter=20)
    bad = restore_burst(frames, log, cam, frame_times=wrong, exposure_time=EXPOSURE, reference=1, num_iter=20)
    assert bad.weights[2] < good.weights[2]  # measured 0.980 against 0.992; 27.96 dB against 30.65 (single 27.85)


@pytest.mark.parametrize("change, error, match", [
    (dict(frames=lambda f: f[:1], frame_times=TIMES[:1]), InputValueError, "at least two frames"),
    (dict(reference=3), InputValueError, r"`reference` must be the index of one of the 3 frames"),
    (dict(frame_times=TIMES[::-1].copy()), InputValueError, "`frame_times`"),
    (dict(frames=lambda f: f[..., :90, :]), ShapeError, r"`frames` are \(90, 128\) \(H, W\) but the camera is for"),
    (dict(num_iter=0), InputValueError, "`num_iter`"),
])
def test_bad_input_names_the_argument(burst, change, error, match):
    log, cam, frames, _ = burst
    args = dict(frames=frames, frame_times=TIMES, reference=1, num_iter=2)
    for key, value in change.items():
        args[key] = value(frames) if callable(value) else value
    with pytest.raises(error, match=match):
        restore_burst(args["frames"], log, cam, frame_times=args["frame_times"], exposure_time=EXPOSURE,
                      reference=args["reference"], num_iter=args["num_iter"])


def test_frames_of_different_sizes_or_channels_are_refused(burst, tmp_path):
    log, cam, frames, _ = burst
    paths = [td.io.write_image(tmp_path / f"f{k}.png", f) for k, f in enumerate(frames)]
    grey = td.io.write_image(tmp_path / "grey.png", frames[2][:1])
    with pytest.raises(ShapeError, match=r"`frames` must all have one size and channel count"):
        restore_burst([str(paths[0]), str(paths[1]), str(grey)], log, cam, frame_times=TIMES, exposure_time=EXPOSURE)


def test_cli_restores_a_burst(burst, tmp_path, capsys):
    log, cam, frames, _ = burst
    paths = [str(td.io.write_image(tmp_path / f"f{k}.png", f)) for k, f in enumerate(frames)]
    imu = log.to_csv(tmp_path / "imu.csv")
    prof = cam.to_profile(tmp_path / "cam.yaml")
    np.savetxt(tmp_path / "times.txt", TIMES)
    out = tmp_path / "restored.png"
    rc = main(["deblur", *paths, "--imu", str(imu), "--camera", str(prof), "--frame-times", str(tmp_path / "times.txt"),
               "--exposure-time", str(EXPOSURE), "--reference", paths[1], "--iterations", "3", "-o", str(out)])
    text = capsys.readouterr().out
    assert rc == 0 and out.is_file() and "burst restore of frame 1 from 3 frame(s)" in text
    rc = main(["deblur", paths[0], "--imu", str(imu), "--camera", str(prof), "--frame-times", str(tmp_path / "times.txt"),
               "--exposure-start", "0.5", "-o", str(tmp_path / "one.png")])
    assert rc == 2 and "are for a burst" in capsys.readouterr().err
