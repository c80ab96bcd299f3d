"""TRC marker files (OpenSim's format, written by Pose2Sim) read into the whole body's named points,
and written (``format_trc``, Pose2Sim's layout).

Text in, arrays out: the caller reads the file. ``parse_trc`` reads the format: tab-separated,

    PathFileType  4  (X/Y/Z)  name.trc
    DataRate  CameraRate  NumFrames  NumMarkers  Units  OrigDataRate  OrigDataStartFrame  OrigNumFrames
    60  60  100  22  m  60  0  100
    Frame#  Time  Nose  <tab><tab>  LEar  ...       (each name above its X column)
    <tab><tab>  X1  Y1  Z1  X2  Y2  Z2 ...
    (an optional blank line, then one row a frame: frame number, time, X Y Z per marker)

a missing marker being empty cells (or ``nan``). ``trc_keypoints`` turns it into
``motion.formats.keypoints.KeypointTracks``:

- Names. Markers are matched whatever their case and separators: Pose2Sim's HALPE/COCO/BODY_25/
  BlazePose names (``LShoulder``, ``RWrist``, ``LAnkle``, ``Nose``, ``LEar``; ``left_shoulder``),
  OpenSim-style sided names (``L.Shoulder``, ``r_knee``, ``RHJC``) and joint centres as the midpoint
  of a lateral and a medial marker (``R.Knee.Lat`` + ``R.Knee.Med``; the marker augmenter's
  ``r_knee_study`` + ``r_mknee_study``), which win over a single marker; last, the conventions' own
  ``LeftHand``/``LeftFoot`` (the wrist and the ankle: the project's markers.trc). The augmenter's ``_study``
  markers count only for a point no other marker gives (Pose2Sim's augmented TRC keeps the
  detector's keypoints beside them). ``markers=`` (``ROLE=MARKER`` or ``ROLE=MARKER+MARKER``) names
  any point outright. Hands are the wrists, feet the ankles; the Head is the midpoint of the ears
  (the conventions' markerless head), or a ``Head`` marker where the file has no ears. A file
  without the five end-effectors is an error listing the markers it has.
- Units. The header's ``Units`` (m, cm or mm) turns the values to metres; a head standing less
  than 0.3 m or more than 3 m above the ankles (median) is an error: the Units or the up axis are wrong.
- Up. The TRC header does not say which axis is up: OpenSim's files and Pose2Sim's are Y-up
  (Pose2Sim turns its Z-up lab frame with X->Z, Y->X, Z->Y before writing), other labs write Z-up.
  ``up="auto"`` takes the axis along which the head stands farthest above the ankles (median over
  the take; it must be at least twice any other axis) and turns it to +Y with a proper rotation
  (Z-up: Pose2Sim's own X->Z, Y->X, Z->Y). Heading and floor are left as the file has them (the
  scaler turns the take with ``heading: auto``).
"""
from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from motion.body.model import EFFECTORS
from motion.formats.keypoints import ALL_KEYPOINTS as KEYPOINTS
from motion.formats.keypoints import KeypointTracks, keypoint_tracks

UNITS_M = {"m": 1.0, "cm": 0.01, "mm": 0.001}
UP_AXES = ("auto", "X", "Y", "Z", "-X", "-Y", "-Z")
# The head's median height above the ankles that a person's take can have (a crouch to a tall
# adult, generously): outside it the file's Units or its up axis are wrong.
PERSON_HEAD_ABOVE_ANKLES_M = (0.3, 3.0)

# Per whole-body part, the marker names that give it (normalised: lower case, no separators), a
# tuple of several being averaged; tried in order, so a lateral+medial pair wins over one marker.
_SIDED_PARTS = {
    "Shoulder": (("shoulder",), ("acromion",), ("acromium",)),
    "Elbow": (("lelbow", "melbow"), ("elbowlat", "elbowmed"), ("elbow",)),
    "Hand": (("lwrist", "mwrist"), ("wristlat", "wristmed"), ("wrist",), ("hand",)),
    "Hip": (("hjc",), ("hipjc",), ("hip",)),
    "Knee": (("knee", "mknee"), ("kneelat", "kneemed"), ("knee",)),
    "Foot": (("ankle", "mankle"), ("anklelat", "anklemed"), ("ankle",), ("foot",)),
    "Ear": (("ear",),),
    "Heel": (("heel",), ("cal",)),
    "Toe": (("bigtoe",), ("footindex",), ("toe",)),
}
_SIDES = {"Left": ("l", "left"), "Right": ("r", "right")}
_UNSIDED = {"Nose": (("nose",),), "Head": (("head",),)}


