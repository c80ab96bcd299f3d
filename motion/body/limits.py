"""Anatomical joint limits, and the averaging and re-fitting of joint-angle curves.

This module owns the seed's "reject anatomically impossible angles, average the angles over
intervals, re-fit B-splines" steps, as plain arrays in / arrays out.

Joint limits are judged on the *pose*, not on one representation of it: a limb's angles
(θ1, θ2, θ3) and (θ1 + 180°, 180° − θ2, −θ3) are the same limb (``design/CONVENTIONS.md``), so a
limb passes when either representation lies within the preset's θ1 arc, θ2 arc and flexion
interval (flexion = θ3 × ``motion.body.ik.FLEXION_SIGN``: elbows flex with θ3 > 0, knees with θ3 < 0),
and its upper segment points outside the preset's forbidden cones. Presets are written for the
left limbs; the right ones are their mirror images (θ1 → 180° − θ1, X → −X).

``"seed"``: the paper's Table 1 read literally. Arms: θ1 within −135°…45° (left; right mirrored
to 135°…315°), θ2 within ±90°. Legs by the same reading: θ1 within −180°…0° (the half-plane
centred on straight ahead, −90°, as the arms' is centred on forward-left, −45°), θ2 within ±90°.
Flexion 0…150° for elbows and knees (our choice: the table's middle-joint range is taken as
flexion only, never hyperextension). θ1 arcs 180° wide plus θ2 within ±90° mean the hand must be
in front of the shoulder's diagonal and the foot in front of the hip: a walk's back swing fails.

``"human"`` (the default), what differs from the seed and why:
- No θ2 arc, and the θ1 arcs are ``motion.body.ik``'s canonical half-planes (left arm −135°…45°,
  legs −180°…0°): 180° wide, so they reject nothing by themselves - every pose has exactly one
  representation inside - they only fix the representation the flexion is read in. Hands and
  feet go behind the shoulder and hip in every walk; what a shoulder or hip cannot do is
  described as directions the upper arm or thigh cannot point in (cones, representation-free):
  the upper arm within 25° of straight medial (through the chest: horizontal adduction more
  than 65° past straight ahead), the thigh within 35° of straight up (through the belly, hip
  flexion > 145°), within 30° of straight medial (through the other leg) or within 30° of
  straight back (hip extension > 60°). Why 25° and not the shoulder's own ~45° of horizontal
  adduction past straight ahead: the model's shoulders sit at fixed offsets from the head, so
  the torso's turn (±15-20° in a run) and the shoulder blade's reach show up as extra adduction;
  with a 30° cone, 10 of the clean run 16_36's 186 right-arm frames were rejected (the hand
  swinging across the chest, the upper arm 24-30° from straight medial in the model), 4 with 25°.
- Flexion −10°…165° for elbows and knees: bent the wrong way by more than 10° is rejected (a
  knee bent backwards, an elbow bent forwards); the 10° allow the small hyperextension people
  have and the model's vertical-plane approximation.
- Measured on the five real clips (walks, run, jump) through ``motion.body.ik`` on the actor's own
  shoulders, hips and bone lengths: no limb-frame is rejected by "human" (tests/test_limits.py).
Not checked: a forearm or shin through the torso (needs the character's sizes, not just angles).

Averaging is circular-safe: each angle column is unwrapped along time before the interval
means, and every angle leaves wrapped to (−180°, 180°]. A rejected or missing stretch is bridged
by the re-fit, except where its two ends are different poses (an angle of the limb changing by
more than ``POSE_CHANGE_DEG``: in this model a knee or elbow flipping to the other side of the
limb's plane): there the limb is held at the nearer end's pose (``hold_across_pose_changes``).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from motion.body.model import ANGLE_SLICE, JOINT_COLUMNS, LIMBS
from motion.body.ik import BEND_PLANE_CENTRE_DEG, FLEXION_SIGN, LIMB_KINDS, wrap180
from motion.curves.splines import fit_bspline

_EPS_DEG = 1e-9


@dataclass(frozen=True)
class LimbLimits:
    """Limits of one left limb (degrees). An arc (lo, hi) runs counter-clockwise from lo to hi."""

    theta1: tuple[float, float] | None = None     # None: any θ1
    theta2: tuple[float, float] | None = None     # None: any θ2
    flexion: tuple[float, float] = (-10.0, 165.0)  # θ3 × FLEXION_SIGN
    # Directions the upper segment may not point in: ((x, y, z) unit vector, half-angle degrees),
    # world frame of a character facing +Z (X = the left limb's lateral side).
    forbidden: tuple[tuple[tuple[float, float, float], float], ...] = ()

    def mirrored(self) -> "LimbLimits":
        """The right limb's limits: θ1 → 180° − θ1 (so the arc reverses), X → −X."""
        t1 = None if self.theta1 is None else (180.0 - self.theta1[1], 180.0 - self.theta1[0])
        cones = tuple(((-v[0], v[1], v[2]), a) for v, a in self.forbidden)
        return LimbLimits(theta1=t1, theta2=self.theta2, flexion=self.flexion, forbidden=cones)


