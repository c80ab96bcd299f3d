"""The actor's body estimated from the five end-effector tracks alone (no skeleton): issue #10.1.

API (stable; the rest of this docstring says how and how well):

    estimate_actor(times, positions, valid, *, rate_hz=None, head_height=None) -> ActorEstimate
        times (N,), positions (N, 5, 3) world frame in EFFECTORS order (NaN/invalid allowed),
        valid (N, 5); head_height overrides the measured one; partial=False (the live warm-up) asks
        for every limb. Raises ActorError (a ValueError) naming what is missing and how much is
        needed: fewer than min_head_frames(rate) head frames (10 at 30-60 Hz, 17 at 120 Hz), or
        with partial=False less than 1 s of head or 0.5 s of any hand or foot.
    A partial take (issue #17): a limb seen in fewer than `need` frames (0.5 s, at most half the
    head frames of a short take, at least min_head_frames) is not measured: a foot -> V = 0.948 of
    the head height (the default character's), no foot -> the leg is the measured arm / ARM_OF_LEG
    or the hip's height above the ankle (1 - hip_drop ratio of V), no hand -> the arm ARM_OF_LEG of
    the leg; `measured` says "assumed: ..." for each such field.
    ActorEstimate (frozen dataclass):
        character: motion.body.model.Character   the actor's body (metres), usable as a character
        noise_m:   np.ndarray (5,)         per-effector jitter (m, RMS over the three coordinates)
        measured:  dict[str, str]          per Character field: how it was got, "measured ..." (in
                                           this take, or a fixed ratio of what was) or "assumed:
                                           ..." (a prior scaled by what was measured: the take
                                           has too few frames of the limb; assumed_fields)
        frames:    int                     frames with a valid head that were used
        short:     tuple[str]              what the take had too few frames of ("feet", "legs",
                                           "arms"): their fields are assumed
        to_dict() -> dict                  JSON-able (summary.json's "actor")
    character_yaml(character, comment="") -> str   a character YAML the user can reuse (safe_dump)
    noise_per_effector(times, positions, valid, rate_hz=None) -> np.ndarray (5,)   the jitter alone

What the tracks can tell, and what they cannot. Five points per frame carry no elbow, knee,
shoulder or hip, so of the nine fields only some are measured; the others are anthropometric
ratios of measured ones, and this module says which:

- head_height (measured): :func:`motion.body.scaling.estimate_actor_head_height`, the top of the head's
  bob (the scaler's own estimator, so a character estimated from a clip scales it by exactly 1).
- stature below the head, ``V`` (measured): head_height minus the planted ankle's height (the 2nd
  percentile of both feet's smoothed Y). Both are heights above the same floor, so a floor put a
  few centimetres off cancels out (tests/test_positions_graph.py: the floor 5 cm off).
- shoulder_half_width, shoulder_drop, hip_half_width, hip_drop (ratios of V): the model's bases
  are fixed offsets from the head, and no track passes through them. Fitting a sphere to each
  hand's and foot's reach envelope (the base is its centre) was tried and fails: a walk's arcs
  span 40-60 degrees with the elbow or knee bending on one side of them, and the centre came out
  10-50 cm off. Where the hands and feet sit sideways does not work either: in a walk the feet
  land near the midline (median |x| 1-4 cm for hips 6-9 cm apart) and the hands 1.0-1.9 times
  the shoulder width out. So the offsets are ratios of V (``OFFSET_RATIOS``).
- arm and leg length, upper_arm + forearm and thigh + shin (measured): the 99.5th percentile of
  the distance from the model's base (the offsets above) to the hand or foot, per side, the
  longer side (the model has one length for both), divided by ``REACH_FRACTION`` (a walking arm
  never straightens fully). Each sample is measured from the nearer of the two bases, so a
  left/right confusion does not stretch a limb; samples more than 5 sigma (at least 5 cm) from
  their running median are left out (outlier bursts); the distance series then gets a short
  running median (0.06 s, which keeps the top of a run's push-off) and the noise left in it is
  taken off (``DEBIAS_SIGMAS``).
  Measured from the model's own bases, the lengths are what the length check and the IK need:
  hands and feet are within reach of the bases they are checked from. An arm that never
  stretches (a run's arms stay bent at 90 degrees: reach 0.42 of the arm) cannot be measured;
  when the measured arm is below ``MIN_ARM_OF_LEG`` of the leg, the arm is the ratio
  ``ARM_OF_LEG`` of the leg instead (``measured`` says so).
- the split of each limb, upper_arm : forearm and thigh : shin (ratios): the elbow and the knee
  are not tracked, and a hand's or foot's reach distribution only constrains the split through
  the limb's most folded pose (reach |l1 - l2|), which walks, runs and jumps never come near.
  ``SPLIT_RATIOS``.

Robustness: the statistics use running medians over 0.14 s (17 samples at 120 Hz; an outlier
burst of up to 8 frames is out-voted), trusted only where most of their window is seen (the ends
of the clip and of gaps are left out: there a burst is half of what is left); missing samples are
skipped; left/right confusions are handled by pooling both sides (nearer base, both feet's
heights). The jitter ``noise_m`` is the robust spread of the samples' second differences
(:func:`noise_per_effector`).

How well. Settings chosen on 07_03, 16_36 and 13_32 (tuned); 16_15 and xia_neutral_walk_01
held out. Estimate / ``motion.formats.bvh.fit_character_to_actor`` (the clip's own skeleton) - 1, in per
cent, clean clip | noisy (motion.curves.noise seed 1000, outliers removed by motion.curves.outliers); measured
by tests/test_actor.py, which asserts 5 % on every field but the Xia clip's ratio fields:

    clip      head    sh.w  sh.drop   hip.w hip.drop  u.arm forearm   thigh    shin    (arm     leg)
    07_03  t     0|0     0|0   -2|-2     0|0   -1|-1   -1|-1   -1|-1     0|0     0|0   -1|-1     0|0
    13_32  t     0|0     0|0   +3|+3    0|-1     0|0    +1|0   +1|+1     0|0    -1|0   +1|+1    -1|0
    16_36  t     0|0   +1|+1   -2|-2   -1|-1   -1|-1   +1|+1   +1|+1    0|+1    0|+1   +1|+1    0|+1
    16_15  h     0|0   -3|-3   -5|-5   -4|-4   -4|-4   -2|-2   -1|-2   +2|+2   +2|+2   -1|-2   +2|+2
    xia    h     0|0 -42|-42 -30|-30 +48|+48   +4|+4     0|0 +27|+27 -12|-12   +7|+7 +11|+11   -2|-3

(16_15's shoulder drop is -4.6 | -4.8 %, the closest to the target.)
The four CMU clips share one skeleton (cgspeed's Daz conversion), so "held out" 16_15 tests a new
motion and actor size, not new proportions; the Xia clip is the only other skeleton, and on it the
measured fields (head height, the leg, the hip drop and the upper arm) are within 5 % and the
ratios are not: its shoulders are 1.7x wider apart and 1.4x lower, its hips 0.65x as wide, its
arm split 0.60 and leg split 0.50 against the tuned 0.543 and 0.448; the arm, measured from a
shoulder put 8 cm too far in, comes out 11 % long. What that costs downstream is small: the
lengths are measured from the model's own bases, so the length check and the IK reach where the
hands and feet go (clean clips through graphs/positions.yaml with `character: auto`: 0-0.54 % of
limb-frames rejected; tests/test_positions_graph.py).
Priors from a published table instead (tried, not kept): Winter's segment lengths and heights
as fractions of stature (after Drillis and Contini) and Pheasant's biacromial breadth, none fitted
to a clip, put the project's generated walker within 6-11 % on every field (shoulder width +6 %
against -35 % here; the default run's joint-angle RMSE 9.3 -> 5.9 deg) and Xia's shoulders at -6 %,
but the Daz figure's shoulders at +63 % (its shoulder joints are 0.069 of the stature from the
midline, Xia's 0.119, the walker's 0.106): its walks' angles went from 3.7-4.8 to 17-23 deg and the
clean run 16_36 from 0.54 to 8.7 % of limb-frames rejected. The bodies differ by more than 5 % in
every prior field, so no one set of ratios meets the 5 % target on all of them; these were kept
because four of the five shared clips are on the Daz figure.
A person who bends: the model's hips stay under the head, so a forward lean reads as a longer
leg. On the Pose2Sim demo (a person bowing deeply, markerless, cam01 + cam02) the reach gives a
leg of 0.83 of V (a human's is 0.57-0.62) and an arm of 0.48 (0.37-0.38): the body that reaches
where the feet and hands go in this 15-DOF model, not the person's anatomy. Capping the limbs at
a human's length (tried: 0.64 and 0.43 of V) gives the anatomy but then the length check rejects
139 of 400 limb-frames there, against 10 with the measured reach; the measured reach is kept.
Robustness (tests/test_actor.py): four 6-frame outlier bursts of 30 cm left in (no outlier
filter), left/right swaps of 3 % of the frames, 25 % of the samples missing and a 1/3 s gap
together move no field by more than 1.1 % from the clean estimate; the 2 s live warm-up of a walk
gives its legs within 5 %.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import yaml

from motion.body.model import EFFECTORS, Character
from motion.curves.tracks import check_tracks
from motion.body.scaling import (MIN_HEAD_HEIGHT_SAMPLES, SMOOTH_S, ScalingError, estimate_actor_head_height,
                                 running_statistic)

__all__ = ["ActorError", "ActorEstimate", "estimate_actor", "min_head_frames", "assumed_fields", "noise_per_effector", "character_yaml",
           "never_seen", "body_shortfall",
           "OFFSET_RATIOS", "SPLIT_RATIOS", "REACH_FRACTION", "ARM_OF_LEG", "TUNED_CLIPS", "HELD_OUT_CLIPS"]

# The shared clips the settings below were chosen on, and the ones held out to report separately.
TUNED_CLIPS = ("07_03", "16_36", "13_32")
HELD_OUT_CLIPS = ("16_15", "xia_neutral_walk_01")

# Base offsets from the head as fractions of V (head height above the planted ankle), tuned on
# 07_03, 16_36, 13_32 (the CMU/Daz skeleton; the Xia skeleton has shoulders 1.7x wider apart).
OFFSET_RATIOS = {"shoulder_half_width": 0.080, "shoulder_drop": 0.081, "hip_half_width": 0.061, "hip_drop": 0.410}
# Upper segment's share of the limb (tuned clips: 0.543 and 0.448; Xia's skeleton 0.60 and 0.50).
SPLIT_RATIOS = {"arm": 0.543, "leg": 0.448}
# The smoothed 99.5th percentile of reach from the model's base over the limb's length (tuned clips:
# arms 0.97-1.0, legs 0.996-1.0).
REACH_FRACTION = {"arm": 0.985, "leg": 0.998}
REACH_QUANTILE = 99.5
# Arm length over leg length (tuned clips 0.617-0.65; the run's, 0.617, is the one it is for), used
# when the arms never stretch.
ARM_OF_LEG = 0.62
MIN_ARM_OF_LEG = 0.50
# What the estimate needs: this much time, and this much of it seen, per hand and foot.
MIN_SECONDS = 1.0
MIN_SEEN_S = 0.5
MIN_SAMPLES = 20
# A partial take (estimate_actor(partial=True)), the prior for V where no foot is seen: the default
# character's (hip drop + thigh + shin) / head height, 1.47 / 1.55.
V_OF_HEAD = 0.948
# The running median is trusted where this share of its window is seen (positions; the reach
# series, which needs the head and the effector both, half).
FULL_WINDOW = 0.7
REACH_WINDOW = 0.5
# The reach series' running median (the bursts are gone by then): short, so that the peak of a
# run's push-off (~9 frames at 120 Hz) keeps its top.
REACH_S = 7 / 120.0
DEBIAS_SIGMAS = 1.0
# A sample this far from its running median is not used for the reach (m, or sigmas of the jitter).
HAMPEL_M = 0.05
HAMPEL_SIGMAS = 5.0


class ActorError(ValueError):
    """A clip the body cannot be estimated from (too short, too sparse) or a bad argument."""


@dataclass(frozen=True)
class ActorEstimate:
    character: Character
    noise_m: np.ndarray
    measured: dict = field(default_factory=dict)
    frames: int = 0
    short: tuple = ()

    def to_dict(self) -> dict:
        return {"character": self.character.to_dict(),
                "noise_m": {e: float(v) for e, v in zip(EFFECTORS, self.noise_m)},
                "measured": dict(self.measured), "frames": int(self.frames), "short": list(self.short)}

    @property
    def jitter_m(self) -> float:
        """The tracks' jitter (m): the largest of the hands' and feet's (noise_m[1:]), NaN where none was measured."""
        limbs = self.noise_m[1:]
        return float(np.nanmax(limbs)) if np.isfinite(limbs).any() else float("nan")

    def fields(self) -> dict:
        """Each field of the body -> "measured", or "assumed" (a prior scaled by what was measured)."""
        assumed = set(assumed_fields(self.measured))
        return {k: "assumed" if k in assumed else "measured" for k in self.measured}


