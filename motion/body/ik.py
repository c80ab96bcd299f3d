"""Closed-form inverse kinematics of the seed's limbs (the exact inverse of ``motion.body.model.fk_limb``).

This module owns the mapping from end-effector positions to the 15 joint values of
``JOINT_COLUMNS``: per limb θ1 from the azimuth of the target about the base, γ from the law of
cosines, θ2 = atan2(β, α) − η, θ3 = ±γ (the seed's eqs. 2-8, see ``design/CONVENTIONS.md``).

Two decisions the closed form leaves open, made here:

1. **Which pose** (where the elbow or knee goes). Every target has two poses, mirror images
   across the base-target line inside the limb's vertical plane. The pose is the one whose
   *canonical* representation - θ1 folded into the limb's half-plane ``BEND_PLANE_CENTRE_DEG``
   ± 90°, θ3 of the limb's ``FLEXION_SIGN`` - exists: left arm θ1 in −135°…45° (the seed's
   Table 1 range, centred on forward-left), right arm mirrored (centred on −135°, forward-right),
   with θ3 ≥ 0; legs θ1 in −180°…0° (centred on forward, −90°) with θ3 ≤ 0. So an elbow is
   behind the shoulder-wrist line when the hand hangs and below it when the arm is raised to
   the front or side, and a knee is in front of the hip-ankle line whenever the foot is below
   the hip. (``motion.capture.synthetic.generated_walk`` uses the same representation.)
2. **Which representation** of that pose. (θ1 + 180°, 180° − θ2, −θ3) is the same pose, so θ1 is
   only decided modulo 180°; it is chosen *continuous*: each frame takes the branch nearest the
   previous frame's θ1 (a period-180° unwrap of the azimuth), starting from the canonical branch
   (or from ``theta1_prev``, the state a live node passes from window to window). So when a foot
   passes under its hip θ1 keeps its value and α changes sign, instead of θ1 jumping by 180°.
   The pose rule of (1) still holds, so θ3 can change sign along a clip without θ1 jumping:
   that happens only where the target crosses the edge of the canonical half-plane (a foot
   passing beside its hip, the plane of the leg then being frontal and the knee's side
   flipping between medial and lateral, the one pose change this model cannot make smoothly).

Where the azimuth is undefined (target straight above/below the base, horizontal distance
ρ ≤ ``hold_radius``) θ1 is held from the previous frame and the target is projected onto that
plane. The default hold radius is 1e-12 of the limb length, so FK(IK(p)) = p to rounding for
every reachable p; a node fed noisy triangulations can pass a few centimetres to stop the
azimuth of noise from turning the plane, at the cost of up to ``hold_radius`` of error in the
held frames (reported in ``held``).

Unreachable targets (|p − B| > l1 + l2) give the straight limb pointing at the target; targets
too close (|p − B| < |l1 − l2|) give the fully folded limb pointing at it; both are flagged.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from motion.body.model import EFFECTORS, JOINT_COLUMNS, LIMBS, Character, limb_bases

LIMB_KINDS = {"LeftArm": "arm", "RightArm": "arm", "LeftLeg": "leg", "RightLeg": "leg"}
# θ1 at the centre of each limb's canonical half-plane, degrees (see the module docstring).
BEND_PLANE_CENTRE_DEG = {"LeftArm": -45.0, "RightArm": -135.0, "LeftLeg": -90.0, "RightLeg": -90.0}
# Sign of θ3 in the canonical representation: the way an elbow / a knee flexes.
FLEXION_SIGN = {"arm": 1.0, "leg": -1.0}

_REL_HOLD = 1e-12
_REL_REACH_TOL = 1e-12


def wrap180(deg):
    """Angles (degrees) wrapped to (−180, 180]."""
    deg = np.asarray(deg, dtype=np.float64)
    out = 180.0 - np.mod(180.0 - deg, 360.0)
    # np.mod of a tiny negative number is 360.0 exactly: that would give -180, outside the range.
    return np.where(out <= -180.0, out + 360.0, out)[()]


@dataclass(frozen=True)
class LimbIK:
    """One limb's IK over N frames."""

    theta: np.ndarray        # (N, 3) θ1, θ2, θ3 in degrees, wrapped to (−180, 180]; NaN where invalid
    reachable: np.ndarray    # (N,) bool: l1 − l2 ≤ |p − B| ≤ l1 + l2 (False where invalid)
    held: np.ndarray         # (N,) bool: θ1 held from the previous frame (target within hold_radius)
    theta1_last: float       # θ1 of the last valid frame (degrees), the state for the next window; NaN if none


