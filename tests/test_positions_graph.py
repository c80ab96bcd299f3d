"""The positions graph end to end: `python launch.py graphs/positions.yaml` on real mocap.

Checks what a user gets in the output folder (columns, rows, times, FK consistency, flags,
summary), that the offline result is identical whatever the source's block size, that the live
graph (graphs/positions_live.yaml) gives the same files' shape and close values, and, node by
node, that the live spline fitter converges to the offline fit as its lag grows. Clip: the Xia
neutral walk (327 frames), clean (the BVH itself) and corrupted with a fixed seed (a CSV).
"""
from __future__ import annotations

import csv
import io
import json
import subprocess
import sys

import numpy as np
import pytest
import yaml

from bus.harness import feed_edge
from motion.body import EFFECTORS, JOINT_COLUMNS, POSITION_COLUMNS, forward_kinematics
from motion.ik import solve_ik, wrap180
from motion.splines import fit_positions
from motion.tables import parse_joints_csv, parse_positions_csv
from nodes.common import effector_frame
from tests.conftest import ROOT, noisy_clip

CLIP = "xia_neutral_walk_01"


def launch(graph, source, out, character, *sets):
    cmd = [sys.executable, "launch.py", f"graphs/{graph}", "--no-progress", "--set", f"source.path={source}",
           "--set", f"sink.dir={out}"]
    for node in ("scaler", "lengths", "ik", "sink"):
        cmd += ["--set", f"{node}.character={character}"]
    for s in sets:
        cmd += ["--set", s]
    res = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stdout + res.stderr
    return out


def read_flags(path):
    rows = list(csv.reader(io.StringIO(path.read_text())))
    return rows[0], np.array([float(r[0]) for r in rows[1:]]), np.array([r[1:] for r in rows[1:]])


@pytest.fixture(scope="module")
def clip(mocap_clips, tmp_path_factory):
    path = next(p for p in mocap_clips if p.stem == CLIP)
    return noisy_clip(path, 11, tmp_path_factory.mktemp("positions"))


@pytest.fixture(scope="module")
def clean_run(clip):
    return launch("positions.yaml", clip["bvh"], clip["work"] / "clean", clip["character_path"])


@pytest.fixture(scope="module")
def noisy_runs(clip):
    w = clip["work"]
    a = launch("positions.yaml", clip["csv"], w / "block240", clip["character_path"])
    b = launch("positions.yaml", clip["csv"], w / "block1", clip["character_path"], "source.block=1")
    return a, b


def test_clean_clip_files_hold_the_papers_columns_and_the_clip(clip, clean_run):
    tracks, ch = clip["tracks"], clip["character"]
    n = tracks.n_frames
    header = (clean_run / "joints.csv").read_text().splitlines()[0].split(",")
    assert header == ["time", *JOINT_COLUMNS]
    assert (clean_run / "effectors.csv").read_text().splitlines()[0].split(",") == ["time", *POSITION_COLUMNS]
    tj, joints = parse_joints_csv((clean_run / "joints.csv").read_text(), "joints.csv")
    te, eff, eff_valid, _ = parse_positions_csv((clean_run / "effectors.csv").read_text(), "effectors.csv")
    # one row per output frame, at the input's own times (the BVH's frames after its glitches)
    np.testing.assert_array_equal(tj, tracks.times)
    np.testing.assert_array_equal(te, tj)
    assert np.isfinite(joints).all() and eff_valid.all()
    # effectors.csv is FK of joints.csv with the character of the run
    np.testing.assert_allclose(eff, forward_kinematics(joints, ch), atol=1e-12)
    # clean motion, the actor's own character: the scale is 1, GCV hardly smooths clean mocap, and
    # the pipeline gives the clip back (measured: 0.004 mm and 0.003° RMS)
    err = np.linalg.norm(eff - tracks.positions, axis=-1)
    assert np.sqrt(np.mean(err ** 2)) < 0.0002, np.sqrt(np.mean(err ** 2))
    truth = solve_ik(tracks.positions, np.ones((n, 5), bool), ch).joints
    assert np.sqrt(np.mean(wrap180(joints[:, 3:] - truth[:, 3:]) ** 2)) < 0.1

    head, tf, words = read_flags(clean_run / "flags.csv")
    assert head == ["time", *EFFECTORS]
    np.testing.assert_array_equal(tf, tracks.times)
    assert set(np.unique(words)) <= {"ok", "missing", "outlier", "length"}
    assert (words == "ok").mean() > 0.99

    s = json.loads((clean_run / "summary.json").read_text())
    assert s["frames_in"] == n and s["frames_out"] == n
    assert s["scale"] == pytest.approx(1.0, abs=1e-12)
    assert s["rejected"]["length"] == 0 and s["rejected"]["joint_limit"] <= 0.01 * 4 * n
    assert s["rejected"]["outlier"] == int((words == "outlier").sum())
    assert s["character"] == yaml.safe_load(clip["character_path"].read_text())


