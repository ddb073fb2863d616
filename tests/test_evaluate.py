import csv
import json

import numpy as np
import pytest
import torch
from PIL import Image

import torchdeblur as td
from torchdeblur.cli import main
from torchdeblur.errors import InputTypeError, InputValueError
from torchdeblur.evaluate import COLUMNS, evaluate, load_samples, resolve_method
from torchdeblur.io import read_image, write_image

from _scenes import asym_kernel, tiled_photo

pytestmark = pytest.mark.usefixtures("one_thread")

SIZE = (40, 56)


def write_png16(path, image):
    """``(1, H, W)`` in [0, 1] as a 16-bit grey PNG."""
    Image.fromarray((image[0].numpy() * 65535).round().astype(np.uint16)).save(path)


def write_sample(root, sid, grid, k, *, bits=8, field_size=SIZE, blurred_size=SIZE, skip=()):
    """A sample following the dataset spec: sharp and blurred PNGs, the field's .npz; returns the manifest entry."""
    sharp = tiled_photo(*SIZE, dtype=torch.float32, channels=1)
    kernels = asym_kernel(k, seed=len(sid), lead=grid).float()
    blurred = td.spatially_variant_blur(sharp, td.PSFField.from_kernels(kernels, SIZE))[0]
    if blurred_size != SIZE:
        blurred = blurred[:, : blurred_size[0], : blurred_size[1]]
    names = {"sharp": f"{sid}_sharp.png", "blurred": f"{sid}_blurred.png", "field": f"{sid}_field.npz", "meta": f"{sid}.json"}
    for key, image in (("sharp", sharp[0]), ("blurred", blurred)):
        if key in skip:
            continue
        if bits == 16:
            write_png16(root / names[key], image)
        else:
            write_image(root / names[key], image)
    np.savez(root / names["field"], kernels=kernels.numpy(), image_size=np.array(field_size, dtype=np.int64))
    (root / names["meta"]).write_text("{}")
    return {"id": sid, "source": f"src/{sid}.png", **names}


@pytest.fixture
def dataset(tmp_path):
    root = tmp_path / "ds"
    root.mkdir()
    entries = [
        write_sample(root, "a", (1, 1), 5),
        write_sample(root, "b", (2, 2), 7, bits=16),
        write_sample(root, "c", (2, 2), 3, skip=("blurred",)),
        write_sample(root, "d", (2, 2), 3, field_size=(40, 55)),
        write_sample(root, "e", (1, 1), 3, blurred_size=(40, 50)),
    ]
    (root / "manifest.jsonl").write_text("".join(json.dumps(e) + "\n" for e in entries))
    return root


def rows_by(rows, sid, method):
    (row,) = [r for r in rows if r["id"] == sid and r["method"] == method]
    return row


def test_psnr_and_ssim_are_those_of_td_metrics(dataset):
    methods = ["identity", "wiener:weight=0.01", "richardson_lucy:num_iter=3"]
    rows = evaluate(dataset, methods, progress=False)
    assert len(rows) == 5 * 3 and all(set(r) == set(COLUMNS) for r in rows)
    for sid, k in (("a", 5), ("b", 7)):
        sharp = read_image(dataset / f"{sid}_sharp.png")[0][None]
        blurred = read_image(dataset / f"{sid}_blurred.png")[0][None]
        with np.load(dataset / f"{sid}_field.npz") as z:
            field = td.PSFField.from_kernels(torch.from_numpy(z["kernels"]), tuple(z["image_size"]))
        ident = rows_by(rows, sid, "identity")
        assert ident["status"] == "ok" and ident["crop"] == k
        assert ident["psnr"] == float(td.psnr(blurred, sharp, crop=k)[0])
        assert ident["ssim"] == float(td.ssim(blurred, sharp, crop=k)[0])
        restored = td.deblur(blurred, field, "wiener", options={"weight": 0.01}).clamp(0, 1)
        row = rows_by(rows, sid, "wiener:weight=0.01")
        assert row["psnr"] == float(td.psnr(restored, sharp, crop=k)[0])
        assert row["settings"] == '{"weight": 0.01}'
        assert row["psnr"] > ident["psnr"] + 3  # deconvolution does something on this blur
        assert row["seconds"] > 0 and row["peak_mb"] is not None


def test_16_bit_pngs_are_read_at_16_bits(dataset):
    rows = evaluate(dataset, ["identity"], progress=False)
    row = rows_by(rows, "b", "identity")
    blurred, info = read_image(dataset / "b_blurred.png")
    assert info.bits == 16
    assert len(torch.unique(blurred)) > 256  # not quantised to 8 bits on the way
    assert row["status"] == "ok"


