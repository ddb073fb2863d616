"""One place for argument checks: shapes with named dimensions, finiteness, choices.

Each check raises one of :mod:`torchdeblur.errors` with a message that names the argument,
what was expected and what came. Nothing here uses ``assert``.
"""

from __future__ import annotations

import math
import os
from typing import Any, Iterable, Mapping, Optional, Sequence, Union

import numpy as np
import torch

from .errors import ConfigError, InputTypeError, InputValueError, ShapeError

PathLike = Union[str, "os.PathLike[str]"]
"""A file or folder argument: a string or a path-like object."""

Array = Union[torch.Tensor, np.ndarray]


def recorded(*tensors: Optional[torch.Tensor]) -> bool:
    """Whether autograd records an operation on any of ``tensors`` (``None`` skipped): grad mode on
    and one of them requires grad. Where it does not, the solvers work in place on their own
    temporaries, with the same values; where it does, they build their graph out of place.

    Example:
        >>> a, b = torch.ones(2), torch.ones(2, requires_grad=True)
        >>> recorded(a), recorded(a, b, None)
        (False, True)
        >>> with torch.no_grad():
        ...     recorded(b)
        False
    """
    return torch.is_grad_enabled() and any(t is not None and t.requires_grad for t in tensors)


def check_type(value: Any, types: Union[type, tuple], name: str) -> None:
    """Raise :class:`InputTypeError` unless ``value`` is an instance of ``types``."""
    if not isinstance(value, types):
        names = types.__name__ if isinstance(types, type) else " or ".join(t.__name__ for t in types)
        raise InputTypeError(f"`{name}` must be {names}, got {type(value).__name__}")


def check_shape(x: Array, spec: Sequence[Union[str, int]], name: str) -> dict:
    """Check the dimensions of ``x`` against ``spec`` and return the named sizes.

    Args:
        x: tensor or array.
        spec: one entry per dimension: an ``int`` (that size exactly) or a ``str`` naming the
            dimension; the same name twice must have the same size.
        name: the argument's name, for the message.

    Returns:
        dict from each dimension name to its size.

    Example:
        >>> check_shape(torch.zeros(2, 3, 5, 7), ["B", "C", "H", "W"], "image")
        {'B': 2, 'C': 3, 'H': 5, 'W': 7}
    """
    shape = tuple(x.shape)
    expected = "(" + ", ".join(str(s) for s in spec) + ")"
    if len(shape) != len(spec):
        raise ShapeError(f"`{name}` must have shape {expected}, got {len(shape)} dimensions {shape}")
    sizes: dict = {}
    for dim, (want, got) in enumerate(zip(spec, shape)):
        if isinstance(want, int):
            if got != want:
                raise ShapeError(f"`{name}` must have shape {expected}, got {shape} (dimension {dim})")
        elif want in sizes and sizes[want] != got:
            raise ShapeError(f"`{name}` must have shape {expected} with equal `{want}` sizes, got {shape}")
        else:
            sizes[want] = got
    return sizes


def check_finite(x: Array, name: str) -> None:
    """Raise :class:`InputValueError` if ``x`` holds NaN or Inf, saying how many."""
    if isinstance(x, torch.Tensor):
        # one pass first: NaN and Inf always reach the sum; a finite sum means every value is
        # finite (a sum that overflows is counted exactly)
        inexact = x.is_floating_point() or x.is_complex()
        bad = int((~torch.isfinite(x)).sum()) if inexact and not bool(torch.isfinite(x.sum())) else 0
    else:
        arr = np.asarray(x)
        bad = int((~np.isfinite(arr)).sum()) if np.issubdtype(arr.dtype, np.inexact) else 0
    if bad:
        raise InputValueError(f"`{name}` must be finite, got {bad} NaN/Inf value(s) of {x.size if isinstance(x, np.ndarray) else x.numel()}")


def check_choice(value: Any, choices: Iterable, name: str) -> None:
    """Raise :class:`InputValueError` unless ``value`` is one of ``choices`` (quoted in the message)."""
    choices = list(choices)
    if value not in choices:
        allowed = ", ".join(repr(c) for c in choices)
        raise InputValueError(f"`{name}` must be one of {allowed}, got {value!r}")


def choose(registry: Mapping[str, Any], value: str, name: str) -> Any:
    """Look ``value`` up in a registry of named implementations, or raise listing the names."""
    check_choice(value, registry, name)
    return registry[value]


