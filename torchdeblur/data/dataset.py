"""Degradation datasets: sharp images blurred by one camera motion each, reproducible to the byte.

:class:`DegradationDataset` is a :class:`torch.utils.data.Dataset` over a folder of sharp
images: sample ``i`` blurs image ``i // per_image`` with one camera motion (a window of a real
IMU log, or synthetic hand shake drawn by :class:`ShakeDistribution`), so its whole image has
one spatially-variant field from one motion, and adds sensor noise, both in linear light
(an sRGB source is linearised first and the result re-encoded; ``linear=False`` for the
encoded values). Sample ``i`` is a pure
function of ``(seed, i)`` and the settings: every random draw comes from generators derived
from ``numpy.random.SeedSequence([seed, i])``, nothing global is drawn from, and the work runs
on one torch thread, so the bytes do not depend on the worker count, the order or the engine.

:func:`generate` (``torchdeblur dataset SRC OUT``) writes the samples to a folder, locally
(``engine="local"``, processes) or through Ray Data (``engine="ray"``, ``map_batches`` over the
same per-sample function :func:`write_sample`).

Output format (``OUT/``; file names in JSON are relative to ``OUT``)::

    dataset.json          {"format": 2, "settings": {...}, "summary": {...}}: the settings that
                          decide every byte (seed, per_image, size, bits, forward model, grid,
                          camera, motion and noise distributions, digests of the source list and
                          of the IMU logs) and the summary ("complete", "samples", "expected",
                          "sources", "skipped": [{"source", "reason"}] for unreadable files).
    manifest.jsonl        one JSON object per complete sample, sorted by index:
                          {"id", "index", "source" (path relative to SRC), "sharp", "blurred",
                          "field", "meta"}.
    <id>_sharp.png        the sharp image that was blurred (after the --size crop and resize,
                          quantised to ``bits``), 8-bit (default) or 16-bit PNG, grey or RGB.
    <id>_blurred.png      the blurred, noisy image, clipped to [0, 1], same bit depth.
    <id>_field.npz        "kernels" (gh, gw, k, k) float32: the true field of the motion (the
                          one the spatially-variant forward model blurs with);
                          "observed_kernels" (gh, gw, k', k') float32: the field an IMU-based
                          deblurrer would compute, with the sampled clock offset and timing
                          noise; "image_size" (2,) int64 [H, W]. Load with
                          ``PSFField.from_kernels(kernels, image_size=tuple(image_size))``.
    <id>.json             metadata: seed, index, source, motion parameters, exposure, noise
                          parameters, forward model, camera, settings digest.

``<id>`` is the sample index, zero-padded to 8 digits. Every file is written to a temporary
name and renamed into place (:func:`os.replace`); a manifest line is appended only once the
sample's four files are in place, so a run killed at any point and restarted with the same
settings redoes only the samples without a line, and leaves no half-written file. An ``OUT``
whose ``dataset.json`` holds other settings is refused (:class:`DatasetMismatchError`).

Read the PNGs back with :func:`torchdeblur.io.read_image` (16-bit RGB included; Pillow alone
reads those at 8 bits).

Byte-exact means: the same torchdeblur, torch and NumPy versions on the same kind of CPU. Ray
nodes of another CPU family may pick other vectorised kernels (FFT, ``grid_sample``) and differ
in the last bits of a float32 (which then may move an 8-bit level or not).
"""

from __future__ import annotations

import hashlib
import json
import os
import zipfile
from contextlib import contextmanager
from dataclasses import dataclass, field as dc_field, replace
from pathlib import Path
from typing import Callable, Dict, Iterator, List, Optional, Tuple

import numpy as np
import torch

from .._check import PathLike, check_choice, check_int, check_pair
from .distributions import LogWindows, MotionDraw, NoiseDistribution, SyntheticShake, _apply_noise
from ..motion.camera import Camera
from ..photo.color import linear_to_srgb, srgb_to_linear
from ..errors import InputValueError
from ..psf.field import PSFField
from ..photo.io import _atomic_write, encode_png
from ..photo.noise import quantize


