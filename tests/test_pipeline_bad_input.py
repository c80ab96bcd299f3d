"""Bad input to the positions path: a clear error naming the place, and the graph goes on.

A positions file that cannot be used (a missing column, text in a number, a time that does not
increase, a BVH that does not parse, no file at all) makes the source fail with the file, line and
column in its log and end its stream, so every other node finishes; a NaN or inf value is a
missing sample, marked invalid and counted, and the run completes. Frames whose values are not
finite, and malformed wire messages, reaching a node in the middle of the graph, are handled there.
"""
from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from bus.harness import feed_edge
from motion.formats.bvh import clip_effector_tracks, parse_bvh
from motion.body.model import POSITION_COLUMNS
from motion.formats.tables import format_positions_csv
from msgs import Flag
from msgs.codec import topic_frame
from nodes.common import effector_frame
from tests.conftest import ROOT

GRAPH = ROOT / "graphs" / "positions.yaml"
HEADER = "time," + ",".join(POSITION_COLUMNS)


def rows(n, start=0.0):
    return [",".join([repr(start + i / 120)] + ["0.5"] * 15) for i in range(n)]


def source_run(path):
    return feed_edge(GRAPH, "source", {}, params={"path": str(path)})


@pytest.mark.parametrize("name, text, where", [
    ("missing_column.csv", HEADER.replace(",LeftFootZ", "") + "\n" + "\n".join(r[:r.rindex(",")] for r in rows(5)),
     ["missing_column.csv:1", "LeftFootZ"]),
    ("text.csv", "\n".join([HEADER] + rows(3) + ["0.5,0.1,0.2,abc" + ",0.5" * 12]), ["text.csv:5 column HeadZ", "'abc'"]),
    ("time_backwards.csv", "\n".join([HEADER] + rows(4) + rows(1, start=0.01)), ["time_backwards.csv:6 column time",
                                                                               "does not increase"]),
    ("no_time.csv", "\n".join([HEADER] + rows(2) + ["," + ",".join(["0.5"] * 15)]), ["no_time.csv:4 column time"]),
    ("short_row.csv", "\n".join([HEADER] + rows(2) + ["0.5,0.1"]), ["short_row.csv:4", "cells"]),
    ("empty.csv", "", ["empty.csv:1", "empty"]),
])
def test_a_bad_csv_fails_the_source_naming_the_place_and_ends_the_stream(tmp_path, name, text, where):
    path = tmp_path / name
    path.write_text(text)
    run = source_run(path)
    assert run.returncode == 1
    for w in where:
        assert w in run.log, run.log
    assert run.eos["effectors"].reason == "failed" and run.outputs["effectors"] == []


def test_a_bvh_that_does_not_parse_names_its_line(tmp_path, mocap_clips):
    text = mocap_clips[0].read_text().splitlines()
    motion = text.index("MOTION")
    broken = tmp_path / "broken.bvh"
    # a frame line with a value that is not a number, 3 frames after the header
    bad = text[motion + 5].split()
    bad[4] = "1.2.3"
    broken.write_text("\n".join(text[:motion + 5] + [" ".join(bad)] + text[motion + 6:]) + "\n")
    run = source_run(broken)
    assert run.returncode == 1
    assert f"broken.bvh, line {motion + 6}, value 5" in run.log and "'1.2.3' is not a number" in run.log, run.log
    truncated = tmp_path / "truncated.bvh"
    truncated.write_text("\n".join(text[:motion + 10]) + "\n")
    run = source_run(truncated)
    assert run.returncode == 1 and "truncated.bvh" in run.log and "truncated file?" in run.log, run.log
    nan = tmp_path / "nan.bvh"
    bad = text[motion + 5].split()
    bad[0] = "nan"
    nan.write_text("\n".join(text[:motion + 5] + [" ".join(bad)] + text[motion + 6:]) + "\n")
    run = source_run(nan)
    assert run.returncode == 1 and f"nan.bvh, line {motion + 6}, value 1: 'nan' is not a finite number" in run.log


def test_no_file_at_all(tmp_path):
    run = source_run(tmp_path / "nowhere.csv")
    assert run.returncode == 1 and "nowhere.csv: cannot read" in run.log
    run = feed_edge(GRAPH, "source", {}, params={"path": ""})
    assert run.returncode == 1 and "parameter path is not set" in run.log
    assert run.eos["effectors"].reason == "failed"