@dataclass(frozen=True)
class JointLimits:
    """A named set of limits: one LimbLimits per left limb kind; the right side is mirrored."""

    name: str
    arm: LimbLimits
    leg: LimbLimits
    per_limb: tuple[LimbLimits, ...] = field(init=False, repr=False)

    def __post_init__(self):
        object.__setattr__(self, "per_limb", (self.arm, self.arm.mirrored(), self.leg, self.leg.mirrored()))

    @classmethod
    def preset(cls, name: str) -> "JointLimits":
        try:
            return PRESETS[name]
        except KeyError:
            raise ValueError(f"unknown joint-limit preset {name!r}; expected one of {sorted(PRESETS)}") from None


def _canonical_arc(limb: str) -> tuple[float, float]:
    centre = BEND_PLANE_CENTRE_DEG[limb]
    return (centre - 90.0, centre + 90.0)


PRESETS = {
    "seed": JointLimits(
        "seed",
        arm=LimbLimits(theta1=(-135.0, 45.0), theta2=(-90.0, 90.0), flexion=(0.0, 150.0)),
        leg=LimbLimits(theta1=(-180.0, 0.0), theta2=(-90.0, 90.0), flexion=(0.0, 150.0)),
    ),
    "human": JointLimits(
        "human",
        arm=LimbLimits(theta1=_canonical_arc("LeftArm"), flexion=(-10.0, 165.0),
                       forbidden=(((-1.0, 0.0, 0.0), 25.0),)),
        leg=LimbLimits(theta1=_canonical_arc("LeftLeg"), flexion=(-10.0, 165.0), forbidden=(
            ((0.0, 1.0, 0.0), 35.0), ((-1.0, 0.0, 0.0), 30.0), ((0.0, 0.0, -1.0), 30.0))),
    ),
}


def _in_arc(x: np.ndarray, arc) -> np.ndarray:
    if arc is None:
        return np.ones(np.shape(x), dtype=bool)
    lo, hi = arc
    width = hi - lo
    if width >= 360.0:
        return np.ones(np.shape(x), dtype=bool)
    d = np.mod(x - lo, 360.0)
    return (d <= width + _EPS_DEG) | (d >= 360.0 - _EPS_DEG)


def _upper_direction(theta1_deg: np.ndarray, theta2_deg: np.ndarray) -> np.ndarray:
    t1, t2 = np.radians(theta1_deg), np.radians(theta2_deg)
    return np.stack([np.cos(t2) * np.cos(t1), np.sin(t2), -np.cos(t2) * np.sin(t1)], axis=-1)