__all__ = ["FORMAT_VERSION", "FORWARD_MODELS", "DatasetMismatchError", "DegradationDataset", "SourceImageError",
           "encode_npz", "fit_image", "list_sources", "write_png"]



FORMAT_VERSION = 2
"""Version of the output format written into ``dataset.json``. 2: samples cut from real IMU logs
take their windows on the log's own clock (no longer re-based to its first sample) and are blurred
by the homographies their field was made from (no second integration per row window); their
bytes differ from version 1's in the last bits of a float (after the Poisson draw, up to 0.1% of
the 8-bit pixels of a sample, by up to 34 levels), synthetic-shake samples are byte-identical.
A version-1 folder is refused as other settings (``--force`` starts over)."""






class DatasetMismatchError(InputValueError):
    """The output folder holds another run's data (other seed or settings)."""



class SourceImageError(InputValueError):
    """A file of the source folder is not an image that can be read (the run skips it)."""



# ----------------------------------------------------------------------------------------------
# Forward models
# ----------------------------------------------------------------------------------------------


def _blur_spatially_variant(image: torch.Tensor, field: PSFField, draw: MotionDraw, camera: Camera) -> torch.Tensor:
    from ..forward.blur import spatially_variant_blur

    return spatially_variant_blur(image, field)



def _blur_projective(image: torch.Tensor, field: PSFField, draw: MotionDraw, camera: Camera) -> torch.Tensor:
    """The exact blur: each row band of cells warped by the homographies its field was made from."""
    from ..forward.projective import field_projective_blur

    return field_projective_blur(image, field)


FORWARD_MODELS: Dict[str, Callable[..., torch.Tensor]] = {
    "projective": _blur_projective,
    "spatially_variant": _blur_spatially_variant,
}
"""Forward models by name: ``"projective"`` (exact: the time-weighted average of homography
warps, :func:`~torchdeblur.projective.projective_blur`, one set of homographies per row band of
cells with a rolling shutter) and ``"spatially_variant"`` (the field itself,
:func:`~torchdeblur.blur.spatially_variant_blur`)."""



# ----------------------------------------------------------------------------------------------
# Images
# ----------------------------------------------------------------------------------------------


def list_sources(root: PathLike) -> List[str]:
    """Every file under ``root`` (recursively, hidden names skipped), as sorted POSIX paths relative to it.

    Raises:
        FileNotFoundError: ``root`` is not a folder.
    """
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"no such source folder: {root}")
    names = []
    for p in root.rglob("*"):
        rel = p.relative_to(root)
        if p.is_file() and not any(part.startswith(".") for part in rel.parts):
            names.append(rel.as_posix())
    return sorted(names)



def fit_image(image: torch.Tensor, size: Optional[Tuple[int, int]]) -> torch.Tensor:
    """Centre-crop ``(C, H, W)`` to the aspect of ``size`` and resize (bilinear, antialiased) to it.

    Example:
        >>> fit_image(torch.rand(3, 40, 90), (24, 32)).shape
        torch.Size([3, 24, 32])
    """
    if size is None:
        return image
    th, tw = size
    _, h, w = image.shape
    if h * tw > w * th:  # too tall: crop rows
        ch, cw = max(1, round(w * th / tw)), w
    else:
        ch, cw = h, max(1, round(h * tw / th))
    top, left = (h - ch) // 2, (w - cw) // 2
    crop = image[:, top:top + ch, left:left + cw]
    if (ch, cw) == (th, tw):
        return crop.contiguous()
    return torch.nn.functional.interpolate(crop[None], size=(th, tw), mode="bilinear", align_corners=False,
                                           antialias=True)[0].clamp(0.0, 1.0)



def write_png(path: PathLike, image: torch.Tensor, bits: int = 8) -> Path:
    """Write :func:`~torchdeblur.io.encode_png` bytes atomically (temporary file, then :func:`os.replace`)."""
    return _atomic_write(Path(path), encode_png(image, bits))



