"""Batched evaluation: every sample of a dataset through every method, scored against the sharp image.

What ``torchdeblur evaluate DATASET --methods M1 M2 ... -o results.csv`` runs.

Dataset (what ``torchdeblur dataset`` writes, or any folder of pairs with fields):

- ``DATASET/manifest.jsonl``: one JSON object per line, ``{"id", "source", "sharp", "blurred",
  "field", "meta"}``, file names relative to ``DATASET`` (``"<id>_sharp.png"``,
  ``"<id>_blurred.png"``, ``"<id>_field.npz"``, ``"<id>.json"``);
- without a manifest, every ``<id>`` that has any of ``<id>_sharp.png``, ``<id>_blurred.png``,
  ``<id>_field.npz`` in the folder is a sample (``source`` empty);
- ``<id>_field.npz``: ``"kernels"`` ``(gh, gw, k, k)`` float32 (each kernel sums to 1) and
  ``"image_size"`` ``(2,)`` int ``[H, W]``;
- PNGs of 8 or 16 bits, read by :func:`torchdeblur.io.read_image` as ``(C, H, W)`` float32 in
  [0, 1] (divided by 255 or 65535).

A sample whose files are missing, whose sharp and blurred images differ in shape, or whose
field belongs to another image size is not run: each of its rows says why (``status``), and the
summary counts it. A method that raises on a sample gives that row ``status = "error: ..."``;
the evaluation goes on.

Methods are ``name`` or ``name:key=value,...`` (:func:`torchdeblur.bench.parse_method`):

- every deconvolver of :data:`torchdeblur.deconv.METHODS` with its options (``weight``,
  ``num_iter``, ``border`` and its own, e.g. ``richardson_lucy:num_iter=10``);
- the option ``spatial=seed`` runs a method the seed's way (the whole image once per PSF, hard
  stitch, :func:`torchdeblur.deconv.seed_stitch`);
- ``seed``: the thesis' pipeline, ``unsupervised_wiener_skimage:spatial=seed,border=circular``;
- ``identity``: the blurred input as it is (the score to beat).

CSV columns (one row per sample x method, in the order of the samples, then of ``methods``):

=========== ==============================================================================
``id``      the sample's id
``source``  the manifest's ``source`` (empty without a manifest)
``method``  the method as given (e.g. ``wiener:weight=0.01``)
``settings`` the options passed to the deconvolver, JSON (``{}`` for defaults)
``psnr``    dB, :func:`torchdeblur.metrics.psnr` of the restored image clipped to [0, 1]
            against the sharp one, over the interior (``crop`` px left out at every border);
            empty unless ``status`` is ``ok``
``ssim``    :func:`torchdeblur.metrics.ssim` over the same interior (Gaussian window, 11 taps)
``crop``    the pixels left out at every border: ``crop`` if given, else the field's kernel
            size ``k`` (more than any PSF of the field reaches, so no scored pixel holds
            light from beyond the photo)
``seconds`` wall time of the method on this sample (one run, loading not included)
``peak_mb`` peak memory the method added, MiB (:func:`torchdeblur.bench.peak_memory`: resident
            set on CPU, allocated memory on CUDA)
``status``  ``ok``, ``missing: <files>``, ``mismatch: <what differs>`` or ``error: <type>: <message>``
=========== ==============================================================================

Besides the CSV, :func:`evaluate` writes ``<output>.md`` (per method: samples scored, mean and
median PSNR and SSIM, median seconds and peak memory, and every row that is not ``ok``) and
``<output>.png`` (PSNR against seconds on a log axis: one point per sample, and per method its mean
PSNR at its median seconds drawn larger; ``identity`` as a horizontal line).
"""

from __future__ import annotations

import csv
import json
import statistics
import sys
import time
import zipfile
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Dict, List, Optional, Sequence, Tuple, Union

import numpy as np
import torch

from .._check import check_int, choose
from .bench import parse_method, peak_memory
from ..deconv.spatial import METHODS, SINGLE_PSF, _check_options, deblur_field
from ..errors import InputValueError, TorchDeblurError
from ..psf.field import PSFField
from ..photo.io import read_image
from ..viz import save_figure
from .metrics import psnr, ssim

