"""Reading and writing photos (Pillow), with the EXIF fields the pipeline uses."""

from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from typing import Optional, Union

import numpy as np
import torch

from ._check import check_float_tensor
from .errors import InputValueError, ShapeError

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
        capture_wall_time: ``DateTimeOriginal`` + ``SubSecTimeOriginal``, the camera's wall clock
            as seconds since 1970-01-01 read as if it were UTC (no zone applied).
        utc_offset: ``OffsetTimeOriginal`` in seconds (``"+02:00"`` is 7200), so the capture
            instant in Unix time is ``capture_wall_time - utc_offset``; ``None`` = not recorded.
    """

    exposure_time: Optional[float] = None
    focal_length_mm: Optional[float] = None
    focal_length_35mm: Optional[float] = None
    bits: int = 8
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
    palette and grey+alpha images are converted to RGB or grey, alpha is dropped.

    Raises:
        FileNotFoundError: no such file.
        InputValueError: not an image Pillow can read.
    """
    from PIL import Image, UnidentifiedImageError

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no such image: {path}")
    try:
        with Image.open(path) as img:
            exif = img.getexif()
            sub = exif.get_ifd(_EXIF_IFD) if exif else {}
            info_fields = {
                "exposure_time": _number(sub.get(_EXPOSURE_TIME)),
                "focal_length_mm": _number(sub.get(_FOCAL_LENGTH)),
                "focal_length_35mm": _number(sub.get(_FOCAL_35MM)),
                "capture_wall_time": _wall_time(sub.get(_DATETIME_ORIGINAL), sub.get(_SUBSEC_ORIGINAL)),
                "utc_offset": _utc_offset(sub.get(_OFFSET_ORIGINAL)),
            }
            if img.mode in ("I;16", "I;16B", "I;16L", "I"):
                arr = np.asarray(img, dtype=np.float64) / 65535.0
                bits = 16
            else:
                img = img.convert("L" if img.mode in ("L", "LA", "1") else "RGB")
                arr = np.asarray(img, dtype=np.float64) / 255.0
                bits = 8
    except (UnidentifiedImageError, OSError, ValueError) as exc:
        raise InputValueError(f"cannot read image {path}: {exc}") from None
    tensor = torch.from_numpy(arr.astype(np.float32))
    tensor = tensor[None] if tensor.ndim == 2 else tensor.permute(2, 0, 1).contiguous()
    return tensor, PhotoInfo(bits=bits, **info_fields)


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
