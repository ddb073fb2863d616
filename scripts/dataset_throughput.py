"""Throughput of the degradation dataset at 1 MP RGB: samples/s local vs Ray, and the cost per sample by stage.

Three sharp photos (scikit-image's astronaut, coffee and chelsea, centre-cropped and resized to
864 x 1152 = 1.0 MP RGB) make the source folder; every sample uses the default settings
(synthetic hand shake, 3 x 4 field, Poisson-Gaussian noise, 8-bit PNG) with the forward model
given. Stage costs are medians over ``--split`` samples written in this process on one torch
thread (:func:`torchdeblur.dataset.write_sample`): motion (drawing the parameters and the
synthetic log), PSF (the true and the observed field), blur, noise, I/O (reading the source,
writing two PNGs, the .npz and the .json). Throughput: ``generate`` over ``--samples`` samples
with the local engine on 1 and 2 processes and with Ray Data on 2 actors
(``ray.init(num_cpus=2)``, its start-up timed apart); the Ray output is checked byte for byte
against the local one. Writes ``scripts/results/dataset_throughput.md`` (``--out``).

    flock /tmp/torchdeblur-bench.lock python scripts/dataset_throughput.py [--samples 8] [--split 6]
"""

import argparse
import os
import platform
import statistics
import tempfile
import time
from pathlib import Path

import torch
from skimage import data

from torchdeblur.dataset import DegradationDataset, fit_image, generate, write_sample
from torchdeblur.io import write_image

from _scenes import write_results

RESULTS = Path(__file__).resolve().parent / "results"
SIZE = (864, 1152)
STAGES = [("motion", ("motion",)), ("PSF", ("psf",)), ("blur", ("blur",)), ("noise", ("noise",)), ("I/O", ("read", "write"))]


def make_sources(root: Path) -> Path:
    for name in ("astronaut", "coffee", "chelsea"):
        img = torch.from_numpy(getattr(data, name)()).permute(2, 0, 1).float() / 255.0
        write_image(root / f"{name}.png", fit_image(img, SIZE), force=True)
    return root


def tree(out: Path) -> dict:
    return {p.name: p.read_bytes() for p in sorted(out.iterdir()) if p.is_file()}


def split(src: Path, work: Path, forward: str, count: int) -> dict:
    ds = DegradationDataset(src, per_image=count, seed=0, forward=forward)
    out = work / f"split-{forward}"
    out.mkdir()
    write_sample(ds, 0, out)  # warm-up (first read, lazy imports)
    rows = []
    for i in range(count):
        t = time.perf_counter()
        seconds = write_sample(ds, i, out)["seconds"]
        seconds["total"] = time.perf_counter() - t
        rows.append(seconds)
    return {key: statistics.median(sum(r[k] for k in keys) for r in rows) for key, keys in STAGES + [("total", ("total",))]}


def throughput(src: Path, work: Path, samples: int, engine: str, workers: int) -> dict:
    per_image = -(-samples // 3)
    ds = DegradationDataset(src, per_image=per_image, seed=1)
    summary = generate(ds, work / f"{engine}-{workers}", engine=engine, workers=workers, progress=False)
    return summary


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=9, help="samples per throughput run (a multiple of 3)")
    parser.add_argument("--split", type=int, default=6, help="samples timed per forward model for the stage split")
    parser.add_argument("--out", default=str(RESULTS / "dataset_throughput.md"))
    args = parser.parse_args()
    torch.set_num_threads(1)
    load_before = os.getloadavg()
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        src = make_sources(work / "src")
        splits = {fwd: split(src, work, fwd, args.split) for fwd in ("projective", "spatially_variant")}
        runs = [("local", 1), ("local", 2)]
        results = {run: throughput(src, work, args.samples, *run) for run in runs}
        ray_note = ""
        try:
            import ray

            t = time.perf_counter()
            ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
            ray_start = time.perf_counter() - t
            try:
                results[("ray", 2)] = throughput(src, work, args.samples, "ray", 2)
            finally:
                ray.shutdown()
            same = tree(work / "ray-2") == tree(work / "local-1")
            ray_note = (f"Ray {ray.__version__}: `ray.init(num_cpus=2)` took {ray_start:.1f} s (not counted above; actor "
                        f"start-up is). Ray output equal to local byte for byte: **{'yes' if same else 'NO'}**.")
        except ImportError:
            ray_note = "Ray is not installed (`pip install 'torchdeblur[ray]'`): no Ray row."
    load_after = os.getloadavg()

    lines = [
        "# Dataset generation throughput, 1 MP RGB",
        "",
        f"`python scripts/dataset_throughput.py --samples {args.samples} --split {args.split}`; {SIZE[0]} x {SIZE[1]} RGB "
        f"sources, default settings (synthetic hand shake, 3 x 4 field, Poisson-Gaussian noise, 8-bit PNG). "
        f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores visible, torch {torch.__version__}, one "
        f"torch thread per worker. Load average {load_before[0]:.2f} before, {load_after[0]:.2f} after (the machine is "
        "shared: other jobs ran beside this one).",
        "",
        "## Samples per second",
        "",
        "| engine | workers | samples | seconds | samples/s |",
        "|---|---|---|---|---|",
    ]
    for (engine, workers), s in results.items():
        lines.append(f"| {engine} | {workers} | {s['written']} | {s['seconds']:.1f} | {s['samples_per_second']:.2f} |")
    lines += ["", ray_note, "", "## Cost per sample by stage (median seconds, one process, one thread)", "",
              "| forward model | " + " | ".join(k for k, _ in STAGES) + " | total |",
              "|---|" + "---|" * (len(STAGES) + 1)]
    for fwd, s in splits.items():
        lines.append(f"| {fwd} | " + " | ".join(f"{s[k]:.3f}" for k, _ in STAGES) + f" | {s['total']:.3f} |")
    lines += ["", "Motion: drawing the parameters and the synthetic log. PSF: the true and the observed field "
              "(`psf_field` twice). I/O: reading the source (cached per image within a process) and writing two PNGs "
              "(zlib level 6), the .npz and the .json.", ""]
    write_results(args.out, "\n".join(lines), echo=True)


if __name__ == "__main__":
    main()
