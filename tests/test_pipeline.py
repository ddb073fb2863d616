import numpy as np
import pytest
import torch

import torchdeblur as td
from torchdeblur.errors import ConfigError, InputValueError, ShapeError
from torchdeblur.pipeline import PipelineConfig

METHODS = ["wiener", "richardson_lucy", "unsupervised_wiener", "hyper_laplacian"]


def test_public_names_of_the_contract():
    for name in ("ImuLog", "read_imu", "Camera", "psf_field", "PSFField", "homographies", "spatially_variant_blur",
                 "projective_blur", "deblur", "SpatiallyVariantBlur", "Deblur"):
        assert hasattr(td, name), name


@pytest.mark.parametrize("method", METHODS)
def test_every_method_returns_a_delta_blurred_input(method):
    x = torch.rand(2, 3, 37, 53, generator=torch.Generator().manual_seed(0))
    delta = torch.zeros(2, 2, 3, 3)
    delta[..., 1, 1] = 1.0
    field = td.PSFField.from_kernels(delta, (37, 53))
    torch.testing.assert_close(td.deblur(x, field, method), x, rtol=0, atol=1e-5)


def test_deblur_module_passes_every_argument_through(monkeypatch):
    seen = {}

    def fake(blurred, field, method, *, spatial, **options):
        seen.update(method=method, spatial=spatial, options=options, kernels=field.kernels)
        return blurred

    import torchdeblur.deconv as deconv

    monkeypatch.setattr(deconv, "deblur_field", fake)
    field = td.PSFField.from_kernels(torch.ones(1, 1, 3, 3) / 9, (16, 16))
    module = td.Deblur(field, method="richardson_lucy", options={"num_iter": 7}, spatial="seed")
    module(torch.rand(1, 1, 16, 16))
    assert seen["method"] == "richardson_lucy" and seen["spatial"] == "seed" and seen["options"] == {"num_iter": 7}
    torch.testing.assert_close(seen["kernels"], field.kernels)
    assert "kernels" in dict(module.named_buffers())
    with pytest.raises(InputValueError, match="field"):
        td.Deblur()(torch.rand(1, 1, 16, 16))


def test_restore_runs_the_plan_and_skips_a_still_camera():
    t = np.linspace(0, 1, 101)
    cam = td.Camera(focal_length_mm=5.1, pixel_size_mm=0.0017 * 40, image_size=(45, 60))
    still = td.ImuLog(time=t, gyro=np.zeros((101, 3)))
    x = torch.rand(1, 1, 45, 60, generator=torch.Generator().manual_seed(1))
    result = td.restore(x, still, cam, (0.2, 0.3))
    assert result.image is x and result.field is None and not result.plan.deconvolve
    moving = td.ImuLog(time=t, gyro=np.tile([0.0, 0.3, 0.1], (101, 1)))
    result = td.restore(x, moving, cam, (0.2, 0.3), config="fast")
    assert result.image.shape == x.shape and bool(torch.isfinite(result.image).all())
    assert result.field.grid == result.plan.grid and set(result.seconds) == {"plan", "psf", "deconvolution"}
    with pytest.raises(ShapeError, match="image_size"):
        td.restore(torch.rand(1, 1, 40, 60), moving, cam, (0.2, 0.3))


def test_seed_pipeline_runs_and_always_deconvolves():
    """Its ``blur_threshold: 0`` means: deconvolve whatever the blur (the thesis never skips)."""
    t = np.linspace(0, 1, 101)
    cam = td.Camera(focal_length_mm=5.1, pixel_size_mm=0.0017 * 40, image_size=(45, 60))
    x = torch.rand(1, 1, 45, 60, generator=torch.Generator().manual_seed(1))
    still = td.ImuLog(time=t, gyro=np.zeros((101, 3)))
    result = td.restore(x, still, cam, (0.2, 0.3), config="seed")
    assert result.plan.deconvolve and result.plan.grid == (3, 4)
    assert result.image.shape == x.shape and bool(torch.isfinite(result.image).all())


@pytest.mark.parametrize("name", ["default", "fast", "quality", "seed"])
def test_pipeline_configs_load(name):
    cfg = PipelineConfig.load(name)
    assert cfg.name == name and cfg.method in td.deconv.METHODS


