"""Reading and writing photos (Pillow), with the EXIF fields the pipeline uses."""

from __future__ import annotations

import math
import os
import struct
import warnings
import zlib
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from typing import Optional, Union

import numpy as np
import torch

from .._check import check_choice, check_float_tensor
from ..errors import InputTypeError, InputValueError, ShapeError, TorchDeblurWarning

_EXIF_IFD = 0x8769
_EXPOSURE_TIME = 33434
_FOCAL_LENGTH = 37386
_FOCAL_35MM = 41989
_DATETIME_ORIGINAL = 36867
_SUBSEC_ORIGINAL = 37521
_OFFSET_ORIGINAL = 36881


@dataclass(frozen=True)
class PhotoInfo:
    """EXIF fields of a photo (``None`` where absent).

    Attributes:
        exposure_time: seconds.
        focal_length_mm: the physical focal length.
        focal_length_35mm: the 35 mm-equivalent one (never used as the physical one).
        bits: bits per sample of the file.
        linear: the file holds linear light (a PNG with ``gAMA`` 1.0, an ICC profile named
            linear, a floating-point TIFF); ``False``: sRGB-encoded, what
            ``linear="auto"`` of :func:`torchdeblur.restore` linearises.
        capture_wall_time: ``DateTimeOriginal`` + ``SubSecTimeOriginal``, the camera's wall clock
            as seconds since 1970-01-01 read as if it were UTC (no zone applied).
        utc_offset: ``OffsetTimeOriginal`` in seconds (``"+02:00"`` is 7200), so the capture
            instant in Unix time is ``capture_wall_time - utc_offset``; ``None`` = not recorded.
    """

    exposure_time: Optional[float] = None
    focal_length_mm: Optional[float] = None
    focal_length_35mm: Optional[float] = None
    bits: int = 8
    linear: bool = False
    capture_wall_time: Optional[float] = None
    utc_offset: Optional[float] = None


def _number(value) -> Optional[float]:
    if value is None:
        return None
    try:
        number = float(Fraction(value)) if isinstance(value, str) else float(value)
    except (TypeError, ValueError, ZeroDivisionError):
        return None
    return number if np.isfinite(number) and number > 0 else None


def _is_linear(img) -> bool:
    """Whether the file says its values are linear light (see :attr:`PhotoInfo.linear`)."""
    if img.mode == "F":
        return True
    gamma = img.info.get("gamma")
    if gamma is not None and abs(float(gamma) - 1.0) < 1e-3:
        return True
    icc = img.info.get("icc_profile") or b""
    return b"linear" in icc[:1024].lower()


def _alpha_dropped(img, path: Path):
    """``img`` without its alpha channel; a transparent pixel has no colour to deblur, so
    anything but a fully opaque alpha is refused."""
    alpha = np.asarray(img.getchannel("A"))
    if alpha.min() < 255:  # Pillow's alpha band is 8-bit in every mode that has one
        raise InputValueError(
            f"{path} has an alpha channel with transparent pixels (alpha {int(alpha.min())}..{int(alpha.max())}); "
            "their colour is undefined: flatten it onto a background first (e.g. PIL Image.alpha_composite)"
        )
    return img.convert("L" if img.mode == "LA" else "RGB")


def _png_chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)


