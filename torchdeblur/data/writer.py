"""Writing a dataset to a folder, resumably: locally with processes or through Ray Data.

:func:`generate` (``torchdeblur dataset SRC OUT``) writes every pending sample of a
:class:`~torchdeblur.data.dataset.DegradationDataset` with :func:`write_sample` (the same
per-sample function for both engines) and appends its manifest line once its files are in place;
the output format is described in :mod:`~torchdeblur.data.dataset`.
"""

from __future__ import annotations

import hashlib
import json
from contextlib import contextmanager
from pathlib import Path
from typing import Dict, Iterator, List, Optional

import numpy as np
import torch

from .._check import PathLike, check_choice, check_int
from ..photo.io import _atomic_write
from .dataset import FORMAT_VERSION, DatasetMismatchError, DegradationDataset, SourceImageError, _json_bytes, encode_npz, write_png


# ----------------------------------------------------------------------------------------------
# Writing a dataset
# ----------------------------------------------------------------------------------------------


def write_sample(dataset: DegradationDataset, index: int, out: PathLike) -> dict:
    """Compute sample ``index`` and write its four files atomically into ``out``.

    Returns:
        ``{"status": "ok", "record": <manifest line as dict>, "seconds": {...}}`` or, for an
        unreadable source image, ``{"status": "skipped", "index", "source", "reason"}``.
    """
    import time

    out = Path(out)
    try:
        sample = dataset[index]
    except SourceImageError as exc:
        return {"status": "skipped", "index": index, "source": dataset.source_of(index), "reason": str(exc)}
    t = time.perf_counter()
    sid = sample["id"]
    names = {"sharp": f"{sid}_sharp.png", "blurred": f"{sid}_blurred.png", "field": f"{sid}_field.npz", "meta": f"{sid}.json"}
    meta = dict(sample["meta"], files=names, settings_sha256=hashlib.sha256(_json_bytes(dataset.settings())).hexdigest())
    write_png(out / names["sharp"], sample["sharp"], dataset.bits)
    write_png(out / names["blurred"], sample["blurred"], dataset.bits)
    h, w = sample["field"].image_size
    _atomic_write(out / names["field"], encode_npz({
        "kernels": sample["field"].kernels.to(torch.float32).numpy(),
        "observed_kernels": sample["observed_field"].kernels.to(torch.float32).numpy(),
        "image_size": np.array([h, w], dtype=np.int64),
    }))
    _atomic_write(out / names["meta"], _json_bytes(meta))
    seconds = dict(sample["seconds"], write=time.perf_counter() - t)
    record = {"id": sid, "index": index, "source": sample["source"], **names}
    return {"status": "ok", "record": record, "seconds": seconds}



def _write_manifest(out: Path, done: Dict[int, dict]) -> None:
    """Rewrite ``manifest.jsonl`` atomically: one line per finished sample, in index order."""
    _atomic_write(out / "manifest.jsonl", "".join(_line(done[i]) for i in sorted(done)).encode())



def _read_manifest(out: Path, expected: int) -> Dict[int, dict]:
    """The complete samples of a manifest: parseable lines whose four files exist, by index."""
    path = out / "manifest.jsonl"
    done: Dict[int, dict] = {}
    if not path.exists():
        return done
    for line in path.read_text().splitlines():
        try:
            rec = json.loads(line)
            index = int(rec["index"])
            files = [rec[k] for k in ("sharp", "blurred", "field", "meta")]
        except (ValueError, KeyError, TypeError):
            continue  # a line cut short by a kill
        if 0 <= index < expected and all((out / f).is_file() for f in files):
            done[index] = rec
    return done



def _line(record: dict) -> str:
    return json.dumps(record, sort_keys=True) + "\n"