def check_positive(value: float, name: str, *, strict: bool = True, finite: bool = True) -> float:
    """Return ``float(value)`` if it is positive (or non-negative when ``strict=False``)."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise InputTypeError(f"`{name}` must be a real number, got {type(value).__name__}")
    value = float(value)
    if math.isnan(value) or (finite and math.isinf(value)):
        raise InputValueError(f"`{name}` must be a finite number, got {value}")
    if value < 0 or (strict and value == 0):
        kind = "> 0" if strict else ">= 0"
        raise InputValueError(f"`{name}` must be {kind}, got {value}")
    return value


def check_int(value: Any, name: str, *, minimum: int = 0) -> int:
    """Return ``int(value)`` if it is an integer ``>= minimum``."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise InputTypeError(f"`{name}` must be an int, got {type(value).__name__}")
    if value < minimum:
        raise InputValueError(f"`{name}` must be >= {minimum}, got {value}")
    return int(value)


def check_pair(value: Any, name: str, *, minimum: int = 1) -> tuple:
    """Return a ``(rows, cols)`` tuple of ints, each ``>= minimum``, from a pair or one int."""
    if isinstance(value, (int, np.integer)) and not isinstance(value, bool):
        value = (value, value)
    if not isinstance(value, (tuple, list)) or len(value) != 2:
        raise InputTypeError(f"`{name}` must be an int or a pair (rows, cols), got {value!r}")
    return tuple(check_int(v, f"{name}[{i}]", minimum=minimum) for i, v in enumerate(value))


def check_float_tensor(x: Any, name: str) -> torch.Tensor:
    """Check that ``x`` is a floating-point tensor with finite values; return it unchanged.

    Integer tensors are refused rather than guessed at: ``uint8`` images must be converted
    with their range said out loud (``x.float() / 255``).
    """
    check_type(x, torch.Tensor, name)
    if not x.is_floating_point():
        raise InputTypeError(
            f"`{name}` must be a floating-point tensor with values in [0, 1], got dtype {x.dtype}"
            + ("; convert uint8 images with `x.float() / 255`" if x.dtype == torch.uint8 else "")
        )
    check_finite(x, name)
    return x


def as_image_batch(x: Any, name: str = "image") -> tuple:
    """Return ``(x4, restore)`` with ``x4`` of shape ``(B, C, H, W)``.

    Accepts ``(B, C, H, W)``, ``(C, H, W)`` and ``(H, W)`` floating-point tensors; ``restore``
    maps a ``(B, C, H, W)`` result back to the input's layout.
    """
    check_float_tensor(x, name)
    if x.ndim == 4:
        return x, lambda y: y
    if x.ndim == 3:
        return x.unsqueeze(0), lambda y: y.squeeze(0)
    if x.ndim == 2:
        return x[None, None], lambda y: y[0, 0]
    raise ShapeError(f"`{name}` must have shape (B, C, H, W), (C, H, W) or (H, W), got {tuple(x.shape)}")


def as_float64_array(x: Any, name: str, *, ndim: int) -> np.ndarray:
    """Convert an array-like to a float64 NumPy array with ``ndim`` dimensions, finite values."""
    if isinstance(x, torch.Tensor):
        x = x.detach().cpu().numpy()
    try:
        arr = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputTypeError(f"`{name}` must be numeric array-like, got {type(x).__name__}: {exc}") from None
    if arr.ndim != ndim:
        raise ShapeError(f"`{name}` must have {ndim} dimension(s), got shape {arr.shape}")
    check_finite(arr, name)
    return arr


def as_real_array(x: Any, name: str) -> np.ndarray:
    """A float64 copy of a numeric array-like of any shape; refuses bool, complex, strings and dates.

    Stricter than :func:`as_float64_array`: nothing is turned into a number that was not one
    (``None`` entries, booleans, datetimes), and no dimension count is imposed.
    """
    if x is None:
        raise InputTypeError(f"`{name}` must be a numeric array, got None")
    if isinstance(x, torch.Tensor):
        if x.is_complex() or x.dtype == torch.bool:
            raise InputTypeError(f"`{name}` must be a real numeric array, got a tensor of dtype {x.dtype}")
        return x.detach().cpu().to(torch.float64).numpy().copy()
    try:
        arr = np.asarray(x)
    except (TypeError, ValueError) as exc:  # ragged nested lists
        raise InputTypeError(
            f"`{name}` must be a numeric array, got {type(x).__name__} that NumPy cannot read: {exc}") from None
    kind = arr.dtype.kind
    if kind in "iuf":
        return arr.astype(np.float64, copy=True)
    if kind == "O":
        if any(v is None for v in arr.flat):  # NumPy would turn None into NaN
            raise InputTypeError(f"`{name}` must be a numeric array, got None entries")
        try:
            return arr.astype(np.float64)
        except (TypeError, ValueError, OverflowError) as exc:
            raise InputTypeError(
                f"`{name}` must be a numeric array, got {type(x).__name__} with non-numeric entries: {exc}") from None
    what = {"b": "booleans", "c": "complex numbers (the imaginary part would be lost)", "U": "strings",
            "S": "bytes", "M": "datetimes (convert to seconds first)", "m": "timedeltas (convert to seconds first)"}
    raise InputTypeError(f"`{name}` must be a real numeric array, got {what.get(kind, f'dtype {arr.dtype}')}")