def _limb_name(limb: str, side: str | None) -> str:
    if limb in LIMB_KINDS:
        return limb
    if limb not in ("arm", "leg"):
        raise ValueError(f"limb must be 'arm', 'leg' or one of {LIMBS}, got {limb!r}")
    side = "left" if side is None else side
    if side not in ("left", "right"):
        raise ValueError(f"side must be 'left' or 'right', got {side!r}")
    return ("Left" if side == "left" else "Right") + ("Arm" if limb == "arm" else "Leg")


def _continuous_theta1(az: np.ndarray, defined: np.ndarray, centre: float, theta1_prev,
                       clear: np.ndarray | None = None) -> tuple[np.ndarray, float]:
    """θ1 per frame (unwrapped, degrees): the azimuth branch nearest the previous frame's θ1.

    Without ``theta1_prev`` the branch is anchored at the first ``clear`` frame (target well away
    from the base's vertical, so its azimuth is not the azimuth of noise), canonical there, and
    unwrapped forwards and backwards from it.
    """
    n = az.shape[0]
    idx = np.flatnonzero(defined)
    if not idx.size:
        start = float(theta1_prev) if theta1_prev is not None and np.isfinite(theta1_prev) else centre
        return np.full(n, start), start
    if theta1_prev is not None and np.isfinite(theta1_prev):
        seq = np.unwrap(np.concatenate([[float(theta1_prev)], az[idx]]), period=180.0)[1:]
    else:
        good = np.flatnonzero(clear[idx]) if clear is not None else np.empty(0, int)
        k = int(good[0]) if good.size else 0
        anchor = centre + (np.mod(az[idx[k]] - centre + 90.0, 180.0) - 90.0)
        fwd = np.unwrap(np.concatenate([[anchor], az[idx[k:]]]), period=180.0)[1:]
        back = np.unwrap(np.concatenate([[anchor], az[idx[:k + 1]][::-1]]), period=180.0)[1:][::-1]
        seq = np.concatenate([back[:-1], fwd])
    pos = np.searchsorted(idx, np.arange(n), side="right") - 1
    theta1 = np.where(pos >= 0, seq[np.clip(pos, 0, None)], seq[0])
    return theta1, float(seq[-1])


