"""The ``torchdeblur`` command: deblur, degrade, dataset, psf, bench, evaluate, calibrate, consistency, demo.

Every failure on bad input prints one line, ``torchdeblur: error: ...``, and exits with 2;
nothing is overwritten without ``--force``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import List, Optional

import torch

from .allocator import reuse_freed_memory
from ._cli_args import (_check_output, _common, _exposure, _log_and_focal, _photo_and_motion,
                        _read_log, _setup)
from .errors import TorchDeblurError

DEMO_SIZE = (384, 512)
DEMO_EXPOSURE = (0.45, 0.55)
ASSETS = Path(__file__).resolve().parent / "assets"


def _progress(total: int, desc: str):
    from tqdm.auto import tqdm

    return tqdm(total=total, desc=desc, unit="step", leave=False, disable=not sys.stderr.isatty())


def cmd_deblur(args) -> int:
    from .photo.io import write_image
    from .pipeline.restoration import restore

    from .calibration.exif import setup_lines

    if len(args.image) > 1:
        return _deblur_burst(args)
    if args.frame_times is not None or args.reference is not None or args.calibrate:
        raise TorchDeblurError("--frame-times, --reference and --calibrate are for a burst: give two or more frames")
    args.image = args.image[0]
    out, image, log, setup, exposure, info = _photo_and_motion(args)
    print("\n".join(setup_lines(setup, log, exposure)), flush=True)
    if args.explain:
        return 0
    linear = {"auto": "auto", "on": True, "off": False}[args.linear]
    result = restore(image.to(args.device), log, setup.camera, exposure, distance=args.distance, config=args.config,
                     linear=linear, info=info)
    print(result.plan)
    write_image(out, result.image[0] if result.image.ndim == 4 else result.image, force=args.force)
    print(f"wrote {out} (" + ", ".join(f"{k} {v:.2f} s" for k, v in result.seconds.items()) + ")")
    return 0


def _deblur_burst(args) -> int:
    """``deblur F1 F2 ... --frame-times FILE``: the reference frame restored from the whole burst."""
    import numpy as np

    from .calibration.exif import setup_lines
    from .motion.camera import exposure_start
    from .photo.io import read_burst, write_image
    from .pipeline.burst import restore_burst

    out = Path(args.output)
    if not args.explain:
        _check_output(out, args.force)
    if args.frame_times is None:
        raise TorchDeblurError("a burst needs each frame's time: pass --frame-times FILE (one per frame, seconds on the "
                               "camera clock: each first row's exposure start, or its middle with --frame-times-at middle)")
    times = np.atleast_1d(np.loadtxt(args.frame_times, comments="#", dtype=np.float64))
    frames, infos = read_burst(list(args.image))
    reference = _reference_index(args.reference, args.image)
    first = infos[0 if reference is None else reference]
    exposure_time = args.exposure_time if args.exposure_time is not None else first.exposure_time
    if exposure_time is None:
        raise TorchDeblurError("the frames have no EXIF exposure time: pass --exposure-time T (seconds)")
    log = _read_log(args)
    setup = _setup(args, tuple(frames.shape[-2:]), first)
    if args.calibrate:
        from .calibration import calibrate

        cal = calibrate(log, setup.camera, frames=frames, frame_times=times, exposure_time=exposure_time,
                        frame_times_at=args.frame_times_at)
        print("calibration on the burst:\n" + cal.summary(), flush=True)
        setup = replace(setup, camera=cal.camera)
    k = 0 if reference is None else reference
    start = exposure_start(float(times[k]), exposure_time, args.frame_times_at)
    print("\n".join(setup_lines(setup, log, (start, start + exposure_time))), flush=True)
    if args.explain:
        return 0
    from .photo.color import resolve_linear

    linear = resolve_linear({"auto": "auto", "on": True, "off": False}[args.linear], first)  # the files' encoding, decided once
    result = restore_burst(frames, log, setup.camera, frame_times=times,
                           exposure_time=exposure_time, reference=reference, frame_times_at=args.frame_times_at,
                           linear=linear, **({} if args.iterations is None else {"num_iter": args.iterations}))
    print(result)
    write_image(out, result.image, force=args.force)
    print(f"wrote {out} (" + ", ".join(f"{k} {v:.2f} s" for k, v in result.seconds.items()) + ")")
    return 0


def _reference_index(reference, images) -> Optional[int]:
    """``--reference``: one of the frames' paths, or its index among them; ``None`` = the shortest blur."""
    if reference is None:
        return None
    names = [str(p) for p in images]
    if reference in names:
        return names.index(reference)
    if reference.isdigit() and int(reference) < len(names):
        return int(reference)
    raise TorchDeblurError(f"--reference {reference!r} is not one of the frames ({', '.join(names)}) nor an index among them")