def format_time(t: float) -> str:
    """A time on a log's clock for a message, to the microsecond whatever its size (``0.45``,
    ``658938.984858``): a clock far from zero keeps its milliseconds, which ``:.6g`` would drop."""
    t = float(t)
    return f"{t:.6f}".rstrip("0").rstrip(".") if math.isfinite(t) else repr(t)


def format_row(row: np.ndarray) -> str:
    """One sample for a message: ``(D,)`` as ``[a, b, c]``, a scalar or ``(1,)`` as ``a`` (6 digits)."""
    row = np.atleast_1d(row)
    return "[" + ", ".join(f"{v:.6g}" for v in row) + "]" if row.size > 1 else f"{row[0]:.6g}"


def check_finite_rows(arr: np.ndarray, name: str, hint: str = "") -> None:
    """Raise :class:`InputValueError` naming the first row of ``arr`` (``(N, ...)``) with NaN/Inf.

    ``hint`` is appended to the message (e.g. how to repair the input).
    """
    bad = ~np.isfinite(arr)
    if arr.ndim > 1:
        bad = bad.any(axis=tuple(range(1, arr.ndim)))
    if bad.any():
        rows = np.flatnonzero(bad)
        i = int(rows[0])
        raise InputValueError(
            f"`{name}` must be finite, got {format_row(arr[i])} at index {i} ({rows.size} non-finite row(s) in all){hint}"
        )


def check_increasing(t: np.ndarray, name: str, hint: str = "") -> None:
    """Raise :class:`InputValueError` naming the first index where ``t`` (``(N,)``) does not increase.

    The message says whether it is a duplicated or an unsorted timestamp; ``hint`` is appended.
    """
    if t.size < 2:
        return
    with np.errstate(over="ignore", invalid="ignore"):
        bad = np.flatnonzero(~(np.diff(t) > 0))
    if bad.size:
        i = int(bad[0]) + 1
        dup = t[i] == t[i - 1]
        raise InputValueError(
            f"`{name}` must be strictly increasing, but {name}[{i}] = {float(t[i])!r} {'==' if dup else '<'} "
            f"{name}[{i - 1}] = {float(t[i - 1])!r} ({'duplicated timestamp' if dup else 'unsorted'}; "
            f"first bad index {i}, {bad.size} in all){hint}"
        )


def check_real(value: Any, name: str) -> float:
    """``float(value)`` for a finite real scalar (Python, NumPy or 0-d tensor), else raise."""
    if isinstance(value, torch.Tensor) and value.numel() == 1 and not value.is_complex():
        value = value.item()
    if isinstance(value, np.ndarray) and value.ndim == 0 and value.dtype.kind in "iuf":
        value = value.item()
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise InputTypeError(f"`{name}` must be a real number, got {type(value).__name__}")
    out = float(value)
    if not math.isfinite(out):
        raise InputValueError(f"`{name}` must be a finite number, got {out}")
    return out


def yaml_mapping(name, folder, argument: str, kind: str) -> tuple:
    """``(path, mapping)``: the YAML file of a configuration given by name (``folder/NAME.yaml``)
    or by a ``.yaml`` path, read as a mapping (an empty file is an empty one).

    Args:
        name: a name or a path.
        folder: where the named ones live (``Path``).
        argument: the argument's name, for the message (``"profile"``, ``"config"``).
        kind: what the file is, for the message (``"camera profile"``, ``"pipeline config"``).

    Raises:
        ConfigError: no such name or file (the message lists the known names), unreadable YAML,
            or not a mapping.
    """
    import yaml
    from pathlib import Path

    path = Path(name)
    if path.suffix not in (".yaml", ".yml"):
        path = Path(folder) / f"{name}.yaml"
    if not path.is_file():
        known = sorted(p.stem for p in Path(folder).glob("*.yaml"))
        raise ConfigError(f"`{argument}` {str(name)!r} not found; known {kind}s: {', '.join(known)} (or a path to a .yaml file)")
    try:
        data = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise ConfigError(f"{kind} {str(path)!r} could not be read: {exc}") from None
    data = {} if data is None else data
    if not isinstance(data, dict):
        raise ConfigError(f"{kind} {str(path)!r} must be a YAML mapping, got {type(data).__name__}")
    return path, data
