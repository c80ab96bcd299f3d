"""The actor's body from the five effector tracks alone (motion.body.actor), on the real clips.

Settings were chosen on 07_03, 16_36 and 13_32 (motion.body.actor.TUNED_CLIPS); 16_15 and xia_neutral_walk_01 are held
out. The reference is the body fitted from the clip's own skeleton (motion.formats.bvh.fit_character_to_actor).
"""
from __future__ import annotations

import numpy as np
import pytest

from motion.body.actor import (TUNED_CLIPS, ActorError, assumed_fields, character_yaml, estimate_actor,
                               min_head_frames, noise_per_effector)
from motion.body.model import Character
from motion.formats.bvh import fit_character_to_actor
from motion.curves.noise import corrupt_tracks
from motion.curves.outliers import detect_outliers
from nodes.common import load_character
from tests.conftest import clip_tracks

FIELDS = [f for f in Character().to_dict()]
# What the tracks cannot tell on a skeleton unlike the tuned clips' (the Xia clip's shoulders are
# 1.7x wider apart and lower, its hips narrower, its forearm shorter: the offsets and the splits are
# ratios, see motion/actor.py); asserted within 5 % everywhere else.
RATIO_MISSES = {"xia_neutral_walk_01": {"shoulder_half_width", "shoulder_drop", "hip_half_width", "forearm",
                                        "thigh", "shin", "arm"}}


def _errors(est: Character, ref: Character) -> dict:
    e, r = est.to_dict(), ref.to_dict()
    out = {k: e[k] / r[k] - 1 for k in FIELDS}
    out["arm"] = (e["upper_arm"] + e["forearm"]) / (r["upper_arm"] + r["forearm"]) - 1
    out["leg"] = (e["thigh"] + e["shin"]) / (r["thigh"] + r["shin"]) - 1
    return out


def _noisy(tracks, seed=1000):
    noisy, valid, _ = corrupt_tracks(tracks.times, tracks.positions, seed=seed)
    return noisy, valid & ~detect_outliers(tracks.times, noisy, valid)


def test_estimated_lengths_within_5_percent_of_the_skeleton_fitted_body(mocap_clips):
    rows = []
    for path in mocap_clips:
        tracks = clip_tracks(path)
        ref = fit_character_to_actor(tracks)
        for kind in ("clean", "noisy"):
            pos, valid = (tracks.positions, np.ones((tracks.n_frames, 5), bool)) if kind == "clean" else _noisy(tracks)
            err = _errors(estimate_actor(tracks.times, pos, valid).character, ref)
            group = "tuned" if path.stem in TUNED_CLIPS else "held-out"
            rows.append(f"{path.stem:22s} {group:8s} {kind:5s} " + " ".join(f"{k[:6]}{100 * v:+5.1f}" for k, v in err.items()))
            for k, v in err.items():
                if k not in RATIO_MISSES.get(path.stem, ()):
                    assert abs(v) <= 0.05, (path.stem, kind, k, f"{100 * v:+.1f} %")
    print("\nestimated / skeleton-fitted - 1 (%):\n" + "\n".join(rows))