class TrcError(ValueError):
    """A TRC text that cannot be used; the message names the source, the line and the problem."""


@dataclass(frozen=True)
class TrcTable:
    """A TRC file's markers as written: file units, the file's axes."""

    source: str
    rate: float                # DataRate (frames per second), NaN if not given
    units: str                 # as the header says
    markers: tuple             # (M,) names
    times: np.ndarray          # (N,) seconds
    positions: np.ndarray      # (N, M, 3) file units, NaN where missing


_AUGMENTED = "study"   # the suffix of the marker augmenter's markers (Pose2Sim, OpenCap)


def _key(name: str) -> tuple[str, bool]:
    """A marker name compared whatever its case and separators, without the augmenter's suffix, and
    whether it had that suffix."""
    key = re.sub(r"[\s._:|-]", "", name).lower()
    augmented = key.endswith(_AUGMENTED) and len(key) > len(_AUGMENTED)
    return (key[: -len(_AUGMENTED)] if augmented else key), augmented


def _number(cell: str, source: str, line: int, what: str) -> float:
    cell = cell.strip()
    if cell == "" or cell.lower() == "nan":
        return float("nan")
    try:
        v = float(cell)
    except ValueError:
        raise TrcError(f"{source}, line {line}, {what}: {cell[:30]!r} is not a number") from None
    return v if np.isfinite(v) else float("nan")


def parse_trc(text: str, source: str = "<trc>") -> TrcTable:
    """Parse TRC text (see the module docstring); errors name the source, the line and the column."""
    lines = text.splitlines()
    if not lines or not lines[0].startswith("PathFileType"):
        raise TrcError(f"{source}, line 1: not a TRC file (the first line must start with PathFileType)")
    if len(lines) < 5:
        raise TrcError(f"{source}, line {len(lines)}: the file ends inside the header (5 lines expected)")
    keys = [k.strip() for k in lines[1].split("\t")]
    values = [v.strip() for v in lines[2].split("\t")]
    header = dict(zip(keys, values))
    units = header.get("Units", "")
    if units.lower() not in UNITS_M:
        raise TrcError(f"{source}, line 3, Units: {units!r} is not one of {', '.join(UNITS_M)}"
                       + ("" if "Units" in keys else " (line 2 names no Units column)"))
    rate = _number(header.get("DataRate", ""), source, 3, "DataRate")
    cells = lines[3].split("\t")
    if len(cells) < 3 or cells[0].strip() != "Frame#" or cells[1].strip() != "Time":
        raise TrcError(f"{source}, line 4: expected the tab-separated marker row 'Frame#, Time, names...', "
                       f"found {lines[3][:40]!r}")
    markers, columns = [], []
    for i, c in enumerate(cells[2:]):
        name = c.strip()
        if not name:
            continue
        if name in markers:
            raise TrcError(f"{source}, line 4: marker {name!r} is named twice")
        markers.append(name)
        columns.append(2 + i)
    if not markers:
        raise TrcError(f"{source}, line 4: no marker names")
    declared = header.get("NumMarkers", "")
    if declared.isdigit() and int(declared) != len(markers):
        raise TrcError(f"{source}, line 3, NumMarkers: the header says {declared}, line 4 names {len(markers)} "
                       f"markers")
    # The cells converted all at once (one C loop); a cell that is not a number is then found cell by
    # cell, only to name it.
    take = [1] + [c + a for c in columns for a in range(3)]
    width = max(take) + 1
    rows, at = [], []
    for lineno, raw in enumerate(lines[5:], start=6):
        if not raw.strip():
            continue
        cells = [c.strip() or "nan" for c in raw.split("\t")[:width]]
        rows.append(cells + ["nan"] * (width - len(cells)))
        at.append(lineno)
    if not rows:
        raise TrcError(f"{source}, line {len(lines)}: no data rows")
    cells = np.array(rows)[:, take]
    try:
        values = cells.astype(np.float64)
    except ValueError:
        what = ["Time"] + [f"{m} {a}" for m in markers for a in "XYZ"]
        for row, lineno in zip(cells, at):
            for cell, w in zip(row, what):
                _number(cell, source, lineno, w)
        raise
    values[~np.isfinite(values)] = np.nan
    times = values[:, 0]
    if np.isnan(times).any():
        raise TrcError(f"{source}, line {at[int(np.flatnonzero(np.isnan(times))[0])]}, Time: missing")
    back = np.flatnonzero(np.diff(times) <= 0)
    if back.size:
        k = int(back[0]) + 1
        raise TrcError(f"{source}, line {at[k]}, Time: {times[k]} does not increase (previous row {times[k - 1]})")
    return TrcTable(source, rate, units, tuple(markers), times, values[:, 1:].reshape(len(at), len(markers), 3))


