"""td.restore_burst: one sharp frame from several blurred frames of a burst on one gyro log."""

import numpy as np
import pytest
import torch
import torch.nn.functional as F

import torchdeblur as td
from _bursts import shaken_burst
from torchdeblur.cli import main
from torchdeblur.errors import InputValueError, ShapeError, TorchDeblurWarning
from torchdeblur.forward.views import BurstViews
from torchdeblur.photo.regularisation import REGULARISERS, effective_noise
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
    assert _psnr(res.image, truth) > single + 0.5, (_psnr(res.image, truth), single)  # measured 30.74 against 27.82 dB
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
    assert bad.weights[2] < good.weights[2]  # measured 0.991 against 0.995; 28.04 dB against 30.74 (single 27.82)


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


def test_the_prior_follows_the_effective_noise(burst):
    """The weight is the single photo's rule from the reference's effective noise (its measured
    noise and the PSFs' uncertainty): a real phone's processed frames can measure no noise at all
    (the iPhone video's read 0.00/255, which gave no prior), an uncertain PSF still asks for one."""
    log, cam, frames, _ = burst
    field = td.psf_field(log, cam, (TIMES[1], TIMES[1] + EXPOSURE), grid=(3, 4))
    smooth = F.avg_pool2d(frames, 5, stride=1, padding=2, count_include_pad=False)  # the fine band (the noise) gone
    chosen = {}
    for name, data in (("noisy", frames), ("smooth", smooth)):
        for u in (0.0, 0.2):
            res = restore_burst(data, log, cam, frame_times=TIMES, exposure_time=EXPOSURE, reference=1, num_iter=1,
                                psf_uncertainty=u)
            prior = next(d for d in res.decisions if d.name == "prior")
            eff = effective_noise(data[1:2], field, u, "off")[0]
            chosen[name, u] = float(prior.choice.split()[1])
            expected = REGULARISERS["richardson_lucy"](float(eff))["weight"]
            assert chosen[name, u] == pytest.approx(expected, rel=0.02, abs=1e-4), prior  # the views' own field
    assert chosen["smooth", 0.0] < 0.5 * chosen["noisy", 0.0], chosen
    assert chosen["smooth", 0.2] > chosen["noisy", 0.0] and chosen["noisy", 0.2] > chosen["noisy", 0.0]


def test_a_coarse_estimate_carries_its_margins_to_the_finer_level(burst):
    """The coarse start's estimate, on its extended domain, resampled onto the next level's: a ramp
    in the frame's own coordinates (the fraction of its width and height) stays that ramp, in the
    margins too, wherever the finer domain lies inside the coarser one (bilinear is exact on a
    linear function)."""
    from torchdeblur.pipeline.burst import _resampled

    log, cam, _, _ = burst
    coarse, fine = (BurstViews(log, cam.resized(size), TIMES, EXPOSURE, 1, grid=(2, 2), extended=True)
                    for size in ((48, 64), (96, 128)))
    assert sum(coarse.margins) > 0 and sum(fine.margins) > 0

    def ramp(views):
        (h, w), (top, _, left, _) = views.camera.image_size, views.margins
        v = (torch.arange(views.domain[0], dtype=torch.float64) - top + 0.5) / h
        u = (torch.arange(views.domain[1], dtype=torch.float64) - left + 0.5) / w
        return torch.stack(torch.broadcast_tensors(u[None, :], v[:, None]))[None]  # (1, 2, H', W'): u, v

    src, want = ramp(coarse), ramp(fine)
    got = _resampled(src, coarse, fine)
    inside = ((want[:, 0] >= src[:, 0].min()) & (want[:, 0] <= src[:, 0].max())
              & (want[:, 1] >= src[:, 1].min()) & (want[:, 1] <= src[:, 1].max()))[:, None].expand_as(want)
    assert got.shape == want.shape and inside.float().mean() > 0.9
    torch.testing.assert_close(got[inside], want[inside], rtol=0, atol=1e-12)


def test_the_callback_gets_each_iterate_to_keep(burst):
    """The loop updates its estimate in place (no second full-size image at 12 MP): what the
    callback was handed must not change with later iterations."""
    log, cam, frames, _ = burst
    kept = {}
    for n in (1, 3):
        seen = []
        restore_burst(frames, log, cam, frame_times=TIMES, exposure_time=EXPOSURE, reference=1, num_iter=n, levels=0,
                      callback=lambda it, x, seen=seen: seen.append(x))
        kept[n] = seen
    assert len(kept[3]) == 3 and not torch.equal(kept[3][0], kept[3][2])
    torch.testing.assert_close(kept[3][0], kept[1][0], rtol=0, atol=0)


def test_clipped_pixels_are_lower_bounds(burst):
    """Frames 1.3x brighter, clipped at 1: a clipped pixel only says "at least 1", the others are
    data. On the unclipped pixels the restore beats the frame (it fails if the bound is applied to
    them), and the clipped ones are not pulled down to the clip (it fails without the bound)."""
    log, cam, frames, truth = burst
    bright = (1.3 * frames).clamp(max=1.0)
    res = restore_burst(bright, log, cam, frame_times=TIMES, exposure_time=EXPOSURE, reference=1, num_iter=20,
                        levels=0)
    unclipped = (bright[1] < 0.975).all(dim=0)[12:-12, 12:-12]  # the interior
    assert 0.05 < 1 - float(unclipped.float().mean()) < 0.6  # clipped, and enough left to score
    seen = F.pad(unclipped, (12, 12, 12, 12))[None].expand_as(bright[1])

    def error(x):
        return float(((x - 1.3 * truth)[seen] ** 2).mean().sqrt())

    assert error(res.image) < 0.8 * error(bright[1]), (error(res.image), error(bright[1]))
    clipped = F.pad(~unclipped, (12, 12, 12, 12))[None].expand_as(bright[1])
    rise = float(res.image[clipped].mean()), float((1.3 * truth)[clipped].mean())
    # not pulled down to the clip: 0.88 against the light's 0.85, where taken as data they fell to 0.80
    assert rise[0] > rise[1] - 0.02, rise