def _rate(times: np.ndarray, rate_hz) -> float:
    if rate_hz is not None:
        if not (np.isfinite(rate_hz) and rate_hz > 0):
            raise ActorError(f"rate_hz: expected a positive rate, got {rate_hz!r}")
        return float(rate_hz)
    if len(times) < 2:
        raise ActorError(f"times: {len(times)} frame(s); the body estimate needs at least {MIN_SECONDS} s of frames")
    return 1.0 / float(np.median(np.diff(times)))


def _check(times, positions, valid):
    positions = np.asarray(positions, dtype=np.float64)
    if positions.ndim != 3 or positions.shape[1:] != (5, 3):
        raise ActorError(f"positions: expected shape (N, 5, 3) in EFFECTORS order, got {positions.shape}")
    times, positions, valid = check_tracks(times, positions, valid, error=ActorError)
    return times, np.where(valid[..., None], positions, np.nan), valid


def _smooth(positions: np.ndarray, width: int) -> tuple[np.ndarray, np.ndarray]:
    """(running median of (N, 5, 3), running mean of that median for the feet's Y (N, 2)), NaN
    where unseen (only the feet's heights are used smoothed twice).

    The median is NaN where fewer than ``FULL_WINDOW`` of its window's samples are seen (the ends
    of the clip and of gaps): there a burst of outliers is half of what is left and wins."""
    med = running_statistic(positions, width, np.nanmedian)
    seen = running_statistic(np.isfinite(positions).astype(float), width, np.nansum)
    med[seen < FULL_WINDOW * width] = np.nan
    return med, np.where(np.isfinite(positions[:, 3:, 1]), running_statistic(med[:, 3:, 1], width, np.nanmean), np.nan)


