"""The seed's limb-length check (its eq. 1): a hand or foot out of its limb's reach is invalid.

This module owns the test of each frame against the character's limb lengths. The limb bases
come from the head by the character's fixed offsets (:func:`motion.body.model.limb_bases`: shoulders
and hips, no torso rotation); a hand farther from its shoulder than upper_arm + forearm, or a
foot farther from its hip than thigh + shin, by more than the factor (1 + tolerance), cannot be
reached by the character's IK and is marked invalid. The positions must already be scaled to
the character (:mod:`motion.body.scaling`). Per frame and stateless, so it runs the same on a clip
and on a live window.

A length check that knows the noise (:func:`clamp_limb_lengths`, issue #10.3): straight arms and
legs are the most common poses there are, and measurement noise puts half of them a little
beyond reach. An effector beyond its limb's reach by at most ``tolerance_m`` (the node derives it
from the measured jitter of the tracks, ``motion.body.actor.noise_per_effector``: a few sigma) is
pulled radially onto the reach sphere and flagged clamped (still valid); beyond that it is
rejected, as the seed does.

The whole body (:func:`check_bone_lengths`): where the input carries the shoulders, elbows, hips
and knees, every bone between two of those points and the hands and feet is judged against the
full body's length (motion.body.full.FullBody, the take's own): the upper arms, forearms, thighs,
shins and the shoulders' and hips' widths. A bone longer or shorter than its length by more than
the tolerance rejects its far end (a wrist for a forearm), or both ends of a width (which of the
two is wrong is not known). The shoulders' width is the full body's with its clavicles level: a
shrug shortens it (by 13 % at 30°), within the default tolerance of 25 %. A width is short (the
shoulders' 15-20 cm between MediaPipe's landmarks, the hips' 10-14), so it may also be off by up to
`width_tolerance_m` (WIDTH_TOLERANCE_M: two landmarks' scatter) before its ends are rejected; the
hips judged by the facing (below) keep that rule alone.

The hips' width judged by the facing (`check_bone_lengths(facing_deg=...)`, issue #25): the hips are
10-14 cm apart, so 25 % of it is 3 cm, less than two landmarks' own scatter (each 2-3 cm against
the truth); on the rendered walk and dance (graphs/video.yaml, the eight pairs 75-105° apart) both
hips were within 60 mm of the truth in 97 of the 110 frames whose hip width was off by 25-50 %,
and rejecting both ends threw them away. Where the nose and ears are seen, a hip width off its
length is kept while its line lies within `facing_deg` of the person's left from the head (`widths_from_facing_deg`), and both hips are rejected only beyond it:
a wrong pair of hips is one whose line has turned (the landmarks merged in a side view, one
crossed in a back view), and the line is what turns the pelvis. The shoulders stay judged by
their length: their wrong widths (the walk's) lie as near the facing as the right ones.

The reach of a whole body's hands and feet (:func:`clamp_limb_reach`): where the limb's base (the
shoulder or hip keypoint) is measured, the seed's head model is not used for that limb. It places
the bases at fixed offsets from the head in the world frame, so a person who turns or leans has them
a hip's width away from the real ones, and on the rendered walk (a circle) it rejected 114 hands and
feet whose median error against the truth was 22-30 mm (issue #25). With its middle joint (elbow,
knee) measured too, the limb is judged by its bones alone; with only its base, by the reach from
that base against the full body's two bones, with the bones' own relative tolerance.
"""
from __future__ import annotations

import numpy as np

from motion.body.model import Character, facing_from_head, limb_bases

_UP = np.array([0.0, 1.0, 0.0])

__all__ = ["LengthCheckError", "limb_reach_ratio", "check_limb_lengths", "clamp_limb_lengths", "BONES",
           "bone_lengths_of_body", "check_bone_lengths", "LIMB_CHAINS", "clamp_limb_reach", "HIP_FACING_DEG",
           "widths_from_facing_deg", "WIDTH_TOLERANCE_M", "widths_against_facing", "FACING_LINES",
           "FACING_LINE_DEG"]