__all__ = ["COLUMNS", "Sample", "evaluate", "load_samples", "resolve_method"]

COLUMNS = ("id", "source", "method", "settings", "psnr", "ssim", "crop", "seconds", "peak_mb", "status")
"""The CSV columns, in order (see the module docstring)."""

ALIASES: Dict[str, str] = {
    "seed": "unsupervised_wiener_skimage:spatial=seed,border=circular",
}
"""Method names that stand for a whole setting: ``seed`` is the thesis' way."""

_SUFFIXES = {"sharp": "_sharp.png", "blurred": "_blurred.png", "field": "_field.npz"}


@dataclass(frozen=True)
class Sample:
    """One sample of a dataset: its id, source and the paths of its files (``meta`` may be ``None``)."""

    id: str
    source: str
    sharp: Path
    blurred: Path
    field: Path
    meta: Optional[Path] = None


def load_samples(dataset_dir: Union[str, Path]) -> List[Sample]:
    """The samples of a dataset folder: from ``manifest.jsonl`` if present, else from file names.

    Args:
        dataset_dir: the folder (see the module docstring for its layout).

    Returns:
        The samples in manifest order (or sorted by id); paths are not checked here.

    Raises:
        FileNotFoundError: ``dataset_dir`` is not a folder.
        InputValueError: a manifest line is not a JSON object with ``id``, ``sharp``, ``blurred``
            and ``field``; no sample found.
    """
    root = Path(dataset_dir)
    if not root.is_dir():
        raise FileNotFoundError(f"no such dataset folder: {root}")
    manifest = root / "manifest.jsonl"
    samples: List[Sample] = []
    if manifest.is_file():
        for number, line in enumerate(manifest.read_text().splitlines(), start=1):
            if not line.strip():
                continue
            try:
                entry = json.loads(line)
            except json.JSONDecodeError as exc:
                raise InputValueError(f"{manifest}:{number} is not JSON: {exc}") from None
            missing = [key for key in ("id", "sharp", "blurred", "field") if not isinstance(entry, dict) or key not in entry]
            if missing:
                raise InputValueError(f"{manifest}:{number} must be a JSON object with keys id, sharp, blurred, field; "
                                      f"missing {missing}")
            samples.append(Sample(id=str(entry["id"]), source=str(entry.get("source", "")),
                                  sharp=root / entry["sharp"], blurred=root / entry["blurred"], field=root / entry["field"],
                                  meta=root / entry["meta"] if entry.get("meta") else None))
    else:
        ids = sorted({p.name[: -len(s)] for s in _SUFFIXES.values() for p in root.glob(f"*{s}")})
        samples = [Sample(id=i, source="", **{k: root / f"{i}{s}" for k, s in _SUFFIXES.items()}) for i in ids]
    if not samples:
        raise InputValueError(f"no samples in {root}: expected manifest.jsonl or files <id>_sharp.png, <id>_blurred.png, "
                              "<id>_field.npz")
    return samples


def _read_field(path: Path) -> PSFField:
    try:
        with np.load(path) as data:
            for key in ("kernels", "image_size"):
                if key not in data:
                    raise InputValueError(f"{path.name} has no {key!r} array (it has {sorted(data.files)})")
            kernels = torch.from_numpy(np.asarray(data["kernels"], dtype=np.float32))
            size = tuple(int(v) for v in np.asarray(data["image_size"]).reshape(-1))
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:  # truncated or not an .npz
        raise InputValueError(f"{path.name} cannot be read as an .npz: {exc}") from None
    if len(size) != 2:
        raise InputValueError(f"{path.name}: `image_size` must be [H, W], got {list(size)}")
    return PSFField.from_kernels(kernels, image_size=size)