def noise_per_effector(times, positions, valid, rate_hz=None) -> np.ndarray:
    """(5,) per-effector jitter (m): RMS over X, Y, Z of the robust spread of each sample about the
    mean of its two neighbours (second differences over three consecutive seen samples, 1.4826
    MAD / sqrt(1.5)): the high-frequency noise, outliers excluded by the MAD, missing samples
    skipped. A residual about a running median was tried first: with samples missing, the
    median's window is no longer centred on the sample and a moving hand reads as noise (a
    clean run with 25 % missing read 10-17 mm). The motion's own second difference is a dt^2
    (0.1-0.3 mm for a hand at 120 Hz; up to a few mm at 30 Hz, where this reads high). NaN for an
    effector with fewer than MIN_SAMPLES such triples."""
    times, positions, valid = _check(times, positions, valid)
    return _noise(positions, valid)


def _noise(positions, valid) -> np.ndarray:
    out = np.full(5, np.nan)
    for e in range(5):
        ok = valid[1:-1, e] & valid[:-2, e] & valid[2:, e]
        d = positions[1:-1, e] - 0.5 * (positions[:-2, e] + positions[2:, e])
        d = d[ok]
        if len(d) >= MIN_SAMPLES:
            sig = 1.4826 * np.median(np.abs(d), axis=0) / np.sqrt(1.5)
            out[e] = float(np.sqrt(np.mean(sig ** 2)))
    return out


