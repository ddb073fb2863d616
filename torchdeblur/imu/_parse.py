"""What the readers share: text tables with line numbers, per-file stream checks, one log from streams.

Every error names the file and, where there is one, the line and the column.
"""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any, Dict, List, NamedTuple, Optional, Tuple

import numpy as np

from .._check import format_row
from ..errors import ImuFormatError, InputValueError
from .log import DEFAULT_GAP_FACTOR, ImuLog, warn_input
from .timeline import align_streams, repair_index, repair_message

_NS_LIMIT = 2**62  # nanosecond timestamps beyond this (146 years) are refused, so differences fit int64

AXES = ("x", "y", "z")


class Table(NamedTuple):
    """A text table as read: its fields as strings, each row with its line number."""

    source: str
    header: Optional[List[str]]
    lines: np.ndarray  # 1-based line number of each data row
    rows: List[List[str]]
    header_line: int = 0  # 1-based line number of the header row (0: none)


def read_text(path: Path) -> str:
    """The file as UTF-8 text (a BOM dropped); binary files are refused."""
    data = path.read_bytes()
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ImuFormatError(f"{path}: not a UTF-8 text file ({exc.reason} at byte {exc.start})") from None
    if "\x00" in text:
        raise ImuFormatError(f"{path}: not a text file (it holds NUL bytes)")
    return text


def split_fields(line: str, delimiter: Optional[str]) -> List[str]:
    """Fields of one line; ``delimiter=None`` splits on white space and commas alike."""
    if delimiter is None:
        return line.replace(",", " ").split()
    return [f.strip().strip('"').strip() for f in line.split(delimiter)]


def parse_table(source: str, text_lines: List[Tuple[int, str]], delimiter: Optional[str], header: bool,
                 skip_comments: bool = False) -> Table:
    """Split numbered lines into fields; every data row must have as many fields as the first."""
    rows: List[List[str]] = []
    lines: List[int] = []
    head: Optional[List[str]] = None
    head_ln = 0
    width = None
    for ln, raw in text_lines:
        line = raw.strip()
        if not line or (skip_comments and line.startswith("#")):
            continue
        fields = split_fields(line, delimiter)
        if header and head is None:
            head, head_ln = [f.lower() for f in fields], ln
            width = len(head)
            continue
        if width is None:
            width = len(fields)
        if len(fields) != width:
            expect = f" ({', '.join(head)})" if head else ""
            raise ImuFormatError(
                f"{source}, line {ln}: expected {width} fields{expect}, got {len(fields)} "
                f"({'truncated row?' if len(fields) < width else 'extra fields?'})"
            )
        rows.append(fields)
        lines.append(ln)
    if header and head is None:
        raise ImuFormatError(f"{source}: empty file (no header row)")
    if not rows:
        raise ImuFormatError(f"{source}: no data rows{' after the header' if header else ''} (empty file?)")
    return Table(source, head, np.asarray(lines, dtype=np.int64), rows, head_ln)


def numbered_lines(text: str, start: int = 1) -> List[Tuple[int, str]]:
    """``(line number, line)`` pairs, whatever the line endings."""
    return list(enumerate(text.replace("\r\n", "\n").replace("\r", "\n").split("\n"), start=start))


def floats(table: Table, j: int, label: str) -> np.ndarray:
    """Column ``j`` as float64; an unparsable entry raises naming the line and column."""
    tokens = [row[j] for row in table.rows]
    try:
        return np.asarray(tokens, dtype=np.float64)
    except (ValueError, OverflowError):
        pass
    out = np.empty(len(tokens))
    for i, tok in enumerate(tokens):
        try:
            out[i] = float(tok)
        except (ValueError, OverflowError):
            what = "empty value" if not tok else f"{tok[:40]!r} is not a number"
            raise ImuFormatError(f"{table.source}, line {table.lines[i]}, column {label!r}: {what}") from None
    return out


_INT_RE = re.compile(r"[+-]?\d+")