def test_missing_and_mismatched_pairs_are_reported_not_fatal(dataset, tmp_path):
    out = tmp_path / "res" / "results.csv"
    rows = evaluate(dataset, ["identity", "wiener"], output=out, progress=False)
    assert rows_by(rows, "c", "wiener")["status"] == "missing: c_blurred.png"
    assert rows_by(rows, "d", "identity")["status"].startswith("mismatch: field image_size (40, 55)")
    assert rows_by(rows, "e", "wiener")["status"].startswith("mismatch: sharp (1, 40, 56) and blurred (1, 40, 50)")
    for sid in "cde":
        assert rows_by(rows, sid, "wiener")["psnr"] is None
    with out.open() as f:
        table = list(csv.DictReader(f))
    assert tuple(table[0]) == COLUMNS and len(table) == 10
    assert table[4]["status"] == "missing: c_blurred.png" and table[4]["psnr"] == ""
    text = out.with_suffix(".md").read_text()
    assert "| identity | 2 / 5 |" in text and "Rows not scored: 6." in text and "`d` wiener: mismatch" in text
    assert out.with_suffix(".png").stat().st_size > 0


def test_a_corrupt_field_file_is_a_row_not_a_crash(dataset):
    (dataset / "a_field.npz").write_bytes(b"PK\x03\x04 truncated")
    rows = evaluate(dataset, ["identity"], progress=False)
    assert rows_by(rows, "a", "identity")["status"].startswith("error: InputValueError: a_field.npz cannot be read")
    assert rows_by(rows, "b", "identity")["status"] == "ok"


def test_a_failing_method_is_a_row_not_a_crash(dataset):
    rows = evaluate(dataset, ["wiener:weight=-1", "identity"], progress=False)
    assert rows_by(rows, "a", "wiener:weight=-1")["status"] == "error: InputValueError: `weight` must be > 0, got -1.0"
    assert rows_by(rows, "a", "identity")["status"] == "ok"


def test_folder_without_manifest(dataset):
    (dataset / "manifest.jsonl").unlink()
    samples = load_samples(dataset)
    assert [s.id for s in samples] == list("abcde") and samples[0].source == ""
    rows = evaluate(dataset, ["seed", "wiener:spatial=seed"], progress=False)
    assert [r["status"] for r in rows][:4] == ["ok"] * 4
    assert rows[0]["settings"] == '{"border": "circular", "spatial": "seed"}'
    assert rows[0]["psnr"] != rows[2]["psnr"]


def test_methods_are_checked_before_anything_runs(dataset):
    with pytest.raises(InputValueError, match="`method` must be one of"):
        evaluate(dataset, ["identity", "no_such_method"], progress=False)
    with pytest.raises(InputTypeError, match="has no option"):
        evaluate(dataset, ["wiener:iterations=3"], progress=False)
    with pytest.raises(InputValueError, match="spatial"):
        resolve_method("wiener:spatial=tiles")
    assert resolve_method("seed") == ("unsupervised_wiener_skimage", {"border": "circular"}, "seed")


def test_cli_evaluate(dataset, tmp_path, capsys):
    out = tmp_path / "r.csv"
    rc = main(["evaluate", str(dataset), "--methods", "identity", "wiener", "-o", str(out)])
    text = capsys.readouterr().out
    assert rc == 0 and out.is_file() and "| wiener | 2 / 5 |" in text
    rc = main(["evaluate", str(dataset), "--methods", "identity", "-o", str(out)])
    assert rc == 2 and "exists" in capsys.readouterr().err


def test_evaluates_what_the_dataset_command_writes(tmp_path):
    """``torchdeblur dataset`` then ``torchdeblur evaluate``: every sample found and scored, the
    16-bit pairs read at 16 bits (identity's PSNR recomputed from the files)."""
    src = tmp_path / "src"
    g = torch.Generator().manual_seed(0)
    write_image(src / "a.png", torch.rand(3, 48, 64, generator=g))
    write_image(src / "b.png", torch.rand(3, 48, 64, generator=g))
    out = tmp_path / "out"
    assert main(["dataset", str(src), str(out), "--per-image", "2", "--seed", "3", "--bits", "16",
                 "--forward", "spatially_variant"]) == 0
    assert main(["evaluate", str(out), "--methods", "identity", "wiener", "-o", str(tmp_path / "r.csv")]) == 0
    with open(tmp_path / "r.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 8 and {r["status"] for r in rows} == {"ok"}
    first = json.loads((out / "manifest.jsonl").read_text().splitlines()[0])
    sharp, info = read_image(out / first["sharp"])
    blurred, _ = read_image(out / first["blurred"])
    assert info.bits == 16
    row = next(r for r in rows if r["id"] == first["id"] and r["method"] == "identity")
    expected = td.psnr(blurred[None], sharp[None], crop=int(row["crop"]))
    assert float(row["psnr"]) == pytest.approx(float(expected), abs=1e-4)