def cmd_degrade(args) -> int:
    from .data.degradation import degrade
    from .photo.io import write_image

    out, image, log, setup, exposure, _ = _photo_and_motion(args)
    noise = None if args.noise == "none" else args.noise
    result = degrade(image, log, setup.camera, exposure, distance=args.distance, noise=noise, generator=args.seed)
    write_image(out, result.blurred, force=args.force)
    print(f"wrote {out}: exact projective blur over {exposure[1] - exposure[0]:.4g} s, largest path "
          f"{result.field.meta['max_displacement_px']:.1f} px, noise {args.noise!r} (seed {args.seed})")
    return 0


def cmd_dataset(args) -> int:
    from .data import DegradationDataset, NoiseDistribution, generate

    motion = "synthetic" if args.motion == ["synthetic"] else args.motion
    dataset = DegradationDataset(args.src, per_image=args.per_image, seed=args.seed, motion=motion,
                                 size=None if args.size is None else tuple(args.size), forward=args.forward,
                                 grid=tuple(args.grid), noise=NoiseDistribution(model=args.noise.replace("-", "_")),
                                 camera=args.camera, bits=args.bits, linear=not args.encoded)
    summary = generate(dataset, args.out, engine=args.engine, workers=args.workers, force=args.force,
                       ray_address=args.ray_address)
    for item in summary["skipped"]:
        print(f"skipped {item['source']}: {item['reason']}", file=sys.stderr)
    print(f"wrote {summary['written']} samples into {args.out} in {summary['seconds']:.1f} s "
          f"({summary['samples_per_second']:.2f} samples/s); {summary['samples']} of {summary['expected']} complete, "
          f"{len(summary['skipped'])} source file(s) skipped")
    return 0


def cmd_psf(args) -> int:
    from .motion.camera import Camera
    from .photo.io import PhotoInfo, read_image
    from .psf.paths import psf_field

    out = Path(args.output)
    _check_output(out, args.force)
    image, info = (read_image(args.image) if args.image else (None, PhotoInfo()))
    log = _read_log(args)
    if args.exposure_start == "exif" and not args.image:
        raise TorchDeblurError("--exposure-start exif needs --image (the photo whose EXIF time is read)")
    exposure = _exposure(args, info, log)
    if image is not None:
        size = tuple(image.shape[-2:])
    else:
        sensor = Camera.profile_values(args.camera).get("sensor_size")
        if sensor is None:
            raise TorchDeblurError(f"the profile {args.camera!r} has no sensor_size: pass --image (its size is the camera's)")
        size = tuple(sensor)
    cam = _setup(args, size, info, log, exposure).camera
    field = psf_field(log, cam, exposure, grid=tuple(args.grid), distance=args.distance)
    field.plot(image=image, path=str(out), title=f"{cam.name} {cam.image_size}, exposure {exposure}")
    print(f"wrote {out}: {field.grid[0]}x{field.grid[1]} kernels of {field.kernel_size} px, {field.meta['samples']} path samples")
    return 0


def cmd_bench(args) -> int:
    from .evaluation.bench import QUICK, bench, format_table

    def progress(name: str) -> None:
        if not args.json:
            print(f"  ... {name}", file=sys.stderr, flush=True)

    setting = dict(QUICK) if args.quick else {"size": tuple(args.size), "scene": args.scene, "repeats": args.repeats}
    if args.methods is not None:  # else bench's own default, or QUICK's
        setting["methods"] = args.methods
    report = bench(**setting, restore=not args.no_restore, device=args.device, progress=progress)
    print(json.dumps(report, indent=2) if args.json else format_table(report))
    return 0


