"""Per-edge integration tests of the stereo front end, every node in its own real process
(bus.harness.run_isolated): stereo_capture -> triangulate on a rendered recording read back from
its folder, triangulate -> outlier_filter on pairs with a wrong marker burst and hidden markers,
and a small run of bench/stereo.py."""
from __future__ import annotations

import numpy as np

from bench.stereo import accuracy, section, throughput, write_section
from bus.harness import run_isolated
from motion.body.model import Character
from motion.capture.synthetic import default_rig, render_stereo_pair
from msgs import Flag, StereoFrame
from nodes.stereo_capture import synthetic_motion


def test_capture_to_triangulate_on_a_rendered_recording(tmp_path):
    # A recording made by the synthetic source (its save_dir), then played by the images source.
    synth = run_isolated("stereo_capture", "synth", {
        "source": "synthetic", "duration_s": 1.0, "fps": 15.0, "seed": 2, "noise_sigma": 2.0, "occluders": 1,
        "calibration_out": str(tmp_path / "calib.yaml"), "save_dir": str(tmp_path / "rec")}, [], {}, timeout_s=90)
    assert synth.returncode == 0, synth.log
    cap = run_isolated("stereo_capture", "cap", {"source": "images", "path": str(tmp_path / "rec")}, [], {},
                       timeout_s=60)
    assert cap.returncode == 0, cap.log
    frames = cap.outputs["frames"]
    assert len(frames) == 15
    tri = run_isolated("triangulate", "tri", {"calibration": str(tmp_path / "calib.yaml")},
                       [("cap/frames", m) for m in frames], {"frames": "cap/frames"}, timeout_s=60)
    assert tri.returncode == 0, tri.log
    eff = tri.outputs["effectors"]
    assert [m.seq for m in eff] == list(range(15)) and tri.eos["effectors"].last_seq == 14
    np.testing.assert_allclose([m.stamp for m in eff], np.arange(15) / 15.0)
    assert all(m.source == "images" for m in eff)
    truth = np.concatenate([m.positions for m in synth.outputs["truth"]])
    pos = np.concatenate([m.positions for m in eff])
    valid = np.concatenate([m.valid for m in eff])
    assert valid.mean() > 0.6, tri.log
    err = np.linalg.norm(pos - truth, axis=-1)
    assert np.median(err[valid]) < 0.003 and err[valid].max() < 0.08
    assert np.isnan(pos[~valid]).all()
    # Invalid effectors are those the cameras did not both see (or whose match failed a check).
    det = tri.outputs["detections"]
    both = np.concatenate([m.found_left & m.found_right for m in det])
    assert (valid <= both).all()


def test_triangulate_to_outlier_filter_flags_a_wrong_burst_and_keeps_invalid_nan(tmp_path):
    character = Character()
    rig = default_rig(character=character)
    n = 60
    stamps, truth, body, _ = synthetic_motion("", 30.0, n / 30.0, 4, character)
    rng = np.random.default_rng(4)
    burst, hidden = (30, 31), (40, 41, 42)
    feed = []
    for i in range(n):
        # Not a SyntheticTake: the markers drawn are moved and hidden away from the truth a take draws.
        markers = truth[i].copy()
        if i in burst:
            markers[2] += (0.0, 0.30, 0.0)      # RightHand's marker seen 30 cm off (both views agree)
        if i in hidden:
            markers[0] = np.nan                 # Head's marker hidden from both cameras
        left, right = render_stereo_pair(rig, {k: v[i] for k, v in body.items()}, markers, 0.04, 2.0, rng)
        feed.append(("cap/frames", StereoFrame(seq=i, stamp=float(stamps[i]), left=left, right=right,
                                               frame_index=i, source="synthetic")))
    calib = tmp_path / "calib.yaml"
    rig.calibration.save(calib)
    tri = run_isolated("triangulate", "tri", {"calibration": str(calib)}, feed, {"frames": "cap/frames"},
                       timeout_s=60)
    assert tri.returncode == 0, tri.log
    eff = tri.outputs["effectors"]
    assert len(eff) == n
    tri_pos = np.concatenate([m.positions for m in eff])
    tri_valid = np.concatenate([m.valid for m in eff])
    assert tri_valid[list(burst), 2].all()     # the wrong marker triangulates: only the filter can catch it
    assert not tri_valid[list(hidden), 0].any()

    out = run_isolated("outlier_filter", "outliers", {}, [("tri/effectors", m) for m in eff],
                       {"effectors": "tri/effectors"}, timeout_s=60)
    assert out.returncode == 0, out.log
    pos = np.concatenate([m.positions for m in out.outputs["effectors"]])
    valid = np.concatenate([m.valid for m in out.outputs["effectors"]])
    flags = np.concatenate([m.flags for m in out.outputs["effectors"]])
    stamps_out = np.concatenate([m.stamps for m in out.outputs["effectors"]])
    assert pos.shape == (n, 5, 3)
    np.testing.assert_allclose(stamps_out, stamps)
    # The burst: invalid, NaN, flagged OUTLIER.
    assert (flags[list(burst), 2] == Flag.OUTLIER).all() and not valid[list(burst), 2].any()
    assert np.isnan(pos[list(burst), 2]).all()
    # Invalid from triangulate stays invalid and NaN, with its MISSING flag; nothing is filled in.
    assert not valid[~tri_valid].any() and np.isnan(pos[~tri_valid]).all()
    assert (flags[~tri_valid] == Flag.MISSING).all()
    # What the filter keeps is what triangulate measured, unchanged; it flags little else.
    np.testing.assert_array_equal(pos[valid], tri_pos[valid])
    assert (flags == Flag.OUTLIER).sum() <= len(burst) + 4


def test_bench_small_run(shared_data, tmp_path):
    speed = throughput(n_pairs=12, passes=2)
    assert speed["pairs"] == 12 and speed["pipeline_pairs_s"] > 0 and speed["floor_pairs_s"] > 0
    clip = sorted((shared_data / "mocap").glob("*.bvh"))[0]
    acc = accuracy([clip], noise_levels=(0.0, 3.0), max_frames=10)
    for noise in (0.0, 3.0):
        s = acc[noise]["all"]
        assert s["frames"] == 10 and 0.5 < s["valid"] <= 1.0
        assert s["median_mm"] < 5.0          # loose: a broken triangulation is off by decimetres
    text = section(speed, acc, 0.04, 30.0)
    assert text.startswith("## Stereo") and clip.name in text
    # The section replaces only itself in RESULTS.md.
    results = tmp_path / "RESULTS.md"
    results.write_text("# Results\n\n## Other\nkeep me\n\n## Stereo\nold numbers\n\n## Later\nme too\n")
    write_section(text, results)
    new = results.read_text()
    assert "keep me" in new and "me too" in new and "old numbers" not in new and new.count("## Stereo") == 1
    write_section(text, results)
    assert results.read_text() == new