def limb_limit_violations(theta: np.ndarray, limb: str, limits: LimbLimits) -> np.ndarray:
    """(N, 3) bool: which of θ1, θ2, θ3 of one limb break ``limits`` (all False: the pose passes).

    ``limits`` is for this very limb (already mirrored for a right limb). NaN rows give False.
    """
    theta = np.asarray(theta, dtype=np.float64)
    sign = FLEXION_SIGN[LIMB_KINDS[limb]]
    t1, t2, t3 = theta[:, 0], theta[:, 1], theta[:, 2]
    reps = ((t1, t2, t3), (t1 + 180.0, 180.0 - t2, -t3))
    flags = []
    for a1, a2, a3 in reps:
        flex = sign * a3
        lo, hi = limits.flexion
        flags.append(np.stack([~_in_arc(a1, limits.theta1), ~_in_arc(a2, limits.theta2),
                               (flex < lo - _EPS_DEG) | (flex > hi + _EPS_DEG)], axis=1))
    a, b = flags
    # Report the representation with θ1 inside its arc and the fewest violations.
    score_a = a.sum(axis=1) + 3 * a[:, 0]
    score_b = b.sum(axis=1) + 3 * b[:, 0]
    bad = np.where((score_a <= score_b)[:, None], a, b)
    if limits.forbidden:
        u = _upper_direction(t1, t2)
        cone = np.zeros(theta.shape[0], dtype=bool)
        for v, half_angle in limits.forbidden:
            v = np.asarray(v, dtype=np.float64)
            cone |= u @ (v / np.linalg.norm(v)) > np.cos(np.radians(half_angle))
        bad = bad | cone[:, None] & np.array([True, True, False])
    bad &= np.isfinite(theta).all(axis=1)[:, None]
    return bad


def apply_joint_limits(joints, valid, limits: JointLimits | str = "human", whole_limb: bool = True):
    """Reject anatomically impossible limb poses.

    joints (N, 15) in JOINT_COLUMNS units, valid (N, 15) bool. Returns (valid_out (N, 15),
    rejected (N, 15)): ``rejected`` marks each angle value that breaks a limit (valid inputs
    only); ``valid_out`` is ``valid`` without them, and with ``whole_limb`` (default) without the
    limb's other two angles too (one impossible angle makes the whole limb's pose suspect).
    The root columns (HeadX..Z) are never rejected.
    """
    if isinstance(limits, str):
        limits = JointLimits.preset(limits)
    joints = np.asarray(joints, dtype=np.float64)
    valid = np.asarray(valid, dtype=bool)
    if joints.ndim != 2 or joints.shape[1] != len(JOINT_COLUMNS):
        raise ValueError(f"apply_joint_limits: joints must be (N, {len(JOINT_COLUMNS)}), got {joints.shape}")
    if valid.shape != joints.shape:
        raise ValueError(f"apply_joint_limits: valid must be {joints.shape}, got {valid.shape}")
    rejected = np.zeros_like(valid)
    valid_out = valid.copy()
    for i, limb in enumerate(LIMBS):
        cols = slice(3 + 3 * i, 6 + 3 * i)
        ok = valid[:, cols].all(axis=1)
        bad = limb_limit_violations(np.where(ok[:, None], joints[:, cols], np.nan), limb, limits.per_limb[i])
        bad &= valid[:, cols]
        rejected[:, cols] = bad
        if whole_limb:
            valid_out[:, cols] &= ~bad.any(axis=1)[:, None]
        else:
            valid_out[:, cols] &= ~bad
    return valid_out, rejected


def rejected_limb_fraction(rejected) -> np.ndarray:
    """(4,) fraction of frames in which each limb (LIMBS order) has a rejected angle."""
    rejected = np.asarray(rejected, dtype=bool)
    return np.array([rejected[:, 3 + 3 * i: 6 + 3 * i].any(axis=1).mean() for i in range(len(LIMBS))])


def _unwrap_valid(column: np.ndarray, ok: np.ndarray) -> np.ndarray:
    out = column.copy()
    if ok.any():
        out[ok] = np.unwrap(column[ok], period=360.0)
    return out


def _is_angle_column() -> np.ndarray:
    mask = np.zeros(len(JOINT_COLUMNS), dtype=bool)
    mask[ANGLE_SLICE] = True
    return mask


