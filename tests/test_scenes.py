"""The scripts' shared scene builders (``scripts/_scenes.py``) keep the conventions they promise."""

from __future__ import annotations

import numpy as np
import pytest
import torch

import _scenes as S
import torchdeblur as td

pytestmark = pytest.mark.usefixtures("one_thread")


def test_rotation_homographies_agree_with_the_library():
    log = S.constant_rate_log([0.1, -0.3, 0.2], duration=0.1, rate_hz=1000.0)
    cam = S.camera()
    ours = S.rotation_homographies(log, S.FOCAL_PX, S.SIZE)
    ref = td.homographies(log, cam, log.time)
    assert ours.shape == (len(log), 3, 3)
    torch.testing.assert_close(ours, ref, rtol=0, atol=1e-9)


def test_field_from_homographies_is_the_true_field():
    log = S.constant_rate_log([0.0, 0.5, 0.0], duration=0.01, rate_hz=2000.0)
    field = S.field_from_homographies(S.rotation_homographies(log, S.FOCAL_PX, S.SIZE), S.SIZE, (2, 3))
    assert field.grid == (2, 3) and field.image_size == S.SIZE
    torch.testing.assert_close(field.kernels.sum((-2, -1)), torch.ones(2, 3, dtype=torch.float64))
    # a pan to +x moves the scene to -u: the mass lies left of the centre (DESIGN section 3)
    k = field.kernel_size
    assert float(field.kernels[0, 0, :, : k // 2].sum()) > 0.9


def test_kernels_sum_to_one_and_are_asymmetric():
    for ker in (S.asym_kernel(9), S.random_kernels((2, 3), 7, seed=1), S.motion_psf(15, seed=2)):
        torch.testing.assert_close(ker.sum((-2, -1)), torch.ones(ker.shape[:-2], dtype=ker.dtype))
        assert ker.shape[-1] % 2 == 1 and not torch.equal(ker, torch.flip(ker, (-1,)))
    assert S.delta_kernel(5)[2, 2] == 1 and S.delta_kernel(5).sum() == 1


def test_images_have_the_promised_layout():
    x = S.tiled_photo(41, 100, torch.float32, channels=2, batch=3)
    assert x.shape == (3, 2, 41, 100) and x.dtype == torch.float32
    assert not torch.equal(x[0, 0], x[0, 1]) and 0 <= float(x.min()) and float(x.max()) <= 1
    rgb, grey = S.photo((37, 53)), S.photo((37, 53), grey=True)
    assert rgb.shape == (1, 3, 37, 53) and grey.shape == (1, 1, 37, 53)
    assert 0 <= float(rgb.min()) and float(rgb.max()) <= 1 and float(grey.std()) > 0.05


def test_median_time_is_a_median():
    calls = []
    assert S.median_time(lambda: calls.append(1), 3) >= 0 and len(calls) == 4  # one warm-up
    assert np.isfinite(S.median_time(lambda: None, 1, warmup=False))


def test_error_vs_runtime_pareto_and_psf_errors():
    import torch

    from error_vs_runtime import Row, pareto, psf_errors
    from torchdeblur.field import PSFField

    rows = [Row("s", "c", "f", name, False, sec, psnr=p) for name, sec, p in
            (("slow good", 3.0, 30.0), ("fast bad", 0.1, 20.0), ("dominated", 4.0, 25.0), ("mid", 1.0, 28.0), ("free", 0.0, 10.0))]
    assert [r.label for r in pareto(rows, "psnr", True)] == ["fast bad", "mid", "slow good"]
    assert [r.label for r in pareto(rows, "psnr", False)] == ["fast bad"]
    a = torch.zeros(1, 2, 3, 3, dtype=torch.float64)
    a[..., 1, 1] = 1.0
    b = torch.zeros(1, 2, 5, 5, dtype=torch.float64)
    b[0, 0, 2, 2] = 1.0
    b[0, 1, 2, 4] = 1.0  # two pixels right of the centre
    l1, centroid = psf_errors(PSFField.from_kernels(a, (9, 9)), PSFField.from_kernels(b, (9, 9)))
    assert l1 == 1.0 and centroid == 2.0  # (0 + 2) / 2 cells; the shifted cell's centroid is 2 px off


def test_error_vs_runtime_large_parts_rows(tmp_path):
    """Parts (f) and (g) at a tiny size: their rows, and the seed pipeline run or estimated by the limit."""
    import error_vs_runtime as E

    log, exposure = E.scene_log("short"), E.SCENES["short"]["exposure"]
    rows, seed = E.anchors_1mp("short", log, exposure, (48, 64), 1, True, tmp_path)
    assert [r.label for r in rows][1:] == ["skimage wiener balance 1e-2", "td.restore default", "td.restore fast"]
    assert seed is None and all(r.part == "f" and r.psnr is not None for r in rows)
    assert rows[2].default and rows[1].peak_mib is not None and list(tmp_path.glob("error_vs_runtime_short_48x64_*.pt"))
    g = E.timed_12mp("short", log, exposure, (96, 128), 2.0, (48, 64), 1.0, True)
    assert g[-1].label.endswith("estimated") and g[-1].seconds == 8.0 and g[-1].psnr is None and g[-1].runs == 0
    g = E.timed_12mp("short", log, exposure, (96, 128), 2.0, (48, 64), 10.0, True)
    assert g[-1].label == "td.restore seed (the thesis as printed)" and g[-1].runs == 1 and g[-1].psnr is not None


def test_wiener_tilings_quick_run_scores_every_tiling_against_the_default(tmp_path):
    """``scripts/wiener_tilings.py --quick``: a row per scene and size, and the default's own difference zero."""
    import wiener_tilings as W

    out = tmp_path / "tilings.md"
    assert W.main(["--quick", "--out", str(out)]) == 0
    text = out.read_text()
    rows = [line for line in text.splitlines() if line.startswith(("| short |", "| long |"))]
    assert len(rows) == 2 * len(W.QUICK_SCALES) + 2  # the sweep's rows and the two means
    assert all(line.count(" dB, ") == len(W.TILINGS) for line in rows[:-2])
    assert all(line.split(" | ")[1].startswith("+0.00 (+0.00 to +0.00)") for line in rows[-2:])
    assert "## 12 MP" not in text


def test_burst_bound_oracle_is_the_wiener_error_of_the_frames_together():
    """``scripts/burst_bound.py``: with a flat spectrum ``s`` and ``n`` unblurred frames the oracle's error is
    ``1 / (1 / s + n / sigma^2)`` at every frequency; an extra frame never raises it; a still camera's PSF passes
    every frequency."""
    import burst_bound as B
    from torchdeblur.imu import ImuLog

    s, sigma2 = 0.01, 1e-4
    power = torch.full((8, 12), s, dtype=torch.float64)
    ones = torch.ones_like(power)
    for n in (1, 3):
        assert B.oracle_mse(power, [ones] * n, sigma2) == pytest.approx(1 / (1 / s + n / sigma2), rel=1e-12)
    half = torch.full_like(power, 0.25)
    assert B.oracle_mse(power, [ones, half], sigma2) < B.oracle_mse(power, [ones], sigma2)
    t = np.arange(11) * 0.01
    still = ImuLog(time=t, gyro=np.zeros((11, 3)))
    cam = td.Camera(focal_length_px=1500.0, image_size=(108, 192), readout_time=0.025)
    assert torch.allclose(B.transfer_power(still, cam, 0.02), torch.ones(B.CROP, dtype=torch.float64), atol=1e-12)


def test_burst_bound_reads_the_studys_best_solver_and_leaves_out_its_robustness_rows(tmp_path):
    """``burst_bound.measured_gains``: a burst's solver variants (``"<burst>: burst ..."``) give their best gain;
    rows of other data (a wrong stamp, a moving object) and the header do not count."""
    import burst_bound as B

    study = tmp_path / "burst_study.md"
    head = "| burst | frames | blur | input | single | burst | gain dB | time | a | b | c |"
    rows = ["| steady pan, seed 0 | 3 | 1 | 1 | x | y | **-0.03** | 1x | a | b | c |",
            "| steady pan, seed 0: burst extrapolated (`accelerate=True`) | 3 | 1 | 1 | x | y | **+0.20** | 1x | a | b | c |",
            "| hand shake, seed 0 | 5 | 1 | 1 | x | y | **+3.51** | 1x | a | b | c |",
            "| hand shake, seed 0: frame 4's stamp 10 ms off | 5 | 1 | 1 | x | y | **+4.67** | 1x | a | b | c |"]
    study.write_text("\n".join([head, "|---|---:|", *rows]))
    assert B.measured_gains(study) == {("steady pan, seed 0", 3): 0.20, ("hand shake, seed 0", 5): 3.51}
    assert B.measured_gains(tmp_path / "missing.md") == {}


def test_burst_study_scores_each_target_within_the_time_limit():
    """``burst_study``: the burst's best count within 4x the single frame's time (not its best overall); a target
    missed or met per seed at the best solver variant; a robustness row on its own."""
    import burst_study as B

    s = {"best": 300, "runs": {300: (19.84, 0.5, 10.0, None)}}
    m = {"best": 120, "runs": {10: (20.5, 0.5, 30.0, None), 20: (21.0, 0.5, 39.0, None), 120: (22.0, 0.5, 41.0, None)}}
    assert B.within_time(s, m) == 20
    assert B.within_time(s, {"best": 10, "runs": {10: (20.0, 0.5, 41.0, None)}}) is None
    results = [{"name": "steady pan, seed 0", "frames": 3, "gain": -0.03, "fast": -0.2},
               {"name": "steady pan, seed 0: burst extrapolated", "frames": 3, "gain": 1.2, "fast": 1.1},
               {"name": "hand shake, seed 0", "frames": 3, "gain": 2.5, "fast": 1.9},
               {"name": "hand shake, seed 0: a moving object in frame 4", "frames": 5, "gain": 0.0, "fast": None}]
    lines = [line for line in B.target_lines(results) if line.startswith("- ")]
    assert lines == ["- hand shake, seed 0, 3 frames: +1.90 dB against >= +2: **missed**",
                     "- steady pan, seed 0, 3 frames: +1.10 dB against >= +1: met",
                     "- hand shake, seed 0: a moving object in frame 4 (5 frames): no count within 4x against >= -0.3: "
                     "**missed**"]
