"""Regularisation from the noise and PSF uncertainty, and the safeguard of restore (issue 13)."""

import numpy as np
import pytest
import torch

import torchdeblur as td
import torchdeblur.deconv.richardson_lucy as deconv_richardson_lucy
import torchdeblur.deconv.spatial as deconv_spatial
import torchdeblur.pipeline.restoration as pipeline
from torchdeblur.deconv.weights import noise_level
from torchdeblur.errors import TorchDeblurWarning
from torchdeblur.io import PhotoInfo
from torchdeblur.regularisation import PSF_ERROR_GAIN, REGULARISERS, effective_noise, noise_amplification

pytestmark = pytest.mark.usefixtures("one_thread")


def test_noise_level_survives_the_loss_of_the_finest_band():
    g = torch.Generator().manual_seed(0)
    noise = 0.03 * torch.randn(1, 1, 128, 160, generator=g, dtype=torch.float64)
    assert float(noise_level(0.5 + noise)) == pytest.approx(0.03, rel=0.1)
    # noise low-passed as JPEG does: the finest band reads far less, the next band keeps it
    smooth = torch.nn.functional.avg_pool2d(noise, 2, stride=1, padding=1, count_include_pad=False)[..., :128, :160]
    fine = float(td.deconv.weights.estimate_noise(smooth)[0, 0])
    assert float(noise_level(smooth)) > 1.5 * fine


def test_effective_noise_adds_the_psf_uncertainty():
    g = torch.Generator().manual_seed(1)
    y = 0.9 * torch.rand(1, 1, 48, 64, generator=g, dtype=torch.float64)  # nothing clipped
    delta = torch.zeros(1, 1, 5, 5, dtype=torch.float64)
    delta[..., 2, 2] = 1.0
    eff, noise, psf = effective_noise(y, td.PSFField.from_kernels(delta, (48, 64)))
    torch.testing.assert_close(eff, noise)  # no blur: a wrong length changes nothing
    assert float(psf) == 0.0
    line = torch.zeros(1, 1, 9, 9, dtype=torch.float64)
    line[..., 4, :] = 1 / 9
    field = td.PSFField.from_kernels(line, (48, 64))
    eff, noise, psf = effective_noise(y, field, uncertainty=0.2)
    ay = td.spatially_variant_blur(y, field, border_type="replicate")
    assert float(psf) == pytest.approx(PSF_ERROR_GAIN * 0.2 * float((ay - y).pow(2).mean().sqrt()))
    assert float(eff) == pytest.approx(float((noise**2 + psf**2).sqrt()))
    torch.testing.assert_close(effective_noise(y, field, uncertainty=0.0)[0], noise)


def test_noise_amplification():
    g = torch.Generator().manual_seed(2)
    y = 0.5 + 0.01 * torch.randn(1, 3, 64, 64, generator=g, dtype=torch.float64)
    assert float(noise_amplification(y, y)) == pytest.approx(1.0)
    assert float(noise_amplification(0.5 + 5 * (y - 0.5), y)) == pytest.approx(5.0, rel=1e-6)


def test_regularisers_grow_with_the_noise():
    for method, rule in REGULARISERS.items():
        low, high = rule(1 / 255), rule(8 / 255)
        (key,) = low
        if method == "hyper_laplacian":
            assert high[key] > low[key]
        else:
            assert high[key] > low[key] > 0


def _moving_scene():
    t = np.linspace(0, 1, 101)
    cam = td.Camera(focal_length_mm=5.1, pixel_size_mm=0.0017 * 40, image_size=(45, 60))
    log = td.ImuLog(time=t, gyro=np.tile([0.0, 0.3, 0.1], (101, 1)))
    x = torch.rand(1, 1, 45, 60, generator=torch.Generator().manual_seed(1))
    return x, log, cam