def average_intervals(times, joints, valid, interval_s: float, origin_s: float = 0.0, min_samples: int = 1):
    """Means of the joint values over intervals [origin + k·interval, origin + (k+1)·interval).

    times (N,) s increasing; joints (N, D) (D = 15: JOINT_COLUMNS, angle columns unwrapped before
    averaging, wrapped back after); valid (N, D). Intervals are aligned to ``origin_s`` rather than
    to the first sample, so consecutive windows of a stream average the same intervals.
    Returns (t_mid (K,), mean (K, D), valid (K, D)) for the K intervals holding samples: t_mid is
    the mean time of the interval's samples; a value is valid where at least ``min_samples`` of
    them are (its mean is NaN otherwise).
    """
    times = np.asarray(times, dtype=np.float64)
    joints = np.asarray(joints, dtype=np.float64)
    valid = np.asarray(valid, dtype=bool)
    if times.ndim != 1 or joints.ndim != 2 or joints.shape[0] != times.size or valid.shape != joints.shape:
        raise ValueError(f"average_intervals: expected times (N,), joints (N, D), valid (N, D); got "
                         f"{times.shape}, {joints.shape}, {valid.shape}")
    if not (np.isfinite(interval_s) and interval_s > 0):
        raise ValueError(f"average_intervals: interval_s must be a positive number of seconds, got {interval_s!r}")
    if times.size and (not np.all(np.isfinite(times)) or np.any(np.diff(times) < 0)):
        raise ValueError("average_intervals: times must be finite and non-decreasing")
    d = joints.shape[1]
    angle = _is_angle_column() if d == len(JOINT_COLUMNS) else np.zeros(d, dtype=bool)
    ok = valid & np.isfinite(joints)
    work = joints.copy()
    for c in np.flatnonzero(angle):
        work[:, c] = _unwrap_valid(joints[:, c], ok[:, c])
    if times.size == 0:
        return np.empty(0), np.empty((0, d)), np.zeros((0, d), dtype=bool)
    k = np.floor((times - origin_s) / interval_s + 1e-9).astype(np.int64)
    bins, start = np.unique(k, return_index=True)
    counts = np.add.reduceat(ok.astype(np.int64), start, axis=0)
    sums = np.add.reduceat(np.where(ok, work, 0.0), start, axis=0)
    t_mid = np.add.reduceat(times, start) / np.diff(np.append(start, times.size))
    out_valid = counts >= max(1, int(min_samples))
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(out_valid, sums / np.maximum(counts, 1), np.nan)
    mean[:, angle] = wrap180(mean[:, angle])
    return t_mid, mean, out_valid


def refit_joint_curves(t_samples, values, valid, out_times, smoothing=None, max_gap_s: float | None = None):
    """Cubic B-splines through averaged joint samples, evaluated at ``out_times``.

    t_samples (K,), values (K, D), valid (K, D) (e.g. from ``average_intervals``); angle columns
    (D = 15) are unwrapped along time before the fit and wrapped to (−180, 180] on output.
    smoothing: None interpolates the samples (the averaging already smoothed them), "gcv" or a
    lam >= 0 smooths (``motion.curves.splines.fit_bspline``). max_gap_s: the longest stretch without
    valid samples a curve may bridge (default 2.5 × the median sample spacing).
    Returns (fitted (M, D), valid_out (M, D)); never extrapolated beyond the valid samples.
    """
    t_samples = np.asarray(t_samples, dtype=np.float64)
    values = np.asarray(values, dtype=np.float64)
    valid = np.asarray(valid, dtype=bool)
    if values.ndim != 2 or values.shape[0] != t_samples.size or valid.shape != values.shape:
        raise ValueError(f"refit_joint_curves: expected t_samples (K,), values (K, D), valid (K, D); got "
                         f"{t_samples.shape}, {values.shape}, {valid.shape}")
    d = values.shape[1]
    if max_gap_s is None:
        max_gap_s = 2.5 * float(np.median(np.diff(t_samples))) if t_samples.size > 1 else 0.0
    angle = _is_angle_column() if d == len(JOINT_COLUMNS) else np.zeros(d, dtype=bool)
    ok = valid & np.isfinite(values)
    work = values.copy()
    for c in np.flatnonzero(angle):
        work[:, c] = _unwrap_valid(values[:, c], ok[:, c])
    fitted, valid_out = fit_bspline(t_samples, work, ok, out_times, smoothing=smoothing, max_gap_s=max_gap_s)
    fitted[:, angle] = wrap180(fitted[:, angle])
    return fitted, valid_out


# A limb's angles changing by more than this across a bridged gap: the two ends are different poses
# (in this model, the knee or elbow on the other side of the limb's plane), not one motion.
POSE_CHANGE_DEG = 90.0


