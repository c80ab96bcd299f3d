"""markers.trc (issue #27): the take's points as a TRC marker file, written by
motion.formats.trc.format_trc in the conventions' names, millimetres, Y up; read back by the
project's reader, and by the rules Pose2Sim's own TRC reader follows (Pose2Sim/common.py read_trc:
the header's first five lines, the marker names from line 4's every third cell from the third,
the table read tab-separated with line 5 as its header row, the first two columns Frame# and Time,
the unnamed columns dropped)."""
from __future__ import annotations

import numpy as np

from motion.body.full import KEYPOINTS
from motion.formats.trc import format_trc, parse_trc, trc_keypoints


def _take(n=50):
    """The conventions' sixteen points of a person standing 1.5 m tall, swaying, some samples missing."""
    rng = np.random.default_rng(4)
    t = np.arange(n) / 30.0
    base = {"Head": (0, 1.55, 0), "LeftHand": (0.3, 0.9, 0), "RightHand": (-0.3, 0.9, 0), "LeftFoot": (0.1, 0.08, 0),
            "RightFoot": (-0.1, 0.08, 0), "LeftShoulder": (0.18, 1.4, 0), "RightShoulder": (-0.18, 1.4, 0),
            "LeftElbow": (0.25, 1.15, 0), "RightElbow": (-0.25, 1.15, 0), "LeftHip": (0.09, 0.95, 0),
            "RightHip": (-0.09, 0.95, 0), "LeftKnee": (0.1, 0.5, 0), "RightKnee": (-0.1, 0.5, 0),
            "Nose": (0, 1.6, 0.1), "LeftEar": (0.086, 1.55, 0), "RightEar": (-0.086, 1.55, 0)}
    pos = np.array([base[k] for k in KEYPOINTS], float)[None] + 0.01 * rng.standard_normal((n, len(KEYPOINTS), 3))
    pos[:, 0] = 0.5 * (pos[:, KEYPOINTS.index("LeftEar")] + pos[:, KEYPOINTS.index("RightEar")])  # the ears' midpoint
    pos[10:14, KEYPOINTS.index("LeftHand")] = np.nan
    return t, pos


def test_markers_trc_reads_back_with_the_projects_reader():
    t, pos = _take()
    text = format_trc(t, KEYPOINTS, pos, units="mm", up="Y", file_name="markers.trc")
    table = parse_trc(text, "markers.trc")
    assert table.units == "mm" and table.rate == 30.0 and table.markers == KEYPOINTS
    tracks = trc_keypoints(table)          # the conventions' names need no markers= mapping
    assert tuple(tracks.names) == KEYPOINTS
    assert np.allclose(tracks.positions, pos, equal_nan=True, atol=1e-9)
    assert np.isnan(tracks.positions[10:14, 1]).all()


def test_markers_trc_parses_by_pose2sims_rules():
    t, pos = _take()
    lines = format_trc(t, KEYPOINTS, pos, units="mm", up="Y", file_name="markers.trc").split("\n")
    header = lines[:5]
    assert header[0].split("\t")[:2] == ["PathFileType", "4"]
    keys, values = header[1].split("\t"), header[2].split("\t")
    assert keys == ["DataRate", "CameraRate", "NumFrames", "NumMarkers", "Units", "OrigDataRate",
                    "OrigDataStartFrame", "OrigNumFrames"]
    meta = dict(zip(keys, values))
    assert float(meta["DataRate"]) == 30.0 and int(meta["NumFrames"]) == len(t)
    assert int(meta["NumMarkers"]) == len(KEYPOINTS) and meta["Units"] == "mm"
    markers = [m.strip() for m in header[3].split("\t")[2::3] if m.strip()]       # read_trc's rule
    assert markers == list(KEYPOINTS)
    # trc_plot's and trc_mot_filter's: line 4 as a table header (empty cells named "Unnamed: i"),
    # every third column from the third, the last one dropped
    cells = [c or f"Unnamed: {i}" for i, c in enumerate(header[3].split("\t"))]
    assert cells[2::3][:-1] == list(KEYPOINTS)
    columns = header[4].split("\t")                                                # the table's header row
    named = [c for c in columns[2:] if c]
    assert len(named) == 3 * len(markers) and named[:3] == ["X1", "Y1", "Z1"]
    rows = [r.split("\t") for r in lines[5:] if r.strip()]
    # the data rows fill the named columns (the header's one trailing empty column is dropped as unnamed)
    assert len(rows) == len(t) and all(len(r) == 2 + len(named) for r in rows)
    assert [int(r[0]) for r in rows] == list(range(1, len(t) + 1))
    assert np.allclose([float(r[1]) for r in rows], t)
    # millimetres, Y up: the head's Y column is its height
    head_y = np.array([float(r[2 + 1]) for r in rows])
    assert np.allclose(head_y, 1000 * pos[:, 0, 1])