def encode_png(image: torch.Tensor, bits: int = 8) -> bytes:
    """PNG bytes of ``(C, H, W)`` (C = 1 or 3) values in [0, 1], 8 or 16 bits, deterministic.

    Values are clipped and rounded to ``2 ** bits - 1`` levels; no ancillary chunk (no time
    stamp), filter 0 on every row, zlib level 6, so the same image always gives the same bytes
    (Pillow cannot write 16-bit RGB). :func:`read_image` reads them back exactly.

    Example:
        >>> encode_png(torch.zeros(1, 2, 3))[:8]
        b'\\x89PNG\\r\\n\\x1a\\n'
    """
    check_choice(bits, (8, 16), "bits")
    c, h, w = image.shape
    check_choice(c, (1, 3), "channels")
    levels = 2**bits - 1
    arr = torch.round(image.detach().to(torch.float64).clamp(0.0, 1.0) * levels).to(torch.int64).permute(1, 2, 0).numpy()
    arr = arr.astype(">u2" if bits == 16 else np.uint8).reshape(h, w * c)
    raw = np.concatenate([np.zeros((h, 1), np.uint8), arr.view(np.uint8).reshape(h, -1)], axis=1).tobytes()
    header = struct.pack(">IIBBBBB", w, h, bits, 0 if c == 1 else 2, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + _png_chunk(b"IHDR", header) + _png_chunk(b"IDAT", zlib.compress(raw, 6)) + _png_chunk(b"IEND", b"")


def _plain_png(data: bytes) -> Optional[np.ndarray]:
    """``(H, W, 3)`` float64 in [0, 1] of a 16-bit RGB, non-interlaced PNG whose rows use filters
    0-2 (none, sub, up: undone without a loop over pixels); ``None`` for any other PNG."""
    chunks, pos = {}, 8
    while pos + 8 <= len(data):
        (n,) = struct.unpack(">I", data[pos:pos + 4])
        kind = data[pos + 4:pos + 8]
        chunks[kind] = chunks.get(kind, b"") + data[pos + 8:pos + 8 + n]
        pos += 12 + n
    if b"IHDR" not in chunks or b"IDAT" not in chunks:
        return None
    w, h, bits, colour, _, _, interlace = struct.unpack(">IIBBBBB", chunks[b"IHDR"][:13])
    if (bits, colour, interlace) != (16, 2, 0):
        return None
    try:
        raw = np.frombuffer(zlib.decompress(chunks[b"IDAT"]), np.uint8)
    except zlib.error:
        return None
    row = 1 + w * 6
    if raw.size != h * row:
        return None
    rows = raw.reshape(h, row)
    filters = rows[:, 0]
    if (filters > 2).any():
        return None
    lines = rows[:, 1:].astype(np.int64)
    sub = filters == 1
    lines[sub] = np.cumsum(lines[sub].reshape(-1, w, 6), axis=1).reshape(-1, w * 6) % 256
    for i in np.flatnonzero(filters == 2):
        lines[i] = (lines[i] + (lines[i - 1] if i else 0)) % 256
    values = lines.astype(np.uint8).view(">u2").reshape(h, w, 3)
    return values.astype(np.float64) / 65535.0


def _wall_time(date, subsec) -> Optional[float]:
    """``"YYYY:MM:DD HH:MM:SS"`` plus sub-second digits as seconds since 1970 (read as UTC), or ``None``."""
    from datetime import datetime, timezone

    if not isinstance(date, str):
        return None
    try:
        stamp = datetime.strptime(date.strip().rstrip("\x00"), "%Y:%m:%d %H:%M:%S").replace(tzinfo=timezone.utc).timestamp()
    except ValueError:
        return None
    digits = str(subsec).strip().rstrip("\x00") if subsec is not None else ""
    return stamp + (float("0." + digits) if digits.isdigit() else 0.0)


def _utc_offset(text) -> Optional[float]:
    """``"+HH:MM"`` / ``"-HH:MM"`` as seconds, or ``None``."""
    if not isinstance(text, str):
        return None
    t = text.strip().rstrip("\x00")
    if len(t) != 6 or t[0] not in "+-" or t[3] != ":" or not (t[1:3] + t[4:]).isdigit():
        return None
    return (1 if t[0] == "+" else -1) * (int(t[1:3]) * 3600 + int(t[4:]) * 60)


def read_image(path: Union[str, Path]) -> tuple:
    """Read a photo as ``(C, H, W)`` float32 in [0, 1] and its :class:`PhotoInfo`.

    8-bit files are divided by 255, 16-bit ones by 65535 (the range is said, not guessed);
    palette images are converted to RGB; an opaque alpha channel is dropped, a transparent
    one refused. Pillow reads 16-bit RGB PNGs at 8 bits per sample: those whose rows use only
    PNG filters 0-2 (what :func:`encode_png` and the dataset writer produce) are decoded here at 16
    bits, others are read at 8 bits with a warning.
    :attr:`PhotoInfo.linear` says whether the file is tagged linear (else it is taken as
    sRGB-encoded).

    Raises:
        FileNotFoundError: no such file.
        InputValueError: not an image Pillow can read; transparent pixels.
    """
    from PIL import Image, UnidentifiedImageError

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no such image: {path}")
    try:
        with Image.open(path) as img:
            wide = img.mode == "RGB" and any(";16" in str(t.args) for t in getattr(img, "tile", ()) or ())
            exif = img.getexif()
            sub = exif.get_ifd(_EXIF_IFD) if exif else {}
            info_fields = {
                "exposure_time": _number(sub.get(_EXPOSURE_TIME)),
                "focal_length_mm": _number(sub.get(_FOCAL_LENGTH)),
                "focal_length_35mm": _number(sub.get(_FOCAL_35MM)),
                "capture_wall_time": _wall_time(sub.get(_DATETIME_ORIGINAL), sub.get(_SUBSEC_ORIGINAL)),
                "utc_offset": _utc_offset(sub.get(_OFFSET_ORIGINAL)),
            }
            linear = _is_linear(img)
            if img.mode in ("RGBA", "LA", "PA") or (img.mode == "P" and "transparency" in img.info):
                img = _alpha_dropped(img.convert("LA" if img.mode == "LA" else "RGBA"), path)
            if img.mode in ("I;16", "I;16B", "I;16L", "I"):
                arr = np.asarray(img, dtype=np.float64) / 65535.0
                bits = 16
            elif img.mode == "F":
                arr = np.asarray(img, dtype=np.float64)
                bits = 32
            else:
                arr = _plain_png(path.read_bytes()) if wide and img.format == "PNG" else None
                if arr is not None:
                    bits = 16
                else:
                    if wide:
                        warnings.warn(
                            f"{path} is a 16-bit RGB image; Pillow reads it at 8 bits per sample (torchdeblur reads "
                            "16-bit RGB PNGs whose rows use PNG filters 0-2, as its own writer makes them, at 16 bits)",
                            TorchDeblurWarning,
                            stacklevel=2,
                        )
                    img = img.convert("L" if img.mode in ("L", "1") else "RGB")
                    arr = np.asarray(img, dtype=np.float32) / np.float32(255.0)  # the float64 quotients rounded, all 256 of them
                    bits = 8
    except (UnidentifiedImageError, OSError, ValueError) as exc:
        raise InputValueError(f"cannot read image {path}: {exc}") from None
    tensor = torch.from_numpy(arr.astype(np.float32))
    tensor = tensor[None] if tensor.ndim == 2 else tensor.permute(2, 0, 1).contiguous()
    return tensor, PhotoInfo(bits=bits, linear=linear, **info_fields)


def read_burst(frames, name: str = "frames") -> tuple:
    """The frames of a burst as one ``(N, C, H, W)`` float tensor and each one's :class:`PhotoInfo`.

    Args:
        frames: a list of image paths (each decoded once, :func:`read_image`), a list of
            ``(C, H, W)`` tensors or arrays, or an ``(N, C, H, W)`` tensor or array of values in
            [0, 1] (their infos ``None``).
        name: the argument's name, for messages.

    Returns:
        ``(frames (N, C, H, W), infos)``; ``infos`` a list of :class:`PhotoInfo` (paths) or ``None``.

    Raises:
        ShapeError: frames of different sizes or channel counts (the first that differs named), a
            tensor that is not ``(N, C, H, W)``.
        InputTypeError: not a tensor, array or list of paths or tensors; not floating point.
        InputValueError: values outside [0, 1] or not finite.
    """
    infos = None
    if isinstance(frames, (list, tuple)) and frames and all(isinstance(f, (str, Path)) for f in frames):
        stack, infos = None, []
        for k, f in enumerate(frames):  # each decoded frame copied in and let go (0.15 GB a 12 MP frame)
            x, info = read_image(f)
            if stack is not None and tuple(x.shape) != tuple(stack.shape[1:]):
                raise ShapeError(f"`{name}` must all have one size and channel count (C, H, W), got "
                                 f"{Path(frames[0]).name} {tuple(stack.shape[1:])} for frame 0 and {Path(f).name} "
                                 f"{tuple(x.shape)} for frame {k}")
            if stack is None:
                stack = x.new_empty(len(frames), *x.shape)
            stack[k] = x
            infos.append(info)
            del x
        frames = stack
    elif isinstance(frames, (list, tuple)):
        items = [torch.from_numpy(np.asarray(f)) if isinstance(f, np.ndarray) else f for f in frames]
        bad = [type(f).__name__ for f in items if not isinstance(f, torch.Tensor)]
        if bad:
            raise InputTypeError(f"`{name}` must be an (N, C, H, W) tensor or a list of (C, H, W) tensors or image "
                                 f"paths, got a list holding {bad[0]}")
        shapes = [tuple(f.shape) for f in items]
        if any(len(sz) != 3 for sz in shapes):
            raise ShapeError(f"`{name}` listed must each have shape (C, H, W), got {shapes}")
        if len(set(shapes)) > 1:
            k = next(k for k, sz in enumerate(shapes) if sz != shapes[0])
            raise ShapeError(f"`{name}` must all have one size and channel count (C, H, W), got {shapes[0]} for "
                             f"frame 0 and {shapes[k]} for frame {k} (sizes {sorted(set(shapes))})")
        frames = torch.stack(items) if items else torch.empty(0, 1, 1, 1)
    if isinstance(frames, np.ndarray):
        frames = torch.from_numpy(frames)
    if not isinstance(frames, torch.Tensor):
        raise InputTypeError(f"`{name}` must be an (N, C, H, W) tensor or a list of image paths, got {type(frames).__name__}")
    if frames.ndim != 4:
        raise ShapeError(f"`{name}` must have shape (N, C, H, W), got {tuple(frames.shape)}")
    if not frames.is_floating_point():
        raise InputTypeError(f"`{name}` must be floating point in [0, 1], got dtype {frames.dtype}")
    if frames.numel():
        low, high = float(frames.min()), float(frames.max())
        if not (math.isfinite(low) and math.isfinite(high)) or low < 0 or high > 1:
            raise InputValueError(f"`{name}` must be finite values in [0, 1], got range [{low:.3g}, {high:.3g}]")
    return frames, infos


def write_image(path: Union[str, Path], image: torch.Tensor, *, force: bool = False) -> Path:
    """Write ``(C, H, W)`` or ``(H, W)`` values in [0, 1] as an 8-bit image (format from suffix).

    Values outside [0, 1] are clipped for the file only (the tensor is not changed).

    Raises:
        FileExistsError: ``path`` exists and ``force`` is false.
    """
    from PIL import Image

    path = Path(path)
    if path.exists() and not force:
        raise FileExistsError(f"{path} exists; pass --force (force=True) to overwrite it")
    check_float_tensor(image, "image")
    img = image.detach().float().cpu()
    if img.ndim == 3:
        if img.shape[0] not in (1, 3):
            raise ShapeError(f"`image` must have 1 or 3 channels, got {img.shape[0]}")
        img = img.permute(1, 2, 0)
        img = img[..., 0] if img.shape[-1] == 1 else img
    elif img.ndim != 2:
        raise ShapeError(f"`image` must have shape (C, H, W) or (H, W), got {tuple(image.shape)}")
    arr = (img.clamp(0, 1) * 255.0).round().to(torch.uint8).numpy()
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(arr).save(path)
    return path


def _atomic_write(path: Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically: into a temporary file beside it, then renamed into
    place (:func:`os.replace`), so a reader sees the old file or the new one, never a part; the
    temporary file is removed where the write fails (the error is raised)."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "wb") as fh:
            fh.write(data)
        os.replace(tmp, path)
    except OSError:
        tmp.unlink(missing_ok=True)
        raise
    return path