def _prepare_out(out: Path, settings: dict, force: bool) -> None:
    """Check that the folder ``out`` holds this run's data (or nothing); clear it with ``force``.
    Called with ``out/.lock`` held."""
    info = out / "dataset.json"
    ours = ("manifest.jsonl", "dataset.json")
    if force:
        for p in out.iterdir():
            if p.is_file() and (p.name in ours or p.name.endswith((".tmp", "_sharp.png", "_blurred.png", "_field.npz"))
                                or (p.suffix == ".json" and p.stem.isdigit())):
                p.unlink()
    if not info.exists() and any(p.name != ".lock" for p in out.iterdir()):
        raise DatasetMismatchError(
            f"output folder {out} is not empty and holds no dataset.json: it is not a dataset of this tool; "
            "choose an empty or new folder, or pass --force (force=True) to write into it")
    if info.exists():
        try:
            there = json.loads(info.read_text())["settings"]
        except (ValueError, KeyError, TypeError) as exc:
            raise DatasetMismatchError(f"{info} cannot be read ({exc}); pass --force (force=True) to start over") from None
        if there != settings:
            keys = sorted(k for k in set(there) | set(settings) if there.get(k) != settings.get(k))
            detail = "; ".join(f"{k}: {json.dumps(there.get(k))[:80]} there, {json.dumps(settings.get(k))[:80]} here" for k in keys)
            raise DatasetMismatchError(
                f"output folder {out} holds another run's data ({detail}); pass --force (force=True) to start over, "
                "or choose another folder")
    for p in out.iterdir():
        if p.name.startswith(".") and p.name.endswith(".tmp"):
            p.unlink()  # left by a killed run



@contextmanager
def _exclusive(out: Path) -> Iterator[None]:
    """Hold ``out/.lock`` (POSIX ``flock``) for the block: two runs never write one folder at once."""
    try:
        import fcntl
    except ImportError:  # not POSIX: no lock
        yield
        return
    with open(out / ".lock", "a") as fh:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            raise DatasetMismatchError(f"another run is writing into {out} (it holds {out / '.lock'})") from None
        yield



_WORKER: dict = {}



def _init_worker(dataset: DegradationDataset, out: str) -> None:
    torch.set_num_threads(1)
    _WORKER["dataset"], _WORKER["out"] = dataset, out



def _work(index: int) -> dict:
    return write_sample(_WORKER["dataset"], index, _WORKER["out"])



def _run_local(dataset: DegradationDataset, out: Path, pending: List[int], workers: int) -> Iterator[dict]:
    if workers == 1:
        for i in pending:
            yield write_sample(dataset, i, out)
        return
    import multiprocessing

    # fork where there is one (workers start in milliseconds, not seconds of importing torch)
    ctx = multiprocessing.get_context("fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn")
    with ctx.Pool(workers, initializer=_init_worker, initargs=(dataset, str(out))) as pool:
        yield from pool.imap(_work, pending, chunksize=1)



class _RayWriter:
    """The Ray Data actor: holds one dataset (logs read once) and writes the samples of a batch."""

    def __init__(self, dataset: DegradationDataset, out: str):
        torch.set_num_threads(1)
        self.dataset, self.out = dataset, out

    def __call__(self, batch: Dict[str, np.ndarray]) -> Dict[str, np.ndarray]:
        results = [write_sample(self.dataset, int(i), self.out) for i in batch["index"]]
        return {"result": np.array([json.dumps(r) for r in results], dtype=object)}



def _run_ray(dataset: DegradationDataset, out: Path, pending: List[int], workers: int,
             address: Optional[str]) -> Iterator[dict]:
    try:
        import ray
        import ray.data
    except ImportError as exc:
        raise ImportError(f"--engine ray needs Ray Data: pip install 'torchdeblur[ray]' ({exc})") from None
    if not ray.is_initialized():
        ray.init(address=address, include_dashboard=False, log_to_driver=False)
    ctx = ray.data.DataContext.get_current()
    ctx.execution_options.preserve_order = True
    ctx.enable_progress_bars = False
    items = ray.data.from_items([{"index": i} for i in pending])
    results = items.map_batches(_RayWriter, fn_constructor_args=(dataset, str(out)), batch_size=dataset.per_image,
                                compute=ray.data.ActorPoolStrategy(size=workers), num_cpus=1, batch_format="numpy")
    for row in results.iter_rows():
        yield json.loads(row["result"])



ENGINES = ("local", "ray")
"""Engines of :func:`generate`."""