def test_restore_sets_the_weight_from_the_noise_and_says_so():
    x, log, cam = _moving_scene()
    photo = td.restore(x, log, cam, (0.2, 0.3), config="fast", info=PhotoInfo(), linear=False)
    names = [d.name for d in photo.plan.decisions]
    assert "noise" in names and names[-1] == "safeguard" and photo.plan.decisions[-1].choice == "passed"
    assert "a photo" in next(d for d in photo.plan.decisions if d.name == "noise").reason
    # a tensor without PhotoInfo keeps the method's default weight: the result of deblur()
    tensor = td.restore(x, log, cam, (0.2, 0.3), config="fast")
    assert next(d for d in tensor.plan.decisions if d.name == "noise").choice == "method default"
    # ... and its bright pixels are data (x is uniform noise: 2.5% of it at or above the clipping level)
    assert next(d for d in tensor.plan.decisions if d.name == "saturation").choice == "off"
    assert next(d for d in photo.plan.decisions if d.name == "saturation").choice == "auto"
    options = {**tensor.plan.method_options, "saturation": "off"}
    torch.testing.assert_close(tensor.image, td.deblur(x, tensor.field, "wiener", options=options))
    assert not torch.allclose(photo.image, tensor.image)


def test_safeguard_strengthens_the_prior_then_returns_the_input(monkeypatch):
    x, log, cam = _moving_scene()
    monkeypatch.setattr(pipeline, "AMPLIFICATION_LIMIT", 0.0)  # nothing passes
    with pytest.warns(TorchDeblurWarning, match="input is returned"):
        result = td.restore(x, log, cam, (0.2, 0.3), config="fast")
    assert result.image is x
    choices = [d.choice for d in result.plan.decisions if d.name == "safeguard"]
    assert choices == ["stronger prior"] * pipeline.SAFEGUARD_STEPS + ["input returned"]
    # explicit options are the caller's: no rule, no safeguard
    cfg = pipeline.PipelineConfig(name="explicit", method="wiener", method_options={"weight": 1e-2})
    result = td.restore(x, log, cam, (0.2, 0.3), config=cfg)
    assert "safeguard" not in [d.name for d in result.plan.decisions]


def test_the_measured_rules():
    from torchdeblur.regularisation import RL_TV_LIMIT, RL_TV_SCALE, WIENER_LIMITS, WIENER_PSF_BALANCE, WIENER_SCALE

    wiener, rl = REGULARISERS["wiener"], REGULARISERS["richardson_lucy"]
    assert wiener(7 / 255)["weight"] == pytest.approx(WIENER_SCALE * 49) == pytest.approx(0.147)
    # the PSF-length uncertainty sets a least balance, 0.5 at u = 0.2, as u^2
    assert wiener(7 / 255, 0.2)["weight"] == WIENER_PSF_BALANCE == 0.5
    assert wiener(7 / 255, 0.1)["weight"] == pytest.approx(0.147)  # 0.125 from the uncertainty: the noise wins
    assert wiener(16 / 255, 0.2)["weight"] == pytest.approx(WIENER_SCALE * 256)  # 0.768: the noise wins
    assert wiener(0.0)["weight"] == WIENER_LIMITS[0] and wiener(1.0, 0.2)["weight"] == WIENER_LIMITS[1] == 1.0
    assert rl(8 / 255)["weight"] == pytest.approx(RL_TV_SCALE * 8) == pytest.approx(0.008)
    assert rl(1.0)["weight"] == RL_TV_LIMIT < 0.25  # Richardson-Lucy refuses 0.25