def hold_across_pose_changes(t_samples, values, valid, out_times, fitted, fitted_valid,
                             max_change_deg: float = POSE_CHANGE_DEG) -> np.ndarray:
    """`fitted` with each limb held at its nearer end's pose across a gap whose ends are different poses.

    t_samples (K,), values (K, 15), valid (K, 15): the samples the curves were fitted to;
    out_times (M,), fitted (M, 15), fitted_valid (M, 15): the fit. A gap is a run of samples
    where a limb is not valid (rejected by the limits, or missing) between two where it is. When
    one of the limb's angles differs by more than max_change_deg between those two ends, a
    spline through the gap sweeps the limb through poses neither end has (on the Pose2Sim demo, a
    knee bent 87° whose leg plane turns past frontal: the pose rule of motion.body.ik flips the knee
    to the other side, the limits reject the medial one, and the bridge swung the foot 25-30 cm,
    through the floor). Those output frames take the nearer end's angles instead: the limb
    changes pose once, at the middle of the gap, as the model itself would at the flip.
    """
    out = np.array(fitted, dtype=np.float64, copy=True)
    t_samples = np.asarray(t_samples, dtype=np.float64)
    out_times = np.asarray(out_times, dtype=np.float64)
    values = np.asarray(values, dtype=np.float64)
    valid = np.asarray(valid, dtype=bool)
    for i in range(len(LIMBS)):
        cols = slice(3 + 3 * i, 6 + 3 * i)
        ok = np.flatnonzero(valid[:, cols].all(axis=1) & np.isfinite(values[:, cols]).all(axis=1))
        for k0, k1 in zip(ok[:-1], ok[1:]):
            if k1 == k0 + 1:
                continue
            a, b = values[k0, cols], values[k1, cols]
            if np.max(np.abs(wrap180(b - a))) <= max_change_deg:
                continue
            inside = (out_times > t_samples[k0]) & (out_times < t_samples[k1]) & fitted_valid[:, cols].all(axis=1)
            nearer_a = out_times - t_samples[k0] <= t_samples[k1] - out_times
            out[inside & nearer_a, cols] = a
            out[inside & ~nearer_a, cols] = b
    return out


def limit_and_refit(t, values, valid, limits: JointLimits | str, interval_s: float, out_times,
                    max_gap_s: float = 0.25):
    """The seed's three steps on one clip or window: (checked_valid, rejected, fitted, fitted_valid).

    ``apply_joint_limits`` (``limits`` a preset name or a JointLimits), ``average_intervals`` over
    intervals centred on whole multiples of ``interval_s`` from t = 0 (so a live window averages
    the same intervals as the whole clip), then ``refit_joint_curves`` evaluated at ``out_times``,
    bridging rejected or missing stretches up to ``max_gap_s`` (at least one interval), each
    limb held at the nearer end's pose across a gap between two different poses
    (``hold_across_pose_changes``).
    checked_valid/rejected: (N, 15) at ``t``; fitted/fitted_valid: (len(out_times), 15).
    """
    out_times = np.asarray(out_times, dtype=np.float64)
    ok, rejected = apply_joint_limits(values, valid, limits)
    t_mid, mean, mean_ok = average_intervals(t, values, ok, interval_s, origin_s=-0.5 * interval_s)
    if len(t_mid) >= 2:
        # The interval means sit half an interval inside the clip's ends: hold the curves over
        # that last half interval instead of leaving the first and last frames without a value.
        edge = (out_times >= t_mid[0] - interval_s) & (out_times <= t_mid[-1] + interval_s)
        at = np.where(edge, np.clip(out_times, t_mid[0], t_mid[-1]), out_times)
        fitted, fit_ok = refit_joint_curves(t_mid, mean, mean_ok, at, max_gap_s=max(max_gap_s, interval_s))
        fitted = hold_across_pose_changes(t_mid, mean, mean_ok, at, fitted, fit_ok)
    else:
        fitted = np.full((len(out_times), values.shape[1]), np.nan)
        fit_ok = np.zeros((len(out_times), values.shape[1]), bool)
    return ok, rejected, fitted, fit_ok