def _open(sample: Sample) -> Tuple[Optional[tuple], str]:
    """``((sharp (1, C, H, W), blurred (1, C, H, W), field), "ok")``, or ``(None, status)``."""
    absent = [p.name for p in (sample.sharp, sample.blurred, sample.field) if not p.is_file()]
    if absent:
        return None, "missing: " + ", ".join(absent)
    try:
        sharp, _ = read_image(sample.sharp)
        blurred, _ = read_image(sample.blurred)
        field = _read_field(sample.field)
    except TorchDeblurError as exc:
        return None, f"error: {type(exc).__name__}: {exc}"
    if sharp.shape != blurred.shape:
        return None, f"mismatch: sharp {tuple(sharp.shape)} and blurred {tuple(blurred.shape)} (C, H, W) differ"
    if tuple(field.image_size) != tuple(sharp.shape[-2:]):
        return None, f"mismatch: field image_size {tuple(field.image_size)} but the images are {tuple(sharp.shape[-2:])}"
    return (sharp[None], blurred[None], field), "ok"


def resolve_method(text: str) -> Tuple[str, Dict[str, object], str]:
    """``(name, options, spatial)`` of a method text, checked against the deconvolver's signature.

    Example:
        >>> resolve_method("wiener:weight=0.01,spatial=seed")
        ('wiener', {'weight': 0.01}, 'seed')
        >>> resolve_method("seed")
        ('unsupervised_wiener_skimage', {'border': 'circular'}, 'seed')
    """
    name, options = parse_method(ALIASES.get(text, text))
    if name == "identity":
        if options:
            raise InputValueError(f"method 'identity' takes no options, got {sorted(options)}")
        return name, options, "windows"
    spatial = str(options.pop("spatial", "windows"))
    if spatial not in ("windows", "seed"):
        raise InputValueError(f"option `spatial` of {text!r} must be 'windows' or 'seed', got {spatial!r}")
    _check_options(choose(SINGLE_PSF if spatial == "seed" else METHODS, name, "method"), options, text)
    return name, options, spatial


def _run(name: str, options: dict, spatial: str, blurred: torch.Tensor, field: PSFField) -> torch.Tensor:
    if name == "identity":
        return blurred
    return deblur_field(blurred, field, name, spatial=spatial, **options)


@dataclass
class _Row:
    id: str
    source: str
    method: str
    settings: str
    psnr: Optional[float] = None
    ssim: Optional[float] = None
    crop: Optional[int] = None
    seconds: Optional[float] = None
    peak_mb: Optional[float] = None
    status: str = "ok"


def evaluate(
    dataset_dir: Union[str, Path],
    methods: Sequence[str],
    *,
    output: Union[str, Path, None] = None,
    crop: Optional[int] = None,
    device: str = "cpu",
    progress: bool = True,
) -> List[Dict[str, object]]:
    """Run every method on every sample of a dataset and score it against the sharp image.

    Args:
        dataset_dir: a dataset folder (module docstring).
        methods: method texts, ``name`` or ``name:key=value,...`` (module docstring); checked
            before anything runs.
        output: CSV path; ``<output>.md`` (summary) and ``<output>.png`` (plot) are written
            beside it. ``None``: nothing is written.
        crop: pixels left out at every border for PSNR and SSIM; ``None`` = each field's kernel
            size ``k``.
        device: torch device the images, fields and methods run on.
        progress: a progress bar on stderr (where stderr is a terminal).

    Returns:
        One dict per sample x method with the keys :data:`COLUMNS` (numbers as floats and ints,
        ``None`` where the row is not ``ok``).

    Raises:
        FileNotFoundError, InputValueError: no dataset folder, a bad manifest, no sample.
        InputValueError, InputTypeError: an unknown method or option (before any sample runs).
    """
    from tqdm.auto import tqdm

    resolved = [resolve_method(m) for m in methods]
    if not resolved:
        raise InputValueError("`methods` must name at least one method")
    if crop is not None:
        crop = check_int(crop, "crop", minimum=0)
    dev = torch.device(device)
    samples = load_samples(dataset_dir)
    rows: List[_Row] = []
    bar = tqdm(total=len(samples) * len(methods), desc="evaluate", unit="run", leave=False,
               disable=not (progress and sys.stderr.isatty()))
    for sample in samples:
        opened, status = _open(sample)
        for text, (name, options, spatial) in zip(methods, resolved):
            settings = json.dumps({**options, **({"spatial": spatial} if spatial != "windows" else {})}, sort_keys=True)
            row = _Row(sample.id, sample.source, text, settings, status=status)
            rows.append(row)
            bar.update()
            if opened is None:
                continue
            sharp, blurred, field = opened
            row.crop = field.kernel_size if crop is None else crop
            try:
                x, f = blurred.to(dev), field.to(dev)
                t0 = time.perf_counter()
                out, row.peak_mb = peak_memory(lambda: _run(name, options, spatial, x, f), dev)
                row.seconds = time.perf_counter() - t0
                restored = out.clamp(0, 1).cpu()
                row.psnr = float(psnr(restored, sharp, crop=row.crop)[0])
                row.ssim = float(ssim(restored, sharp, crop=row.crop)[0])
            except (TorchDeblurError, ValueError, TypeError, RuntimeError) as exc:
                row.psnr = row.ssim = row.seconds = row.peak_mb = None
                row.status = f"error: {type(exc).__name__}: {exc}"
    bar.close()
    result = [asdict(r) for r in rows]
    if output is not None:
        out = Path(output)
        write_csv(result, out)
        out.with_suffix(".md").write_text(summary(result, title=f"Evaluation of {Path(dataset_dir)}"))
        plot(result, out.with_suffix(".png"))
    return result