def solve_limb_ik(base, target, l1: float, l2: float, limb: str = "arm", theta1_prev: float | None = None, *,
                  side: str | None = None, hold_radius: float = 0.0, valid=None) -> LimbIK:
    """IK of one limb: base (N, 3), target (N, 3), segment lengths l1, l2 (m).

    ``limb`` is "arm" or "leg" (with ``side`` "left" (default) or "right") or a name of LIMBS.
    ``theta1_prev`` is the previous window's ``theta1_last`` (keeps θ1 continuous across calls).
    ``valid`` (N,) marks usable frames (default: finite base and target).
    """
    name = _limb_name(limb, side)
    kind = LIMB_KINDS[name]
    base = np.asarray(base, dtype=np.float64)
    target = np.asarray(target, dtype=np.float64)
    if base.ndim == 1:
        base = np.broadcast_to(base, target.shape)
    if target.ndim != 2 or target.shape[1] != 3 or base.shape != target.shape:
        raise ValueError(f"solve_limb_ik: base and target must be (N, 3), got {base.shape} and {target.shape}")
    for what, v in (("l1", l1), ("l2", l2)):
        if not (np.isfinite(v) and v > 0):
            raise ValueError(f"solve_limb_ik: {what} must be a positive length, got {v!r}")
    if not (np.isfinite(hold_radius) and hold_radius >= 0):
        raise ValueError(f"solve_limb_ik: hold_radius must be ≥ 0 metres, got {hold_radius!r}")
    n = target.shape[0]
    ok = np.isfinite(base).all(axis=1) & np.isfinite(target).all(axis=1)
    if valid is not None:
        valid = np.asarray(valid, dtype=bool)
        if valid.shape != (n,):
            raise ValueError(f"solve_limb_ik: valid must be ({n},), got {valid.shape}")
        ok &= valid
    d = np.where(ok[:, None], target - base, 0.0)
    rho = np.hypot(d[:, 0], d[:, 2])
    hold = max(hold_radius, _REL_HOLD * (l1 + l2))
    defined = ok & (rho > hold)
    az = np.degrees(np.arctan2(-d[:, 2], d[:, 0]))
    centre = BEND_PLANE_CENTRE_DEG[name]
    theta1, last = _continuous_theta1(az, defined, centre, theta1_prev, clear=rho > 0.15 * (l1 + l2))

    t1 = np.radians(theta1)
    alpha = d[:, 0] * np.cos(t1) - d[:, 2] * np.sin(t1)   # d · h
    beta = d[:, 1]
    r = np.hypot(alpha, beta)
    # Law of cosines with the differences of squares factored, so γ is accurate near 0° and 180°.
    one_minus_c = (l1 + l2 - r) * (l1 + l2 + r) / (2.0 * l1 * l2)
    one_plus_c = (r - abs(l1 - l2)) * (r + abs(l1 - l2)) / (2.0 * l1 * l2)
    tol = _REL_REACH_TOL * (l1 + l2)
    reachable = ok & (r <= l1 + l2 + tol) & (r >= abs(l1 - l2) - tol)
    one_minus_c = np.clip(one_minus_c, 0.0, 2.0)
    one_plus_c = np.clip(one_plus_c, 0.0, 2.0)
    cos3 = np.clip(1.0 - one_minus_c, -1.0, 1.0)
    cos3 = np.where(one_plus_c < one_minus_c, one_plus_c - 1.0, cos3)
    gamma = np.arctan2(np.sqrt(one_minus_c * one_plus_c), cos3)
    # The pose rule: the canonical representation (θ1 within centre ± 90°) has θ3 of FLEXION_SIGN.
    canonical = np.cos(t1 - np.radians(centre)) >= 0.0
    sign = FLEXION_SIGN[kind] * np.where(canonical, 1.0, -1.0)
    t3 = sign * gamma
    eta = np.arctan2(l2 * np.sin(t3), l1 + l2 * np.cos(t3))
    t2 = np.arctan2(beta, alpha) - eta

    theta = np.stack([theta1, np.degrees(t2), np.degrees(t3)], axis=1)
    theta = wrap180(theta)
    theta[~ok] = np.nan
    held = ok & ~defined
    if not ok.any() and theta1_prev is not None:
        last = float(theta1_prev)
    elif not ok.any():
        last = float("nan")
    return LimbIK(theta=theta, reachable=reachable, held=held, theta1_last=float(wrap180(last)))


@dataclass(frozen=True)
class JointSolution:
    """IK of the whole body over N frames."""

    joints: np.ndarray       # (N, 15) in JOINT_COLUMNS units (m, degrees); NaN where invalid
    valid: np.ndarray        # (N, 15) bool: head valid (root), head and the limb's effector valid (angles)
    unreachable: np.ndarray  # (N, 4) bool per limb (LIMBS order): target out of reach or too close
    held: np.ndarray         # (N, 4) bool per limb: θ1 held (target within hold_radius of the vertical)
    theta1_last: np.ndarray  # (4,) θ1 of each limb's last valid frame: the state for the next window