def encode_npz(arrays: Dict[str, np.ndarray]) -> bytes:
    """``.npz`` bytes (uncompressed zip of ``.npy``), with fixed zip time stamps: deterministic."""
    import io

    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_STORED) as zf:
        for name, arr in arrays.items():
            member = io.BytesIO()
            np.lib.format.write_array(member, np.ascontiguousarray(arr), allow_pickle=False)
            zf.writestr(zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0)), member.getvalue())
    return buf.getvalue()



def _json_bytes(obj) -> bytes:
    return (json.dumps(obj, sort_keys=True, indent=1) + "\n").encode()



# ----------------------------------------------------------------------------------------------
# The dataset
# ----------------------------------------------------------------------------------------------


@contextmanager
def one_thread() -> Iterator[None]:
    """Run the block on one intra-op torch thread (reductions then add in a fixed order)."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(before)



def _seed_int(seq: np.random.SeedSequence) -> int:
    return int(seq.generate_state(1, dtype=np.uint64)[0] >> np.uint64(1))



@dataclass
class DegradationDataset(torch.utils.data.Dataset):
    """Sharp images of a folder, each blurred ``per_image`` times by one camera motion and noised.

    Sample ``i`` uses image ``i // per_image`` (of :func:`list_sources`, sorted) and is a pure
    function of ``(seed, i)`` and the settings: its motion and noise parameters come from
    ``numpy.random.default_rng(SeedSequence([seed, i]).spawn(2)[0])``, its noise pixels from a
    CPU :class:`torch.Generator` seeded from the second child; it is computed on one torch thread.

    Args:
        root: folder of sharp images (any file Pillow reads; others raise
            :class:`SourceImageError` when their samples are asked for).
        per_image: samples per image, ``>= 1``.
        seed: integer seed of the whole dataset.
        motion: ``"synthetic"`` (:class:`SyntheticShake` with the default distribution), a
            sequence of IMU log paths (:class:`LogWindows`), or a motion source object (with
            ``sample(rng) -> MotionDraw`` and ``settings() -> dict``).
        size: ``(H, W)`` to centre-crop and resize every image to (:func:`fit_image`); ``None``
            = each image's own size.
        forward: a name of :data:`FORWARD_MODELS`.
        grid: ``(gh, gw)`` cells of the field.
        noise: :class:`NoiseDistribution`.
        camera: camera profile name or path (:meth:`~torchdeblur.camera.Camera.from_profile`):
            its focal length and field of view over the longer image side; ``cam_R_imu`` is
            identity (the motions are in camera axes), readout time is drawn per sample.
        bits: 8 or 16: the sharp image is quantised to it before blurring, as it is written.
        linear: ``True`` (default): blur and noise act in linear light, where blur is a sum of
            light and sensor noise is Poisson-Gaussian: a source read as sRGB-encoded (every
            8/16-bit file without a linear tag, :attr:`~torchdeblur.io.PhotoInfo.linear`) is
            linearised (:func:`~torchdeblur.color.srgb_to_linear`), blurred, noised and
            re-encoded, so the pairs are what :func:`torchdeblur.restore` with
            ``linear="auto"`` models; a source tagged linear stays linear. ``False``: blur and
            noise act on the encoded values (the seed's way).

    Returns (``dataset[i]``):
        dict with ``"id"`` (str), ``"index"``, ``"source"`` (path relative to ``root``),
        ``"sharp"`` and ``"blurred"`` ``(C, H, W)`` float32 in [0, 1], ``"field"``
        (:class:`~torchdeblur.field.PSFField`, kernels ``(gh, gw, k, k)``), ``"observed_field"``
        (the field with the drawn clock offset and timing noise), ``"noise"`` (the drawn
        parameters), ``"meta"`` (JSON-ready: everything drawn) and ``"seconds"`` (time spent in
        ``read``, ``motion``, ``psf``, ``blur``, ``noise``; not part of the sample's bytes).
        A :class:`~torchdeblur.field.PSFField` does not collate: give a
        :class:`~torch.utils.data.DataLoader` a ``collate_fn``.

    Raises:
        IndexError: ``i`` outside ``[0, len)``.
        SourceImageError: the image of sample ``i`` cannot be read.

    Example:
        >>> import tempfile
        >>> from torchdeblur.io import write_image
        >>> root = Path(tempfile.mkdtemp())
        >>> _ = write_image(root / "a.png", torch.rand(3, 24, 32, generator=torch.Generator().manual_seed(0)))
        >>> ds = DegradationDataset(root, per_image=2, seed=7)
        >>> s = ds[1]
        >>> len(ds), s["id"], s["blurred"].shape, bool(torch.equal(s["blurred"], ds[1]["blurred"]))
        (2, '00000001', torch.Size([3, 24, 32]), True)
        >>> import shutil; shutil.rmtree(root)
    """

    root: PathLike
    per_image: int = 1
    seed: int = 0
    motion: object = "synthetic"
    size: Optional[Tuple[int, int]] = None
    forward: str = "projective"
    grid: Tuple[int, int] = (3, 4)
    noise: NoiseDistribution = dc_field(default_factory=NoiseDistribution)
    camera: str = "generic"
    bits: int = 8
    linear: bool = True

    def __post_init__(self):
        self.root = Path(self.root)
        self.sources = list_sources(self.root)
        self.per_image = check_int(self.per_image, "per_image", minimum=1)
        self.seed = check_int(self.seed, "seed")
        if isinstance(self.motion, str):
            check_choice(self.motion, ("synthetic",), "motion")
            self.motion = SyntheticShake()
        elif isinstance(self.motion, (list, tuple)):
            self.motion = LogWindows(self.motion)
        self.size = None if self.size is None else check_pair(self.size, "size")
        check_choice(self.forward, tuple(FORWARD_MODELS), "forward")
        self.grid = check_pair(self.grid, "grid")
        check_choice(self.bits, (8, 16), "bits")
        check_choice(self.linear, (True, False), "linear")
        self._profile = Camera.from_profile(self.camera)
        self._cache: Tuple[Optional[str], Optional[torch.Tensor], bool] = (None, None, False)
        self._settings: Optional[dict] = None

    def __len__(self) -> int:
        return len(self.sources) * self.per_image

    def settings(self) -> dict:
        """Everything that decides the bytes of the samples, JSON-ready (``dataset.json``); computed once."""
        if self._settings is None:
            self._settings = self._describe()
        return self._settings

    def _describe(self) -> dict:
        listing = hashlib.sha256()
        for name in self.sources:
            listing.update(f"{name}\t{(self.root / name).stat().st_size}\n".encode())
        p = self._profile
        return json.loads(json.dumps({
            "format": FORMAT_VERSION,
            "seed": self.seed,
            "per_image": self.per_image,
            "size": None if self.size is None else list(self.size),
            "bits": self.bits,
            "linear": self.linear,
            "forward": self.forward,
            "grid": list(self.grid),
            "camera": {"profile": self.camera, "focal_length_mm": p.focal_length_mm, "pixel_size_mm": p.pixel_size_mm,
                       "sensor_size": list(p.image_size),
                       **({} if p.focal_length_px is None else {"focal_length_px": p.focal_length_px})},
            "motion": self.motion.settings(),
            "noise": self.noise.to_dict(),
            "sources": {"count": len(self.sources), "sha256": listing.hexdigest()},
        }))

    def sample_id(self, index: int) -> str:
        """The id of sample ``index``: zero-padded to 8 digits."""
        return f"{index:08d}"

    def source_of(self, index: int) -> str:
        """Path (relative to ``root``) of the image of sample ``index``."""
        return self.sources[index // self.per_image]

    def _image(self, name: str) -> Tuple[torch.Tensor, bool]:
        """The quantised sharp image of source ``name`` and whether its file is tagged linear."""
        from ..photo.io import read_image

        if self._cache[0] != name:
            try:
                image, info = read_image(self.root / name)
            except (InputValueError, OSError) as exc:
                raise SourceImageError(str(exc).replace(str(self.root) + os.sep, "")) from None
            self._cache = (name, quantize(fit_image(image, self.size), self.bits), info.linear)
        return self._cache[1], self._cache[2]

    def _camera_for(self, size: Tuple[int, int], readout: float) -> Camera:
        p = self._profile
        if p.focal_length_px is not None:  # a profile in pixels (an OpenCV K): the pixels scale with the image
            return Camera(focal_length_px=p.focal_length_px * max(size) / max(p.image_size), image_size=size,
                          readout_time=readout, name=p.name)
        pitch = p.pixel_size_mm * max(p.image_size) / max(size)
        return Camera(focal_length_mm=p.focal_length_mm, pixel_size_mm=pitch, image_size=size, readout_time=readout,
                      name=p.name)

    def __getitem__(self, index: int) -> dict:
        import time

        from ..psf.paths import psf_field

        if not 0 <= index < len(self):
            raise IndexError(f"sample index {index} outside [0, {len(self)})")
        seconds = {}
        t = time.perf_counter()
        name = self.source_of(index)
        with one_thread():
            sharp, tagged_linear = self._image(name)
            linearise = self.linear and not tagged_linear
            seconds["read"] = time.perf_counter() - t
            motion_seq, noise_seq = np.random.SeedSequence([self.seed, index]).spawn(2)
            rng = np.random.default_rng(motion_seq)
            t = time.perf_counter()
            draw = self.motion.sample(rng)
            noise_params = self.noise.sample(rng)
            seconds["motion"] = time.perf_counter() - t
            t = time.perf_counter()
            cam = self._camera_for(tuple(sharp.shape[-2:]), draw.readout_time)
            field = psf_field(draw.log, cam, draw.exposure, grid=self.grid, distance=draw.distance)
            observed = psf_field(draw.log, replace(cam, time_offset=draw.time_offset), draw.exposure, grid=self.grid,
                                 distance=draw.distance, gyro_time_shift=draw.timing_shift)
            seconds["psf"] = time.perf_counter() - t
            t = time.perf_counter()
            light = srgb_to_linear(sharp) if linearise else sharp
            blurred = FORWARD_MODELS[self.forward](light, field, draw, cam)
            seconds["blur"] = time.perf_counter() - t
            t = time.perf_counter()
            generator = torch.Generator("cpu").manual_seed(_seed_int(noise_seq))
            blurred = _apply_noise(blurred, noise_params, generator)
            if linearise:
                blurred = linear_to_srgb(blurred).clamp(0.0, 1.0)
            seconds["noise"] = time.perf_counter() - t
        meta = {
            "id": self.sample_id(index),
            "index": index,
            "seed": self.seed,
            "source": name,
            "variant": index % self.per_image,
            "image_size": list(sharp.shape[-2:]),
            "channels": int(sharp.shape[0]),
            "motion": draw.params,
            "exposure_s": [draw.exposure[0], draw.exposure[1]],
            "exposure_time_s": draw.exposure[1] - draw.exposure[0],
            "readout_time_s": draw.readout_time,
            "observed": {"time_offset_s": draw.time_offset, "timing_shift_s": list(draw.timing_shift)},
            "noise": noise_params,
            "linear_light": linearise,
            "forward": self.forward,
            "grid": list(self.grid),
            "camera": {"focal_px": cam.focal_px, "principal_point": [float(v) for v in cam.K[:2, 2]]},
            "field": {"kernel_size": field.kernel_size, "samples": field.meta["samples"],
                      "max_displacement_px": field.meta["max_displacement_px"]},
        }
        return {"id": meta["id"], "index": index, "source": name, "sharp": sharp, "blurred": blurred, "field": field,
                "observed_field": observed, "noise": noise_params, "meta": json.loads(json.dumps(meta)), "seconds": seconds}