def nanoseconds(table: Table, j: int, label: str) -> np.ndarray:
    """Column ``j`` as int64 nanoseconds (integers, or floats such as ``1.2E15``)."""
    tokens = [row[j] for row in table.rows]
    out = np.empty(len(tokens), dtype=np.int64)
    for i, tok in enumerate(tokens):
        try:
            v = int(tok) if _INT_RE.fullmatch(tok) else float(tok)
        except (ValueError, OverflowError):
            what = "empty value" if not tok else f"{tok[:40]!r} is not a number"
            raise ImuFormatError(f"{table.source}, line {table.lines[i]}, column {label!r}: {what}") from None
        if not (isinstance(v, int) or math.isfinite(v)) or not -_NS_LIMIT < v < _NS_LIMIT:
            raise ImuFormatError(
                f"{table.source}, line {table.lines[i]}, column {label!r}: timestamp {tok[:40]!r} is out of range "
                f"for nanoseconds (|t| < 2**62)")
        if isinstance(v, float) and v != round(v) and abs(v) < 1e12:
            raise ImuFormatError(
                f"{table.source}, line {table.lines[i]}, column {label!r}: {tok[:40]!r} is not a whole number of "
                "nanoseconds (is this column in seconds?)")
        out[i] = int(round(v))
    return out


def vectors(table: Table, cols: List[int], labels: List[str]) -> np.ndarray:
    """Columns ``cols`` (three) as one ``(rows, 3)`` float64 array; errors name ``labels``."""
    return np.stack([floats(table, j, lab) for j, lab in zip(cols, labels)], axis=1)


def columns_by_name(table: Table, wanted: Dict[str, List[str]], required: Tuple[str, ...]) -> Dict[str, List[int]]:
    """Map each group (e.g. ``"gyro": ["gyro_x", "gyro_y", "gyro_z"]``) to its column indices."""
    head = table.header or []
    seen: Dict[str, int] = {}
    for j, name in enumerate(head):
        if name in seen:
            raise ImuFormatError(f"{table.source}, line {table.header_line}: column {name!r} appears twice "
                                 f"(columns {seen[name] + 1} and {j + 1})")
        seen[name] = j
    found: Dict[str, List[int]] = {}
    for group, names in wanted.items():
        present = [n for n in names if n in seen]
        if not present and group not in required:
            continue
        missing = [n for n in names if n not in seen]
        if missing:
            raise ImuFormatError(
                f"{table.source}: missing column(s) {', '.join(repr(m) for m in missing)} in the header; found "
                f"{', '.join(repr(h) for h in head)}")
        found[group] = [seen[n] for n in names]
    return found


class Stream(NamedTuple):
    """One sensor's samples as read from its file, before alignment."""

    time: np.ndarray  # (M,) seconds relative to the reader's origin
    values: np.ndarray  # (M, 3)
    source: str  # file (and variable) it came from
    lines: Optional[np.ndarray]  # 1-based line numbers, or None (then 0-based sample indices)


def _where(s: Stream, i: int) -> str:
    return f"{s.source}, line {int(s.lines[i])}" if s.lines is not None else f"{s.source}, sample {i}"


def checked(s: Stream, name: str, repair: bool) -> Stream:
    """Check a stream as read from its file (errors name the line), or repair it with a warning."""
    if s.time.size == 0:
        raise ImuFormatError(f"{s.source}: no samples")
    if repair:
        idx, counts = repair_index(s.time, [s.values])
        if idx.size == 0:
            raise ImuFormatError(
                f"{s.source}: no valid sample remains after dropping {counts['nonfinite']} row(s) with NaN/Inf")
        msg = repair_message(f"read_imu(repair=True), {s.source} ({name})", counts)
        if msg:
            warn_input(msg, stacklevel=4)
        return Stream(s.time[idx], s.values[idx], s.source, None if s.lines is None else s.lines[idx])
    bad = ~(np.isfinite(s.time) & np.isfinite(s.values).all(axis=1))
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise ImuFormatError(
            f"{_where(s, i)}: non-finite {name} sample (time {s.time[i]:.6g}, values {format_row(s.values[i])}); "
            f"{int(bad.sum())} such row(s) in all; pass repair=True to drop them")
    with np.errstate(over="ignore", invalid="ignore"):
        step = np.flatnonzero(~(np.diff(s.time) > 0))
    if step.size:
        i = int(step[0]) + 1
        dup = s.time[i] == s.time[i - 1]
        prev = f"line {int(s.lines[i - 1])}" if s.lines is not None else f"sample {i - 1}"
        raise ImuFormatError(
            f"{_where(s, i)}: timestamp is {'the same as' if dup else 'before'} that of {prev} "
            f"({'duplicated' if dup else 'unsorted'}; {step.size} such step(s) in all); pass repair=True to sort the "
            "samples and drop duplicates")
    return s