def test_unknown_config_lists_the_known_ones():
    with pytest.raises(ConfigError, match="default"):
        PipelineConfig.load("no-such-pipeline")


def test_the_command_and_python_plan_the_same_photo_alike(tmp_path):
    """Issue 32: the ``torchdeblur`` command keeps its freed memory (faster transforms), and the plan's
    speeds were measured and kept per allocator mode, so the same 1080p photo got 6 x 8 from the command
    and 3 x 4 from ``td.restore``. Now both plan with the speeds of a process that returns its memory:
    the command (run first, on an empty cache) measures them in a child process, Python reads them."""
    import json
    import os
    import subprocess
    import sys

    from torchdeblur.data import hand_shake
    from torchdeblur.io import write_image

    g = torch.Generator().manual_seed(0)
    photo = write_image(tmp_path / "photo.png", torch.rand(3, 60, 80, generator=g))
    log = hand_shake(duration=1.0, seed=1, rms=(2.0, 2.0, 0.5)).to_csv(tmp_path / "log.csv")  # about 10 px of blur
    env = dict(os.environ, TORCHDEBLUR_CACHE_DIR=str(tmp_path / "cache"), OMP_NUM_THREADS="1")
    args = [str(photo), "--imu", str(log), "--exposure", "0.4", "0.5", "--camera", "generic"]
    command = ("import sys; from torchdeblur.cli import main; "
               "sys.exit(main(['deblur', *sys.argv[1:], '-o', sys.argv[1] + '.out.png'], reuse_memory=True))")
    out = subprocess.run([sys.executable, "-c", command, *args], capture_output=True, text=True, env=env, check=True).stdout
    lines = {line.split()[0]: line.split()[1] for line in out.splitlines() if line.startswith("  ") and len(line.split()) > 1}
    python = "\n".join([
        "import json, sys",
        "import torchdeblur as td",
        "from torchdeblur.allocator import freed_memory_kept",
        "from torchdeblur.calibration.exif import camera_for_photo",
        "image, info = td.io.read_image(sys.argv[1])",
        "setup = camera_for_photo('generic', tuple(image.shape[-2:]), info)",
        "plan = td.restore(image, td.read_imu(sys.argv[2]), setup.camera, (0.4, 0.5), info=info).plan",
        "print(json.dumps([freed_memory_kept(), plan.to_dict()]))",
    ])
    kept, plan = json.loads(subprocess.run([sys.executable, "-c", python, str(photo), str(log)], capture_output=True,
                                           text=True, env=env, check=True).stdout.splitlines()[-1])
    assert not kept
    assert lines["grid"] == "x".join(map(str, plan["grid"]))
    assert lines["budget"] == f"{plan['estimated_seconds']:.3g}"  # the same speeds: estimated alike to the digit
    (key,) = json.loads((tmp_path / "cache" / "speeds.json").read_text())  # one measurement, shared
    assert "freed memory" not in key


def test_the_default_photo_method_runs_with_its_multiscale_options():
    from torchdeblur.io import PhotoInfo

    cfg = PipelineConfig.load("default")
    assert cfg.photo_method == "richardson_lucy" and cfg.photo_method_options == {"levels": "auto", "num_iter": "auto"}
    t = np.linspace(0, 1, 101)
    cam = td.Camera(focal_length_mm=5.1, pixel_size_mm=0.0017 * 40, image_size=(45, 60))
    moving = td.ImuLog(time=t, gyro=np.tile([0.0, 0.3, 0.1], (101, 1)))
    x = torch.rand(1, 1, 45, 60, generator=torch.Generator().manual_seed(1))
    photo = td.restore(x, moving, cam, (0.2, 0.3), info=PhotoInfo(), linear=False)
    assert photo.plan.method_options["levels"] == "auto" and photo.plan.method_options["num_iter"] == "auto"
    assert "Richardson-Lucy, 30 iterations" in next(d for d in photo.plan.decisions if d.name == "budget").reason
    # a tensor gets the method, with the method's options only
    tensor = td.restore(x, moving, cam, (0.2, 0.3))
    assert "levels" not in tensor.plan.method_options
