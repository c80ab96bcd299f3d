"""The project's CSV tables as text <-> arrays: positions (the paper's columns, and the whole-body
points' triples after them), joint angles, and the feet's contacts (written only).

Parsing is strict and names the place of every problem (`TableError`: source, line, column): a
missing column, a column read twice, half a point's triple, text in a number, a non-monotonic
time. A missing value is an empty cell or `nan`; `inf` is not a value either, so it too becomes
missing and is counted in `nonfinite`.
"""
from __future__ import annotations

import csv
import io
from dataclasses import dataclass

import numpy as np

from motion.body.model import JOINT_COLUMNS, POSITION_COLUMNS
from motion.formats.keypoints import (ALL_KEYPOINTS, WHOLE_BODY_POINTS, KeypointTracks, keypoint_columns, keypoint_tracks,
                                      order_keypoints)


class TableError(ValueError):
    def __init__(self, reason: str, source: str, line: int | None = None, column: str | None = None):
        self.reason, self.source, self.line, self.column = reason, source, line, column
        where = source + (f":{line}" if line is not None else "") + (f" column {column}" if column else "")
        super().__init__(f"{where}: {reason}")


@dataclass
class Table:
    times: np.ndarray       # (N,)
    values: np.ndarray      # (N, C) float64, NaN where missing
    columns: tuple
    nonfinite: int = 0      # cells that held inf/-inf (now NaN)


def _header(text: str, source: str) -> list[str]:
    try:
        header = next(csv.reader(io.StringIO(text)))
    except StopIteration:
        raise TableError("the file is empty (expected a header row)", source, 1) from None
    return [h.strip() for h in header]


def _check_unique(header: list[str], columns, source: str) -> None:
    """A column the table reads may be named only once (which one would be meant?)."""
    for c in columns:
        at = [i + 1 for i, h in enumerate(header) if h == c]
        if len(at) > 1:
            raise TableError(f"the header names {c} {len(at)} times (columns {', '.join(map(str, at))})",
                             source, 1, c)


def parse_table(text: str, columns: tuple, source: str = "<csv>") -> Table:
    """Parse a CSV with a header `time, *columns` (extra columns are ignored, order is free)."""
    reader = csv.reader(io.StringIO(text))
    header = _header(text, source)
    next(reader)
    want = ("time",) + tuple(columns)
    missing = [c for c in want if c not in header]
    if missing:
        raise TableError(f"missing column(s) {missing} in the header", source, 1)
    _check_unique(header, want, source)
    idx = [header.index(c) for c in want]
    times, rows, nonfinite = [], [], 0
    for lineno, row in enumerate(reader, start=2):
        if not row or all(not c.strip() for c in row):
            continue
        if len(row) < len(header):
            raise TableError(f"{len(row)} cells, the header has {len(header)}", source, lineno)
        vals = []
        for c, i in zip(want, idx):
            cell = row[i].strip()
            if cell == "" or cell.lower() == "nan":
                v = float("nan")
            else:
                try:
                    v = float(cell)
                except ValueError:
                    raise TableError(f"{cell[:30]!r} is not a number", source, lineno, c) from None
                if not np.isfinite(v):
                    nonfinite += 1
                    v = float("nan")
            vals.append(v)
        if not np.isfinite(vals[0]):
            raise TableError("time is missing", source, lineno, "time")
        if times and vals[0] <= times[-1]:
            raise TableError(f"time {vals[0]} does not increase (previous row {times[-1]})", source, lineno, "time")
        times.append(vals[0])
        rows.append(vals[1:])
    if not rows:
        raise TableError("no data rows", source, 2)
    return Table(np.asarray(times), np.asarray(rows, dtype=np.float64), tuple(columns), nonfinite)


def parse_positions_csv(text: str, source: str = "<csv>") -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """-> times (N,), positions (N,5,3) with NaN where missing, valid (N,5), count of inf cells."""
    t = parse_table(text, POSITION_COLUMNS, source)
    pos = t.values.reshape(-1, 5, 3)
    valid = np.isfinite(pos).all(axis=2)
    pos = np.where(valid[..., None], pos, np.nan)
    return t.times, pos, valid, t.nonfinite


def parse_keypoints_csv(text: str, source: str = "<csv>") -> KeypointTracks:
    """A positions CSV with any whole triples of the whole-body points after the paper's fifteen
    columns (``LeftShoulderX, LeftShoulderY, LeftShoulderZ``, ...): the five end-effectors, then the
    points carried in the conventions' order. A five-point CSV gives the five (the seed's body).
    A keypoint column named twice, or a point with one or two of its three columns, is an error
    naming the file, line 1 and the column."""
    header = _header(text, source)
    _check_unique(header, ("time",) + keypoint_columns(ALL_KEYPOINTS), source)
    carried = []
    for point in WHOLE_BODY_POINTS:
        cols = keypoint_columns((point,))
        have = [c for c in cols if c in header]
        if have and len(have) < 3:
            lack = [c for c in cols if c not in have]
            at = ", ".join(str(header.index(c) + 1) for c in have)
            raise TableError(f"half a point: {', '.join(have)} (column{'s' if len(have) > 1 else ''} {at}) without "
                             f"{', '.join(lack)}; a point needs all three of X, Y, Z", source, 1, lack[0])
        if have:
            carried.append(point)
    names = order_keypoints(carried)
    t = parse_table(text, keypoint_columns(names), source)
    return keypoint_tracks(source, t.times, names, t.values.reshape(len(t.times), len(names), 3), t.nonfinite)


def parse_joints_csv(text: str, source: str = "<csv>") -> tuple[np.ndarray, np.ndarray]:
    """-> times (N,), joints (N,15) in JOINT_COLUMNS units, NaN where missing."""
    t = parse_table(text, JOINT_COLUMNS, source)
    return t.times, t.values


def format_table(times: np.ndarray, values: np.ndarray, columns: tuple) -> str:
    """CSV text with a header; NaN written as an empty cell; full float64 precision (repr)."""
    out = io.StringIO()
    out.write(",".join(("time",) + tuple(columns)) + "\n")
    vals = np.asarray(values, dtype=np.float64).reshape(len(times), -1)
    for t, row in zip(np.asarray(times, dtype=np.float64), vals):
        out.write(repr(float(t)) + "," + ",".join("" if not np.isfinite(v) else repr(float(v)) for v in row) + "\n")
    return out.getvalue()


def format_positions_csv(times, positions) -> str:
    return format_table(times, np.asarray(positions).reshape(len(times), 15), POSITION_COLUMNS)


def format_keypoints_csv(times, names, positions) -> str:
    """A positions CSV of the named points (the five effectors first, then whole-body points)."""
    return format_table(times, np.asarray(positions).reshape(len(times), 3 * len(names)), keypoint_columns(names))


def format_joints_csv(times, joints) -> str:
    return format_table(times, joints, JOINT_COLUMNS)


def format_contacts_csv(times, planted, known) -> str:
    """contacts.csv: time, LeftFoot, RightFoot, 1 where the foot is planted (`planted` (N, 2)), 0 where
    it is not, an empty cell where it is not known (`known` (N, 2); None: no foot known)."""
    lines = ["time,LeftFoot,RightFoot"]
    for k in range(len(times)):
        cells = ["" if known is None or not known[k, f] else str(int(planted[k, f])) for f in range(2)]
        lines.append(repr(float(times[k])) + "," + ",".join(cells))
    return "\n".join(lines) + "\n"