def solve_ik(effectors, valid, character: Character, theta1_prev=None, *, hold_radius: float = 0.0) -> JointSolution:
    """Joint values for end-effectors (N, 5, 3) with validity (N, 5), for ``character``.

    The root is the head; the limb bases are the character's fixed offsets from it. For a
    streaming node, pass the previous window's ``theta1_last`` as ``theta1_prev`` (4,).
    """
    effectors = np.asarray(effectors, dtype=np.float64)
    if effectors.ndim != 3 or effectors.shape[1:] != (len(EFFECTORS), 3):
        raise ValueError(f"solve_ik: effectors must be (N, 5, 3), got {effectors.shape}")
    n = effectors.shape[0]
    valid = np.asarray(valid, dtype=bool)
    if valid.shape != (n, len(EFFECTORS)):
        raise ValueError(f"solve_ik: valid must be ({n}, 5), got {valid.shape}")
    valid = valid & np.isfinite(effectors).all(axis=2)
    if theta1_prev is None:
        theta1_prev = np.full(len(LIMBS), np.nan)
    theta1_prev = np.asarray(theta1_prev, dtype=np.float64)
    if theta1_prev.shape != (len(LIMBS),):
        raise ValueError(f"solve_ik: theta1_prev must be (4,) degrees (NaN = none), got {theta1_prev.shape}")
    head = effectors[:, 0]
    bases = limb_bases(np.where(valid[:, :1], head, 0.0), character)
    lengths = character.limb_lengths()
    joints = np.full((n, len(JOINT_COLUMNS)), np.nan)
    jvalid = np.zeros((n, len(JOINT_COLUMNS)), dtype=bool)
    joints[valid[:, 0], 0:3] = head[valid[:, 0]]
    jvalid[:, 0:3] = valid[:, :1]
    unreachable = np.zeros((n, len(LIMBS)), dtype=bool)
    held = np.zeros((n, len(LIMBS)), dtype=bool)
    last = np.full(len(LIMBS), np.nan)
    for i, limb in enumerate(LIMBS):
        ok = valid[:, 0] & valid[:, i + 1]
        prev = theta1_prev[i] if np.isfinite(theta1_prev[i]) else None
        sol = solve_limb_ik(bases[:, i], effectors[:, i + 1], lengths[i, 0], lengths[i, 1], limb, prev,
                            hold_radius=hold_radius, valid=ok)
        cols = slice(3 + 3 * i, 6 + 3 * i)
        joints[:, cols] = sol.theta
        jvalid[:, cols] = ok[:, None]
        unreachable[:, i] = ok & ~sol.reachable
        held[:, i] = sol.held
        last[i] = sol.theta1_last
    return JointSolution(joints=joints, valid=jvalid, unreachable=unreachable, held=held, theta1_last=last)


def pose_angle_difference(joints, reference) -> np.ndarray:
    """Angle differences (..., 12) degrees between two joint frames (..., 15), per limb in the
    representation of ``joints`` nearer ``reference``: (θ1, θ2, θ3) and (θ1 + 180°, 180° − θ2, −θ3)
    are one pose, so comparing poses must not count the choice between them as an error."""
    got = np.asarray(joints, dtype=np.float64)[..., 3:].reshape(*np.shape(joints)[:-1], 4, 3)
    ref = np.asarray(reference, dtype=np.float64)[..., 3:].reshape(*np.shape(reference)[:-1], 4, 3)
    plain = wrap180(got - ref)
    other = np.stack([got[..., 0] + 180.0, 180.0 - got[..., 1], -got[..., 2]], axis=-1)
    alt = wrap180(other - ref)
    use_alt = np.nansum(alt ** 2, axis=-1) < np.nansum(plain ** 2, axis=-1)
    return np.where(use_alt[..., None], alt, plain).reshape(*plain.shape[:-2], 12)