def test_noisy_clip_outliers_are_flagged_and_the_fit_is_close(clip, noisy_runs):
    out, _ = noisy_runs
    tracks = clip["tracks"]
    _, tf, words = read_flags(out / "flags.csv")
    np.testing.assert_array_equal(tf, tracks.times)
    flagged, truth, seen = words == "outlier", clip["truth"], clip["valid"]
    assert (words[~seen] == "missing").all()
    assert (flagged & truth).sum() >= 0.99 * truth.sum()
    assert (flagged & ~truth).sum() <= 0.01 * (seen & ~truth).sum()
    s = json.loads((out / "summary.json").read_text())
    assert s["rejected"]["outlier"] == flagged.sum() and s["missing"] == (~seen).sum()
    assert s["frames_in"] == s["frames_out"] == tracks.n_frames
    _, eff, ok, _ = parse_positions_csv((out / "effectors.csv").read_text())
    assert ok.all()   # dropouts and rejected samples are bridged
    err = np.linalg.norm(eff - tracks.positions * s["scale"], axis=-1)
    assert np.sqrt(np.mean(err ** 2)) < 0.007   # 5-15 mm noise and 4 % outliers in (measured 4.3 mm out)


def test_offline_result_is_identical_whatever_the_block_size(noisy_runs):
    a, b = noisy_runs
    for name in ("joints.csv", "effectors.csv", "flags.csv", "summary.json"):
        assert (a / name).read_bytes() == (b / name).read_bytes(), name


def test_live_graph_writes_every_frame_close_to_the_offline_result(clip, noisy_runs):
    offline, _ = noisy_runs
    live = launch("positions_live.yaml", clip["csv"], clip["work"] / "live", clip["character_path"])
    n = clip["tracks"].n_frames
    s = json.loads((live / "summary.json").read_text())
    assert s["frames_in"] == s["frames_out"] == n
    tl, el, okl, _ = parse_positions_csv((live / "effectors.csv").read_text())
    to, eo, _, _ = parse_positions_csv((offline / "effectors.csv").read_text())
    np.testing.assert_array_equal(tl, to)
    assert okl.all()
    # other estimators (a 2 s warm-up for the scale, a lagged 6 Hz spline; measured 5.6 mm RMS)
    err = np.linalg.norm(el - clip["tracks"].positions, axis=-1)
    assert np.sqrt(np.mean(err ** 2)) < 0.009
    _, wl = read_flags(live / "flags.csv")[1:]
    _, wo = read_flags(offline / "flags.csv")[1:]
    assert ((wl == "outlier") == (wo == "outlier")).mean() > 0.99


def test_live_spline_converges_to_the_offline_fit_as_the_lag_grows(clip):
    t = clip["tracks"].times
    noisy, valid = clip["noisy"], clip["valid"] & ~clip["truth"]
    single = [effector_frame(t[i:i + 1], noisy[i:i + 1], valid[i:i + 1]) for i in range(len(t))]
    offline, ok = fit_positions(t, np.where(valid[..., None], noisy, np.nan), valid, t, cutoff_hz=6.0)
    errors = []
    for lag in (0.05, 0.12, 0.3):
        run = feed_edge(ROOT / "graphs" / "positions.yaml", "spline", {"effectors": single},
                        params={"live": True, "lag_s": lag, "history_s": 1.0, "cutoff_hz": 6.0})
        assert run.returncode == 0, run.log
        out = run.outputs["effectors"]
        assert len(out) == len(t) and all(len(m.stamps) == 1 for m in out)
        pos = np.concatenate([m.positions for m in out])
        np.testing.assert_array_equal(np.concatenate([m.stamps for m in out]), t)
        both = ok & np.concatenate([m.valid for m in out])
        errors.append(np.abs(pos - offline)[both].max())
    print("live spline, largest difference from offline (m) at lag 0.05/0.12/0.3 s:", errors)
    assert errors[0] > errors[1] > errors[2], errors
    assert errors[2] < 5e-5, errors   # 0.3 s of look-ahead: within 0.05 mm of the offline fit (measured 0.012)


def test_accuracy_bench_runs_and_the_pipeline_beats_the_oracle(mocap_clips, tmp_path):
    """A tiny run of bench/accuracy.py's own code (the real graphs, one clip, two variants)."""
    sys.path.insert(0, str(ROOT / "bench"))
    import accuracy

    index = [p.stem for p in mocap_clips].index(CLIP)
    results, _, clip = accuracy.bench_clip(mocap_clips[index], index, tmp_path, {"pipeline", "oracle"},
                                           true_scale=False)
    by = {r.variant: r for r in results}
    assert set(by) == {"pipeline", "oracle"}
    p, o = by["pipeline"], by["oracle"]
    # measured 5.2 mm against the oracle's 7.6 mm; the outliers are all found
    assert p.eff_mm < 1.1 * o.eff_mm and p.eff_mm < 8.0, (p.eff_mm, o.eff_mm)
    assert p.recall >= 0.99 and p.fp <= 0.01 and p.covered == 1.0
    assert p.angles["matched"] <= p.angles["plain"] + 1e-9 and p.angles["away"] < p.angles["matched"]
    # The angle-error budget runs the same stages in one process: it must reproduce the graph's figure,
    # and the frames beside the truth's own knee/elbow flips (~2 % of limb-frames) carry most of the error.
    budget = accuracy.angle_budget(clip)
    assert abs(budget["pipeline"] - p.angles["matched"]) < 0.02, (budget, p.angles)
    assert budget["flip_share"] < 0.05 and budget["flip_error_share"] > 0.3, budget
    assert budget["without_flips"] < budget["pipeline"] and budget["head and feet exact"] < budget["pipeline"], budget