def _candidates(point: str) -> tuple[tuple[str, ...], ...]:
    """The normalised marker-name tuples that give a point (or the Head), best first."""
    if point in _UNSIDED:
        return _UNSIDED[point]
    side = "Left" if point.startswith("Left") else "Right"
    out = []
    for alt in _SIDED_PARTS[point.removeprefix(side)]:
        for t in _SIDES[side]:
            out.append(tuple(t + k for k in alt))
            out.append(tuple(k + t for k in alt))
    return tuple(out)


def _explicit(spec: str, table: TrcTable, point: str, where: str) -> tuple[str, ...]:
    names = tuple(n.strip() for n in spec.split("+"))
    for n in names:
        if n not in table.markers:
            raise TrcError(f"{table.source}: {where}: {point}={spec}: the file has no marker {n!r}; its markers: "
                           f"{', '.join(table.markers)}")
    return names


def find_markers(table: TrcTable, markers: dict | None = None, where: str = "markers") -> dict:
    """{point: marker names averaged} for each of KEYPOINTS (and ``Head``) the file has markers for.

    The detector's own keypoints win over the augmenter's ``_study`` markers where a file has both
    (Pose2Sim's augmented TRC keeps its keypoints beside them): the study markers are tried only for
    a point no plain marker gives."""
    tiers: tuple[dict, dict] = ({}, {})     # plain markers, augmented ones: key -> names
    for m in table.markers:
        key, augmented = _key(m)
        tiers[augmented].setdefault(key, []).append(m)
    found = {}
    for point in ("Head",) + KEYPOINTS[1:]:
        if markers and point in markers:
            found[point] = _explicit(markers[point], table, point, where)
            continue
        for by_key in tiers:
            hits = next((h for h in ([by_key.get(k, []) for k in alt] for alt in _candidates(point)) if all(h)), None)
            if hits is None:
                continue
            twice = [h for h in hits if len(h) > 1]
            if twice:
                raise TrcError(f"{table.source}: markers {' and '.join(twice[0])} both read as {point}; "
                               f"name it with {where}={point}=MARKER")
            found[point] = tuple(h[0] for h in hits)
            break
    return found


def _up_rotation(up: str) -> np.ndarray:
    """The proper rotation taking the file's signed ``up`` axis to +Y (rows: new axes in file axes)."""
    axis = "XYZ".index(up[-1])
    # Cyclic permutations keep handedness: Z-up -> new (X, Y, Z) = old (Y, Z, X), Pose2Sim's turn.
    rot = np.eye(3)[[(axis + 2) % 3, axis, (axis + 1) % 3]]
    if up.startswith("-"):
        rot = np.diag([-1.0, -1.0, 1.0]) @ rot   # half a turn about Z: down becomes up
    return rot


def _decide_up(head: np.ndarray, feet: np.ndarray, source: str) -> str:
    rise = np.nanmedian(head - np.nanmean(feet, axis=1), axis=0)   # (3,) metres along the file's axes
    if not np.isfinite(rise).all():
        raise TrcError(f"{source}: cannot tell which axis is up (no frame with the head and a foot); set up=Y or up=Z")
    order = np.argsort(-np.abs(rise))
    if abs(rise[order[0]]) < 2.0 * abs(rise[order[1]]):
        raise TrcError(f"{source}: cannot tell which axis is up (head above the ankles by {np.round(rise, 3)} "
                       f"along X, Y, Z); set up=Y or up=Z")
    return ("-" if rise[order[0]] < 0 else "") + "XYZ"[order[0]]