def generate(
    dataset: DegradationDataset,
    out: PathLike,
    *,
    engine: str = "local",
    workers: int = 1,
    force: bool = False,
    ray_address: Optional[str] = None,
    progress: Optional[bool] = None,
) -> dict:
    """Write every sample of ``dataset`` into ``out`` in the format of the module docstring; resume.

    Samples already listed in ``out/manifest.jsonl`` (with their files) are not redone; a
    line cut short by a kill and files without a line are redone; the manifest is rewritten
    sorted by index at the end, and ``dataset.json`` gets the summary.

    Args:
        dataset: what to write.
        out: output folder (created).
        engine: ``"local"`` (``workers`` processes; 1 = this process) or ``"ray"`` (Ray Data
            ``map_batches`` over ``workers`` actors of one CPU each). Ray connects to
            ``ray_address``, else to ``RAY_ADDRESS`` (``ray.init``'s rule), else starts a local
            instance; an already initialised Ray is used as it is. On a cluster, ``out`` and the
            source folder must be on a file system every node sees.
        workers: ``>= 1``.
        force: delete this tool's files in ``out`` first (starts over).
        ray_address: e.g. ``"ray://head:10001"`` or ``"auto"``.
        progress: tqdm bar with samples/s on stderr; ``None`` = when stderr is a terminal.

    Returns:
        The summary: ``{"complete", "samples", "expected", "sources", "skipped", "written",
        "seconds", "samples_per_second"}`` (``written`` and the timings are of this call only and
        not stored).

    Raises:
        DatasetMismatchError: ``out`` holds another run's data (other settings), or is a
            non-empty folder that is not a dataset, and ``force`` is false; another run is
            writing into ``out`` (it holds ``out/.lock``).
    """
    check_choice(engine, ENGINES, "engine")
    workers = check_int(workers, "workers", minimum=1)
    out = Path(out)
    settings = dataset.settings()
    if out.exists() and not out.is_dir():
        raise DatasetMismatchError(f"output {out} exists and is not a folder")
    out.mkdir(parents=True, exist_ok=True)
    with _exclusive(out):  # before anything in out is checked or removed: a running writer's files stay
        _prepare_out(out, settings, force)
        return _generate(dataset, out, settings, engine, workers, ray_address, progress)



def _generate(dataset: DegradationDataset, out: Path, settings: dict, engine: str, workers: int,
              ray_address: Optional[str], progress: Optional[bool]) -> dict:
    import time

    from tqdm.auto import tqdm

    info = out / "dataset.json"
    if not info.exists():
        _atomic_write(info, _json_bytes({"format": FORMAT_VERSION, "settings": settings, "summary": {"complete": False}}))
    done = _read_manifest(out, len(dataset))
    _write_manifest(out, done)
    pending = [i for i in range(len(dataset)) if i not in done]
    skipped: Dict[str, str] = {}
    start = time.perf_counter()
    written = 0
    runs = iter(())  # nothing left to do: no engine is started
    if pending:
        runs = _run_local(dataset, out, pending, workers) if engine == "local" else _run_ray(dataset, out, pending, workers, ray_address)
    with open(out / "manifest.jsonl", "a") as manifest, \
            tqdm(total=len(pending), unit="sample", desc="dataset", disable=None if progress is None else not progress) as bar:
        for result in runs:
            if result["status"] == "ok":
                manifest.write(_line(result["record"]))
                manifest.flush()
                done[result["record"]["index"]] = result["record"]
                written += 1
            else:
                skipped[result["source"]] = result["reason"]
            bar.update()
    seconds = time.perf_counter() - start
    _write_manifest(out, done)
    summary = {
        "complete": len(done) + len(skipped) * dataset.per_image == len(dataset),
        "samples": len(done),
        "expected": len(dataset),
        "sources": len(dataset.sources),
        "skipped": [{"source": s, "reason": skipped[s]} for s in sorted(skipped)],
    }
    _atomic_write(info, _json_bytes({"format": FORMAT_VERSION, "settings": settings, "summary": summary}))
    return dict(summary, written=written, seconds=seconds, samples_per_second=written / seconds if seconds > 0 else 0.0)


__all__ = ["ENGINES", "generate", "write_sample"]