def write_csv(rows: Sequence[Dict[str, object]], path: Union[str, Path]) -> Path:
    """Write rows with the keys :data:`COLUMNS` as CSV (``None`` as an empty field); return the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=COLUMNS)
        writer.writeheader()
        for row in rows:
            writer.writerow({k: ("" if row[k] is None else row[k]) for k in COLUMNS})
    return path


def _stats(values: List[float]) -> str:
    return f"{statistics.mean(values):.3f} | {statistics.median(values):.3f}" if values else "- | -"


def summary(rows: Sequence[Dict[str, object]], title: str = "Evaluation") -> str:
    """Markdown: per method the samples scored, mean | median PSNR and SSIM, median seconds and
    peak memory; then every row that is not ``ok``."""
    methods = list(dict.fromkeys(r["method"] for r in rows))
    lines = [f"# {title}", "", "| method | ok / rows | PSNR mean | PSNR median | SSIM mean | SSIM median "
             "| seconds (median) | peak MiB (median) |", "|---|---:|---:|---:|---:|---:|---:|---:|"]
    for m in methods:
        ok = [r for r in rows if r["method"] == m and r["status"] == "ok"]
        n = sum(r["method"] == m for r in rows)
        sec = f"{statistics.median(r['seconds'] for r in ok):.3f}" if ok else "-"
        mem = f"{statistics.median(r['peak_mb'] for r in ok):.0f}" if ok else "-"
        lines.append(f"| {m} | {len(ok)} / {n} | {_stats([r['psnr'] for r in ok])} | {_stats([r['ssim'] for r in ok])} "
                     f"| {sec} | {mem} |")
    bad = [r for r in rows if r["status"] != "ok"]
    lines += ["", f"Rows not scored: {len(bad)}."]
    lines += [f"- `{r['id']}` {r['method']}: {r['status']}" for r in bad]
    return "\n".join(lines) + "\n"


def plot(rows: Sequence[Dict[str, object]], path: Union[str, Path]) -> Path:
    """PSNR against seconds (log axis), one colour per method; ``identity`` as a horizontal line."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.5))
    for m in dict.fromkeys(r["method"] for r in rows):
        ok = [r for r in rows if r["method"] == m and r["status"] == "ok"]
        if not ok:
            continue
        p = [r["psnr"] for r in ok]
        if m == "identity":
            ax.axhline(statistics.mean(p), color="grey", ls="--", label=f"identity (mean {statistics.mean(p):.2f} dB)")
            continue
        s = [max(r["seconds"], 1e-6) for r in ok]
        line = ax.scatter(s, p, s=12, alpha=0.4)
        ax.scatter([statistics.median(s)], [statistics.mean(p)], s=60, color=line.get_facecolor()[0], edgecolor="k",
                   label=m)
    ax.set_xscale("log")
    ax.set_xlabel("seconds per sample (log)")
    ax.set_ylabel("interior PSNR, dB")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    return save_figure(fig, path, dpi=120)