def test_a_photo_gets_the_photo_method_a_tensor_the_method():
    x, log, cam = _moving_scene()
    assert pipeline.PipelineConfig.load("default").photo_method == "richardson_lucy"
    cfg = pipeline.PipelineConfig(name="p", method="wiener", photo_method="richardson_lucy", time_budget=None)
    photo = td.restore(x, log, cam, (0.2, 0.3), config=cfg, info=PhotoInfo(), linear=False)
    assert next(d for d in photo.plan.decisions if d.name == "method").choice == "richardson_lucy"
    noise = next(d for d in photo.plan.decisions if d.name == "noise")
    assert "richardson_lucy with {'weight'" in noise.reason
    weight = REGULARISERS["richardson_lucy"](float(effective_noise(x, photo.field, saturation="auto")[0]))["weight"]
    expected = td.deblur(x, photo.field, "richardson_lucy", options={"weight": weight, "saturation": "auto"})
    torch.testing.assert_close(photo.image, expected)
    tensor = td.restore(x, log, cam, (0.2, 0.3), config=cfg)
    assert "method" not in [d.name for d in tensor.plan.decisions]
    torch.testing.assert_close(tensor.image, td.deblur(x, tensor.field, "wiener",
                                                       options={**tensor.plan.method_options, "saturation": "off"}))


def test_a_photo_over_the_time_budget_falls_back_to_the_method():
    x, log, cam = _moving_scene()

    def estimate(method):
        return td.make_plan(log, cam, (0.2, 0.3), method=method, channels=1).cost.seconds

    rl, wiener = estimate("richardson_lucy"), estimate("wiener")
    assert wiener < rl
    budget = (rl * wiener) ** 0.5  # Richardson-Lucy over it, Wiener within it
    cfg = pipeline.PipelineConfig(name="p", method="wiener", photo_method="richardson_lucy", time_budget=budget)
    photo = td.restore(x, log, cam, (0.2, 0.3), config=cfg, info=PhotoInfo(), linear=False)
    decision = next(d for d in photo.plan.decisions if d.name == "method")
    assert decision.choice == "wiener" and "fits no grid within the time budget" in decision.reason
    assert decision.reason.endswith("(within the budget)")
    # both over the budget: the one estimated faster
    tight = td.restore(x, log, cam, (0.2, 0.3), config=pipeline.PipelineConfig(
        name="p", method="wiener", photo_method="richardson_lucy", time_budget=wiener / 2), info=PhotoInfo(), linear=False)
    decision = next(d for d in tight.plan.decisions if d.name == "method")
    assert decision.choice == "wiener" and not decision.reason.endswith("(within the budget)")
    # within the budget the photo method stays
    roomy = td.restore(x, log, cam, (0.2, 0.3), config=pipeline.PipelineConfig(
        name="p", method="wiener", photo_method="richardson_lucy", time_budget=rl * 10), info=PhotoInfo(), linear=False)
    assert next(d for d in roomy.plan.decisions if d.name == "method").choice == "richardson_lucy"


def test_a_photo_is_costed_with_the_weights_its_regulariser_sets():
    from torchdeblur.cost import RL_PASSES, RL_TV_PASSES

    x, log, cam = _moving_scene()
    cfg = pipeline.PipelineConfig(name="p", method="wiener", photo_method="richardson_lucy")
    photo = td.restore(x, log, cam, (0.2, 0.3), config=cfg, info=PhotoInfo(), linear=False)
    budget = next(d for d in photo.plan.decisions if d.name == "budget")
    assert f"{RL_PASSES + RL_TV_PASSES} full-size passes" in budget.reason  # the total-variation term, costed
    assert "weight" not in photo.plan.method_options  # and then set from the noise, not from the plan
    assert any(d.name == "noise" and "weight" in d.reason for d in photo.plan.decisions)