# A limb's pose stepping by more than this in one frame (θ2 or θ3, representations matched) is
# its elbow or knee changing side: the one pose change the model cannot make smoothly (see 1.).
SIDE_FLIP_STEP_DEG = 20.0


def side_flips(joints, step_deg: float = SIDE_FLIP_STEP_DEG) -> np.ndarray:
    """(N-1, 4) bool: between frames f and f+1 the limb's elbow or knee changes side: in the
    representation of frame f+1 nearer frame f, θ3 changes sign and θ2 or θ3 moves more than
    ``step_deg`` (the sign alone would also catch a limb passing through straight; the step alone
    a fast swing at a low frame rate: a generated walk's knee extends 22° in one frame at 30 fps)."""
    joints = np.asarray(joints, dtype=np.float64)
    step = pose_angle_difference(joints[1:], joints[:-1]).reshape(-1, len(LIMBS), 3)
    theta3 = joints[:-1, 3:].reshape(-1, len(LIMBS), 3)[..., 2]
    crosses = theta3 * (theta3 + step[..., 2]) < 0
    return crosses & (np.abs(step[..., 1:]) > step_deg).any(axis=2)


def beside_side_flips(joints, half_width_frames: float = 1.0, step_deg: float = SIDE_FLIP_STEP_DEG) -> np.ndarray:
    """(N, 4) bool: the limb-frames within ``half_width_frames`` of one of the limb's own side
    flips (a flip is at the instant between its two frames, so 1 marks those two frames).

    Accuracy against a truth leaves these out (issue #10's decision): the 15-DOF body cannot
    follow a flip, and which frame noise puts it on is chance."""
    n = len(joints)
    flips = side_flips(joints, step_deg) if n > 1 else np.zeros((0, len(LIMBS)), dtype=bool)
    out = np.zeros((n, len(LIMBS)), dtype=bool)
    frames = np.arange(n, dtype=np.float64)
    for f, limb in zip(*np.nonzero(flips)):
        out[np.abs(frames - (f + 0.5)) <= half_width_frames, limb] = True
    return out


def joint_angle_accuracy(joints, truth) -> dict:
    """The seed's 15 angles (N, 15, degrees) against the truth's (N, 15; time-matched, unwrapped), as
    summary.json's accuracy gives them: pose-matched (pose_angle_difference), leaving out the
    limb-frames beside the truth's own elbow/knee side flips (beside_side_flips), which the 15-DOF body
    cannot follow: joint_rmse_deg, with joint_rmse_all_deg over every frame and
    joint_rmse_flip_frames_deg over the flips' joint_flip_limb_frames (an RMSE left out where it has no
    finite sample); knee_frames_straight_where_bent: knee-frames held within 5 degrees of straight where
    the truth bends the knee by 15 degrees or more."""
    joints, truth = np.asarray(joints, np.float64), np.asarray(truth, np.float64)
    d = pose_angle_difference(joints, truth).reshape(len(joints), 4, 3)
    flip = beside_side_flips(truth)                         # (N, 4) limb-frames beside a flip
    sq = d ** 2
    acc = {}
    for key, mask in (("joint_rmse_deg", ~flip), ("joint_rmse_all_deg", np.ones_like(flip)),
                      ("joint_rmse_flip_frames_deg", flip)):
        x = sq[mask]                                        # the three angles of each limb-frame in mask
        x = x[np.isfinite(x)]
        if x.size:
            acc[key] = float(np.sqrt(x.mean()))
    acc["joint_flip_limb_frames"] = int(flip.sum())
    knee = np.abs(joints[:, [11, 14]])
    bent = np.abs(truth[:, [11, 14]]) >= 15.0
    acc["knee_frames_straight_where_bent"] = int((bent & (knee < 5.0)).sum())
    return acc