class LengthCheckError(ValueError):
    """Bad input to the limb-length check."""


def _check(positions, valid=None):
    positions = np.asarray(positions, dtype=np.float64)
    if positions.ndim < 2 or positions.shape[-2:] != (5, 3):
        raise LengthCheckError(f"positions: expected shape (..., 5, 3) in EFFECTORS order, got {positions.shape}")
    if valid is None:
        return positions, None
    valid = np.asarray(valid, dtype=bool)
    if valid.shape != positions.shape[:-1]:
        raise LengthCheckError(f"valid: expected shape {positions.shape[:-1]} to match positions, got {valid.shape}")
    return positions, valid


def limb_reach_ratio(positions, character: Character) -> np.ndarray:
    """(..., 4) distance from each limb's base to its end-effector over the limb's full length.

    Limbs in LIMBS order (LeftArm, RightArm, LeftLeg, RightLeg); NaN where the head or the
    effector is NaN. A ratio above 1 is beyond the character's reach.
    """
    positions, _ = _check(positions)
    bases = limb_bases(positions[..., 0, :], character)                  # (..., 4, 3)
    reach = np.linalg.norm(positions[..., 1:, :] - bases, axis=-1)        # (..., 4)
    return reach / character.limb_lengths().sum(axis=1)


def check_limb_lengths(positions, valid, character: Character, tolerance: float = 0.05) -> np.ndarray:
    """Mask (..., 5) of length violations: effectors beyond (1 + tolerance) x their limb's length.

    Only samples whose effector and head are both valid can be judged; the others are never
    flagged (they are already invalid or their base is unknown). The head column is always False.
    """
    positions, valid = _check(positions, valid)
    if not isinstance(character, Character):
        raise LengthCheckError(f"character: expected a motion.body.model.Character, got {type(character).__name__}")
    if not (np.isfinite(tolerance) and tolerance >= 0):
        raise LengthCheckError(f"tolerance: expected a fraction >= 0, got {tolerance!r}")
    with np.errstate(invalid="ignore"):
        beyond = limb_reach_ratio(positions, character) > 1.0 + tolerance   # NaN compares False
    judged = valid[..., 1:] & valid[..., :1]
    mask = np.zeros(valid.shape, dtype=bool)
    mask[..., 1:] = beyond & judged
    return mask


def clamp_tolerance(noise_m: float, noise_sigmas: float = 3.0, min_m: float = 0.005,
                    unknown_m: float = 0.03) -> float:
    """How far beyond reach (m) an effector is pulled onto the reach sphere rather than rejected:
    noise_sigmas times the measured jitter, at least min_m; unknown_m when no jitter was measured."""
    if not np.isfinite(noise_m):
        return unknown_m
    return max(min_m, noise_sigmas * noise_m)


