"""td.consistency: the restoration of one frame must predict the burst's others (no ground truth needed)."""

from dataclasses import replace

import numpy as np
import pytest
import torch

import torchdeblur as td
from _bursts import shaken_burst
from torchdeblur.errors import InputValueError, ShapeError, TorchDeblurWarning
from torchdeblur.evaluation.consistency import ConsistencyScorer
from torchdeblur.forward.engine import FieldOperator
from torchdeblur.forward.views import BurstViews, _rows_of

pytestmark = pytest.mark.usefixtures("one_thread")

SIZE, EXPOSURE = (120, 160), 0.03
TIMES = 0.5 + np.arange(4) / 30.0


@pytest.fixture(scope="module")
def burst():
    """4 frames of 120 x 160 with 10-25 px of rolling-shutter blur, noise and JPEG; frame 1's truth."""
    return shaken_burst(SIZE, TIMES, EXPOSURE, focal_px=300.0, readout_time=0.02, rms=(0.7, 0.7, 0.2), seed=2,
                        noise_sigma=0.005)


def test_the_views_carry_the_reference_to_each_frame(burst):
    """Each pixel of frame 3 reads frame 1 where the gyro's homography between the two pixels'
    own row times (found for each pixel, not per band of rows) puts it: at the sides and corners
    too, where the roll moves the reference's row most (these points' rows lie inside frame 1:
    beyond it the time is the first or last row's, and those pixels are not visible)."""
    log, cam, _, _ = burst
    views = BurstViews(log, cam, TIMES, EXPOSURE, reference=1)
    assert views.frames == [0, 1, 2, 3] and views.view(1).motion_px < 1e-6
    h, w = SIZE
    coarse, size = views._coarse_source(3, (0, 0, 0, 0))  # on frame 3's own pixels (no margins)
    source = _rows_of(coarse, size, (0, h)).view(h, w, 2)
    for v, u in [(h // 2, 0), (h // 2, w - 1), (h // 2, w // 2), (h - 1, 0), (h - 1, w - 1), (37, 101)]:
        p1 = source[v, u]
        assert 0 <= p1[1] <= h - 1
        t1, t3 = TIMES[1] + cam.row_delay(float(p1[1])), TIMES[3] + cam.row_delay(v)
        expect = td.homographies(log, cam, [t1, t3])[1] @ torch.tensor([float(p1[0]), float(p1[1]), 1.0], dtype=torch.float64)
        torch.testing.assert_close(expect[:2] / expect[2], torch.tensor([u, v], dtype=torch.float64), rtol=0, atol=0.01)


@pytest.mark.parametrize("extended", [False, True])
@pytest.mark.parametrize("j", [1, 3])
def test_the_views_adjoint_is_exact(burst, extended, j):
    log, cam, _, _ = burst
    views = BurstViews(log, cam, TIMES, EXPOSURE, reference=1, grid=(2, 3), extended=extended)
    assert (views.domain != SIZE) == extended
    g = torch.Generator().manual_seed(0)
    x = torch.rand(1, 2, *views.domain, generator=g, dtype=torch.float64)
    y = torch.rand(1, 2, *SIZE, generator=g, dtype=torch.float64)
    lhs = float((views.forward(x, j) * y).sum())
    rhs = float((x * views.adjoint(y, j)).sum())
    assert abs(lhs - rhs) <= 1e-10 * abs(lhs)


def test_the_extended_reference_image_is_the_frames_blur_domain(burst):
    """``extended``: the reference image reaches as far beyond its frame as its kernels read, so
    the reference's own view is the field's blur of that whole domain, and a neighbour reads the
    same scene point there as from a frame-sized image (shifted by the margins)."""
    log, cam, _, _ = burst
    plain = BurstViews(log, cam, TIMES, EXPOSURE, reference=1, grid=(2, 3))
    views = BurstViews(log, cam, TIMES, EXPOSURE, reference=1, grid=(2, 3), extended=True)
    top, bottom, left, right = views.margins
    assert sum(views.margins) > 0 and views.domain == (SIZE[0] + top + bottom, SIZE[1] + left + right)
    g = torch.Generator().manual_seed(2)
    x = torch.rand(1, 1, *views.domain, generator=g, dtype=torch.float64)
    op = FieldOperator(views.view(1).field.kernels[None].to(torch.float64), SIZE, dtype=torch.float64)
    torch.testing.assert_close(views.forward(x, 1), op.forward(x))
    frame = x[..., top:top + SIZE[0], left:left + SIZE[1]]
    torch.testing.assert_close(views.crop(x), frame)
    inside = plain.warp(torch.ones_like(frame), 3).eq(1)
    # the warps' points are float32 pixels: shifted by the margins they round apart by up to 1e-5 px here
    torch.testing.assert_close(views.warp(x, 3) * inside, plain.warp(frame, 3) * inside, rtol=0, atol=2e-5)
    assert float(views.visible(3).mean()) > float(plain.visible(3).mean())  # more of frame 3 is predicted


def test_a_frame_of_a_few_rows_builds_its_views(burst):
    """A coarse level of a small frame (6 rows): every row's time lies inside the motion's span,
    and the adjoint stays exact."""
    log, cam, _, _ = burst
    views = BurstViews(log, cam.resized((6, 8)), TIMES, EXPOSURE, reference=1, grid=(1, 1))
    assert views.view(3).orientations.shape == (6, 3, 3)
    g = torch.Generator().manual_seed(1)
    x, y = torch.rand(2, 1, 1, 6, 8, generator=g, dtype=torch.float64)
    lhs, rhs = float((views.forward(x, 3) * y).sum()), float((x * views.adjoint(y, 3)).sum())
    assert abs(lhs - rhs) <= 1e-10 * abs(lhs)


def test_it_ranks_truth_above_a_restoration_above_short_psfs_above_the_blurred_frame(burst):
    log, cam, frames, truth = burst
    scorer = ConsistencyScorer(frames, log, cam, TIMES, EXPOSURE, reference=1)
    exposure = (TIMES[1], TIMES[1] + EXPOSURE)
    true_psfs = td.psf_field(log, cam, exposure, grid=(3, 4))
    short_psfs = td.psf_field(log, replace(cam, gyro_scale=0.8), exposure, grid=(3, 4))
    scores = {name: scorer.score(x.clamp(0, 1)) for name, x in (
        ("truth", truth), ("restored", td.deblur(frames[1], true_psfs, "hyper_laplacian")),
        ("short", td.deblur(frames[1], short_psfs, "hyper_laplacian")), ("blurred", frames[1]))}
    psnr = [scores[n].psnr_db for n in ("truth", "restored", "short", "blurred")]
    assert psnr == sorted(psnr, reverse=True), psnr
    corr = [scores[n].gradient_correlation for n in ("truth", "restored", "short", "blurred")]
    assert corr[0] > corr[-1] and corr[1] > corr[3]
    assert [r["index"] for r in scores["truth"].frames] == [0, 2, 3]
    assert all(0.3 < r["used"] <= 1 for r in scores["truth"].frames)
    assert "frame 1's restoration" in scores["truth"].summary() and "| 2 |" in scores["truth"].table()


def test_every_candidate_is_scored_on_the_same_pixels(burst):
    log, cam, frames, truth = burst
    scorer = ConsistencyScorer(frames, log, cam, TIMES, EXPOSURE, reference=1)
    a, b = scorer.score(truth), scorer.score(frames[1])
    for j in (0, 2, 3):
        assert torch.equal(a.images[j][2], b.images[j][2])
    assert [r["used"] for r in a.frames] == [r["used"] for r in b.frames]


def test_the_figure(burst, tmp_path):
    log, cam, frames, truth = burst
    score = td.consistency(truth, frames, log, cam, TIMES, EXPOSURE, reference=1)
    assert score.plot(tmp_path / "c.png", frame=2).stat().st_size > 5000


def test_the_command_line_scores_a_restored_file(burst, tmp_path, capsys):
    from torchdeblur.cli import main
    from torchdeblur.io import write_image

    log, cam, frames, truth = burst
    paths = [str(write_image(tmp_path / f"f{k}.png", f)) for k, f in enumerate(frames)]
    np.savetxt(tmp_path / "times.txt", TIMES)
    common = [*paths, "--imu", str(log.to_csv(tmp_path / "log.csv")), "--camera", str(cam.to_profile(tmp_path / "c.yaml")),
              "--reference", "1", "--frame-times", str(tmp_path / "times.txt"), "--exposure-time", str(EXPOSURE)]
    scores = {}
    for name, image in (("truth", truth), ("blurred", frames[1])):
        restored = write_image(tmp_path / f"{name}.png", image.clamp(0, 1))
        assert main(["consistency", str(restored), *common]) == 0
        printed = capsys.readouterr().out
        assert "frame 1's restoration with 3 other frame(s)" in printed and "| 2 |" in printed
        scores[name] = float(printed.split("frame(s): ")[1].split(" dB")[0])
    assert scores["truth"] > scores["blurred"] + 3, scores
    assert main(["consistency", paths[1], *common[:-6], "--reference", "f9.png", *common[-4:]]) == 2
    assert "--reference 'f9.png' is not one of the frames" in capsys.readouterr().err


def test_frames_outside_the_log_are_left_out_and_named(burst):
    log, cam, frames, truth = burst
    inner = log.slice(TIMES[0] - 0.01, TIMES[2] + EXPOSURE + 0.03)
    with pytest.warns(TorchDeblurWarning, match=r"frame\(s\) 3 are not scored"):
        score = td.consistency(truth, frames, inner, cam, TIMES, EXPOSURE, reference=1)
    assert [r["index"] for r in score.frames] == [0, 2] and 3 in score.left_out


@pytest.mark.parametrize("change, error, match", [
    (dict(reference=4), InputValueError, r"`reference` must be the index of one of the 4 frames, in \[0, 4\), got 4"),
    (dict(reference=1.0), InputValueError, "`reference` must be the index of a frame"),
    (dict(frame_times=TIMES[::-1]), InputValueError, "`frame_times`.*increasing.*time order"),
    (dict(frame_times=TIMES[:3]), ShapeError, r"`frame_times` must have shape \(N,\) = \(4,\)"),
    (dict(restored=torch.zeros(3, 60, 80)), ShapeError, r"`restored` must be one image of the frames' \(C, H, W\)"),
    (dict(frames_cut=True), ShapeError, r"`frames` .* one size"),
])
def test_bad_input_names_the_argument(burst, tmp_path, change, error, match):
    log, cam, frames, truth = burst
    args = dict(restored=truth, frames=frames, frame_times=TIMES, reference=1)
    if change.pop("frames_cut", False):
        paths = [td.io.write_image(tmp_path / f"f{k}.png", f) for k, f in enumerate(frames)]
        paths[2] = td.io.write_image(tmp_path / "small.png", frames[2][:, :60, :80])
        args["frames"] = [str(p) for p in paths]
    args.update(change)
    with pytest.raises(error, match=match):
        td.consistency(args["restored"], args["frames"], log, cam, args["frame_times"], EXPOSURE, args["reference"])