def cmd_evaluate(args) -> int:
    from .evaluation.evaluate import evaluate, summary

    out = Path(args.output)
    for path in (out, out.with_suffix(".md"), out.with_suffix(".png")):
        _check_output(path, args.force)
    rows = evaluate(args.dataset, args.methods, output=out, crop=args.crop, device=args.device)
    print(summary(rows, title=f"Evaluation of {args.dataset}"))
    print(f"wrote {out}, {out.with_suffix('.md')}, {out.with_suffix('.png')}")
    return 0


def demo_sharp_image() -> torch.Tensor:
    """The demo's sharp photo: scikit-image's astronaut, cropped to 384 x 512 (4:3), RGB."""
    from skimage import data

    img = torch.from_numpy(data.astronaut()).permute(2, 0, 1).float() / 255.0
    return img[:, 64:448, :].contiguous()


def cmd_demo(args) -> int:
    from .motion.camera import Camera
    from .data.degradation import degrade
    from .imu import read_imu
    from .photo.io import write_image
    from .evaluation.metrics import psnr, ssim
    from .pipeline.restoration import restore

    out = Path(args.out)
    names = ["sharp.png", "blurred.png", "restored.png", "comparison.png", "psf_field.png", "plan.txt", "metrics.json"]
    if out.exists() and not args.force and any((out / n).exists() for n in names):
        raise FileExistsError(f"{out} already holds demo results; pass --force to overwrite them")
    out.mkdir(parents=True, exist_ok=True)
    with _progress(5, "demo") as bar:
        sharp = demo_sharp_image()
        log = read_imu(ASSETS / "handshake.csv")
        cam = Camera.from_profile("iphone13-wide", image_size=DEMO_SIZE)
        bar.update()
        # the exact blur: the average of the sharp image warped by the camera's homographies
        blurred = degrade(sharp[None], log, cam, DEMO_EXPOSURE, noise="seed", generator=0).blurred
        bar.update()
        t0 = time.perf_counter()
        result = restore(blurred, log, cam, DEMO_EXPOSURE, config=args.config)
        elapsed = time.perf_counter() - t0
        bar.update()
        crop = result.field.kernel_size if result.field is not None else 0
        restored = result.image.clamp(0, 1)
        metrics = {
            "config": args.config,
            "image_size": list(DEMO_SIZE),
            "exposure_s": DEMO_EXPOSURE[1] - DEMO_EXPOSURE[0],
            "interior_crop_px": crop,
            "blurred": {"psnr_db": float(psnr(blurred, sharp[None], crop=crop)), "ssim": float(ssim(blurred, sharp[None], crop=crop))},
            "restored": {"psnr_db": float(psnr(restored, sharp[None], crop=crop)), "ssim": float(ssim(restored, sharp[None], crop=crop))},
            "seconds": {**result.seconds, "total": elapsed},
        }
        write_image(out / "sharp.png", sharp, force=True)
        write_image(out / "blurred.png", blurred[0], force=True)
        write_image(out / "restored.png", restored[0], force=True)
        write_image(out / "comparison.png", torch.cat([blurred[0], restored[0], sharp], dim=-1), force=True)
        bar.update()
        if result.field is not None:
            result.field.plot(image=blurred[0], path=str(out / "psf_field.png"), title="demo: PSF field from the bundled hand-shake log")
        (out / "plan.txt").write_text(str(result.plan) + "\n")
        (out / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
        bar.update()
    print(result.plan)
    print(f"blurred  PSNR {metrics['blurred']['psnr_db']:.2f} dB  SSIM {metrics['blurred']['ssim']:.3f}")
    print(f"restored PSNR {metrics['restored']['psnr_db']:.2f} dB  SSIM {metrics['restored']['ssim']:.3f}  ({elapsed:.2f} s)")
    print(f"wrote {', '.join(names)} into {out}/")
    return 0


def cmd_calibrate(args) -> int:
    import numpy as np

    from .calibration import calibrate
    from .photo.io import read_image

    out = Path(args.output)
    _check_output(out, args.force)
    if args.plot:
        _check_output(Path(args.plot), args.force)
    photos = [read_image(p) for p in args.frames]  # each frame decoded once: pixels and EXIF
    sizes = sorted({tuple(x.shape) for x, _ in photos})
    if len(sizes) > 1:
        raise TorchDeblurError(f"the frames must all have one size and channel count, got {sizes}")
    info = photos[0][1]
    log = _read_log(args)
    cam = _setup(args, sizes[0][-2:], info).camera  # the focal length `deblur` will use
    if args.frame_times is not None:
        times = np.atleast_1d(np.loadtxt(args.frame_times, comments="#", dtype=np.float64))
    else:
        from .calibration.exif import exif_frame_times

        times = exif_frame_times([i for _, i in photos], log)
    exposure = args.exposure_time if args.exposure_time is not None else info.exposure_time
    if exposure is None:
        raise TorchDeblurError("the first frame has no EXIF exposure time: pass --exposure-time T (seconds)")
    frames = torch.stack([x for x, _ in photos])
    cal = calibrate(log, cam, frames=frames, frame_times=times, exposure_time=exposure, fit=args.fit, search=args.search,
                    frame_times_at=args.frame_times_at)
    print(cal.summary())
    print(cal.table())
    note = (f"fitted by `torchdeblur calibrate` from {len(args.frames)} frames ({args.frames[0]} ...) and {args.imu}\n"
            + cal.summary())
    if not args.no_score:
        scores = _calibration_consistency(frames, info, log, cam, cal.camera, times, exposure, args.frame_times_at)
        print(scores, flush=True)
        note += "\n" + scores
    cal.camera.to_profile(out, comment=note)
    if args.plot:
        cal.plot(args.plot)
    print(f"wrote {out}" + (f" and {args.plot}" if args.plot else ""))
    return 0


SCORE_NEIGHBOURS = 2
"""``torchdeblur calibrate`` scores its fit on the middle covered frame against this many frames either side."""


def _calibration_consistency(frames, info, log, before, after, times, exposure: float, at: str) -> str:
    """The calibration's effect on a restoration, without ground truth: the middle frame the log covers
    restored with the starting camera and with the fitted one (:func:`~torchdeblur.restore`, the photo
    path), each scored by :func:`~torchdeblur.consistency` against up to :data:`SCORE_NEIGHBOURS`
    frames either side under its own camera. Returns two lines."""
    from .evaluation.consistency import consistency
    from .forward.views import BurstViews
    from .motion.camera import exposure_start
    from .photo.color import resolve_linear
    from .pipeline.restoration import restore

    covered, _ = BurstViews.covered(log, after, times, exposure, at)
    if len(covered) < 2:
        return "consistency: fewer than two frames inside the log, not scored"
    k = covered[len(covered) // 2]
    near = [j for j in covered if 0 < abs(j - k) <= SCORE_NEIGHBOURS]
    linear = resolve_linear("auto", info)
    lines = []
    for name, camera in (("before", before), ("after", after)):
        start = exposure_start(float(times[k]), exposure, at)
        restored = restore(frames[k], log, camera, (start, start + exposure), info=info).image
        c = consistency(restored, frames, log, camera, times, exposure, k, linear=linear, frame_times_at=at,
                        neighbours=near)
        lines.append(f"{name} ({'starting' if name == 'before' else 'fitted'} camera): {c.summary()}")
    return "\n".join(lines)


def cmd_consistency(args) -> int:
    """``consistency RESTORED F1 F2 ... --reference F --frame-times FILE``: the reference-free score."""
    import numpy as np

    from .evaluation.consistency import consistency
    from .photo.color import resolve_linear
    from .photo.io import read_burst, read_image

    if args.plot:
        _check_output(Path(args.plot), args.force)
    frames, infos = read_burst(list(args.frames))
    reference = _reference_index(args.reference, args.frames)
    times = np.atleast_1d(np.loadtxt(args.frame_times, comments="#", dtype=np.float64))
    exposure = args.exposure_time if args.exposure_time is not None else infos[reference].exposure_time
    if exposure is None:
        raise TorchDeblurError("the frames have no EXIF exposure time: pass --exposure-time T (seconds)")
    restored, _ = read_image(args.restored)
    log = _read_log(args)
    camera = _setup(args, tuple(frames.shape[-2:]), infos[reference]).camera
    linear = resolve_linear({"auto": "auto", "on": True, "off": False}[args.linear], infos[reference])
    score = consistency(restored, frames, log, camera, times, exposure, reference, linear=linear,
                        frame_times_at=args.frame_times_at)
    print(score.summary())
    print(score.table())
    if args.plot:
        score.plot(args.plot)
        print(f"wrote {args.plot}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="torchdeblur", description="Remove camera-shake blur using the phone's IMU log.")
    sub = parser.add_subparsers(dest="command", metavar="{deblur,degrade,dataset,psf,bench,evaluate,calibrate,consistency,demo}")
    sub.required = True

    p = sub.add_parser("deblur", help="deblur a photo with its IMU log; or one frame of a burst from all of its frames")
    p.add_argument("image", nargs="+", help="the photo; or the frames of a burst, in time order (then --frame-times)")
    _common(p)
    p.add_argument("--frame-times", metavar="FILE", help="a burst: text file of each frame's time, one per line, seconds on "
                   "the camera clock (the first row's exposure start, or see --frame-times-at)")
    p.add_argument("--frame-times-at", default="start", choices=("start", "middle"),
                   help="what a frame time marks: the first row's exposure start (default) or the exposure's middle")
    p.add_argument("--reference", metavar="FRAME", help="a burst: the frame to restore (its path or index; default: the "
                   "one whose blur is shortest)")
    p.add_argument("--calibrate", action="store_true", help="a burst: fit time offset, readout and gyro scale on it first "
                   "(td.calibrate) and restore with the fitted camera")
    p.add_argument("--iterations", type=int, metavar="N", help="a burst: multi-frame Richardson-Lucy iterations "
                   "(default: the library's, torchdeblur.pipeline.burst.BURST_ITERATIONS)")
    p.add_argument("-o", "--output", required=True, help="output image path")
    p.add_argument("--config", default="default", help="pipeline: default, fast, quality, seed, or a .yaml path")
    p.add_argument("--device", default="cpu", help="torch device (cpu, cuda)")
    p.add_argument("--linear", default="auto", choices=("auto", "on", "off"),
                   help="deblur in linear light: auto (default) = linearise sRGB-encoded files (JPEG, PNG, TIFF without "
                   "a linear tag) and re-encode; on = always; off = deblur the file's values as they are")
    p.add_argument("--explain", action="store_true", help="print the set-up (focal length and where it came from, the "
                   "log's span against the exposure, the blur length, the calibration in use) and stop")
    p.set_defaults(run=cmd_deblur)

    p = sub.add_parser("degrade", help="blur a sharp image exactly as the logged motion would, and add noise")
    p.add_argument("image")
    _common(p)
    p.add_argument("-o", "--output", required=True)
    p.add_argument("--noise", default="seed", help="seed (the thesis' 8-bit model), gaussian (sigma 0.01), poisson-gaussian "
                   "(1000 photons, read noise 0.002), quantize (8 bits) or none; clipped to [0, 1]")
    p.add_argument("--seed", type=int, default=0, help="noise seed (reproducible)")
    p.set_defaults(run=cmd_degrade)

    p = sub.add_parser("dataset", help="sharp images -> reproducible blurred/sharp pairs with fields and metadata (resumable)")
    p.add_argument("src", help="folder of sharp images (searched recursively; other files are reported and skipped)")
    p.add_argument("out", help="output folder (manifest.jsonl, dataset.json, per-sample PNG/NPZ/JSON)")
    p.add_argument("--per-image", type=int, default=1, metavar="N", help="blurred samples per sharp image")
    p.add_argument("--seed", type=int, default=0, help="seed of the whole dataset (sample i depends on (seed, i) only)")
    p.add_argument("--engine", default="local", choices=("local", "ray"), help="local processes, or Ray Data map_batches")
    p.add_argument("--workers", type=int, default=1, metavar="K", help="processes (local) or actors (ray)")
    p.add_argument("--motion", nargs="+", default=["synthetic"], metavar="synthetic|LOG",
                   help="synthetic hand shake, or IMU log files/folders to cut windows from (never copied)")
    p.add_argument("--size", nargs=2, type=int, metavar=("H", "W"), help="centre-crop and resize every image to H x W")
    p.add_argument("--bits", type=int, default=8, choices=(8, 16), help="PNG bit depth of sharp and blurred images")
    p.add_argument("--encoded", action="store_true", help="blur and noise the sRGB-encoded values as they are "
                   "(default: in linear light, then re-encoded)")
    p.add_argument("--forward", default="projective", choices=("projective", "spatially_variant"),
                   help="exact projective blur (default) or the spatially-variant field")
    p.add_argument("--grid", nargs=2, type=int, default=(3, 4), metavar=("ROWS", "COLS"), help="cells of the stored field")
    p.add_argument("--noise", default="poisson-gaussian", choices=("poisson-gaussian", "gaussian", "seed", "none"),
                   help="noise model; its parameters are drawn per sample (see torchdeblur.dataset.NoiseDistribution)")
    p.add_argument("--camera", default="generic", help="camera profile whose field of view the images get (default: generic)")
    p.add_argument("--ray-address", default=None, help="Ray cluster address (default: RAY_ADDRESS, else a local instance)")
    p.add_argument("--force", action="store_true", help="delete this tool's files in OUT and start over")
    p.set_defaults(run=cmd_dataset)

    p = sub.add_parser("psf", help="draw the PSF field of an exposure")
    _common(p)
    p.add_argument("--image", help="photo to draw under the paths (its size sets the camera's)")
    p.add_argument("--grid", nargs=2, type=int, default=(3, 4), metavar=("ROWS", "COLS"))
    p.add_argument("-o", "--output", default="psf_field.png")
    p.set_defaults(run=cmd_psf)

    p = sub.add_parser("bench", help="time the stages against the FFT floor, with peak memory")
    p.add_argument("--size", nargs=2, type=int, default=(768, 1024), metavar=("H", "W"))
    p.add_argument("--scene", default="global", choices=("global", "rolling", "quick"),
                   help="global: 0.1 s hand shake, 3x4 field; rolling: 25 ms readout, 0.02 s fast shake, 24x32 field; "
                        "quick: 50 ms of shake, 2x2 field (CI size)")
    p.add_argument("--quick", action="store_true", help="the CI-sized run: 96x128, scene quick, 3 repeats (3-4 s on 2 cores)")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--methods", nargs="*", default=None, help="deconvolvers, name or name:key=value,... "
                   "(default: wiener richardson_lucy; --quick: wiener)")
    p.add_argument("--no-restore", action="store_true", help="skip the main job (td.restore, default pipeline)")
    p.add_argument("--device", default="cpu", help="torch device (cpu, cuda)")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.set_defaults(run=cmd_bench)

    p = sub.add_parser("evaluate", help="run methods over a dataset of sharp/blurred pairs with fields: CSV, summary, plot")
    p.add_argument("dataset", help="folder with manifest.jsonl (torchdeblur dataset) or <id>_sharp.png, <id>_blurred.png, <id>_field.npz")
    p.add_argument("--methods", nargs="+", required=True,
                   help="identity, seed, or a deconvolver as name or name:key=value,... (spatial=seed for the seed's stitch)")
    p.add_argument("-o", "--output", required=True, help="CSV path; the summary (.md) and plot (.png) go beside it")
    p.add_argument("--crop", type=int, default=None, help="pixels left out at every border (default: the field's kernel size)")
    p.add_argument("--device", default="cpu", help="torch device (cpu, cuda)")
    p.add_argument("--force", action="store_true", help="overwrite existing output")
    p.set_defaults(run=cmd_evaluate)

    p = sub.add_parser("calibrate", help="fit time offset, readout and gyro scale to a burst; write a camera profile")
    p.add_argument("frames", nargs="+", metavar="FRAME", help="two or more frames of a burst, in order")
    _log_and_focal(p)
    p.add_argument("--camera", default="iphone13-wide", help="camera profile to start from (name or .yaml path)")
    when = p.add_mutually_exclusive_group(required=True)
    when.add_argument("--frame-times", metavar="FILE", help="text file: each frame's exposure start (first row), "
                      "seconds on the camera clock, one per line")
    when.add_argument("--exif", action="store_true", help="exposure starts from EXIF DateTimeOriginal + SubSecTimeOriginal "
                      "(+ OffsetTimeOriginal) against a log with an absolute clock")
    p.add_argument("--exposure-time", type=float, metavar="T", help="exposure duration, seconds (default: EXIF)")
    p.add_argument("--fit", nargs="+", default=None, metavar="NAME",
                   help="parameters: time_offset readout_time gyro_scale cam_R_imu (default: the first three)")
    p.add_argument("--frame-times-at", choices=("start", "middle"), default="start",
                   help="what a frame time marks: its first row's exposure start, or the middle of it (video)")
    p.add_argument("--search", type=float, default=0.1, metavar="S", help="half-width of the time-offset scan, seconds")
    p.add_argument("--no-score", action="store_true", help="skip the consistency before and after (two restores of the "
                   "middle frame, each scored against its neighbours)")
    p.add_argument("--plot", metavar="PNG", help="also draw the residual against the offset and the motion per pair")
    p.add_argument("-o", "--output", required=True, help="fitted camera profile (.yaml) that --camera accepts")
    p.add_argument("--force", action="store_true", help="overwrite existing output")
    p.set_defaults(run=cmd_calibrate)

    p = sub.add_parser("consistency", help="score a restored burst frame without ground truth: how well it predicts the "
                       "burst's other frames (td.consistency)")
    p.add_argument("restored", help="the restoration of the reference frame (an image file, the frames' encoding)")
    p.add_argument("frames", nargs="+", metavar="FRAME", help="the burst's frames, in time order, the reference among them")
    _log_and_focal(p)
    p.add_argument("--camera", default="iphone13-wide", help="camera profile (name or .yaml path; the calibration in use)")
    p.add_argument("--reference", required=True, metavar="FRAME", help="the restored frame: its path or index")
    p.add_argument("--frame-times", required=True, metavar="FILE", help="text file of each frame's time, seconds")
    p.add_argument("--frame-times-at", choices=("start", "middle"), default="start",
                   help="what a frame time marks: its first row's exposure start, or the middle of it")
    p.add_argument("--exposure-time", type=float, metavar="T", help="exposure duration, seconds (default: EXIF)")
    p.add_argument("--linear", default="auto", choices=("auto", "on", "off"),
                   help="compare in linear light: auto = linearise sRGB-encoded files")
    p.add_argument("--plot", metavar="PNG", help="also draw the prediction against a neighbour, and the mask")
    p.add_argument("--force", action="store_true", help="overwrite an existing plot")
    p.set_defaults(run=cmd_consistency)

    p = sub.add_parser("demo", help="the whole pipeline on bundled data, no arguments needed")
    p.add_argument("--out", default="torchdeblur-demo", help="output folder (default: ./torchdeblur-demo)")
    p.add_argument("--config", default="default")
    p.add_argument("--force", action="store_true", help="overwrite earlier demo results")
    p.set_defaults(run=cmd_demo)
    return parser


def main(argv: Optional[List[str]] = None, *, reuse_memory: bool = False) -> int:
    """Run one command; ``reuse_memory``: first keep this process's freed memory for reuse
    (:func:`~torchdeblur.allocator.reuse_freed_memory`), for every command but ``bench``, whose
    peak-memory column needs each stage's memory given back."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if reuse_memory and args.run is not cmd_bench:
        reuse_freed_memory()
    try:
        return args.run(args)
    except (TorchDeblurError, FileNotFoundError, FileExistsError, ValueError, TypeError, ImportError) as exc:
        print(f"torchdeblur: error: {exc}", file=sys.stderr)
        return 2


def entry() -> int:
    """The ``torchdeblur`` command: :func:`main` in a process that keeps its freed memory for reuse
    (:func:`~torchdeblur.allocator.reuse_freed_memory`: 1.3-1.6x less time at 12 MP), except
    ``bench``, which times the library as a program that does not call it gets it."""
    return main(reuse_memory=True)


if __name__ == "__main__":
    sys.exit(entry())