def min_head_frames(rate: float) -> int:
    """Head frames the estimate needs at `rate` Hz: one window of the running median that takes
    out outlier bursts (SMOOTH_S: 9 frames at 60 Hz, 17 at 120 Hz; with fewer, a burst is the
    median) and at least the head-height estimator's 10 samples (its mode and upper quantile of
    fewer are noise): 10 frames at 30-60 Hz (0.17-0.33 s), 17 at 120 Hz."""
    return max(MIN_HEAD_HEIGHT_SAMPLES, _median_width(rate))


def _median_width(rate: float) -> int:
    """The outlier running median's window at `rate` Hz (SMOOTH_S, odd, at least 3 samples)."""
    return max(3, int(round(SMOOTH_S * rate)) | 1)


def assumed_fields(measured: dict) -> list[str]:
    """The fields of an estimate's `measured` that a prior gave (nothing in the take measured them)."""
    return [k for k, how in measured.items() if how.startswith("assumed")]


def never_seen(valid) -> list[str]:
    """The hands and feet (EFFECTORS names) no frame of `valid` (N, 5 or more) sees."""
    valid = np.asarray(valid, bool)
    return [e for i, e in enumerate(EFFECTORS) if i and not valid[:, i].any()]


def body_shortfall(estimate: "ActorEstimate", valid) -> tuple[str, list[str]]:
    """What a partial estimate of a take (`valid` (N, 5 or more) its frames) lacks, said for a fault:
    ("" where nothing, else the limbs with too few usable frames and the fields assumed for them, and
    the hands and feet never seen; those never seen)."""
    frames, never = len(valid), never_seen(valid)
    assumed = assumed_fields(estimate.measured)
    parts = ([f"the take has too few usable frames of the {', '.join(estimate.short)} ({frames} frames): "
              f"{', '.join(assumed)} assumed (a prior scaled by what was measured)"] if estimate.short else [])
    if never:
        parts.append(f"never seen, held at the rest pose and flagged missing in all {frames} frames: {', '.join(never)}")
    return "; ".join(parts), never


