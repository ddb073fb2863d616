"""The degradation dataset: purity in (seed, i), byte-identical runs, resume after a kill, bad input, Ray."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from torchdeblur.blur import spatially_variant_blur
from torchdeblur.cli import main
from torchdeblur.dataset import (
    DatasetMismatchError,
    DegradationDataset,
    LogWindows,
    NoiseDistribution,
    ShakeDistribution,
    SyntheticShake,
    generate,
)
from torchdeblur.color import linear_to_srgb, srgb_to_linear
from torchdeblur.field import PSFField
from torchdeblur.io import encode_png, read_image, write_image

pytestmark = pytest.mark.usefixtures("one_thread")
REPO = Path(__file__).resolve().parents[1]


@pytest.fixture
def src(tmp_path):
    """Two tiny RGB photos and a grey one (48 x 64, 40 x 30), and a text file that is no image."""
    root = tmp_path / "src"
    g = torch.Generator().manual_seed(0)
    write_image(root / "a.png", torch.rand(3, 48, 64, generator=g))
    write_image(root / "sub" / "b.png", torch.rand(3, 48, 64, generator=g))
    write_image(root / "c.png", torch.rand(40, 30, generator=g))
    (root / "notes.txt").write_text("not an image\n")
    return root


def tree(out: Path) -> dict:
    """Every file under ``out`` (relative name -> bytes)."""
    return {p.relative_to(out).as_posix(): p.read_bytes() for p in sorted(out.rglob("*")) if p.is_file()}


def test_sample_is_a_pure_function_of_seed_and_index(src):
    ds = DegradationDataset(src, per_image=3, seed=5)
    forward = [ds[i] for i in range(6)]
    again = DegradationDataset(src, per_image=3, seed=5)
    for i in reversed(range(6)):  # another object, the other order
        s = again[i]
        assert torch.equal(s["blurred"], forward[i]["blurred"]) and torch.equal(s["sharp"], forward[i]["sharp"])
        assert torch.equal(s["field"].kernels, forward[i]["field"].kernels)
        assert s["meta"] == forward[i]["meta"]
    assert forward[0]["meta"]["motion"] != forward[1]["meta"]["motion"]  # each sample its own motion
    other = DegradationDataset(src, per_image=3, seed=6)[0]
    assert other["meta"]["motion"] != forward[0]["meta"]["motion"]
    assert not torch.equal(other["blurred"], forward[0]["blurred"])
    assert forward[0]["source"] == "a.png" and forward[3]["source"] == "c.png"


def test_a_dataloader_with_two_workers_gives_the_samples_of_the_dataset(src):
    (src / "notes.txt").unlink()  # a DataLoader passes a SourceImageError on; generate() skips the file
    ds = DegradationDataset(src, per_image=2, seed=5, size=(24, 32))
    loader = torch.utils.data.DataLoader(ds, batch_size=None, num_workers=2, shuffle=False)
    for i, sample in enumerate(loader):
        expected = ds[i]
        assert sample["id"] == expected["id"] and torch.equal(sample["blurred"], expected["blurred"])
        assert torch.equal(sample["field"].kernels, expected["field"].kernels)
    assert i == len(ds) - 1


def test_drawn_parameters_lie_in_their_distributions():
    dist = ShakeDistribution()
    source = SyntheticShake(dist)
    rng = np.random.default_rng(0)
    for _ in range(30):
        draw = source.sample(rng)
        p = draw.params
        assert dist.exposure.low <= draw.exposure[1] - draw.exposure[0] <= dist.exposure.high
        assert dist.rms.low <= p["rms_rad_s"] <= dist.rms.high
        assert dist.roll_share.low <= p["roll_share"] <= dist.roll_share.high
        assert np.isclose(np.linalg.norm(p["rms_per_axis_rad_s"]), p["rms_rad_s"])
        assert dist.distance.low <= draw.distance <= dist.distance.high
        assert dist.readout_time.low <= draw.readout_time <= dist.readout_time.high
        assert abs(draw.time_offset) <= dist.time_offset.high and max(map(abs, draw.timing_shift)) <= dist.timing_noise.high
        draw.log.require_span(draw.exposure[0] + min(draw.time_offset, 0), draw.exposure[1] + draw.readout_time + 0.01)


def test_two_runs_with_the_same_seed_and_one_or_two_workers_give_identical_files(src, tmp_path):
    first = generate(DegradationDataset(src, per_image=2, seed=3), tmp_path / "one", workers=1, progress=False)
    generate(DegradationDataset(src, per_image=2, seed=3), tmp_path / "two", workers=2, progress=False)
    a, b = tree(tmp_path / "one"), tree(tmp_path / "two")
    assert a == b
    assert first["samples"] == 6 and first["written"] == 6 and first["complete"]
    lines = [json.loads(line) for line in a["manifest.jsonl"].decode().splitlines()]
    assert [r["id"] for r in lines] == [f"{i:08d}" for i in (0, 1, 2, 3, 6, 7)]  # 4, 5: notes.txt
    assert {r["source"] for r in lines} == {"a.png", "c.png", "sub/b.png"}
    for r in lines:
        assert {r["sharp"], r["blurred"], r["field"], r["meta"]} <= set(a)
    again = generate(DegradationDataset(src, per_image=2, seed=3), tmp_path / "two", workers=2, progress=False)
    assert again["written"] == 0 and tree(tmp_path / "two") == a  # a complete run is not redone
    generate(DegradationDataset(src, per_image=2, seed=4), tmp_path / "other", progress=False)
    assert tree(tmp_path / "other")["00000000_blurred.png"] != a["00000000_blurred.png"]


@pytest.mark.parametrize("linear", [True, False])
def test_the_stored_field_and_sharp_image_reproduce_the_blurred_one(src, tmp_path, linear):
    """spatially_variant forward model, no noise, 16 bits: blurring sharp.png with the .npz gives
    blurred.png, in linear light (linearised, blurred, re-encoded) or on the encoded values."""
    ds = DegradationDataset(src, per_image=1, seed=1, forward="spatially_variant", size=(37, 53), bits=16,
                            noise=NoiseDistribution(model="none"), linear=linear)
    generate(ds, tmp_path / "out", progress=False)
    records = [json.loads(line) for line in (tmp_path / "out" / "manifest.jsonl").read_text().splitlines()]
    assert len(records) == 3
    for r in records:
        with np.load(tmp_path / "out" / r["field"]) as npz:
            kernels, size = npz["kernels"], npz["image_size"]
            assert kernels.dtype == np.float32 and kernels.shape[:2] == (3, 4) and size.dtype == np.int64
            assert npz["observed_kernels"].ndim == 4
        field = PSFField.from_kernels(torch.from_numpy(kernels), image_size=tuple(size))
        sharp, blurred = read_image(tmp_path / "out" / r["sharp"])[0], read_image(tmp_path / "out" / r["blurred"])[0]
        assert tuple(sharp.shape[-2:]) == (37, 53) == tuple(size)
        if linear:
            expected = linear_to_srgb(spatially_variant_blur(srgb_to_linear(sharp), field)).clamp(0, 1)
        else:
            expected = spatially_variant_blur(sharp, field)
        assert float((expected - blurred).abs().max()) <= 0.5 / 65535 + 1e-5
        meta = json.loads((tmp_path / "out" / r["meta"]).read_text())
        assert meta["linear_light"] is linear and json.loads((tmp_path / "out" / "dataset.json").read_text())["settings"]["linear"] is linear
        assert meta["seed"] == 1 and meta["forward"] == "spatially_variant" and meta["noise"] == {"model": "none"}


def test_png_bytes_read_back_exactly():
    x = torch.rand(3, 5, 7, generator=torch.Generator().manual_seed(1))
    for bits in (8, 16):
        levels = 2**bits - 1
        back = read_png_bytes(encode_png(x, bits))
        assert torch.equal(torch.round(back * levels), torch.round(x * levels))
    assert encode_png(x) == encode_png(x.clone())


def read_png_bytes(data: bytes, tmp=Path(os.environ.get("TMPDIR", "/tmp"))) -> torch.Tensor:
    path = tmp / f"td-dataset-{os.getpid()}.png"
    path.write_bytes(data)
    try:
        img, info = read_image(path)
        assert info.bits == data[24]
        return img
    finally:
        path.unlink()


def test_unreadable_files_are_skipped_and_listed(src, tmp_path, capsys):
    rc = main(["dataset", str(src), str(tmp_path / "out"), "--per-image", "2", "--seed", "0"])
    assert rc == 0
    err = capsys.readouterr().err
    assert "skipped notes.txt" in err
    info = json.loads((tmp_path / "out" / "dataset.json").read_text())
    assert info["summary"]["skipped"] == [{"source": "notes.txt", "reason": info["summary"]["skipped"][0]["reason"]}]
    assert "cannot read image notes.txt" in info["summary"]["skipped"][0]["reason"]
    assert info["summary"]["samples"] == 6 and info["summary"]["expected"] == 8 and info["summary"]["complete"]


def test_an_out_holding_another_runs_data_is_refused(src, tmp_path, capsys):
    out = tmp_path / "out"
    generate(DegradationDataset(src, per_image=1, seed=0), out, progress=False)
    before = tree(out)
    with pytest.raises(DatasetMismatchError, match=r"seed: 0 there, 1 here"):
        generate(DegradationDataset(src, per_image=1, seed=1), out, progress=False)
    with pytest.raises(DatasetMismatchError, match=r"size: null there, \[24, 32\] here"):
        generate(DegradationDataset(src, per_image=1, seed=0, size=(24, 32)), out, progress=False)
    assert tree(out) == before
    rc = main(["dataset", str(src), str(out), "--seed", "1"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and err[-1].startswith("torchdeblur: error: output folder") and "--force" in err[-1]
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "thesis.pdf").write_bytes(b"%PDF")
    with pytest.raises(DatasetMismatchError, match="not a dataset"):
        generate(DegradationDataset(src, per_image=1, seed=0), foreign, progress=False)
    generate(DegradationDataset(src, per_image=1, seed=1), out, force=True, progress=False)
    assert json.loads((out / "dataset.json").read_text())["settings"]["seed"] == 1
    fcntl = pytest.importorskip("fcntl")
    with open(out / ".lock") as held:
        fcntl.flock(held, fcntl.LOCK_EX | fcntl.LOCK_NB)
        with pytest.raises(DatasetMismatchError, match="another run is writing"):
            generate(DegradationDataset(src, per_image=1, seed=1), out, progress=False)


def test_a_killed_run_resumes_to_the_bytes_of_an_uninterrupted_one(src, tmp_path):
    args = ["dataset", str(src), None, "--per-image", "10", "--seed", "9", "--size", "24", "32"]
    complete = [f"{i:08d}" for i in range(40) if not 20 <= i < 30]  # 20-29: notes.txt
    reference = tmp_path / "reference"
    assert main([a if a is not None else str(reference) for a in args]) == 0
    out = tmp_path / "killed"
    env = dict(os.environ, PYTHONPATH=str(REPO), OMP_NUM_THREADS="1")
    command = [sys.executable, "-m", "torchdeblur.cli"] + [a if a is not None else str(out) for a in args]
    proc = subprocess.Popen(command, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    manifest = out / "manifest.jsonl"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and proc.poll() is None:
        if manifest.exists() and len(manifest.read_text().splitlines()) >= 3:
            break
        time.sleep(0.005)
    assert proc.poll() is None, "the run finished before it could be killed"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    lines = manifest.read_text().splitlines()
    assert 3 <= len(lines) < len(complete)
    assert not json.loads((out / "dataset.json").read_text())["summary"]["complete"]
    resumed = subprocess.run(command, env=env, capture_output=True, text=True, timeout=120)
    assert resumed.returncode == 0, resumed.stderr
    redone = len(complete) - len(lines)  # one more where the kill cut the last line short
    assert f"wrote {redone} samples" in resumed.stdout or f"wrote {redone + 1} samples" in resumed.stdout
    assert tree(out) == tree(reference)
    ids = [json.loads(line)["id"] for line in manifest.read_text().splitlines()]
    assert ids == complete
    assert not [p for p in out.iterdir() if p.name.endswith(".tmp")]


def test_real_log_windows_stay_inside_the_log_and_off_its_gap(shared_data, src):
    path = shared_data / "phone_shake_gyro" / "gyro_train.txt"
    source = LogWindows([path])
    log = source.logs[0]
    gap = log.gaps()[0]
    rng = np.random.default_rng(2)
    for _ in range(50):
        draw = source.sample(rng)
        a, b = draw.exposure
        assert log.time[0] < a < b < log.time[-1]
        assert not (a < gap[1] and b + draw.readout_time > gap[0])
        assert draw.distance is None and draw.params["log"] == "gyro_train.txt"
    settings = source.settings()
    assert settings["logs"][0]["name"] == "gyro_train.txt" and len(settings["logs"][0]["sha256"]) == 64
    assert str(shared_data) not in json.dumps(settings)  # the logs are named, never copied or located
    sample = DegradationDataset(src, per_image=2, seed=0, motion=[path])[1]
    assert sample["meta"]["motion"]["kind"] == "log" and sample["meta"]["field"]["max_displacement_px"] > 0


def test_ray_engine_writes_the_bytes_of_the_local_engine(src, tmp_path):
    ray = pytest.importorskip("ray", reason="Ray is an optional extra: pip install 'torchdeblur[ray]'")
    pytest.importorskip("ray.data", reason="Ray Data is missing: pip install 'ray[data]'")
    generate(DegradationDataset(src, per_image=2, seed=3), tmp_path / "local", workers=1, progress=False)
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        summary = generate(DegradationDataset(src, per_image=2, seed=3), tmp_path / "ray", engine="ray", workers=2,
                           progress=False)
    finally:
        ray.shutdown()
    assert summary["written"] == 6
    assert tree(tmp_path / "ray") == tree(tmp_path / "local")


def test_an_atomic_write_that_fails_leaves_no_temporary_file(tmp_path):
    from torchdeblur.io import _atomic_write

    assert _atomic_write(tmp_path / "a.json", b"{}").read_bytes() == b"{}"
    (tmp_path / "dir").mkdir()
    with pytest.raises(OSError):
        _atomic_write(tmp_path / "dir", b"data")  # the rename onto a folder fails
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.json", "dir"]