def test_robust_to_outlier_bursts_left_right_confusions_and_missing_samples(mocap_clips):
    rng = np.random.default_rng(5)
    for path in mocap_clips:
        tracks = clip_tracks(path)
        n = tracks.n_frames
        clean = estimate_actor(tracks.times, tracks.positions, np.ones((n, 5), bool)).character
        pos = tracks.positions.copy()
        valid = np.ones((n, 5), bool)
        for _ in range(4):   # bursts of 6 frames displaced 30 cm, not removed by any outlier filter
            s, e = int(rng.integers(0, n - 6)), int(rng.integers(0, 5))
            pos[s:s + 6, e] += rng.normal(size=3) / np.sqrt(3) * 0.3
        for a, b in ((1, 2), (3, 4)):   # left/right swapped for 3 % of the frames, in runs of 4
            for s in rng.integers(0, n - 4, size=max(1, n * 3 // 400)):
                pos[s:s + 4, [a, b]] = pos[s:s + 4, [b, a]]
        valid &= rng.random((n, 5)) > 0.25                                 # 25 % missing at random
        s = int(rng.integers(0, n - 40))
        valid[s:s + 40, 1] = False                                         # and a 1/3 s gap
        est = estimate_actor(tracks.times, pos, valid).character
        worst = 0.0
        for k, v in _errors(est, clean).items():
            worst = max(worst, abs(v))
            assert abs(v) <= 0.03, (path.stem, k, f"{100 * v:+.1f} %")
        print(path.stem, f"largest change from the clean estimate {100 * worst:.1f} %")


def test_live_warm_up_of_two_seconds_gives_the_walks_legs(mocap_clips):
    """The live scaler estimates from its first 2 s: enough for a walk's legs and head."""
    for path in mocap_clips:
        if "walk" not in path.stem and path.stem not in ("07_03", "16_15"):
            continue
        tracks = clip_tracks(path)
        first = tracks.times < 2.0
        est = estimate_actor(tracks.times[first], tracks.positions[first], np.ones((first.sum(), 5), bool)).character
        err = _errors(est, fit_character_to_actor(tracks))
        assert abs(err["leg"]) <= 0.05, (path.stem, err)


def test_noise_is_the_high_frequency_jitter_not_the_motion_or_the_outliers(mocap_clips):
    tracks = clip_tracks(mocap_clips[0])
    n = tracks.n_frames
    clean = noise_per_effector(tracks.times, tracks.positions, np.ones((n, 5), bool))
    assert (clean < 0.002).all(), clean               # clean mocap: the motion is not noise
    rng = np.random.default_rng(0)
    noisy = tracks.positions + rng.normal(0, 0.008, tracks.positions.shape)
    noisy[::25, 1] += 0.4                             # 4 % gross outliers
    est = noise_per_effector(tracks.times, noisy, np.ones((n, 5), bool))
    np.testing.assert_allclose(est, 0.008, rtol=0.25)


def test_the_estimate_is_a_character_file_the_user_can_reuse(mocap_clips, tmp_path):
    tracks = clip_tracks(mocap_clips[0])
    est = estimate_actor(tracks.times, tracks.positions, np.ones((tracks.n_frames, 5), bool))
    path = tmp_path / "actor.yaml"
    path.write_text(character_yaml(est.character, "estimated"))
    back = load_character(str(path))
    np.testing.assert_allclose(list(back.to_dict().values()), list(est.character.to_dict().values()), atol=1e-5)
    d = est.to_dict()
    assert set(d["measured"]) == set(FIELDS) and "ratio" in d["measured"]["shoulder_half_width"]
    assert d["measured"]["shoulder_half_width"].startswith("measured") and d["short"] == []
    assert d["measured"]["head_height"] == "measured"


def test_too_short_or_too_sparse_a_clip_says_what_is_missing_and_how_much_is_needed(mocap_clips):
    """partial=False (the live warm-up, which can wait for more): what is missing and how much is needed."""
    tracks = clip_tracks(mocap_clips[0])
    t, pos = tracks.times, tracks.positions
    with pytest.raises(ActorError, match=r"head: valid samples span 0\.49 s; the body estimate needs at least 1\.0 s"):
        estimate_actor(t[:60], pos[:60], np.ones((60, 5), bool), partial=False)
    valid = np.ones((len(t), 5), bool)
    valid[12:, 2] = False                            # the right hand seen for 12 frames only
    with pytest.raises(ActorError, match=r"RightHand: 12 valid sample\(s\).*needs at least 60 \(0\.50 s at 120 Hz\)"):
        estimate_actor(t, pos, valid, partial=False)
    with pytest.raises(ActorError, match="positions"):
        estimate_actor(t, pos[:, :4], valid[:, :4])
    lifted = pos.copy()
    lifted[:, 3:, 1] += 2.0                          # feet above the head: not a body standing on a floor
    with pytest.raises(ActorError, match="feet: the planted ankle"):
        estimate_actor(t, lifted, np.ones((len(t), 5), bool))
    # the whole take (partial, the default) needs only min_head_frames of the head: 17 at 120 Hz
    assert min_head_frames(120.0) == 17 and min_head_frames(60.0) == min_head_frames(30.0) == 10
    with pytest.raises(ActorError, match=r"head: 16 frame\(s\) with the head seen; the body estimate needs at least 17"):
        estimate_actor(t[:16], pos[:16], np.ones((16, 5), bool))


def test_a_short_or_sparse_take_measures_what_it_has_and_scales_priors_for_the_rest(mocap_clips):
    """Issue #17: a short take is a take. Clips of 10-40 frames at 30 Hz (0.33-1.3 s) are measured
    (measured: within 5.2 % of the whole clip's estimate, head height the farthest); a hand, both
    hands, the feet never seen get priors scaled by what was measured (within 3 %), marked assumed."""
    for path in mocap_clips:
        if path.stem not in ("07_03", "16_15"):      # one tuned, one held out
            continue
        tracks = clip_tracks(path)
        n = tracks.n_frames
        whole = estimate_actor(tracks.times, tracks.positions, np.ones((n, 5), bool)).character
        for frames in (10, 24, 40):                 # every 4th frame of 120 Hz: 30 Hz
            k = slice(0, 4 * frames, 4)
            est = estimate_actor(tracks.times[k], tracks.positions[k], np.ones((frames, 5), bool))
            assert est.short == () and not assumed_fields(est.measured), (path.stem, frames, est.measured)
            for f, v in _errors(est.character, whole).items():
                assert abs(v) <= 0.06, (path.stem, frames, f, f"{100 * v:+.1f} %")
        # 100 frames at 60 Hz with the right hand seen in 25 (it raised "needs at least 30"): the arm from the left
        k = slice(0, 200, 2)
        valid = np.ones((100, 5), bool)
        valid[np.random.default_rng(3).permutation(100)[:75], 2] = False
        est = estimate_actor(tracks.times[k], tracks.positions[k], valid)
        assert est.short == () and not assumed_fields(est.measured), est.measured
        with pytest.raises(ActorError, match=r"RightHand: 25 valid sample\(s\)"):
            estimate_actor(tracks.times[k], tracks.positions[k], valid, partial=False)
        for unseen, short in (([2], ()), ([1, 2], ("arms",)), ([3, 4], ("feet", "legs")),
                              ([1, 2, 3, 4], ("feet", "legs", "arms"))):
            valid = np.ones((n, 5), bool)
            valid[:, unseen] = False
            est = estimate_actor(tracks.times, tracks.positions, valid)
            assert est.short == short, (path.stem, unseen, est.short)
            assumed = set(assumed_fields(est.measured))
            expect = ({"upper_arm", "forearm"} if "arms" in short else set()) | \
                ({"thigh", "shin"} if "legs" in short else set()) | \
                ({"shoulder_half_width", "shoulder_drop", "hip_half_width", "hip_drop"} if "feet" in short else set())
            assert assumed == expect, (path.stem, unseen, est.measured)
            assert all(how.startswith(("measured", "assumed")) for how in est.measured.values())
            for f, v in _errors(est.character, whole).items():
                assert abs(v) <= 0.03, (path.stem, unseen, f, f"{100 * v:+.1f} %")


@pytest.mark.parametrize("field, value, message", [
    ("thigh", None, "missing character field(s) ['thigh']"), ("shin", -0.4, "field 'shin' must be a positive"),
])
def test_a_character_yaml_with_a_missing_or_negative_length_names_file_and_field(tmp_path, field, value, message):
    data = Character().to_dict()
    if value is None:
        del data[field]
    else:
        data[field] = value
    path = tmp_path / "hero.yaml"
    path.write_text("\n".join(f"{k}: {v}" for k, v in data.items()))
    with pytest.raises(ValueError) as e:
        load_character(str(path))
    assert str(path) in str(e.value) and message in str(e.value)