def estimate_actor(times, positions, valid, *, rate_hz=None, head_height=None, partial=True) -> ActorEstimate:
    """The actor's body from the five tracks (see the module docstring for how and how well).

    `partial` (the default): a take too short or too sparse for a field's measurement gets the
    prior for it, scaled by what was measured (``measured`` says "assumed: ..." for those), so
    any take with ``min_head_frames`` of the head has a body. `partial=False` (the live warm-up,
    which can wait for more of the stream): ActorError instead, naming what is missing."""
    times, positions, valid = _check(times, positions, valid)
    rate = _rate(times, rate_hz)
    head_ok = valid[:, 0]
    span = float(times[head_ok][-1] - times[head_ok][0]) if head_ok.sum() > 1 else 0.0
    n_head = int(head_ok.sum())
    need = max(MIN_SAMPLES, int(round(MIN_SEEN_S * rate)))
    if partial:
        n_min = min_head_frames(rate)
        if n_head < n_min:
            raise ActorError(f"head: {n_head} frame(s) with the head seen; the body estimate needs at least "
                             f"{n_min} at {rate:.0f} Hz (one window of its outlier median)")
        need = max(n_min, min(need, n_head // 2))   # a short take: half its head frames
    elif span < MIN_SECONDS:
        raise ActorError(f"head: valid samples span {span:.2f} s; the body estimate needs at least "
                         f"{MIN_SECONDS} s of frames with the head seen")
    seen = {e: int((valid[:, e] & head_ok).sum()) for e in range(1, 5)}
    for e, n in seen.items():
        if n < need and not partial:
            raise ActorError(f"{EFFECTORS[e]}: {n} valid sample(s) together with the head ({n / rate:.2f} s); the "
                             f"body estimate needs at least {need} ({need / rate:.2f} s at {rate:.0f} Hz) of each "
                             f"hand and foot")
    width = _median_width(rate)
    med, feet_y = _smooth(positions, width)
    noise = _noise(positions, valid)
    if head_height is None:
        try:
            head_height = estimate_actor_head_height(positions, valid, rate_hz=rate)
        except ScalingError as e:
            raise ActorError(f"head: {e}") from None
    elif not (np.isfinite(head_height) and head_height > 0):
        raise ActorError(f"head_height: expected a positive height in metres, got {head_height!r}")
    measured = {"head_height": "measured"}
    short = []     # what the take has too few frames of: their fields assumed
    if np.isfinite(feet_y).any() and max(seen[3], seen[4]) >= need:
        ankle = float(np.percentile(feet_y[np.isfinite(feet_y)], 2.0))
        v = head_height - ankle
        if not v > 0.3:
            raise ActorError(f"feet: the planted ankle ({ankle:.3f} m) is not below the head ({head_height:.3f} m) "
                             f"by a body's height; are the feet tracks on the floor (Y up)?")
        v_how = "measured (ratio {r} of the head's height above the planted ankle)"
    else:
        v = V_OF_HEAD * head_height
        v_how = (f"assumed: ratio {{r}} of V, V taken as {V_OF_HEAD} of the head height (the feet are seen in "
                 f"{max(seen[3], seen[4])} frame(s), fewer than {need})")
        short.append("feet")
    off = {k: r * v for k, r in OFFSET_RATIOS.items()}
    measured.update({k: v_how.format(r=r) for k, r in OFFSET_RATIOS.items()})
    # Reach: the distance of each raw sample from the nearer of the two bases (its own frame's
    # head), then a running median of that distance series. A median of the distances is a
    # distance the limb did reach nearby in time; a distance from per-coordinate medians is not
    # (with samples missing it mixes coordinates of different frames: a clean run's legs read
    # 4 % long with 25 % of the samples gone). A mean on top would cut the peaks of fast limbs.
    # Samples far from their own running median (more than 5 sigma of the jitter, at least 5 cm:
    # what is left of an outlier burst) are left out first; the median's window is trusted
    # (FULL_WINDOW seen), so a burst cannot be the median there.
    far = np.linalg.norm(positions - med, axis=-1) > np.maximum(HAMPEL_M, HAMPEL_SIGMAS * np.nan_to_num(noise))
    kept = np.where((far | ~np.isfinite(med).all(axis=-1))[..., None], np.nan, positions)
    rel = kept[:, 1:] - kept[:, :1]                                                   # (N, 4, 3)

    rwidth = max(3, int(round(REACH_S * rate)) | 1)

    def reach(cols, half_width, drop):
        """The limb's reach from the sides seen in `need` frames (the longer one: the model has one
        length for both); NaN when neither is."""
        bases = np.array([[half_width, -drop, 0.0], [-half_width, -drop, 0.0]])
        out = []
        for c in cols:
            if seen[c + 1] < need:
                continue
            d = np.linalg.norm(rel[:, c, None, :] - bases[None], axis=-1).min(axis=1)  # the nearer base; NaN unseen
            seen_w = running_statistic(np.isfinite(d).astype(float), rwidth, np.nansum)
            d = running_statistic(d, rwidth, np.nanmedian)
            # at the clip's ends the window is cut in half and a burst there wins: leave them out
            inner = np.zeros(len(d), bool)
            inner[width // 2: len(d) - width // 2] = True
            d = d[np.isfinite(d) & (seen_w >= REACH_WINDOW * rwidth) & inner]
            if not d.size:
                continue
            # the noise left after the running median (sigma sqrt(pi / 2w)) pushes an upper
            # percentile up: take DEBIAS_SIGMAS of it off (tuned: noisy = clean on the tuned clips)
            left = np.sqrt(noise[c + 1] ** 2 + noise[0] ** 2) * np.sqrt(np.pi / (2 * rwidth))
            out.append(float(np.percentile(d, REACH_QUANTILE)) - DEBIAS_SIGMAS * (left if np.isfinite(left) else 0.0))
        return max(out) if out else float("nan")

    leg = reach([2, 3], off["hip_half_width"], off["hip_drop"]) / REACH_FRACTION["leg"]
    arm = reach([0, 1], off["shoulder_half_width"], off["shoulder_drop"]) / REACH_FRACTION["arm"]
    leg_how = "measured"
    if not np.isfinite(leg):
        short.append("legs")
        # a standing leg spans the hip to the planted ankle; or the measured arm's share of a leg
        leg, leg_how = ((arm / ARM_OF_LEG, f"assumed: the measured arm over {ARM_OF_LEG} (no foot seen in {need} "
                                           "frames)") if np.isfinite(arm) else
                        ((1 - OFFSET_RATIOS["hip_drop"]) * v, f"assumed: the hip's height above the ankle, "
                         f"{1 - OFFSET_RATIOS['hip_drop']:.2f} of V (no foot seen in {need} frames)"))
    arm_how = "measured"
    if not np.isfinite(arm):
        short.append("arms")
        arm, arm_how = ARM_OF_LEG * leg, f"assumed: ratio {ARM_OF_LEG} of the leg (no hand seen in {need} frames)"
    elif arm < MIN_ARM_OF_LEG * leg:
        arm, arm_how = ARM_OF_LEG * leg, f"assumed: ratio {ARM_OF_LEG} of the leg (the arms never stretch in this clip)"
    ua = SPLIT_RATIOS["arm"]
    th = SPLIT_RATIOS["leg"]
    character = Character(head_height=float(head_height), upper_arm=ua * arm, forearm=(1 - ua) * arm,
                          thigh=th * leg, shin=(1 - th) * leg, **off)
    # each field's how starts with "measured" or "assumed" (assumed_fields)
    measured.update({"upper_arm": f"{arm_how}; the arm split {ua} (ratio)",
                     "forearm": f"{arm_how}; the arm split {ua} (ratio)",
                     "thigh": f"{leg_how}; the leg split {th} (ratio)", "shin": f"{leg_how}; the leg split {th} (ratio)"})
    return ActorEstimate(character=character, noise_m=noise,
                         measured=measured, frames=n_head, short=tuple(dict.fromkeys(short)))


def character_yaml(character: Character, comment: str = "") -> str:
    """A character YAML (the fields of characters/default.yaml) that nodes.common.load_character reads."""
    head = "".join(f"# {line}\n" for line in comment.splitlines())
    return head + yaml.safe_dump({k: round(float(v), 5) for k, v in character.to_dict().items()}, sort_keys=False)