def test_nan_and_inf_cells_are_missing_samples_and_counted(tmp_path, mocap_clips):
    clip = next(p for p in mocap_clips if p.stem == "16_36")
    tracks = clip_effector_tracks(parse_bvh(clip.read_text(), str(clip)), str(clip))
    text = format_positions_csv(tracks.times, tracks.positions).splitlines()
    cells = [line.split(",") for line in text]
    # Frame 20: LeftHandY inf; frame 21: RightFootX -inf; frames 30-32: Head nan; frame 40: 'NaN'
    cells[21][5] = "inf"
    cells[22][13] = "-inf"
    for r in (31, 32, 33):
        cells[r][1] = "nan"
    cells[41][8] = "NaN"
    path = tmp_path / "nonfinite.csv"
    path.write_text("\n".join(",".join(c) for c in cells) + "\n")
    run = source_run(path)
    assert run.returncode == 0, run.log
    assert "2 cell(s) held inf" in run.log
    valid = np.concatenate([m.valid for m in run.outputs["effectors"]])
    expected = np.ones_like(valid)
    expected[20, 1] = expected[21, 4] = expected[40, 2] = False
    expected[30:33, 0] = False
    np.testing.assert_array_equal(valid, expected)

    # the whole graph runs through: the samples count as missing and the spline bridges them
    out = tmp_path / "out"
    res = subprocess.run([sys.executable, "launch.py", str(GRAPH), "--no-progress", "--set", f"source.path={path}",
                          "--set", f"sink.dir={out}"], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["missing"] == 6 and s["frames_in"] == s["frames_out"] == tracks.n_frames
    flags = (out / "flags.csv").read_text().splitlines()
    assert flags[21].split(",")[2] == "missing" and flags[31].split(",")[1] == "missing"
    # the head's three missing frames are bridged by the spline: the root is there in joints.csv
    for line in (out / "joints.csv").read_text().splitlines()[31:34]:
        assert all(c != "" for c in line.split(",")[1:4]), line


def test_a_bad_file_ends_the_whole_graph_with_a_clear_error(tmp_path):
    path = tmp_path / "bad.csv"
    path.write_text("\n".join([HEADER] + rows(3) + ["0.5,0.1,0.2,0.3,x" + ",0.5" * 11]) + "\n")
    out = tmp_path / "out"
    res = subprocess.run([sys.executable, "launch.py", str(GRAPH), "--no-progress", "--set", f"source.path={path}",
                          "--set", f"sink.dir={out}"], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert res.returncode == 1, res.stderr
    assert f"{path}:5 column LeftHandX: 'x' is not a number" in res.stderr
    # every other node got the end of the stream and finished; no frame came, so the sink writes
    # nothing (issue #17: no file pretends a run happened) and an earlier run's files in the folder
    # are removed, so that they do not pass for this one; the run does not say "outputs written"
    for node in ("outliers", "scaler", "lengths", "spline", "ik", "limits", "sink"):
        assert f"[{node}] INFO done:" in res.stderr, (node, res.stderr)
    assert "[sink] WARNING no frame came in: nothing written" in res.stderr
    assert "outputs written" not in res.stdout
    assert not any((out / n).exists() for n in ("joints.csv", "effectors.csv", "flags.csv", "summary.json"))


def test_non_finite_values_in_messages_become_missing_samples(mocap_clips):
    clip = next(p for p in mocap_clips if p.stem == "16_36")
    tracks = clip_effector_tracks(parse_bvh(clip.read_text(), str(clip)), str(clip))
    pos = tracks.positions.copy()
    pos[10, 1, 0] = np.inf
    pos[11, 3, 2] = -np.inf
    pos[12, 0, 1] = np.nan
    msgs = []
    for a in range(0, len(pos), 30):
        m = effector_frame(tracks.times[a:a + 30], pos[a:a + 30], np.ones((len(pos[a:a + 30]), 5), bool), scale=1.0)
        m.positions, m.valid = pos[a:a + 30].copy(), np.ones((len(pos[a:a + 30]), 5), bool)  # claim valid
        msgs.append(m)
    for node in ("outliers", "lengths", "spline"):
        run = feed_edge(GRAPH, node, {"effectors": msgs})
        assert run.returncode == 0, run.log
        out = run.outputs["effectors"]
        valid = np.concatenate([m.valid for m in out])
        positions = np.concatenate([m.positions for m in out])
        assert np.isfinite(positions[valid]).all(), node
        if node != "spline":   # the spline bridges the three samples (they are gaps to it)
            assert not valid[10, 1] and not valid[11, 3] and not valid[12, 0], node
            flags = np.concatenate([m.flags for m in out])
            assert flags[10, 1] == flags[11, 3] == flags[12, 0] == Flag.MISSING, node
        else:
            assert valid[10, 1] and valid[11, 3] and valid[12, 0]


def test_a_malformed_wire_message_is_counted_and_skipped(mocap_clips):
    clip = next(p for p in mocap_clips if p.stem == "16_36")
    tracks = clip_effector_tracks(parse_bvh(clip.read_text(), str(clip)), str(clip))
    valid = np.ones(tracks.positions.shape[:2], bool)
    msgs = [effector_frame(tracks.times[a:a + 50], tracks.positions[a:a + 50], valid[a:a + 50])
            for a in range(0, len(valid), 50)]
    garbage = [topic_frame("source/effectors"), b"not a message", b"\x00\x01"]
    run = feed_edge(GRAPH, "outliers", {"effectors": msgs}, raw_feed=[("effectors", garbage)])
    assert run.returncode == 0, run.log
    assert run.input_stats("effectors").get("malformed") == 1, run.stats
    assert "malformed message" in run.log
    assert sum(len(m.stamps) for m in run.outputs["effectors"]) == len(valid)


def _run_graph(csv_path, out, *sets):
    cmd = [sys.executable, "launch.py", str(GRAPH), "--no-progress", "--set", f"source.path={csv_path}",
           "--set", f"sink.dir={out}"]
    for s in sets:
        cmd += ["--set", s]
    return subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300)


def test_a_clip_too_short_or_too_sparse_for_a_body_still_becomes_a_character(mocap_clips, tmp_path):
    """Issue #17: a short take is a take (half a second of 120 Hz mocap, exit 0); a hand lost after a
    quarter of a second is measured from the other; a hand never seen is held at the rest pose,
    missing in every frame, and the take is degraded (exit 3) with the fault named."""
    clip = next(p for p in mocap_clips if p.stem == "07_03")
    tracks = clip_effector_tracks(parse_bvh(clip.read_text(), str(clip)), str(clip))
    short = tmp_path / "short.csv"
    short.write_text(format_positions_csv(tracks.times[:60], tracks.positions[:60]))
    run = _run_graph(short, tmp_path / "short")
    log = run.stdout + run.stderr
    assert run.returncode == 0, log
    s = json.loads((tmp_path / "short" / "summary.json").read_text())
    assert s["frames_out"] == 60 and set(s["actor_fields"].values()) == {"measured"} and s["faults"] == []
    assert "head_height 1." in log and "(measured)" in log
    sparse = tracks.positions.copy()
    sparse[30:, 1] = np.nan                      # the left hand lost after a quarter of a second
    path = tmp_path / "sparse.csv"
    path.write_text(format_positions_csv(tracks.times, sparse))
    run = _run_graph(path, tmp_path / "sparse")
    assert run.returncode == 0, run.stdout + run.stderr
    never = tracks.positions.copy()
    never[:, 2] = np.nan                         # the right hand never seen
    path = tmp_path / "never.csv"
    path.write_text(format_positions_csv(tracks.times, never))
    run = _run_graph(path, tmp_path / "never")
    log = run.stdout + run.stderr
    assert run.returncode == 3, log
    n = len(tracks.times)
    fault = f"body: never seen, held at the rest pose and flagged missing in all {n} frames: RightHand"
    assert fault in log and "[supervisor] faults" in log
    s = json.loads((tmp_path / "never" / "summary.json").read_text())
    assert s["frames_out"] == n and s["faults"] == [f"scaler: {fault}"]
    flags = (tmp_path / "never" / "flags.csv").read_text().splitlines()[1:]
    assert len(flags) == n and all(row.split(",")[3] == "missing" for row in flags)
    # a known actor needs no estimate: the same short clip runs
    actor = tmp_path / "actor.yaml"
    actor.write_text((ROOT / "characters" / "default.yaml").read_text())
    run = _run_graph(short, tmp_path / "known", f"scaler.actor={actor}")
    assert run.returncode == 0, run.stdout + run.stderr
    assert json.loads((tmp_path / "known" / "summary.json").read_text())["frames_out"] == 60


@pytest.mark.parametrize("text, field", [
    ("head_height: 1.5\nshoulder_half_width: 0.18\nshoulder_drop: 0.13\nhip_half_width: 0.09\nhip_drop: 0.62\n"
     "upper_arm: 0.29\nforearm: 0.26\nthigh: 0.43\n", "missing character field(s) ['shin']"),
    ("head_height: 1.5\nshoulder_half_width: 0.18\nshoulder_drop: 0.13\nhip_half_width: 0.09\nhip_drop: 0.62\n"
     "upper_arm: 0.29\nforearm: -0.26\nthigh: 0.43\nshin: 0.42\n", "field 'forearm' must be a positive number"),
])
def test_a_character_yaml_with_a_missing_or_negative_length_names_file_and_field(tmp_path, text, field):
    hero = tmp_path / "hero.yaml"
    hero.write_text(text)
    clip = tmp_path / "clip.csv"
    clip.write_text("\n".join([HEADER] + rows(200)) + "\n")
    run = _run_graph(clip, tmp_path / "out", f"scaler.character={hero}")
    log = run.stdout + run.stderr
    assert run.returncode != 0 and f"{hero}: {field}" in log, log