def build_log(streams: Dict[str, Stream], meta: Dict[str, Any], origin_s: float = 0.0,
              origin_ns: Optional[int] = None) -> ImuLog:
    """Align the streams on the gyro timeline and keep the file's clock: ``time = origin_s + t``.

    The streams' times ``t`` are seconds from ``origin_s`` (``origin_ns`` for nanosecond clocks,
    whose differences stay exact in :attr:`ImuLog.elapsed`); nothing is re-based.
    ``meta["time_origin"]`` records the first sample's time on that clock (``time_origin_ns``
    too for nanosecond clocks).
    """
    gyro = streams["gyro"]
    others = {k: (s.time, s.values) for k, s in streams.items() if k != "gyro" and s is not None}
    try:
        t, w, values, info = align_streams(gyro.time, gyro.values, others, DEFAULT_GAP_FACTOR)
    except InputValueError as exc:
        raise ImuFormatError(f"{meta.get('source', 'IMU log')}: {exc}") from None
    t0 = float(t[0])
    meta = dict(meta)
    meta["time_origin"] = origin_s + t0
    if origin_ns is not None:
        meta["time_origin_ns"] = int(origin_ns + round(t0 * 1e9))
    meta["raw_samples"] = {k: int(s.time.size) for k, s in streams.items() if s is not None}
    if "accel" not in streams and "gravity" not in streams:
        meta["accel_convention"] = None
    meta["alignment"] = {"cropped": info["cropped"], "dropped_in_gaps": info["dropped_in_gaps"]}
    arrays = dict(gyro=w, accel=values.get("accel"), gravity=values.get("gravity"), meta=meta)
    try:  # a clock far from zero can merge samples in float64
        if origin_ns is None:  # the times as written (ImuLog counts its elapsed seconds from the first)
            return ImuLog(origin_s + t if origin_s else t, **arrays)
        return ImuLog.from_elapsed(origin_s, t, **arrays)
    except InputValueError as exc:
        raise ImuFormatError(f"{meta.get('source', 'IMU log')}: {exc}") from None


def ns_streams(raw: Dict[str, Tuple[np.ndarray, np.ndarray, str, np.ndarray]]) -> Tuple[Dict[str, Stream], int]:
    """int64-ns streams ``(M,)`` to float seconds relative to the earliest first sample (exact differences).

    Returns:
        the streams by name, and that earliest sample in nanoseconds.
    """
    origin_ns = min(int(v[0].min()) for v in raw.values())
    out = {k: Stream((t - origin_ns).astype(np.float64) * 1e-9, x, src, ln) for k, (t, x, src, ln) in raw.items()}
    return out, origin_ns


def files_by_lower_name(folder: Path) -> Dict[str, Path]:
    """The files of ``folder`` by lower-case name (loggers differ in capitalisation)."""
    return {p.name.lower(): p for p in folder.iterdir() if p.is_file()}


def first_token(line: str) -> str:
    """The first field of ``line`` (white space or commas), ``""`` for a blank line."""
    fields = split_fields(line.strip(), None)
    return fields[0] if fields else ""


def looks_numeric(token: str) -> bool:
    """Whether ``float(token)`` parses."""
    try:
        float(token)
        return True
    except ValueError:
        return False