def trc_keypoints(table: TrcTable, markers: dict | None = None, up: str = "auto",
                  where: str = "markers") -> KeypointTracks:
    """The file's whole-body points in the conventions' world frame: metres, +Y up (see the module
    docstring). ``markers``: {point: "MARKER" or "MARKER+MARKER"} for names the matcher does not know."""
    if up not in UP_AXES:
        raise TrcError(f"{table.source}: up={up!r}: expected one of {', '.join(UP_AXES)}")
    found = find_markers(table, markers, where)
    notes = []
    if not (markers and "Head" in markers):
        if "LeftEar" in found and "RightEar" in found:
            found["Head"] = found["LeftEar"] + found["RightEar"]
        elif "Head" in found:
            notes.append(f"{table.source}: no ears: the Head is the marker {found['Head'][0]!r}")
    lack = [p for p in EFFECTORS if p not in found]
    if lack:
        raise TrcError(f"{table.source}: unknown marker names: no marker for {', '.join(lack)} (hands are the "
                       f"wrists, feet the ankles, the head the ears' midpoint, as Pose2Sim names them: LWrist, "
                       f"RWrist, LAnkle, RAnkle, LEar, REar). The file's markers: {', '.join(table.markers)}. "
                       f"Name them with {where}=POINT=MARKER,... (e.g. LeftHand=L_wrist)")
    index = {m: i for i, m in enumerate(table.markers)}
    names = tuple(p for p in KEYPOINTS if p in found)
    pos = np.stack([table.positions[:, [index[m] for m in found[p]]].mean(axis=1) for p in names], axis=1)
    pos = pos * UNITS_M[table.units.lower()]
    if up == "auto":
        up = _decide_up(pos[:, 0], pos[:, 3:5], table.source)
        notes.append(f"{table.source}: +{up.lstrip('-')} is {'down' if up.startswith('-') else 'up'} "
                     f"(the head stands above the ankles along it); turned to +Y")
    pos = pos @ _up_rotation(up).T
    rise = np.nanmedian(pos[:, 0, 1] - np.nanmean(pos[:, 3:5, 1], axis=1))
    if np.isfinite(rise) and not PERSON_HEAD_ABOVE_ANKLES_M[0] <= rise <= PERSON_HEAD_ABOVE_ANKLES_M[1]:
        raise TrcError(f"{table.source}: with Units {table.units} and +{up.lstrip('-')} "
                       f"{'down' if up.startswith('-') else 'up'} the head stands {rise:.3g} m above the ankles, "
                       f"not a person's {PERSON_HEAD_ABOVE_ANKLES_M[0]}-{PERSON_HEAD_ABOVE_ANKLES_M[1]} m: "
                       f"are the header's Units and the up axis right?")
    lack = [p for p in KEYPOINTS[5:] if p not in found]
    if lack:
        notes.append(f"{table.source}: no marker for {', '.join(lack)}")
    notes.append(f"{table.source}: points from markers "
                 + ", ".join(f"{p}={'+'.join(found[p])}" for p in names))
    return keypoint_tracks(table.source, table.times, names, pos, notes=notes)



def format_trc(times, names, positions, units: str = "m", up: str = "Y", file_name: str = "points.trc") -> str:
    """TRC text of named points over time, laid out as Pose2Sim's make_trc writes it (the header's
    five lines, the names above their X columns, then Frame# from 1, Time, X Y Z per marker): what
    OpenSim's TRC reader and Pose2Sim's utilities (pandas, tab-separated, the names from line 4's
    every third cell, the data from line 5 on) parse. The sinks write the take's markers.trc with it
    (millimetres, Y up).

    ``positions`` (N, M, 3) in the conventions' world frame (metres, +Y up), NaN = missing (empty
    cells); ``units`` m, cm or mm; ``up`` the file's up axis (``Z``: a Z-up lab's frame, the turn
    that ``trc_keypoints(up="Z")`` undoes).
    """
    times = np.asarray(times, dtype=np.float64)
    names = list(names)
    if units not in UNITS_M or up not in UP_AXES[1:]:
        raise ValueError(f"format_trc: units {units!r} (one of {', '.join(UNITS_M)}), up {up!r} "
                         f"(one of {', '.join(UP_AXES[1:])})")
    pos = np.asarray(positions, dtype=np.float64) @ _up_rotation(up) / UNITS_M[units]
    n, m = pos.shape[:2]
    rate = (n - 1) / (times[-1] - times[0]) if n > 1 else 0.0
    lines = [f"PathFileType\t4\t(X/Y/Z)\t{file_name}",
             "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames",
             "\t".join(map(str, [rate, rate, n, m, units, rate, 0, n])),
             # the trailing tabs as make_trc writes them: Pose2Sim's utilities (trc_plot, trc_mot_filter)
             # take line 4's every third cell from the third and drop the last, an empty one
             "Frame#\tTime\t" + "\t\t\t".join(names) + "\t\t\t",
             "\t\t" + "\t".join(f"X{i + 1}\tY{i + 1}\tZ{i + 1}" for i in range(m)) + "\t"]
    for k in range(n):
        cells = ["" if not np.isfinite(v) else repr(float(v)) for v in pos[k].ravel()]
        lines.append("\t".join([str(k + 1), repr(float(times[k]))] + cells))
    return "\n".join(lines) + "\n"