def test_restore_measures_the_noise_and_finds_the_clipped_pixels_once(monkeypatch):
    """Work done once: a photo's noise level of the input and its saturation mask, for the weight,
    the deconvolver and every safeguard attempt (each was computed twice, about 1 s at 12 MP)."""
    import torchdeblur.deconv.saturation as saturation
    import torchdeblur.photo.regularisation as regularisation

    x, log, cam = _moving_scene()
    x = x.clone()
    x[..., 10:14, 20:24] = 1.0  # a clipped lamp
    masks, levels = [], []
    made = saturation.saturation_mask

    def counted_mask(y, sat, *args):
        masks.append(isinstance(sat, torch.Tensor))
        return made(y, sat, *args)

    def counted_level(y, *args):
        levels.append(y.data_ptr())
        return noise_level(y, *args)

    for module in (pipeline, regularisation, deconv_spatial, deconv_richardson_lucy):
        if hasattr(module, "saturation_mask"):
            monkeypatch.setattr(module, "saturation_mask", counted_mask)
    for module in (pipeline, regularisation):
        monkeypatch.setattr(module, "noise_level", counted_level)
    result = td.restore(x, log, cam, (0.2, 0.3), config="fast", info=PhotoInfo(), linear=False)
    assert [d.choice for d in result.plan.decisions if d.name == "safeguard"] == ["passed"]
    assert masks.count(False) == 1  # made once from the image; the later calls were handed the mask
    assert len(levels) == 2  # the input's noise once, the restored image's once (was 3)


def test_the_plans_motion_is_the_fields():
    x, log, cam = _moving_scene()
    built = []

    class Counted(td.Motion):
        def __init__(self, *args, **kwargs):
            built.append(args[2])
            super().__init__(*args, **kwargs)

    import torchdeblur.pipeline.plan as plan_module
    import torchdeblur.psf.paths as paths_module

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(plan_module, "Motion", Counted)
        mp.setattr(paths_module, "Motion", Counted)
        result = td.restore(x, log, cam, (0.2, 0.3), config="fast")
    assert len(built) == 1 and result.plan.motion is not None  # the plan's splines, integrated once (was twice)
    cfg = pipeline.PipelineConfig.load("fast")
    again = td.psf_field(log, cam, (0.2, 0.3), result.plan.grid, max_step=cfg.max_step, integrator=cfg.integrator)
    torch.testing.assert_close(result.field.kernels, again.kernels, rtol=0, atol=0)


def test_a_tensors_default_weight_follows_its_noise():
    """Issue 32: ``td.deblur``'s default weight follows the measured noise for every method (the 8-bit
    tuned fixed weights lost up to 4 dB at 2.6 / 255); a number is still the caller's."""
    from torchdeblur.deconv.weights import NOISE_WEIGHTS, noise_weights, tensor_noise
    from torchdeblur.errors import InputValueError

    g = torch.Generator().manual_seed(3)
    sharp = torch.rand(1, 1, 12, 16, generator=g, dtype=torch.float64)
    sharp = 0.2 + 0.6 * torch.nn.functional.interpolate(sharp, size=(48, 64), mode="bilinear", align_corners=False)
    line = torch.zeros(1, 1, 7, 7, dtype=torch.float64)
    line[..., 3, 1:6] = 0.2
    field = td.PSFField.from_kernels(line, (48, 64))
    blurred = td.spatially_variant_blur(sharp, field)
    quiet = blurred + 1 / 255 * torch.randn(blurred.shape, generator=g, dtype=torch.float64)
    loud = (blurred + 8 / 255 * torch.randn(blurred.shape, generator=g, dtype=torch.float64)).clamp(0, 1)
    assert tensor_noise(loud) == pytest.approx(8 / 255, rel=0.15)
    for method in ("wiener", "total_variation", "richardson_lucy"):
        low, high = noise_weights(method, quiet)["weight"], noise_weights(method, loud)["weight"]
        assert high > 2 * low > 0
        rule = NOISE_WEIGHTS[method](tensor_noise(loud))
        options = {"num_iter": 3} if method != "wiener" else {}
        auto = td.deblur(loud, field, method, options=options)
        torch.testing.assert_close(auto, td.deblur(loud, field, method, options={**options, **rule}), rtol=0, atol=0)
        torch.testing.assert_close(auto, td.deblur(loud, field, method, options={**options, "weight": "auto"}), rtol=0, atol=0)
        fixed = td.deblur(loud, field, method, options={**options, "weight": 1e-3})
        assert not torch.allclose(fixed, auto)
    with pytest.raises(InputValueError, match="weight"):
        td.deblur(loud, field, "wiener", options={"weight": "loud"})