def clamp_limb_lengths(positions, valid, character: Character, tolerance_m=0.0
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(positions, clamped (..., 5), rejected (..., 5)) for effectors beyond their limb's reach.

    tolerance_m: metres beyond the full limb length (a scalar, or one per hand and foot (4,) in
    LIMBS order). Beyond reach by at most that: the effector is moved along the line from its base
    onto the reach sphere (clamped); beyond by more: rejected (its position is left as it was).
    Only samples whose effector and head are both valid are judged; the head is never flagged.
    """
    positions, valid = _check(positions, valid)
    if not isinstance(character, Character):
        raise LengthCheckError(f"character: expected a motion.body.model.Character, got {type(character).__name__}")
    tol = np.broadcast_to(np.asarray(tolerance_m, dtype=np.float64), (4,)) if np.ndim(tolerance_m) <= 1 else None
    if tol is None or not (np.all(np.isfinite(tol)) and np.all(tol >= 0)):
        raise LengthCheckError(f"tolerance_m: expected metres >= 0 (a scalar or 4 values), got {tolerance_m!r}")
    full = character.limb_lengths().sum(axis=1)                               # (4,)
    bases = limb_bases(positions[..., 0, :], character)
    v = positions[..., 1:, :] - bases
    reach = np.linalg.norm(v, axis=-1)
    judged = valid[..., 1:] & valid[..., :1]
    with np.errstate(invalid="ignore"):
        over = np.where(judged, reach - full, -np.inf)
    rej, clamp = over > tol, (over > 0) & (over <= tol)
    out = positions.copy()
    with np.errstate(invalid="ignore", divide="ignore"):
        pulled = bases + v * (full / reach)[..., None]
    out[..., 1:, :] = np.where(clamp[..., None], pulled, positions[..., 1:, :])
    shape = valid.shape
    clamped, rejected = np.zeros(shape, dtype=bool), np.zeros(shape, dtype=bool)
    clamped[..., 1:], rejected[..., 1:] = clamp, rej
    return out, clamped, rejected


# (name, near point, far point, both ends judged): the bones check_bone_lengths judges, each after
# the bones nearer the trunk (a rejected elbow leaves its forearm unjudged).
BONES = (("shoulder width", "LeftShoulder", "RightShoulder", True), ("hip width", "LeftHip", "RightHip", True),
         ("left upper arm", "LeftShoulder", "LeftElbow", False), ("right upper arm", "RightShoulder", "RightElbow", False),
         ("left forearm", "LeftElbow", "LeftHand", False), ("right forearm", "RightElbow", "RightHand", False),
         ("left thigh", "LeftHip", "LeftKnee", False), ("right thigh", "RightHip", "RightKnee", False),
         ("left shin", "LeftKnee", "LeftFoot", False), ("right shin", "RightKnee", "RightFoot", False))


def bone_lengths_of_body(body) -> dict:
    """{bone name: length m} of BONES on a motion.body.full.FullBody: the distance between the two
    joints in its rest pose (full_body_fk, every rotation zero), which every pose keeps."""
    from motion.body.full import HUMANOID_JOINTS, JOINT_KEYPOINTS, full_body_fk

    rest = full_body_fk(np.zeros((1, 3)), np.zeros((1, len(HUMANOID_JOINTS), 3)), body)[0]
    at = {JOINT_KEYPOINTS[j]: rest[i] for i, j in enumerate(HUMANOID_JOINTS) if j in JOINT_KEYPOINTS}
    return {name: float(np.linalg.norm(at[a] - at[b])) for name, a, b, _ in BONES}


def _check_named(X: np.ndarray, ok: np.ndarray, names: list, tolerance: float, tolerance_m: float) -> None:
    """Named points (N, K, 3) and valid (N, K) for K names, and two tolerances >= 0, or a named error."""
    if X.ndim != 3 or X.shape[1:] != (len(names), 3) or ok.shape != X.shape[:2]:
        raise LengthCheckError(f"points {X.shape} / valid {ok.shape}: expected (N, {len(names)}, 3) and (N, "
                               f"{len(names)}) for the {len(names)} names")
    if not (np.isfinite(tolerance) and tolerance >= 0 and np.isfinite(tolerance_m) and tolerance_m >= 0):
        raise LengthCheckError(f"tolerance {tolerance!r}, tolerance_m {tolerance_m!r}: expected numbers >= 0")


def check_bone_lengths(points, valid, names, lengths: dict, tolerance: float = 0.25, tolerance_m: float = 0.0,
                       facing_deg: float | None = None, width_tolerance_m: float = 0.0) -> tuple[np.ndarray, dict]:
    """(rejected (N, K), {bone name: rejections}) of named points (N, K, 3) against bone `lengths`
    (m, bone_lengths_of_body's names; a bone whose points or length are not there is not judged).

    A bone judged where both its ends are valid (and not already rejected) is off when its length
    differs from its own by more than max(tolerance x the length, tolerance_m); then its far point
    is rejected, or both for a width. With `facing_deg` (degrees), a width of FACING_WIDTHS (the
    hips) off its length is kept where its line lies within facing_deg of the person's left from
    the nose and ears (`widths_from_facing_deg`; the module's docstring says why), judged by its
    length alone where they are not seen. A width (the shoulders', the hips' where not judged by the
    facing) is off only beyond `width_tolerance_m` (m) as well: a short bone whose two ends each carry
    a landmark's own scatter (WIDTH_TOLERANCE_M says why). Invalid points are never rejected."""
    if not (np.isfinite(width_tolerance_m) and width_tolerance_m >= 0):
        raise LengthCheckError(f"width_tolerance_m {width_tolerance_m!r}: expected metres >= 0")
    X = np.asarray(points, dtype=np.float64)
    ok = np.asarray(valid, dtype=bool).copy()
    names = list(names)
    _check_named(X, ok, names, tolerance, tolerance_m)
    idx = {n: i for i, n in enumerate(names)}
    rejected = np.zeros(ok.shape, dtype=bool)
    counts = {}
    for name, a, b, both in BONES:
        length = lengths.get(name)
        if a not in idx or b not in idx or length is None or not np.isfinite(length):
            continue
        i, j = idx[a], idx[b]
        judged = ok[:, i] & ok[:, j]
        by_facing = both and facing_deg is not None and (a, b) in FACING_WIDTHS
        # a width judged by the facing keeps that rule alone: a turned hips' line is what is wrong there
        allowed = max(tolerance * length, tolerance_m, width_tolerance_m if both and not by_facing else 0.0)
        with np.errstate(invalid="ignore"):
            off = judged & (np.abs(np.linalg.norm(X[:, i] - X[:, j], axis=-1) - length) > allowed)
        if by_facing:
            with np.errstate(invalid="ignore"):
                off &= ~(widths_from_facing_deg(X, ok, names, a, b) <= facing_deg)
        for k in ((i, j) if both else (j,)):
            rejected[off, k] = True
            ok[off, k] = False
        if off.any():
            counts[name] = int(off.sum())
    return rejected, counts


# The widths whose left point must lie on the person's left of the facing (widths_against_facing),
# and whose line is judged against it rather than their length (check_bone_lengths' facing_deg).
FACING_WIDTHS = (("LeftHip", "RightHip"),)
# How far (degrees) a hip width off its length may turn from the person's left of the facing and be
# kept. Chosen on the rendered walk (the dance held out): over its and the dance's pairs the hips the
# width check rejected lay 18-26° (median) from it where both were within 2x their joint's median
# error of the truth, 101-133° where one was farther (bench/RESULTS.md "Coverage: what the stages
# threw away (issue #25)"); 60 kept more of the walk's hips (90-98 % of its frames against 88-96 %)
# but turned its trunk twist 10.7 -> 12.7° RMSE on cam2 + cam3.
HIP_FACING_DEG = 45.0


def _facing_left(X: np.ndarray, ok: np.ndarray, idx: dict) -> tuple[np.ndarray, np.ndarray]:
    """((N,) the nose and both ears valid, (N, 3) the person's left of the facing from them:
    motion.body.model.facing_from_head, the nose against the ears' midpoint)."""
    seen = ok[:, idx["Nose"]] & ok[:, idx["LeftEar"]] & ok[:, idx["RightEar"]]
    facing = facing_from_head(X[:, idx["Nose"]], (X[:, idx["LeftEar"]] + X[:, idx["RightEar"]]) / 2)
    return seen, np.cross(_UP, facing)


def widths_from_facing_deg(points, valid, names, left: str, right: str) -> np.ndarray:
    """(N,) degrees 0-180: the horizontal direction from the `right` point to the `left` one against
    the person's left of the facing from the nose and ears, NaN where any of the five is invalid
    (or not in `names`)."""
    X = np.asarray(points, dtype=np.float64)
    ok = np.asarray(valid, dtype=bool)
    idx = {n: i for i, n in enumerate(names)}
    out = np.full(len(X), np.nan)
    if not all(k in idx for k in ("Nose", "LeftEar", "RightEar", left, right)):
        return out
    seen, side = _facing_left(X, ok, idx)
    seen &= ok[:, idx[left]] & ok[:, idx[right]]
    d = X[:, idx[left]] - X[:, idx[right]]
    with np.errstate(invalid="ignore"):
        turn = np.degrees(np.arctan2(d[:, 2], d[:, 0]) - np.arctan2(side[:, 2], side[:, 0]))
    out[seen] = np.abs((turn + 180.0) % 360.0 - 180.0)[seen]
    return out


def widths_against_facing(points, valid, names, widths=FACING_WIDTHS, max_deg: float = 90.0) -> np.ndarray:
    """(N, K) the points of a width (default the hips) rejected where its left point lies on the
    person's right: the width's horizontal direction more than `max_deg` (90) from the left of the
    facing (motion.body.model.facing_from_head: the nose against the ears' midpoint, which do not
    move when a detector swaps left and right). A frame with its nose or either ear invalid is not judged.

    Where one view crosses a leg's hips but not its knees and ankles (the rendered dance's back
    view cam3, frames 27-31, its knees and ankles collapsed onto one leg), a limb's left/right
    decided whole keeps the hips crossed; the IK then turns the pelvis half round to follow.

    Below 90 (`max_deg`, e.g. FACING_LINE_DEG; the hips, or FACING_LINES): a line turned far from the
    facing whatever its length. One view's hips or shoulders labelled one way and the other view's
    the other (the shoulders and hips decided apart from their limbs, the triangulate node's
    `left_right_trunk_apart`) triangulate as a width of about the right length whose line has turned
    (the rendered dance's cam3+cam4 frames 95-98, the hips 71-87 deg from the facing; 116-119, the
    shoulders 60-73 deg) and which no bone's length tells."""
    if not (np.isfinite(max_deg) and 0.0 <= max_deg <= 180.0):
        raise LengthCheckError(f"max_deg {max_deg!r}: expected degrees 0-180")
    X = np.asarray(points, dtype=np.float64)
    ok = np.asarray(valid, dtype=bool)
    names = list(names)
    idx = {n: i for i, n in enumerate(names)}
    rejected = np.zeros(ok.shape, dtype=bool)
    for a, b in widths:
        if a not in idx or b not in idx:
            continue
        with np.errstate(invalid="ignore"):
            turned = widths_from_facing_deg(X, ok, names, a, b) > max_deg     # NaN (not seen) compares False
        rejected[turned, idx[a]] = rejected[turned, idx[b]] = True
    return rejected


# The widths judged by their line against the facing below 90 degrees (widths_against_facing's max_deg).
FACING_LINES = (("LeftShoulder", "RightShoulder"), ("LeftHip", "RightHip"))
# How far (degrees) the hips' (or shoulders') line may turn from the person's left of the facing and be
# kept, whatever its width (the length_check node's facing_line_deg; its default 0 leaves the test off,
# and no graph sets it). Chosen on the rendered **walk** (the dance held out), in-process on the logged
# scaler keypoints of the default and `left_right_trunk_apart` runs through the lengths stage and the
# 4.5 Hz spline: the walk's twist on its four pairs 60-150 deg apart best at 55 (50 turned cam1+cam2
# 11.3 -> 11.8 deg, 60 gave back cam1+cam4's 11.6 -> 12.1). Through the graph the hips alone at 55 turn
# the twist 0-0.8 deg nearer the truth on all eight such pairs but cost up to 11 points of the hips'
# coverage (the dance's cam1+cam4 96 -> 85 %), the shoulders too up to 14 (their line lies up to 100 deg
# from the facing in the dance's right frames: its head turns on the trunk): not adopted (bench/RESULTS.md
# "Trunk twist: the shoulders' and hips' lines against the facing, and `left_right_trunk_apart` again").
FACING_LINE_DEG = 55.0


# How far (m) a width (the shoulders', the hips') may be off its length before its ends are judged
# wrong, whatever its fraction (graphs/video.yaml sets it; the node's default is 0, the relative
# tolerance alone): the sum of two landmarks' own scatter, each 2-3 cm against the truth, so a width
# 6 cm off can still have both ends right. The take's width is itself a median of MediaPipe's (the
# rendered dance's back views: 0.149 m against the truth's 0.196), so 25 % of it rejected the
# shoulders where they lay right at the truth's width. Chosen on the rendered **dance** (where the
# widths were lost; the walk held out, whose pairs 75-105° apart lose few): on its cam3 + cam4 and
# cam2 + cam3 the shoulders' coverage 58-68 -> 77-83 %, their p95 within 7 mm (bench/RESULTS.md
# "Against the truth: widths by two landmarks' scatter, twists set at their range's end (issue #25)").
WIDTH_TOLERANCE_M = 0.06


# (end-effector, base point, middle point, the base's bone, the far bone) of each limb, in LIMBS order.
LIMB_CHAINS = (("LeftHand", "LeftShoulder", "LeftElbow", "left upper arm", "left forearm"),
               ("RightHand", "RightShoulder", "RightElbow", "right upper arm", "right forearm"),
               ("LeftFoot", "LeftHip", "LeftKnee", "left thigh", "left shin"),
               ("RightFoot", "RightHip", "RightKnee", "right thigh", "right shin"))


def clamp_limb_reach(points, valid, names, lengths: dict, tolerance_m: float = 0.0, tolerance: float = 0.25
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(points, clamped (N, K), rejected (N, K), judged (N, 4)): the hands' and feet's reach from
    their measured limb bases.

    points (N, K, 3) named by `names`, valid (N, K), lengths: bone_lengths_of_body's. For each limb
    (LIMB_CHAINS) in a frame where its effector and base are valid, `judged` is set (the caller's
    head-model check is not needed there). Where its middle joint is valid as well, the bones judge
    the limb (check_bone_lengths) and nothing is done here. Otherwise the effector's distance from
    the base against the two bones' sum L: beyond by at most `tolerance_m` (the noise), pulled onto
    the sphere (clamped); beyond L x (1 + tolerance) and by more than `tolerance_m`, rejected (its
    position left as it was); in between, kept as measured (the bones' own estimate is that
    uncertain). A limb whose points or lengths are not there is not judged.
    """
    X = np.asarray(points, dtype=np.float64).copy()
    ok = np.asarray(valid, dtype=bool)
    names = list(names)
    _check_named(X, ok, names, tolerance, tolerance_m)
    idx = {n: i for i, n in enumerate(names)}
    clamped, rejected = np.zeros(ok.shape, dtype=bool), np.zeros(ok.shape, dtype=bool)
    judged = np.zeros((len(X), len(LIMB_CHAINS)), dtype=bool)
    for k, (end, base, middle, near_bone, far_bone) in enumerate(LIMB_CHAINS):
        full = lengths.get(near_bone, np.nan) + lengths.get(far_bone, np.nan)
        if end not in idx or base not in idx or not np.isfinite(full):
            continue
        e, b = idx[end], idx[base]
        judged[:, k] = ok[:, e] & ok[:, b]
        alone = judged[:, k] & ~(ok[:, idx[middle]] if middle in idx else False)
        v = X[:, e] - X[:, b]
        reach = np.linalg.norm(v, axis=-1)
        with np.errstate(invalid="ignore"):
            over = np.where(alone, reach - full, -np.inf)
        rej = (over > tolerance * full) & (over > tolerance_m)
        pull = (over > 0) & (over <= tolerance_m)
        X[pull, e] = X[pull, b] + v[pull] * (full / reach[pull])[:, None]
        clamped[:, e], rejected[:, e] = pull, rej
    return X, clamped, rejected, judged
