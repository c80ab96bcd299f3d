"""The full-body skeleton (`body: full`): its bones, their lengths over a take, its analytic solver,
forward kinematics, anatomical joint limits and the limit-and-refit of its joint-angle curves.

This module owns the whole-body skeleton of ``design/CONVENTIONS.md`` ("The whole body"): the
humanoid joints ``HUMANOID_JOINTS`` (the HumanIK/Mixamo names, parents before children), their
T-pose rest (facing +Z, +X = the character's left, +Y up, metres; every joint's rest frame is
the world's axes, so a joint's local rotation is ``R_parent_world^T · R_world``) and the rotations
as BVH ``Zrotation Xrotation Yrotation`` Euler angles (R = Rz·Rx·Ry, degrees, local to the parent).

Where each joint sits (``full_body_fk``): ``Hips`` at the hips' midpoint; ``Spine`` (lumbar) and
``Chest`` above it; ``Neck`` at the shoulders' midpoint; ``Head`` at the ears' midpoint (the
effector ``Head``); the clavicles ``LeftShoulder``/``RightShoulder`` start at the Neck's point and
end at the shoulder keypoints (``LeftArm``), then ``LeftForeArm`` (elbow), ``LeftHand`` (wrist);
``LeftUpLeg`` (hip keypoint), ``LeftLeg`` (knee), ``LeftFoot`` (ankle).

The solver (``solve_full_body``), per segment, the lengths held:
- pelvis: position at the hips' midpoint, left axis along the hips, up along the trunk (hips'
  midpoint to shoulders' midpoint) made orthogonal to it;
- spine: the lumbar joint straight above the pelvis; from there a two-link chain (Spine -> Chest
  -> Neck) reaches the shoulders' midpoint, bending backwards (convex behind) in the plane across
  the shoulders, so a shorter trunk than the body's bends at the chest, as a spine flexes (a
  bend of a few degrees, the bend of noise near straight, shrunk: ``SPINE_SOFT_BEND_DEG``); the
  Spine's twist is halfway between the pelvis's and the shoulders', the Chest's the shoulders';
- neck: towards the Head point (twisted like the head where the ears are seen); head: left axis
  along the ears, forward towards the nose;
- each arm and leg, its bend plane through the elbow (knee) keypoint, its lengths held: the elbow
  and wrist (knee and ankle) nearest their two keypoints in the least-squares sense (``limbs="fit"``,
  fit_limb_angle: the elbow on its sphere about the shoulder, the wrist the forearm's length from it
  towards the wrist keypoint); ``"points"``: the upper segment towards the elbow keypoint, the lower
  one towards the wrist; ``"reach"``: a two-link chain reaching the wrist exactly; without the
  elbow keypoint, the reach with the plane held. The shoulder (hip) has 3 DOF, the elbow (knee) 1 (a hinge: flexion moves the forearm
  towards +Z in the rest pose, the shin towards -Z). Below ``SWIVEL_FULL_BEND_DEG`` of bend the
  limb's plane is turned towards the zero-twist one (the plane of a straight limb is noise). Of
  the two ways to bend a hinge into that plane (flexion θ, or -θ with the upper segment turned
  half a turn about its axis) the first frame takes the less twisted, every later one the way
  whose twist is nearer the previous frame's, unless it is twisted beyond 90° +
  ``TWIST_HYSTERESIS_DEG``; so a hanging arm's elbow flexes forwards, a knee backwards, and an
  elbow or knee bent the wrong way shows as negative flexion (rejected by the limits) instead of
  as a shoulder or hip twisted by half a turn;
- hands and feet have no orientation in the keypoints: hands keep the forearm's, feet the pelvis's.

A point missing in a frame: the joint it drives keeps its local rotation from the nearest frame
where it was solved (the rest pose where never), is invalid and flagged ``Flag.MISSING``; its
children are still solved from their own points where those are seen. The pelvis of a frame whose
hips are not seen, between two frames that see them, is interpolated between those two (its place
and axes, linearly in time), not held: every joint's world place hangs on it.

Limits (``FULL_BODY_LIMITS``, ``check_full_body_limits``) are judged on the rotation, not on its
Euler triple: hinges by their flexion (-15°…165°: a few degrees of hyperextension, the Xia clip's
knees reach 11° clean), ball joints by how far their segment swings from rest, the directions it
may not point in (the seed's ``human`` cones: an upper arm through the chest, a thigh through the
belly, the other leg or far behind) and its twist. ``limit_and_refit_full`` rejects a limb whole,
bridges rejected or missing stretches with B-splines (motion.curves.splines) and holds the nearer
end's pose across a gap whose ends are different poses, as the seed's limit stage does
(motion.body.limits).
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace
from typing import Mapping, NamedTuple

import numpy as np

from motion.body.ik import wrap180
from motion.body.model import EFFECTORS
from motion.curves.splines import fit_bspline

BODY_POINTS = ("LeftShoulder", "RightShoulder", "LeftElbow", "RightElbow", "LeftHip", "RightHip",
               "LeftKnee", "RightKnee", "Nose", "LeftEar", "RightEar")
KEYPOINTS = EFFECTORS + BODY_POINTS
# The conventions' points after BODY_POINTS: the heels and toes, carried with the others (the feet's
# contacts and floor, motion.body.contacts), not solved for here.
SOLE_POINTS = ("LeftHeel", "RightHeel", "LeftToe", "RightToe")

HUMANOID_JOINTS = ("Hips", "Spine", "Chest", "Neck", "Head", "LeftShoulder", "LeftArm", "LeftForeArm",
                   "LeftHand", "RightShoulder", "RightArm", "RightForeArm", "RightHand", "LeftUpLeg", "LeftLeg",
                   "LeftFoot", "RightUpLeg", "RightLeg", "RightFoot")
_PARENT_NAMES = {"Hips": None, "Spine": "Hips", "Chest": "Spine", "Neck": "Chest", "Head": "Neck",
                 "LeftShoulder": "Chest", "LeftArm": "LeftShoulder", "LeftForeArm": "LeftArm",
                 "LeftHand": "LeftForeArm", "RightShoulder": "Chest", "RightArm": "RightShoulder",
                 "RightForeArm": "RightArm", "RightHand": "RightForeArm", "LeftUpLeg": "Hips",
                 "LeftLeg": "LeftUpLeg", "LeftFoot": "LeftLeg", "RightUpLeg": "Hips", "RightLeg": "RightUpLeg",
                 "RightFoot": "RightLeg"}
HUMANOID_PARENTS = tuple(-1 if _PARENT_NAMES[j] is None else HUMANOID_JOINTS.index(_PARENT_NAMES[j])
                         for j in HUMANOID_JOINTS)
J = {name: i for i, name in enumerate(HUMANOID_JOINTS)}

# The keypoint of HUMANOID_JOINTS each keypoint-placed joint sits at (full_body_fk's promise).
JOINT_KEYPOINTS = {"Head": "Head", "LeftArm": "LeftShoulder", "RightArm": "RightShoulder",
                   "LeftForeArm": "LeftElbow", "RightForeArm": "RightElbow", "LeftHand": "LeftHand",
                   "RightHand": "RightHand", "LeftUpLeg": "LeftHip", "RightUpLeg": "RightHip",
                   "LeftLeg": "LeftKnee", "RightLeg": "RightKnee", "LeftFoot": "LeftFoot",
                   "RightFoot": "RightFoot"}

_X, _Y, _Z = np.eye(3)


class Flag:
    """The codes of msgs.types.Flag this module sets (motion imports no other package of the
    project; tests/test_full_body.py checks that they agree)."""

    OK = 0
    MISSING = 1
    JOINT_LIMIT = 4
    UNREACHABLE = 5
    CLAMPED = 6      # limit_filter: a hinge a little past its range set at its end (clamp_hinges; valid)


# The limbs: (upper joint, hinge joint, end joint, base keypoint, middle keypoint, end keypoint,
# the upper segment's rest direction r, the rest direction q the distal segment flexes towards).
LIMB_CHAINS = (
    ("LeftArm", "LeftForeArm", "LeftHand", "LeftShoulder", "LeftElbow", "LeftHand", _X, _Z),
    ("RightArm", "RightForeArm", "RightHand", "RightShoulder", "RightElbow", "RightHand", -_X, _Z),
    ("LeftUpLeg", "LeftLeg", "LeftFoot", "LeftHip", "LeftKnee", "LeftFoot", -_Y, -_Z),
    ("RightUpLeg", "RightLeg", "RightFoot", "RightHip", "RightKnee", "RightFoot", -_Y, -_Z),
)
# A hinge's Euler channel (index into Z, X, Y) and sign: the hinge axis is r x q.
HINGE_CHANNEL = {"LeftForeArm": (2, -1.0), "RightForeArm": (2, 1.0), "LeftLeg": (1, 1.0), "RightLeg": (1, 1.0)}
# A limb keeps its way of bending while its upper segment's twist stays within 90° + this.
TWIST_HYSTERESIS_DEG = 30.0
# Below this bend (degrees, at the middle keypoint) a limb's bend plane is turned towards the
# zero-twist one in proportion (_solve_limb): the plane of a straight limb is noise.
SWIVEL_FULL_BEND_DEG = 6.0
LIMB_MODES = ("reach", "points", "fit")
# The chest's bend below about this (degrees) is shrunk (solve_full_body): measured on 07_03 and
# 16_15 with the bench's noise, the Spine/Chest rotation errors 2.0/2.6° -> 1.2/1.1° (16_15) at no
# cost in position (< 0.1 mm); larger values shrink real bends too (a 12° bend shown as 10.8°
# here, as 8.3° with 8°), so no larger.
SPINE_SOFT_BEND_DEG = 4.0
_EPS = 1e-9


class FullBodyError(ValueError):
    """Bad input to the full-body skeleton: names the argument and what is wrong."""


# ---- the body --------------------------------------------------------------------------------

@dataclass(frozen=True)
class FullBody:
    """Bone lengths of the full-body skeleton, metres (defaults: an adult of about 1.75 m).

    ``measured``: the fields measured from keypoints; the others are assumed (a prior, scaled).
    ``lumbar``, ``chest``, ``upper_chest`` split the trunk (hips' midpoint to shoulders' midpoint);
    ``neck``: shoulders' midpoint to the ears' midpoint; ``head``, ``hand``, ``foot``: the End
    Sites' lengths (never seen by the keypoints). Limbs have a length per side (a person's, and
    a mocap skeleton's, differ by up to 1.5 cm: the Xia clip's upper arms 0.281 and 0.296 m)."""

    hip_half_width: float = 0.095
    lumbar: float = 0.10
    chest: float = 0.18
    upper_chest: float = 0.22
    neck: float = 0.20
    head: float = 0.12
    shoulder_half_width: float = 0.18
    left_upper_arm: float = 0.28
    left_forearm: float = 0.25
    right_upper_arm: float = 0.28
    right_forearm: float = 0.25
    hand: float = 0.08
    left_thigh: float = 0.42
    left_shin: float = 0.41
    right_thigh: float = 0.42
    right_shin: float = 0.41
    foot: float = 0.14
    measured: tuple[str, ...] = ()

    @classmethod
    def length_fields(cls) -> tuple[str, ...]:
        return tuple(f.name for f in fields(cls) if f.name != "measured")

    def __post_init__(self):
        for name in self.length_fields():
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.floating)) or not np.isfinite(v) or v <= 0:
                raise FullBodyError(f"FullBody.{name} must be a positive number of metres, got {v!r}")
        unknown = sorted(set(self.measured) - set(self.length_fields()))
        if unknown:
            raise FullBodyError(f"FullBody.measured names unknown field(s) {unknown}")

    def assumed(self) -> list[str]:
        """The length fields not measured from keypoints (priors scaled by what was), in field order."""
        return [f for f in self.length_fields() if f not in self.measured]

    def describe(self) -> str:
        """One line: every length (m), and those not seen in the take (assumed)."""
        assumed = self.assumed()
        return (", ".join(f"{k} {getattr(self, k):.3f}" for k in self.length_fields())
                + (f"; not seen in the take, from the priors scaled by what was: {', '.join(assumed)}" if assumed else ""))

    def scaled(self, factor: float) -> "FullBody":
        """Every length times `factor` (the actor's body put on a character by head height)."""
        if factor == 1.0:
            return self
        return replace(self, **{k: float(getattr(self, k)) * factor for k in self.length_fields()})

    def to_dict(self) -> dict:
        d = {k: float(v) for k, v in asdict(self).items() if k != "measured"}
        d["measured"] = list(self.measured)
        return d

    @classmethod
    def from_dict(cls, d: Mapping, source: str = "full_body") -> "FullBody":
        if not isinstance(d, Mapping):
            raise FullBodyError(f"{source}: expected a mapping of FullBody fields, got {type(d).__name__}")
        names = cls.length_fields()
        unknown = sorted(set(d) - set(names) - {"measured"})
        if unknown:
            raise FullBodyError(f"{source}: unknown field(s) {unknown}; expected {list(names)} and 'measured'")
        missing = [n for n in names if n not in d]
        if missing:
            raise FullBodyError(f"{source}: missing field(s) {missing}")
        measured = d.get("measured", ())
        if isinstance(measured, str) or not all(isinstance(m, str) for m in measured):
            raise FullBodyError(f"{source}: 'measured' must be a list of field names, got {measured!r}")
        try:
            return cls(**{n: d[n] for n in names}, measured=tuple(measured))
        except FullBodyError as e:
            raise FullBodyError(f"{source}: {e}") from None

    def rest_offsets(self) -> dict[str, np.ndarray]:
        """{joint: (3,) offset from its parent in the T-pose} (Hips: zeros, its position is the root's)."""
        s, hw = self.shoulder_half_width, self.hip_half_width
        return {
            "Hips": np.zeros(3), "Spine": self.lumbar * _Y, "Chest": self.chest * _Y,
            "Neck": self.upper_chest * _Y, "Head": self.neck * _Y,
            "LeftShoulder": self.upper_chest * _Y, "LeftArm": s * _X, "LeftForeArm": self.left_upper_arm * _X,
            "LeftHand": self.left_forearm * _X,
            "RightShoulder": self.upper_chest * _Y, "RightArm": -s * _X, "RightForeArm": -self.right_upper_arm * _X,
            "RightHand": -self.right_forearm * _X,
            "LeftUpLeg": hw * _X, "LeftLeg": -self.left_thigh * _Y, "LeftFoot": -self.left_shin * _Y,
            "RightUpLeg": -hw * _X, "RightLeg": -self.right_thigh * _Y, "RightFoot": -self.right_shin * _Y,
        }

    def end_sites(self) -> dict[str, np.ndarray]:
        """{leaf joint: (3,) End Site offset} for the BVH (head top, hand, foot pointing forward)."""
        return {"Head": self.head * _Y, "LeftHand": self.hand * _X, "RightHand": -self.hand * _X,
                "LeftFoot": self.foot * _Z, "RightFoot": self.foot * _Z}


# Which keypoints measure which field: each bone as (field, [(point a, point b), ...]) per side;
# "mid:" points are midpoints of a left/right pair.
_BONES = (
    ("hip_half_width", (("LeftHip", "RightHip"),), 0.5),
    ("shoulder_half_width", (("LeftShoulder", "RightShoulder"),), 0.5),
    ("trunk", (("mid:Hip", "mid:Shoulder"),), 1.0),
    ("neck", (("mid:Shoulder", "Head"),), 1.0),
    ("left_upper_arm", (("LeftShoulder", "LeftElbow"),), 1.0),
    ("right_upper_arm", (("RightShoulder", "RightElbow"),), 1.0),
    ("left_forearm", (("LeftElbow", "LeftHand"),), 1.0),
    ("right_forearm", (("RightElbow", "RightHand"),), 1.0),
    ("left_thigh", (("LeftHip", "LeftKnee"),), 1.0),
    ("right_thigh", (("RightHip", "RightKnee"),), 1.0),
    ("left_shin", (("LeftKnee", "LeftFoot"),), 1.0),
    ("right_shin", (("RightKnee", "RightFoot"),), 1.0),
)
TRUNK_FIELDS = ("lumbar", "chest", "upper_chest")


def _check_points(points, valid, names, where: str):
    if isinstance(names, str) or not all(isinstance(n, str) for n in names):
        raise FullBodyError(f"{where}: names must be a sequence of point names, got {names!r}")
    names = tuple(names)
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise FullBodyError(f"{where}: names lists {dup} more than once")
    unknown = [n for n in names if n not in KEYPOINTS + SOLE_POINTS]
    if unknown:
        raise FullBodyError(f"{where}: names has unknown point(s) {unknown}; known: {list(KEYPOINTS)}")
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 3 or points.shape[1:] != (len(names), 3):
        raise FullBodyError(f"{where}: points must be (N, {len(names)}, 3) for the {len(names)} names, "
                            f"got {points.shape}")
    valid = np.asarray(valid)
    if valid.shape != points.shape[:2]:
        raise FullBodyError(f"{where}: valid must be {points.shape[:2]} like points' (N, K), got {valid.shape}")
    valid = valid.astype(bool) & np.isfinite(points).all(axis=2)
    n = points.shape[0]
    pts, ok = {}, {}
    for k in KEYPOINTS:
        if k in names:
            i = names.index(k)
            pts[k], ok[k] = points[:, i], valid[:, i].copy()
        else:
            pts[k], ok[k] = np.full((n, 3), np.nan), np.zeros(n, bool)
    for side in ("Hip", "Shoulder"):
        a, b = f"Left{side}", f"Right{side}"
        pts[f"mid:{side}"] = 0.5 * (pts[a] + pts[b])
        ok[f"mid:{side}"] = ok[a] & ok[b]
    return pts, ok, n


def estimate_full_body(points, valid, names=KEYPOINTS, prior: FullBody | None = None) -> FullBody:
    """Bone lengths over a take: the median of each bone's length over the frames that see both
    its ends (each side its own; half the distance for the half widths; the trunk split into
    lumbar/chest/upper_chest in the prior's proportions). A bone never seen comes from ``prior``
    (default ``FullBody()``) scaled by the median ratio of the measured bones to the prior's;
    a limb bone seen on one side only takes the other side's; ``measured`` lists the measured fields. FullBodyError for bad shapes or nothing measurable."""
    pts, ok, n = _check_points(points, valid, names, "estimate_full_body")
    prior = FullBody() if prior is None else prior
    if not isinstance(prior, FullBody):
        raise FullBodyError(f"estimate_full_body: prior must be a FullBody, got {type(prior).__name__}")
    values = {}
    for name, pairs, factor in _BONES:
        samples = [factor * np.linalg.norm(pts[b][ok[a] & ok[b]] - pts[a][ok[a] & ok[b]], axis=1)
                   for a, b in pairs]
        samples = np.concatenate(samples)
        samples = samples[samples > _EPS]
        if samples.size:
            values[name] = float(np.median(samples))
    if not values:
        raise FullBodyError(f"estimate_full_body: no bone is seen whole in any of the {n} frames "
                            f"(names: {list(names)})")
    prior_trunk = sum(getattr(prior, f) for f in TRUNK_FIELDS)
    ratios = [v / (prior_trunk if k == "trunk" else getattr(prior, k)) for k, v in values.items()]
    scale = float(np.median(ratios))
    out = {f: getattr(prior, f) * scale for f in FullBody.length_fields()}
    measured = []
    for k, v in values.items():
        if k == "trunk":
            for f in TRUNK_FIELDS:
                out[f] = v * getattr(prior, f) / prior_trunk
            measured += list(TRUNK_FIELDS)
        else:
            out[k] = v
            measured.append(k)
    # A limb bone seen on one side only: the other side's length (still not measured).
    for k in [k for k in out if k.startswith(("left_", "right_"))]:
        other = k.replace("left_", "right_") if k.startswith("left_") else k.replace("right_", "left_")
        if k not in values and other in values:
            out[k] = values[other]
    order = FullBody.length_fields()
    return FullBody(**out, measured=tuple(sorted(measured, key=order.index)))


# ---- rotations -------------------------------------------------------------------------------

def euler_zxy_matrix(angles_deg) -> np.ndarray:
    """(..., 3) BVH Z, X, Y angles (degrees) -> (..., 3, 3) R = Rz·Rx·Ry."""
    a = np.radians(np.asarray(angles_deg, dtype=np.float64))
    ca, sa = np.cos(a[..., 0]), np.sin(a[..., 0])
    cb, sb = np.cos(a[..., 1]), np.sin(a[..., 1])
    cc, sc = np.cos(a[..., 2]), np.sin(a[..., 2])
    r = np.empty(a.shape[:-1] + (3, 3))
    r[..., 0, 0] = ca * cc - sa * sb * sc
    r[..., 0, 1] = -sa * cb
    r[..., 0, 2] = ca * sc + sa * sb * cc
    r[..., 1, 0] = sa * cc + ca * sb * sc
    r[..., 1, 1] = ca * cb
    r[..., 1, 2] = sa * sc - ca * sb * cc
    r[..., 2, 0] = -cb * sc
    r[..., 2, 1] = sb
    r[..., 2, 2] = cb * cc
    return r


def matrix_euler_zxy(r, previous=None) -> np.ndarray:
    """(N, 3, 3) rotations -> (N, 3) Z, X, Y degrees, continuous along the frames: of the two
    Euler triples of a rotation, (z, x, y) and (z + 180, 180 - x, y + 180), each frame takes the
    one nearer the previous frame's (the first frame: ``previous`` if given, else |x| <= 90), so
    a pose passing beyond x = ±90° does not jump; angles wrapped to (-180, 180]."""
    # Each element copied out: numpy's arctan2 picks its SIMD or scalar loop (their last bits differ)
    # by where its output lies against a strided input's span, so on a view it varied run to run.
    e = [np.array(r[:, i, j], dtype=np.float64) for i, j in ((2, 1), (0, 1), (1, 1), (2, 0), (2, 2))]
    x = np.degrees(np.arcsin(np.clip(e[0], -1.0, 1.0)))
    z = np.degrees(np.arctan2(-e[1], e[2]))
    y = np.degrees(np.arctan2(-e[3], e[4]))
    a = np.stack([z, x, y], axis=1)
    b = wrap180(np.stack([z + 180.0, 180.0 - x, y + 180.0], axis=1))
    if previous is None and not (np.abs(x) >= 80.0).any():
        return a   # far from x = ±90° the principal triple is continuous: nothing to choose

    def dist(u, v):   # summed wrapped differences, plain floats (the loop runs per frame)
        return (abs((u[0] - v[0] + 180.0) % 360.0 - 180.0) + abs((u[1] - v[1] + 180.0) % 360.0 - 180.0)
                + abs((u[2] - v[2] + 180.0) % 360.0 - 180.0))

    use_b = np.zeros(len(a), bool)
    prev = None if previous is None else [float(v) for v in previous]
    for i, (ai, bi) in enumerate(zip(a.tolist(), b.tolist())):
        if not all(math.isfinite(x) for x in ai):
            continue
        use_b[i] = prev is not None and dist(bi, prev) < dist(ai, prev)
        prev = bi if use_b[i] else ai
    return np.where(use_b[:, None], b, a)


def _rot_between(u, v):
    """(N, 3, 3) the smallest rotations taking unit vectors u to v (N, 3) (Rodrigues)."""
    c = np.einsum("ni,ni->n", u, v)
    k = _cross(u, v)
    kx = np.zeros(u.shape[:1] + (3, 3))
    kx[:, 0, 1], kx[:, 0, 2], kx[:, 1, 2] = -k[:, 2], k[:, 1], -k[:, 0]
    kx[:, 1, 0], kx[:, 2, 0], kx[:, 2, 1] = k[:, 2], -k[:, 1], k[:, 0]
    f = 1.0 / np.maximum(1.0 + c, _EPS)
    return np.eye(3) + kx + np.einsum("nij,njk->nik", kx, kx) * f[:, None, None]


def _unit(v):
    """v / |v| over the last axis; NaN where |v| is 0 or NaN (without an errstate: it runs per frame)."""
    v = np.asarray(v, dtype=np.float64)
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.divide(v, n, out=np.full(v.shape, np.nan), where=n > 0)


def _cross(a, b):
    """np.cross of (..., 3) vectors written out by component: the same products and differences
    (bitwise the same result), without np.cross's axis handling, which dominates on one frame."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    out = np.empty(a.shape if a.shape == b.shape else np.broadcast_shapes(a.shape, b.shape))
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    out[..., 0] = a1 * b2 - a2 * b1
    out[..., 1] = a2 * b0 - a0 * b2
    out[..., 2] = a0 * b1 - a1 * b0
    return out


def _finite(x):
    """np.nan_to_num(x), skipped where x is already finite (most frames): callers only read it."""
    return x if np.isfinite(x).all() else np.nan_to_num(x)


def _orth(v, axis):
    """v made orthogonal to the unit ``axis`` (both (N, 3)), normalised."""
    return _unit(v - np.einsum("ni,ni->n", v, axis)[:, None] * axis)


def _frame(cols_world, cols_rest):
    """Rotation taking the orthonormal rest columns to the world ones: (N,3,3) from (N,3,3)/(3,3)."""
    return np.einsum("nij,kj->nik", cols_world, cols_rest)


def _twist_deg(local, r, q):
    """Twist (degrees) of rotations ``local`` (N, 3, 3) about the rest axis r: the angle, about
    local·r, from the swing-only image of q to local·q."""
    v = local @ r
    lq = local @ q
    c = v @ r
    k = _cross(np.broadcast_to(r, v.shape), v)
    sq = c[:, None] * q + _cross(k, np.broadcast_to(q, v.shape)) + ((k @ q) / np.maximum(1.0 + c, _EPS))[:, None] * k
    return np.degrees(np.arctan2(np.einsum("ni,ni->n", _cross(sq, lq), v), np.einsum("ni,ni->n", sq, lq)))


def _nearest_fill(values, ok, default):
    """values (N, ...) with the rows where ~ok replaced by the nearest ok row (``default`` if none)."""
    out = np.array(values, dtype=np.float64, copy=True)
    if ok.all():            # every live frame that solved: nothing to fill
        return out
    idx = np.flatnonzero(ok)
    if not idx.size:
        out[...] = default
        return out
    n = len(ok)
    pos = np.searchsorted(idx, np.arange(n))
    lo = idx[np.clip(pos - 1, 0, idx.size - 1)]
    hi = idx[np.clip(pos, 0, idx.size - 1)]
    near = np.where(np.abs(np.arange(n) - lo) <= np.abs(hi - np.arange(n)), lo, hi)
    out[~ok] = out[near[~ok]]
    return out


def _linear_fill(values, ok, default):
    """values (N, C) with the rows where ~ok filled: inside a gap (an ok row before and after it)
    linearly in the row index between the gap's two ends; before the first and after the last ok
    row the nearest ok row's (``default`` where none is ok), as _nearest_fill."""
    out = _nearest_fill(values, ok, default)
    inside = _between_seen(ok)
    if not inside.any():
        return out
    rows, idx = np.arange(len(ok)), np.flatnonzero(ok)
    for c in range(out.shape[1]):
        out[inside, c] = np.interp(rows[inside], idx, out[idx, c])
    return out


def _between_seen(ok):
    """(N,) the rows not ok with an ok row before and after them (a gap inside the seen span)."""
    idx = np.flatnonzero(ok)
    rows = np.arange(len(ok))
    return (~ok & (rows > idx[0]) & (rows < idx[-1])) if idx.size else np.zeros(len(ok), bool)


# ---- forward kinematics ----------------------------------------------------------------------

def _world_from_local(root_position, local, body: FullBody):
    """World rotations (N, J, 3, 3) and positions (N, J, 3) from local rotation matrices."""
    offsets = body.rest_offsets()
    n = local.shape[0]
    rot = np.empty((n, len(HUMANOID_JOINTS), 3, 3))
    pos = np.empty((n, len(HUMANOID_JOINTS), 3))
    for j, name in enumerate(HUMANOID_JOINTS):
        p = HUMANOID_PARENTS[j]
        if p < 0:
            rot[:, j] = local[:, j]
            pos[:, j] = root_position
        else:
            rot[:, j] = rot[:, p] @ local[:, j]
            pos[:, j] = pos[:, p] + rot[:, p] @ offsets[name]
    return rot, pos


def _check_pose(root_position, rotations, where):
    root_position = np.asarray(root_position, dtype=np.float64)
    rotations = np.asarray(rotations, dtype=np.float64)
    if rotations.ndim != 3 or rotations.shape[1:] != (len(HUMANOID_JOINTS), 3):
        raise FullBodyError(f"{where}: rotations must be (N, {len(HUMANOID_JOINTS)}, 3) degrees, got {rotations.shape}")
    if root_position.shape != (rotations.shape[0], 3):
        raise FullBodyError(f"{where}: root_position must be ({rotations.shape[0]}, 3) like rotations' N, "
                            f"got {root_position.shape}")
    return root_position, rotations


def full_body_fk(root_position, rotations, body: FullBody) -> np.ndarray:
    """World joint positions (N, J, 3) in HUMANOID_JOINTS order from the root's position (N, 3) and
    the local rotations (N, J, 3) (BVH Z, X, Y degrees)."""
    root_position, rotations = _check_pose(root_position, rotations, "full_body_fk")
    if not isinstance(body, FullBody):
        raise FullBodyError(f"full_body_fk: body must be a FullBody, got {type(body).__name__}")
    return _world_from_local(root_position, euler_zxy_matrix(rotations), body)[1]


def effectors_where_solved(root_position, valid, positions) -> np.ndarray:
    """The five end-effectors (N, 5, 3) (EFFECTORS) of the joint positions `positions` (N, J, 3) by
    full_body_fk, NaN where a joint above one is not solved (`valid` (N, J)) or the root is unknown.
    A joint's place is set by its parents' rotations, not its own: the Head point stands where the
    neck puts it also where the head's turn (ears and nose) is not seen."""
    from .model import EFFECTORS

    root_position, valid, positions = np.asarray(root_position), np.asarray(valid, bool), np.asarray(positions)
    out = np.full((len(positions), 5, 3), np.nan)
    for i, e in enumerate(EFFECTORS):
        j, ok = HUMANOID_PARENTS[HUMANOID_JOINTS.index(e)], np.isfinite(root_position).all(axis=1)
        while j >= 0:
            ok &= valid[:, j]
            j = HUMANOID_PARENTS[j]
        out[ok, i] = positions[ok, HUMANOID_JOINTS.index(e)]
    return out


def effectors_limit_rejected(rejected) -> np.ndarray:
    """(N, 5) per end-effector (EFFECTORS), whether the joint limits rejected a joint of its own chain in
    the frame (`rejected` (N, J) over HUMANOID_JOINTS): a hand's or foot's limb, the head's neck; the
    trunk's joints (Hips, Spine, Chest) are the trunk's, no effector's."""
    rejected = np.asarray(rejected, bool)
    out = np.zeros((len(rejected), len(EFFECTORS)), bool)
    trunk = {HUMANOID_JOINTS.index(n) for n in ("Hips", "Spine", "Chest")}
    for i, e in enumerate(EFFECTORS):
        j = HUMANOID_PARENTS[HUMANOID_JOINTS.index(e)]
        while j >= 0 and j not in trunk:
            out[:, i] |= rejected[:, j]
            j = HUMANOID_PARENTS[j]
    return out


# What the BVH does with a joint in a frame (`joint_behaviour`; summary.json's missing_by_joint, the report).
JOINT_WORDS = ("solved", "solved straight (points out of reach)", "filled by the spline",
               "held (nearest solved pose)", "at rest (never solved)")


def joint_behaviour(valid, solved, flags=None) -> dict:
    """Per joint of HUMANOID_JOINTS, its frames by what the final pose (`valid` (N, J): a rotation
    there) does there, in JOINT_WORDS (summing to the frames): solved from its points (`solved`
    (N, J); stretched straight where they are beyond its reach: `flags` UNREACHABLE), filled by the
    spline (not solved or outside the limits, bridged), held (the nearest solved pose), at rest (never
    solved in the take). `flags` None: the final pose is all that is known (OK where valid, else MISSING)."""
    valid = np.asarray(valid)
    f = np.where(valid, Flag.OK, Flag.MISSING) if flags is None else np.asarray(flags)
    solved = np.asarray(solved).astype(bool)
    out = {}
    for j, name in enumerate(HUMANOID_JOINTS):
        s, v = solved[:, j], valid[:, j]
        classes = (s & (f[:, j] != Flag.UNREACHABLE), s & (f[:, j] == Flag.UNREACHABLE), ~s & v,
                   ~v & s.any(), ~v & ~s.any())
        out[name] = {"frames": int(len(valid)), **{w: int(c.sum()) for w, c in zip(JOINT_WORDS, classes) if c.any()}}
    return out


# ---- the solver ------------------------------------------------------------------------------

class FullPose(NamedTuple):
    """The full-body skeleton's pose over N frames."""

    root_position: np.ndarray   # (N, 3) Hips, world, metres
    rotations: np.ndarray       # (N, J, 3) local BVH Z, X, Y degrees from the T-pose rest
    valid: np.ndarray           # (N, J) bool: solved from its points this frame
    flags: np.ndarray           # (N, J) uint8 msgs.types.Flag codes (MISSING where held)


def _choose_branches(twist_a, hysteresis=TWIST_HYSTERESIS_DEG, last=None):
    """Per frame True where the half-turned way (B) is taken: at the first frame the less twisted
    one (or, given ``last``, the previous window's twist, as every later frame); then the one whose
    twist is nearer the previous frame's (a limb passing through straight flips its bend plane, not
    its twist), unless that one is twisted beyond 90° + hysteresis (NaN frames keep the way)."""
    def wrapped(x):   # plain floats: the loop runs per frame
        return (x + 180.0) % 360.0 - 180.0

    out = np.zeros(len(twist_a), bool)
    current = None if last is None or not math.isfinite(last) else False
    last = None if current is None else float(last)
    for i, ta in enumerate(np.asarray(twist_a, dtype=np.float64).tolist()):
        if not math.isfinite(ta):
            out[i] = bool(current)
            continue
        tb = wrapped(ta + 180.0)
        if current is None:
            current = abs(tb) < abs(ta)
        else:
            current = abs(wrapped(tb - last)) < abs(wrapped(ta - last))
            if abs(tb if current else ta) > 90.0 + hysteresis:
                current = not current
        last = tb if current else ta
        out[i] = current
    return out


def solve_full_body(points, valid, body: FullBody, names=KEYPOINTS, *,
                    swivel_full_bend_deg: float = SWIVEL_FULL_BEND_DEG, limbs: str = "fit",
                    spine_soft_bend_deg: float = SPINE_SOFT_BEND_DEG, previous: FullPose | None = None,
                    plant_weights=None) -> FullPose:
    """The skeleton's pose per frame from keypoints (N, K, 3) world metres with validity (N, K),
    on ``body`` (lengths held). See the module docstring for each segment's rule;
    ``swivel_full_bend_deg``: below this bend a limb's plane is turned towards the zero-twist one
    (0: always the plane through the middle keypoint). ``limbs``: "fit" (the default: where the
    middle keypoint is seen, the middle joint and the end nearest the middle and end keypoints, the
    summed squared distances least, fit_limb_angle), "points" (the upper segment points at the
    middle keypoint and the lower one at the end keypoint, each missing by its own length's
    mismatch only: the end carries the middle's and its own) or "reach" (each limb reaches its end
    keypoint exactly, the middle joint on its circle: near straight, a base-to-end distance a few mm
    short of the two lengths puts a knee centimetres out of line). bench/whole_body.py and
    bench/whole_body_clips.py measure the three (bench/RESULTS.md, "Whole body").
    ``spine_soft_bend_deg``: the chest's bend below about this is shrunk (0: the exact reach;
    SPINE_SOFT_BEND_DEG). ``previous``: the previous window's pose (a live node's state): its last
    frame carries on, as the frame before this window's first (the limbs' way of bending, the Euler
    triples' continuity, and what a joint never solved in this window holds). ``plant_weights``: (N, 2)
    in [0, 1], how firmly each frame's left and right ankle keypoint is a planted foot's target
    (motion.body.planting.plant_feet's weight): with "fit" the leg's end is weighed
    1 + weight * PLANT_END_WEIGHT against its knee, so a held ankle is met (the other modes reach
    the end, or point at it, as they do)."""
    pts, ok, n = _check_points(points, valid, names, "solve_full_body")
    if plant_weights is not None:
        plant_weights = np.asarray(plant_weights, dtype=np.float64)
        if plant_weights.shape != (n, 2) or not (np.isfinite(plant_weights).all() and (plant_weights >= 0).all()):
            raise FullBodyError(f"solve_full_body: plant_weights must be ({n}, 2) non-negative numbers, "
                                f"got shape {plant_weights.shape}")
    if limbs not in LIMB_MODES:
        raise FullBodyError(f"solve_full_body: limbs must be one of {LIMB_MODES}, got {limbs!r}")
    if not (np.isfinite(spine_soft_bend_deg) and spine_soft_bend_deg >= 0):
        raise FullBodyError(f"solve_full_body: spine_soft_bend_deg must be >= 0 degrees, got {spine_soft_bend_deg!r}")
    if not (np.isfinite(swivel_full_bend_deg) and swivel_full_bend_deg >= 0):
        raise FullBodyError(f"solve_full_body: swivel_full_bend_deg must be >= 0 degrees, got {swivel_full_bend_deg!r}")
    if not isinstance(body, FullBody):
        raise FullBodyError(f"solve_full_body: body must be a FullBody, got {type(body).__name__}")
    nj = len(HUMANOID_JOINTS)
    prev_rot = prev_root = None
    if previous is not None:
        prev_rot = np.asarray(previous.rotations, dtype=np.float64)
        prev_root = np.asarray(previous.root_position, dtype=np.float64)
        if prev_rot.ndim != 3 or prev_rot.shape[1:] != (nj, 3) or not len(prev_rot) or prev_root.shape != (len(prev_rot), 3):
            raise FullBodyError(f"solve_full_body: previous must be a FullPose of at least one frame, got rotations "
                                f"{prev_rot.shape} and root_position {prev_root.shape}")
        prev_rot, prev_root = prev_rot[-1], prev_root[-1]
        if not (np.isfinite(prev_rot).all() and np.isfinite(prev_root).all()):
            raise FullBodyError("solve_full_body: previous's last frame is not finite")
    eye = np.broadcast_to(np.eye(3), (n, 3, 3))
    local = np.empty((n, nj, 3, 3))
    wrot = np.empty((n, nj, 3, 3))
    wpos = np.empty((n, nj, 3))
    jvalid = np.zeros((n, nj), bool)
    flags = np.zeros((n, nj), np.uint8)
    offsets = body.rest_offsets()

    def place(name, rot_local, solved, default=None, given=None):
        """Set joint ``name``'s local rotation where solved (valid) and where ``given`` (N,; default:
        solved) holds one anyway, held from the nearest of those frames elsewhere."""
        j = J[name]
        given = solved if given is None else given
        if default is None and not given.all():      # only a frame given none holds the default
            default = np.eye(3).ravel() if prev_rot is None else euler_zxy_matrix(prev_rot[j]).ravel()
        filled = _nearest_fill(rot_local.reshape(n, 9), given, default)
        local[:, j] = filled.reshape(n, 3, 3)
        jvalid[:, j] = solved
        flags[:, j] = np.where(solved, Flag.OK, Flag.MISSING)
        p = HUMANOID_PARENTS[j]
        if p < 0:
            wrot[:, j] = local[:, j]
        else:
            wrot[:, j] = wrot[:, p] @ local[:, j]
            wpos[:, j] = wpos[:, p] + wrot[:, p] @ offsets[name]

    # Pelvis.
    hips_ok = ok["LeftHip"] & ok["RightHip"]
    sh_ok = ok["LeftShoulder"] & ok["RightShoulder"]
    mid_h, mid_s = pts["mid:Hip"], pts["mid:Shoulder"]
    x_p = _unit(pts["LeftHip"] - pts["RightHip"])
    trunk_ok = hips_ok & sh_ok
    up = _nearest_fill(np.where(trunk_ok[:, None], mid_s - mid_h, np.nan), trunk_ok, _Y)
    y_p = _orth(up, np.where(hips_ok[:, None], x_p, _X))
    r_hips = np.stack([x_p, y_p, _cross(x_p, y_p)], axis=2)
    hips_ok &= np.isfinite(r_hips).all(axis=(1, 2))
    # A frame whose hips are not seen, between two that see them: the pelvis interpolated between
    # those two (its place, its hips' line and its up, linearly in time; still invalid, flagged
    # MISSING), not held from the nearer: the pelvis carries every joint's world place, and the
    # walk's hips unseen for 0.6 s (cam1+cam3) put the legs solved from their seen knees and ankles
    # on a pelvis 0.2-0.4 m behind (knee flexion 27 degrees RMSE there; bench/RESULTS.md "The IK's
    # knee against the points it is given (issue #25)"). Before the first and after the last seen frame: held.
    root = _linear_fill(np.where(hips_ok[:, None], mid_h, np.nan), hips_ok, 0.0 if prev_root is None else prev_root)
    wpos[:, J["Hips"]] = root
    r_pelvis = np.where(hips_ok[:, None, None], r_hips, eye)
    between = _between_seen(hips_ok)
    if between.any():
        x_i = _unit(_linear_fill(np.where(hips_ok[:, None], x_p, np.nan), hips_ok, _X))
        y_i = _orth(_linear_fill(np.where(hips_ok[:, None], y_p, np.nan), hips_ok, _Y), x_i)
        r_i = np.stack([x_i, y_i, _cross(x_i, y_i)], axis=2)
        between &= np.isfinite(r_i).all(axis=(1, 2))
        r_pelvis = np.where(between[:, None, None], r_i, r_pelvis)
    place("Hips", r_pelvis, hips_ok, given=hips_ok | between)

    # Spine -> Chest -> Neck reaching the shoulders' midpoint.
    rp = wrot[:, J["Hips"]]
    p1 = root + body.lumbar * rp[:, :, 1]
    x_t = _unit(pts["LeftShoulder"] - pts["RightShoulder"])
    d = mid_s - p1
    dist = np.linalg.norm(d, axis=1)
    dhat = _unit(d)
    left = _orth(x_t, dhat)
    fwd = _cross(left, dhat)
    b, c = body.chest, body.upper_chest
    cos_a = np.clip((b * b + dist ** 2 - c * c) / np.maximum(2.0 * b * dist, _EPS), -1.0, 1.0)
    alpha = np.arccos(cos_a)
    if spine_soft_bend_deg > 0:
        # Near straight the exact bend is the bend of noise (it grows with the square root of the
        # trunk's shortfall): below about spine_soft_bend_deg it is shrunk (a³/(a² + a0²)), the
        # Neck then missing the shoulders' midpoint by about a millimetre at most.
        a0 = np.radians(spine_soft_bend_deg)
        alpha = alpha ** 3 / (alpha ** 2 + a0 ** 2)
    y_s = np.cos(alpha)[:, None] * dhat - np.sin(alpha)[:, None] * fwd   # bends backwards
    p2 = p1 + b * y_s
    y_c = _unit(mid_s - p2)
    x_s = _orth(_unit(rp[:, :, 0] + x_t), y_s)
    x_c = _orth(x_t, y_c)
    r_s = np.stack([x_s, y_s, _cross(x_s, y_s)], axis=2)
    r_c = np.stack([x_c, y_c, _cross(x_c, y_c)], axis=2)
    trunk_ok &= np.isfinite(r_s).all(axis=(1, 2)) & np.isfinite(r_c).all(axis=(1, 2))
    place("Spine", np.where(trunk_ok[:, None, None], np.einsum("nji,njk->nik", rp, _finite(r_s)), eye), trunk_ok)
    place("Chest", np.where(trunk_ok[:, None, None],
                            np.einsum("nji,njk->nik", wrot[:, J["Spine"]], _finite(r_c)), eye), trunk_ok)
    rc = wrot[:, J["Chest"]]
    unreachable_trunk = trunk_ok & (dist > b + c)
    flags[unreachable_trunk, J["Chest"]] = Flag.UNREACHABLE

    # Head frame (ears and nose) first: the neck takes its twist.
    head_ok = ok["Head"]
    ears_ok = ok["LeftEar"] & ok["RightEar"] & ok["Nose"] & head_ok
    x_h = _unit(pts["LeftEar"] - pts["RightEar"])
    z_h = _orth(pts["Nose"] - pts["Head"], np.where(ears_ok[:, None], x_h, _X))
    r_h = np.stack([x_h, _cross(z_h, x_h), z_h], axis=2)
    ears_ok &= np.isfinite(r_h).all(axis=(1, 2))

    # Neck towards the Head point, twisted like the head where it is seen (like the chest elsewhere).
    neck_base = wpos[:, J["Chest"]] + rc @ offsets["Neck"]
    y_n = _unit(pts["Head"] - neck_base)
    twist_ref = np.where(ears_ok[:, None], x_h, rc[:, :, 0])
    x_n = _orth(twist_ref, y_n)
    r_n = np.stack([x_n, y_n, _cross(x_n, y_n)], axis=2)
    neck_ok = head_ok & np.isfinite(r_n).all(axis=(1, 2))
    place("Neck", np.where(neck_ok[:, None, None], np.einsum("nji,njk->nik", rc, _finite(r_n)), eye), neck_ok)
    place("Head", np.where(ears_ok[:, None, None],
                           np.einsum("nji,njk->nik", wrot[:, J["Neck"]], _finite(r_h)), eye), ears_ok)

    # Clavicles: from the neck's point to the shoulder keypoints.
    for side, rest in (("Left", _X), ("Right", -_X)):
        name = f"{side}Shoulder"
        base = wpos[:, J["Chest"]] + rc @ offsets[name]
        target = _unit(pts[f"{side}Shoulder"] - base)
        cl_ok = ok[f"{side}Shoulder"] & np.isfinite(target).all(axis=1)
        cur = rc @ rest
        r_w = _rot_between(cur, np.where(cl_ok[:, None], target, cur)) @ rc
        place(name, np.where(cl_ok[:, None, None], np.einsum("nji,njk->nik", rc, r_w), eye), cl_ok)

    # Limbs.
    hinge_angles = {}
    for upper, hinge, end, _, kp_mid, kp_end, r, q in LIMB_CHAINS:
        end_weight = LIMB_FIT_END_WEIGHT
        if plant_weights is not None and end.endswith("Foot"):
            end_weight = LIMB_FIT_END_WEIGHT + PLANT_END_WEIGHT * plant_weights[:, 0 if end.startswith("Left") else 1]
        hinge_angles[hinge] = _solve_limb(pts, ok, body, upper, hinge, kp_mid, kp_end, r, q, n, wrot, wpos,
                                          jvalid, flags, place, swivel_full_bend_deg, limbs, prev_rot, end_weight)
        j_end = J[end]
        if end.endswith("Foot"):
            # The foot keeps the pelvis's orientation (its End Site points forward of the pelvis).
            foot = np.einsum("nji,njk->nik", wrot[:, J[hinge]], wrot[:, J["Hips"]])
        else:
            foot = np.broadcast_to(np.eye(3), (n, 3, 3))
        local[:, j_end] = foot
        wrot[:, j_end] = wrot[:, J[hinge]] @ foot
        wpos[:, j_end] = wpos[:, J[hinge]] + wrot[:, J[hinge]] @ offsets[end]
        jvalid[:, j_end] = jvalid[:, J[hinge]]
        flags[:, j_end] = np.where(jvalid[:, j_end], Flag.OK, Flag.MISSING)

    rotations = np.empty((n, nj, 3))
    for j, name in enumerate(HUMANOID_JOINTS):
        if name in HINGE_CHANNEL:
            continue   # written directly by _solve_limb (flexion beyond 90° stays one channel)
        rotations[:, j] = matrix_euler_zxy(local[:, j], None if prev_rot is None else prev_rot[j])
    for name in HINGE_CHANNEL:
        rotations[:, J[name]] = hinge_angles[name]
    return FullPose(root_position=root, rotations=rotations, valid=jvalid, flags=flags)


# Live (solve_live): how long the pelvis of a frame that does not see its hips is held from the last
# frame that did. The pelvis carries every joint's world place, and a person walks 1.6 m/s: held from
# the last message a loaded machine passed on (often a second before), it put the walk's live pose
# 0.6-1 m off in such frames (the mean of the joints' medians 201 mm against 48 before the IK at 1x).
# Chosen on the walk's logged live runs (bench/RESULTS.md "Live: the live stages against offline
# (issue #28)"): 0.1 s keeps 92% of the frames the unbounded hold posed at 0.2x for +0.5 mm against
# holding none; the dance held out.
LIVE_HOLD_S = 0.1
_STAMP_EPS_S = 1e-6    # stamps' rounding: 3 frames at 30 fps are 0.1 s


class LiveSolve(NamedTuple):
    """solve_live's result: the pose and the stamp of the last frame whose pelvis was seen."""

    pose: FullPose
    root_seen: float | None


def solve_live(points, valid, stamps, body: FullBody, names=KEYPOINTS, previous: FullPose | None = None,
               root_seen: float | None = None, max_hold_s: float = LIVE_HOLD_S, **kw) -> LiveSolve:
    """One live window (a live node's next frames, `stamps` (N,) s) solved as solve_full_body solves
    it, with the previous window's pose carried on only while it is fresh: ``previous`` is passed on
    where the pelvis was last seen (``root_seen``, the stamp solve_live returned) at most
    ``max_hold_s`` before the window's first frame, and a frame whose hips are not seen holds the
    pelvis only that long. Past it the frame has no pose (every joint invalid, Flag.MISSING): its
    root would be where the person was, not where they are, and every joint is placed from it
    (offline the whole take's spline bridges such frames from both sides; live nothing comes after).
    ``kw``: solve_full_body's."""
    stamps = np.asarray(stamps, dtype=np.float64).reshape(-1)
    if not (np.isfinite(max_hold_s) and max_hold_s >= 0):
        raise FullBodyError(f"solve_live: max_hold_s must be seconds >= 0, got {max_hold_s!r}")
    if len(stamps) != len(np.asarray(points)):
        raise FullBodyError(f"solve_live: {len(stamps)} stamps for {len(np.asarray(points))} frames of points")
    fresh = previous is not None and root_seen is not None and len(stamps) and stamps[0] - root_seen <= max_hold_s + _STAMP_EPS_S
    pose = solve_full_body(points, valid, body, names, previous=previous if fresh else None, **kw)
    seen = pose.valid[:, J["Hips"]]
    last = np.maximum.accumulate(np.where(seen, stamps, -np.inf)) if len(stamps) else stamps
    if fresh:
        last = np.maximum(last, root_seen)
    unrooted = ~seen & ~(stamps - last <= max_hold_s + _STAMP_EPS_S)
    if unrooted.any():
        valid_out, flags = pose.valid.copy(), pose.flags.copy()
        valid_out[unrooted], flags[unrooted] = False, Flag.MISSING
        pose = pose._replace(valid=valid_out, flags=flags)
    seen_last = float(last[-1]) if len(last) and np.isfinite(last[-1]) else (root_seen if fresh else None)
    return LiveSolve(pose, seen_last)


def _solve_limb(pts, ok, body, upper, hinge, kp_mid, kp_end, r, q, n, wrot, wpos, jvalid, flags, place,
                full_bend_deg, limbs, prev_rot=None, end_weight=None):
    """One arm or leg (see the module docstring); sets the upper and hinge joints through ``place``
    and returns the hinge's (N, 3) Euler angles (its flexion in one channel)."""
    side = "left" if upper.startswith("Left") else "right"
    l1, l2 = ((getattr(body, f"{side}_upper_arm"), getattr(body, f"{side}_forearm")) if "Arm" in upper
              else (getattr(body, f"{side}_thigh"), getattr(body, f"{side}_shin")))
    ju, jh = J[upper], J[hinge]
    parent = HUMANOID_PARENTS[ju]
    rp = wrot[:, parent]
    base = wpos[:, parent] + rp @ body.rest_offsets()[upper]
    mid, tip = pts[kp_mid], pts[kp_end]
    mid_ok, tip_ok = ok[kp_mid], ok[kp_end]
    hinge_axis = _cross(r, q)

    # Bend direction p (perpendicular to base->tip, towards the middle keypoint), local to the parent
    # so it can be held where the middle keypoint is missing.
    d = tip - base
    dist = np.linalg.norm(d, axis=1)
    dhat = _unit(d)
    p_seen = _orth(mid - base, dhat)
    # The zero-twist bend: the upper segment swung from rest without turning about itself, the
    # middle joint displaced away from where the distal segment flexes (an elbow behind, a knee in
    # front). A nearly straight limb's plane through the middle keypoint is the direction of noise:
    # below full_bend_deg of bend it is turned towards the zero-twist plane in proportion.
    d_loc = np.einsum("nji,nj->ni", rp, np.where(tip_ok[:, None], _finite(dhat), r))
    p0 = _orth(-np.einsum("nij,nj->ni", rp, _rot_between(_unit(np.broadcast_to(r, d_loc.shape)), d_loc) @ q),
               np.where(tip_ok[:, None], dhat, _X))
    bend = np.degrees(np.arccos(np.clip(np.einsum("ni,ni->n", _unit(mid - base), _unit(tip - mid)), -1.0, 1.0)))
    w = np.clip(bend / full_bend_deg, 0.0, 1.0) if full_bend_deg > 0 else np.ones(n)
    dphi = np.arctan2(np.einsum("ni,ni->n", _cross(p0, p_seen), dhat), np.einsum("ni,ni->n", p0, p_seen))
    p_blend = np.cos(w * dphi)[:, None] * p0 + np.sin(w * dphi)[:, None] * _cross(dhat, p0)
    p_local = np.einsum("nji,nj->ni", rp, p_blend)
    p_known = tip_ok & mid_ok & np.isfinite(p_local).all(axis=1)
    # Where the middle keypoint is missing, the plane is held (local to the parent) from the nearest frame.
    p_local = _nearest_fill(np.where(p_known[:, None], p_local, np.nan), p_known, -q)
    p = np.where(p_known[:, None], p_blend, _orth(np.einsum("nij,nj->ni", rp, p_local),
                                                  np.where(tip_ok[:, None], dhat, _X)))
    p = np.where(tip_ok[:, None] & ~np.isfinite(p).all(axis=1)[:, None], _finite(p0), p)

    # Two links reaching the tip (straight towards it when out of reach).
    reach = np.clip(dist, abs(l1 - l2) + _EPS, l1 + l2)
    unreachable = tip_ok & ((dist > l1 + l2 + 1e-9) | (dist < abs(l1 - l2) - 1e-9))
    cos_b = np.clip((l1 * l1 + reach ** 2 - l2 * l2) / (2.0 * l1 * reach), -1.0, 1.0)
    if limbs == "points":
        # Where the middle keypoint is seen, the upper segment's angle from the base-tip line is the
        # keypoints' own: a nearly straight limb whose base-tip distance is a few mm short of the
        # two lengths (noise) would otherwise bend its knee centimetres out of the line.
        cos_k = np.einsum("ni,ni->n", _unit(mid - base), dhat)
        cos_b = np.where(p_known & np.isfinite(cos_k), np.clip(cos_k, -1.0, 1.0), cos_b)
        unreachable &= ~p_known
    elif limbs == "fit":
        # Where the middle keypoint is seen: the middle joint and the end placed, the lengths held,
        # nearest both keypoints in the least-squares sense (fit_limb_angle), the middle keypoint
        # turned into the bend plane p (as "points" takes its angle from the base-tip line).
        m = mid - base
        m_e = np.einsum("ni,ni->n", m, dhat)
        m_p = np.sqrt(np.maximum(np.einsum("ni,ni->n", m, m) - m_e ** 2, 0.0))
        phi = fit_limb_angle(m_e, m_p, dist, l1, l2, LIMB_FIT_END_WEIGHT if end_weight is None else end_weight)
        cos_b = np.where(p_known & np.isfinite(phi), np.cos(_finite(phi)), cos_b)
        unreachable &= ~p_known
    u_tip = cos_b[:, None] * dhat + np.sqrt(1.0 - cos_b ** 2)[:, None] * p
    # Without the tip, the upper segment points at the middle keypoint.
    u_mid = _unit(mid - base)
    u = np.where(tip_ok[:, None], u_tip, u_mid)
    upper_ok = (tip_ok | mid_ok) & np.isfinite(u).all(axis=1)
    elbow = base + l1 * u
    f = _unit(tip - elbow)
    q_w = _orth(f, u)
    cos_t = np.einsum("ni,ni->n", f, u)
    theta = np.degrees(np.arctan2(np.einsum("ni,ni->n", f, q_w), cos_t))
    # A straight limb flexes away from the bend plane's middle-joint side; without the tip, the
    # flexion plane is held from the nearest frame that had one.
    bent = tip_ok & upper_ok & np.isfinite(q_w).all(axis=1) & (np.linalg.norm(_cross(f, u), axis=1) > 1e-9)
    q_w = np.where(bent[:, None], q_w, _orth(-_finite(p), _finite(u)))
    plane = tip_ok & upper_ok & np.isfinite(q_w).all(axis=1)
    qw_local = _nearest_fill(np.where(plane[:, None], np.einsum("nji,nj->ni", rp, q_w), np.nan), plane, q)
    q_w = np.where(plane[:, None], q_w, _orth(np.einsum("nij,nj->ni", rp, qw_local),
                                              np.where(upper_ok[:, None], _finite(u), r)))
    theta = np.where(bent, theta, 0.0)
    theta_ok = tip_ok & upper_ok
    channel, sign = HINGE_CHANNEL[hinge]
    theta = _nearest_fill(np.where(theta_ok, theta, np.nan), theta_ok,
                          0.0 if prev_rot is None else sign * prev_rot[jh, channel])
    rest_cols = np.stack([r, q, hinge_axis], axis=1)
    world_a = np.stack([u, q_w, _cross(u, q_w)], axis=2)
    local_a = np.einsum("nji,njk->nik", rp, _frame(_finite(world_a), rest_cols))
    twist = np.where(upper_ok, _twist_deg(local_a, r, q), np.nan)
    last = None if prev_rot is None else float(_twist_deg(euler_zxy_matrix(prev_rot[ju])[None], r, q)[0])
    flip = _choose_branches(twist, last=last)
    half_turn = _rot_about(r, 180.0)
    local_u = np.where(flip[:, None, None], local_a @ half_turn, local_a)
    theta = np.where(flip, -theta, theta)
    place(upper, np.where(upper_ok[:, None, None], local_u, np.eye(3)), upper_ok)
    flags[upper_ok & ~(mid_ok & tip_ok), ju] = Flag.MISSING
    jvalid[:, ju] &= mid_ok & tip_ok
    angles = np.zeros((n, 3))
    angles[:, channel] = sign * theta
    place(hinge, euler_zxy_matrix(angles), np.ones(n, bool))
    jvalid[:, jh] = theta_ok
    flags[:, jh] = np.where(theta_ok, np.where(unreachable, Flag.UNREACHABLE, Flag.OK), Flag.MISSING)
    return angles


# The end keypoint's weight against the middle one's in limbs="fit" (fit_limb_angle): equal, the
# plain least squares over the limb's two measured points.
LIMB_FIT_END_WEIGHT = 1.0
# A planted foot's ankle weighs this much more (times the plant weight, solve_full_body's plant_weights):
# chosen on the walk render (bench/planting.py): 30 holds the ankle about as well as 1e4 does (its travel
# in a contact beyond the truth's 7.4 against 6.9 mm) while the knee stays nearer its keypoint (median
# error +1.1 mm against planting off, +2.5 with 1e4). The ik node no longer weighs it (the held place
# at the keypoint's reach, motion.body.planting.keep_reach: the weight alone cost the walk's knees up to
# 2.5 mm): bench/planting.py --knees measures the two (bench/RESULTS.md "Planted feet: the knees' cost").
PLANT_END_WEIGHT = 30.0
_FIT_GRID = 33          # fit_limb_angle's starting grid over [0, pi]
_FIT_NEWTON_STEPS = 4


def fit_limb_angle(m_along, m_across, end_dist, l1, l2, end_weight: float = LIMB_FIT_END_WEIGHT) -> np.ndarray:
    """(N,) the angle phi (radians, [0, pi]) of a two-link limb's upper segment from its base-end line,
    in the bend plane, that puts the middle joint (base + l1·u) and the end (the middle joint plus l2
    towards the end keypoint: the nearest point to it at that length) nearest the measured middle and
    end keypoints in the least-squares sense (weights 1 and ``end_weight``), the lengths held.

    The measured middle keypoint is given by its components along the base-end line ``m_along`` and
    across it in the bend plane ``m_across`` (>= 0), the end keypoint by its distance ``end_dist``
    from the base (each (N,), metres). With u = cos(phi)·along + sin(phi)·across the cost is
    |l1·u - m|² + end_weight·(|e - l1·u| - l2)², smooth in phi: the best of a grid over [0, pi], then
    a few Newton steps (each kept only where it lowers the cost). Where the keypoints fit the
    lengths, the cost's zero: the exact angle of the middle keypoint (both points met). NaN where an
    input is. ``end_weight``: a number, or one per frame (N,)."""
    m_along, m_across, end_dist = (np.asarray(a, dtype=np.float64) for a in (m_along, m_across, end_dist))
    w = np.broadcast_to(np.asarray(end_weight, dtype=np.float64), m_along.shape)

    def cost(phi, ma=m_along, mc=m_across, e=end_dist, w=w):   # written out whole: exact near its zero
        c, s = np.cos(phi), np.sin(phi)
        reach = np.hypot(e - l1 * c, l1 * s)
        return (l1 * c - ma) ** 2 + (l1 * s - mc) ** 2 + w * (reach - l2) ** 2

    grid = np.linspace(0.0, np.pi, _FIT_GRID)
    g = cost(grid, m_along[..., None], m_across[..., None], end_dist[..., None], w[..., None])
    phi = grid[np.argmin(g if np.isfinite(g).all() else np.nan_to_num(g, nan=np.inf), axis=-1)]
    best = cost(phi)
    step = np.pi / (_FIT_GRID - 1)
    for _ in range(_FIT_NEWTON_STEPS):
        c, s = np.cos(phi), np.sin(phi)
        reach = np.maximum(np.hypot(end_dist - l1 * c, l1 * s), _EPS)
        d1 = l1 * end_dist * s / reach
        d2 = (l1 * end_dist * c - d1 ** 2) / reach
        g1 = -2.0 * l1 * (-m_along * s + m_across * c) + 2.0 * w * (reach - l2) * d1
        g2 = 2.0 * l1 * (m_along * c + m_across * s) + 2.0 * w * (d1 ** 2 + (reach - l2) * d2)
        with np.errstate(invalid="ignore", divide="ignore"):
            delta = np.where(g2 > _EPS, -g1 / g2, -np.sign(g1) * step)
        trial = np.clip(phi + np.clip(_finite(delta), -step, step), 0.0, np.pi)
        tc = cost(trial)
        better = tc < best
        phi, best = np.where(better, trial, phi), np.where(better, tc, best)
    bad = ~(np.isfinite(m_along) & np.isfinite(m_across) & np.isfinite(end_dist))
    return np.where(bad, np.nan, phi)


def _rot_about(axis, deg):
    """The rotation (3, 3) about unit ``axis`` by ``deg``, or (N, 3, 3) for deg (N,) (Rodrigues)."""
    axis = np.asarray(axis, dtype=np.float64)
    a = np.radians(np.asarray(deg, dtype=np.float64))[..., None, None]
    kx = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(a) * kx + (1 - np.cos(a)) * kx @ kx


# Where the head's points sit in the head's rest frame, for full_body_keypoints (metres).
EAR_HALF_WIDTH_M = 0.075
NOSE_FORWARD_M = 0.10


def full_body_keypoints(root_position, rotations, body: FullBody) -> np.ndarray:
    """The KEYPOINTS (N, 16, 3) a pose puts where the solver reads them: the joints' positions
    (full_body_fk) at their keypoints, the ears ±EAR_HALF_WIDTH_M along the head's left axis and
    the nose NOSE_FORWARD_M in front of the Head point (synthetic takes, tests)."""
    root_position, rotations = _check_pose(root_position, rotations, "full_body_keypoints")
    rot, pos = _world_from_local(root_position, euler_zxy_matrix(rotations), body)
    out = np.empty((len(root_position), len(KEYPOINTS), 3))
    for joint, kp in JOINT_KEYPOINTS.items():
        out[:, KEYPOINTS.index(kp)] = pos[:, J[joint]]
    head, rh = pos[:, J["Head"]], rot[:, J["Head"]]
    out[:, KEYPOINTS.index("LeftEar")] = head + EAR_HALF_WIDTH_M * rh[:, :, 0]
    out[:, KEYPOINTS.index("RightEar")] = head - EAR_HALF_WIDTH_M * rh[:, :, 0]
    out[:, KEYPOINTS.index("Nose")] = head + NOSE_FORWARD_M * rh[:, :, 2]
    return out


def rotation_difference_deg(rotations, reference) -> np.ndarray:
    """(..., J) the angle (degrees) of the rotation between two poses' local rotations, joint by
    joint (representation-free: both Euler triples of one rotation give 0)."""
    rel = np.swapaxes(euler_zxy_matrix(reference), -1, -2) @ euler_zxy_matrix(rotations)
    cos = (np.trace(rel, axis1=-2, axis2=-1) - 1.0) / 2.0
    sin = 0.5 * np.linalg.norm(np.stack([rel[..., 2, 1] - rel[..., 1, 2], rel[..., 0, 2] - rel[..., 2, 0],
                                         rel[..., 1, 0] - rel[..., 0, 1]], axis=-1), axis=-1)
    return np.degrees(np.arctan2(sin, cos))   # accurate near 0° too (arccos of the trace is not)


# ---- joint limits ----------------------------------------------------------------------------

@dataclass(frozen=True)
class JointLimit:
    """Anatomical range of one joint (degrees), written for the left side; ``mirrored()`` gives
    the right's. A hinge: ``flexion`` (lo, hi) of its one angle (HINGE_CHANNEL). A ball joint:
    its segment's rest direction ``axis`` in the parent's frame may swing at most ``max_swing``
    from rest, never into a ``forbidden`` cone ((direction, half-angle), the parent's frame), and
    twist about itself within ``twist`` (lo, hi). None: no limit."""

    flexion: tuple[float, float] | None = None
    axis: tuple[float, float, float] | None = None
    max_swing: float | None = None
    twist: tuple[float, float] | None = None
    forbidden: tuple[tuple[tuple[float, float, float], float], ...] = ()

    def mirrored(self) -> "JointLimit":
        axis = None if self.axis is None else (-self.axis[0], self.axis[1], self.axis[2])
        cones = tuple(((-v[0], v[1], v[2]), a) for v, a in self.forbidden)
        twist = None if self.twist is None else (-self.twist[1], -self.twist[0])
        return replace(self, axis=axis, forbidden=cones, twist=twist)


_LEFT_LIMITS = {
    # The trunk and head: generous swings (a forward jump's trunk), twists a spine allows.
    "Spine": JointLimit(axis=(0.0, 1.0, 0.0), max_swing=70.0, twist=(-50.0, 50.0)),
    "Chest": JointLimit(axis=(0.0, 1.0, 0.0), max_swing=75.0, twist=(-50.0, 50.0)),
    "Neck": JointLimit(axis=(0.0, 1.0, 0.0), max_swing=80.0, twist=(-80.0, 80.0)),
    "Head": JointLimit(axis=(0.0, 1.0, 0.0), max_swing=80.0, twist=(-90.0, 90.0)),
    "LeftShoulder": JointLimit(axis=(1.0, 0.0, 0.0), max_swing=45.0, twist=(-30.0, 30.0)),
    # The upper arm never within 25° of straight medial (through the chest), the human preset's
    # cone (motion.body.limits); its twist is at most 90° + the hysteresis by the solver's choice.
    "LeftArm": JointLimit(axis=(1.0, 0.0, 0.0), twist=(-135.0, 135.0), forbidden=(((-1.0, 0.0, 0.0), 25.0),)),
    "LeftForeArm": JointLimit(flexion=(-15.0, 165.0)),
    # The thigh not within 35° of up (hip flexion > 145°), 30° of medial, 30° of back (the preset's).
    "LeftUpLeg": JointLimit(axis=(0.0, -1.0, 0.0), twist=(-135.0, 135.0), forbidden=(
        ((0.0, 1.0, 0.0), 35.0), ((-1.0, 0.0, 0.0), 30.0), ((0.0, 0.0, -1.0), 30.0))),
    "LeftLeg": JointLimit(flexion=(-15.0, 165.0)),
}
FULL_BODY_LIMITS = {**_LEFT_LIMITS,
                    **{k.replace("Left", "Right"): v.mirrored() for k, v in _LEFT_LIMITS.items() if "Left" in k}}


def _joint_ok(name: str, angles: np.ndarray, limit: JointLimit) -> np.ndarray:
    ok = np.ones(len(angles), bool)
    if limit.flexion is not None:
        channel, sign = HINGE_CHANNEL[name]
        flex = sign * angles[:, channel]
        ok &= (flex >= limit.flexion[0] - _EPS) & (flex <= limit.flexion[1] + _EPS)
    if limit.axis is not None:
        r = np.asarray(limit.axis, dtype=np.float64)
        local = euler_zxy_matrix(angles)
        v = local @ r
        if limit.max_swing is not None:
            ok &= v @ r >= np.cos(np.radians(limit.max_swing)) - _EPS
        for cone, half in limit.forbidden:
            ok &= v @ np.asarray(cone, dtype=np.float64) <= np.cos(np.radians(half))
        if limit.twist is not None:
            q = _cross(r, _Z) if abs(r[2]) < 0.5 else _cross(r, _X)
            tw = _twist_deg(local, r, _unit(q))
            ok &= (tw >= limit.twist[0] - _EPS) & (tw <= limit.twist[1] + _EPS)
    return ok


def check_full_body_limits(rotations, limits: Mapping[str, JointLimit] | None = None) -> np.ndarray:
    """(N, J) bool: each joint's local rotation (N, J, 3) within its anatomical range
    (``FULL_BODY_LIMITS`` by default); joints without limits, and NaN rotations, pass."""
    rotations = np.asarray(rotations, dtype=np.float64)
    if rotations.ndim != 3 or rotations.shape[1:] != (len(HUMANOID_JOINTS), 3):
        raise FullBodyError(f"check_full_body_limits: rotations must be (N, {len(HUMANOID_JOINTS)}, 3), "
                            f"got {rotations.shape}")
    limits = FULL_BODY_LIMITS if limits is None else limits
    unknown = sorted(set(limits) - set(HUMANOID_JOINTS))
    if unknown:
        raise FullBodyError(f"check_full_body_limits: limits name unknown joint(s) {unknown}")
    ok = np.ones(rotations.shape[:2], bool)
    for name, limit in limits.items():
        j = J[name]
        finite = np.isfinite(rotations[:, j]).all(axis=1)
        ok[finite, j] = _joint_ok(name, rotations[finite, j], limit)
    return ok


# Joints rejected together by limit_and_refit_full (one broken, all refitted).
LIMIT_GROUPS = tuple((upper, hinge) for upper, hinge, *_ in LIMB_CHAINS) + (("Spine", "Chest"),)


def limit_and_refit_full(stamps, rotations, valid, limits: Mapping[str, JointLimit] | None = None,
                         max_gap_s: float = 0.25, smoothing=None, cutoff_hz: float | None = None,
                         hinge_clamp_deg: float | None = None, needed=None, hold_world: bool = True,
                         refit_unposed: bool = True, clamp_twist: bool = True, nearest: bool = False,
                         bridge_branches: bool = True):
    """The seed's limit stage on the full body: (rotations, valid, flags), each (N, J[, 3]).

    A hinge bent past its range is first set at its end, the limb's end kept in its direction
    (clamp_hinges, up to ``hinge_clamp_deg`` past it, default HINGE_CLAMP_MAX_DEG, 0: none; flag
    CLAMPED, valid); a neck, head or clavicle twisted past its range with its swing in range is set at
    the range's end (``clamp_twist``, clamp_twists: no point below it moves; flag CLAMPED, valid).
    Angles still outside ``limits`` (check_full_body_limits) are rejected (``Flag.JOINT_LIMIT``), a
    limb's upper joint and hinge together and the Spine and Chest together (LIMIT_GROUPS); every
    joint's rejected or missing frames are re-fitted from its kept ones with cubic B-splines
    (motion.curves.splines.fit_bspline, interpolating; the rotations as unit quaternions,
    _refit_rotations) where the gap is at most ``max_gap_s``, and valid again there; longer gaps hold the nearest kept frame's
    angles and stay invalid (``hold_world``: a held limb keeps the world rotation of the frame it holds,
    _hold_world_rotations, not its local angles under a parent that goes on moving). Across a gap whose ends are
    different poses a limb holds the nearer end's (_hold_across_pose_changes), unless ``bridge_branches`` finds
    them one motion in the IK's two ways to bend (_bridge_limb: re-fitted through one). Kept frames are unchanged, unless ``smoothing`` ("gcv" or a lam) or
    ``cutoff_hz`` smooths every rotation's curve (fit_bspline's smoothing, as the seed's stage averages
    its angles over intervals before the re-fit). Flags: JOINT_LIMIT where rejected,
    MISSING where the input was invalid, else OK. ``needed`` (N,) bool: the frames whose output is
    used (a live window's newest); a joint kept in all of them is not re-fitted (without smoothing
    those frames are the same; the others may then be left unfilled). ``refit_unposed`` False: a frame
    with no valid joint (live, solve_live's: no pelvis to place it by) leaves with none, MISSING: the
    re-fit would bridge its angles, but its root is where the person was. ``nearest`` (a live stage with
    no lag, no frame after a rejected one to re-fit it from): a rejected joint-frame the re-fit does not
    bridge is set at the nearest rotation its range allows (nearest_within_limits; valid, flag
    JOINT_LIMIT) instead of holding a kept frame's, a limb's unsolved upper joint or hinge keeps the IK's
    angles where the IK reached the limb's end (invalid still: the hand or foot the IK placed by them), and
    every kept joint under one this stage changed (rejected, clamped, held or filled) keeps the IK's world
    rotation, a clamp's own turn included (_keep_world_rotations' ``moved_by_any``): the IK put the limbs
    at their keypoints (bench/RESULTS.md "Live: a no-lag limit stage that keeps the limb near its keypoints")."""
    stamps = np.asarray(stamps, dtype=np.float64)
    rotations = np.asarray(rotations, dtype=np.float64)
    n = stamps.shape[0] if stamps.ndim == 1 else -1
    if stamps.ndim != 1 or rotations.shape != (n, len(HUMANOID_JOINTS), 3):
        raise FullBodyError(f"limit_and_refit_full: stamps must be (N,) and rotations (N, {len(HUMANOID_JOINTS)}, 3); "
                            f"got {stamps.shape} and {rotations.shape}")
    valid = np.asarray(valid)
    if valid.shape != rotations.shape[:2]:
        raise FullBodyError(f"limit_and_refit_full: valid must be {rotations.shape[:2]}, got {valid.shape}")
    valid = valid.astype(bool) & np.isfinite(rotations).all(axis=2)
    ik_rotations = rotations
    rotations, clamped = clamp_hinges(rotations, valid, limits,
                                      HINGE_CLAMP_MAX_DEG if hinge_clamp_deg is None else hinge_clamp_deg)
    if clamp_twist:
        rotations, twisted = clamp_twists(rotations, valid, limits)
        clamped |= twisted
    ok = check_full_body_limits(rotations, limits)
    clamped &= ok
    # A limb is rejected whole: its upper joint's twist and its hinge's sign are one choice
    # (solve_full_body), so bridging one of them alone would bend the limb the other way.
    for group in LIMIT_GROUPS:
        idx = [J[g] for g in group]
        ok[:, idx] = ok[:, idx].all(axis=1, keepdims=True)
    rejected = valid & ~ok
    keep = valid & ok
    out = rotations.copy()
    out_valid = keep.copy()
    flags = np.where(rejected, Flag.JOINT_LIMIT, np.where(valid, Flag.OK, Flag.MISSING)).astype(np.uint8)
    flags[clamped & keep] = Flag.CLAMPED
    smooth = smoothing is not None or cutoff_hz is not None
    needed = np.ones(n, bool) if needed is None else np.asarray(needed, bool)
    holding = np.zeros(keep.shape, bool)       # frames that hold a kept frame's angles
    for j in range(len(HUMANOID_JOINTS)):
        k = keep[:, j]
        # kept frames are unchanged without smoothing: a joint kept wherever the output is used
        # needs no fit (live, the window's newest frame: most joints most of the time)
        if not k.any() or (k[needed].all() and not smooth):
            continue
        fitted, fit_ok = _refit_rotations(stamps, rotations[:, j], k, smoothing="gcv" if cutoff_hz is not None
                                          else smoothing, cutoff_hz=cutoff_hz, max_gap_s=max_gap_s)
        held = _nearest_fill(np.where(k[:, None], rotations[:, j], np.nan), k, 0.0)
        fill = ~k & fit_ok
        if smooth:
            out[k & fit_ok, j] = fitted[k & fit_ok]
        out[fill, j] = fitted[fill]
        hold = ~k & ~fit_ok
        if nearest and j in _LIMB_ENDS:   # a limb the IK reached its end with, its middle unseen: the IK's angles
            hold &= ~(valid[:, _LIMB_ENDS[j]] & np.isfinite(ik_rotations[:, j]).all(axis=1)) | valid[:, j]
        out[hold, j] = wrap180(held[hold])
        holding[hold, j] = True
        out_valid[fill, j] = True
    if nearest:
        which = rejected & ~out_valid
        unsolved = ~valid & np.isfinite(ik_rotations).all(axis=2) & ~out_valid
        for group in LIMIT_GROUPS:      # a limb moves whole, as it is rejected whole; its unsolved joint with it
            idx = [J[g] for g in group]
            which[:, idx] |= which[:, idx].any(axis=1, keepdims=True) & unsolved[:, idx]
        near, near_ok = nearest_within_limits(rotations, which, limits)
        for group in LIMIT_GROUPS:
            idx = [J[g] for g in group]
            near_ok[:, idx] = (near_ok[:, idx] | ~which[:, idx]).all(axis=1, keepdims=True) & which[:, idx]
        out[near_ok], holding[near_ok] = near[near_ok], False
        out_valid[near_ok & rejected] = True
    holding |= _hold_across_pose_changes(stamps, rotations, keep, out, limits=limits,
                                         bridged=out_valid if bridge_branches else None,
                                         clamp_deg=HINGE_CLAMP_MAX_DEG if hinge_clamp_deg is None else hinge_clamp_deg)
    if hold_world:
        _hold_world_rotations(stamps, out, holding)
    changed = rejected | (clamped & keep)
    if nearest:
        _keep_world_rotations(ik_rotations, out, changed | ~keep, keep, moved_by_any=True)
    else:
        _keep_world_rotations(ik_rotations, out, changed, keep & ~changed)
    if not refit_unposed:
        posed = valid.any(axis=1)
        out_valid, flags = out_valid & posed[:, None], np.where(posed[:, None], flags, Flag.MISSING)
    return out, out_valid, flags


# A hinge past its range by at most this (degrees) is set at the range's end (clamp_hinges); farther
# it is not a near-straight limb's noisy bend plane but a wrong pose, rejected and re-fitted. The
# rendered walk's IK bends its near-straight elbows 3-16° past their range.
HINGE_CLAMP_MAX_DEG = 30.0


def clamp_hinges(rotations, valid, limits: Mapping[str, JointLimit] | None = None,
                 max_deg: float = HINGE_CLAMP_MAX_DEG) -> tuple[np.ndarray, np.ndarray]:
    """(rotations (N, J, 3), clamped (N, J)): each limb whose hinge (elbow, knee) is bent past its
    flexion range (``limits``, FULL_BODY_LIMITS by default) by at most ``max_deg`` set at the range's end, its upper joint
    turned about the hinge's axis by half the change, so the limb's end keeps its direction from the
    upper joint (exact for segments of one length; a few mm off for an arm's or a leg's).

    A near-straight limb's bend plane is noise (three keypoints nearly in a line), so an IK fit to
    them bends it backwards about as often as forwards; rejecting those frames and re-fitting the
    limb from its neighbours put the rendered walk's hands 10-50 cm from the IK's few cm (issue #25),
    where the clamp moves the hand by millimetres. The limit check then judges the result: a limb
    whose upper joint is out of its own range is still rejected."""
    limits = FULL_BODY_LIMITS if limits is None else limits
    rotations = np.asarray(rotations, dtype=np.float64)
    valid = np.asarray(valid, dtype=bool)
    out = rotations.copy()
    clamped = np.zeros(valid.shape, bool)
    for upper, hinge, *_ in LIMB_CHAINS:
        limit = limits.get(hinge)
        if limit is None or limit.flexion is None:
            continue
        channel, sign = HINGE_CHANNEL[hinge]
        u, h = J[upper], J[hinge]
        flex = sign * rotations[:, h, channel]
        with np.errstate(invalid="ignore"):
            target = np.clip(flex, *limit.flexion)
            idx = valid[:, u] & valid[:, h] & np.isfinite(flex) & (target != flex) & (np.abs(target - flex) <= max_deg)
        if not idx.any():
            continue
        half = np.zeros((int(idx.sum()), 3))
        half[:, channel] = 0.5 * sign * (flex[idx] - target[idx])       # the hinge's raw angle removed, halved
        out[idx, h, channel] = sign * target[idx]
        out[idx, u] = _euler_nearest(euler_zxy_matrix(rotations[idx, u]) @ euler_zxy_matrix(half), rotations[idx, u])
        clamped[idx, u] = clamped[idx, h] = True
    return out, clamped


# The ball joints whose children lie along their twist axis (the neck's head, the head's top, a
# clavicle's upper arm): a twist about it moves no point below them, so a twist past the range says
# nothing of where those points are. The rendered dance's back views read the face the other way
# round (the nose behind the head), whose facing twists the neck by half a turn (47 of cam3 + cam4's
# 120 frames, their swing 0-46°): rejected and re-fitted, the neck carried the head (the ears'
# midpoint, right in 38 of the 40 frames held) to 33 / 63 mm from the truth (median / p95 after its
# offset) from the IK's 24 / 43; set at the range's end, 23 / 42 (bench/RESULTS.md "Against the
# truth: widths by two landmarks' scatter, twists set at their range's end (issue #25)"). Not the
# limbs' upper joints, whose twist is one choice with their hinge's sign (LIMIT_GROUPS), nor the
# spine, whose twist moves the shoulders.
TWIST_CLAMP_JOINTS = ("Neck", "Head", "LeftShoulder", "RightShoulder")


def clamp_twists(rotations, valid, limits: Mapping[str, JointLimit] | None = None,
                 joints=TWIST_CLAMP_JOINTS) -> tuple[np.ndarray, np.ndarray]:
    """(rotations (N, J, 3), clamped (N, J)): each of ``joints`` twisted past its range (``limits``,
    FULL_BODY_LIMITS by default) while its swing is within its own (max_swing, the forbidden cones)
    set at the range's end, its swing kept: the segment points where the keypoints put it, and no
    point below it moves (TWIST_CLAMP_JOINTS says why). A swing out of range is left to the check."""
    from scipy.spatial.transform import Rotation

    limits = FULL_BODY_LIMITS if limits is None else limits
    rotations = np.asarray(rotations, dtype=np.float64)
    valid = np.asarray(valid, dtype=bool)
    out = rotations.copy()
    clamped = np.zeros(valid.shape, bool)
    for name in joints:
        limit = limits.get(name)
        if limit is None or limit.twist is None or limit.axis is None:
            continue
        j = J[name]
        idx = valid[:, j] & np.isfinite(rotations[:, j]).all(axis=1)
        if not idx.any():
            continue
        swing_only = replace(limit, twist=None)
        idx &= _joint_ok(name, np.where(idx[:, None], rotations[:, j], 0.0), swing_only)
        r = np.asarray(limit.axis, dtype=np.float64)
        q = _cross(r, _Z) if abs(r[2]) < 0.5 else _cross(r, _X)
        local = euler_zxy_matrix(np.where(idx[:, None], rotations[:, j], 0.0))
        tw = _twist_deg(local, r, _unit(q))
        target = np.clip(tw, *limit.twist)
        idx &= np.abs(target - tw) > _EPS
        if not idx.any():
            continue
        turn = Rotation.from_rotvec(np.radians(target[idx] - tw[idx])[:, None] * r).as_matrix()
        out[idx, j] = _euler_nearest(local[idx] @ turn, rotations[idx, j])
        clamped[idx, j] = True
    return out, clamped


def _toward(a, b, deg):
    """(N, 3) unit vectors: a turned towards b (both unit, (N, 3)) by ``deg`` (N,) along their great circle
    (away from b where deg < 0); where a and b are parallel, towards any direction across a."""
    k = _cross(a, b)
    s = np.linalg.norm(k, axis=1)
    alt = _cross(a, np.where(np.abs(a[:, :1]) < 0.9, _X, _Y))
    k = np.where((s > 1e-9)[:, None], k, alt)
    k = k / np.linalg.norm(k, axis=1, keepdims=True)
    t = np.radians(deg)[:, None]
    return np.cos(t) * a + np.sin(t) * _cross(k, a)      # a ⟂ k: Rodrigues about k


# Rounds of nearest_within_limits' swing projection (the cones and the swing's cap met one after the other).
NEAREST_ROUNDS = 4


def _nearest_ball(local, limit: JointLimit) -> np.ndarray:
    """(N, 3, 3) each rotation ``local`` of a ball joint moved to the nearest its ``limit`` allows, its
    swing and twist apart (the twist-swing split of _twist_deg): the segment's direction out of a
    forbidden cone onto its edge and within max_swing of rest, along the great circle (the least turn),
    then its twist about itself clamped to the range."""
    r = np.asarray(limit.axis, dtype=np.float64)
    q = _unit(_cross(r, _Z) if abs(r[2]) < 0.5 else _cross(r, _X))
    n = len(local)
    rr = np.broadcast_to(r, (n, 3))
    tw = _twist_deg(local, r, q)
    v = local @ r
    for _ in range(NEAREST_ROUNDS):
        for cone, half in limit.forbidden:
            c = np.broadcast_to(_unit(np.asarray(cone, np.float64)), (n, 3))
            ang = np.degrees(np.arccos(np.clip(np.einsum("ni,ni->n", v, c), -1.0, 1.0)))
            inside = ang < half
            if inside.any():        # from the cone's axis through v, out to its edge
                v[inside] = _toward(c[inside], v[inside], np.full(int(inside.sum()), half + 1e-6))
        if limit.max_swing is not None:
            ang = np.degrees(np.arccos(np.clip(v @ r, -1.0, 1.0)))
            far = ang > limit.max_swing
            if far.any():
                v[far] = _toward(rr[far], v[far], np.full(int(far.sum()), limit.max_swing - 1e-6))
    if limit.twist is not None:
        tw = np.clip(tw, *limit.twist)
    return _rot_between(rr, _unit(v)) @ _rot_about(r, tw)


def nearest_within_limits(rotations, which, limits: Mapping[str, JointLimit] | None = None):
    """(rotations (N, J, 3), ok (N, J)): the joints ``which`` (N, J) bool set at the nearest rotation
    their range allows (``limits``, FULL_BODY_LIMITS by default) to the one given, each joint on its own
    rotation: a hinge's flexion clamped to its range with its limb's upper joint turned by half the change
    (clamp_hinges, at any distance: the limb's end keeps its direction) or the limb bent the other way
    (_flip_limbs: the same middle and end), whichever keeps them nearer; a ball joint's segment turned
    the least way out of its forbidden cones and within its swing, its twist clamped (_nearest_ball).
    ``ok``: the joints of ``which`` that are then within their limits (check_full_body_limits); the others
    are left as given, as is a joint already inside its range (a limb's two joints move together).
    Where no frame after a rejected one is there to re-fit it from (a live stage with no lag), this keeps
    a limb near its keypoints, where holding the last kept angles leaves it behind as the body moves on."""
    limits = FULL_BODY_LIMITS if limits is None else limits
    rotations = np.asarray(rotations, dtype=np.float64)
    asked = np.asarray(which, bool) & np.isfinite(rotations).all(axis=2)
    # a joint inside its range is its own nearest; a limb is moved whole where either of its joints is out
    which = asked & ~check_full_body_limits(rotations, limits)
    for upper, hinge, *_ in LIMB_CHAINS:
        u, h = J[upper], J[hinge]
        which[:, [u, h]] |= asked[:, [u, h]] & which[:, [u, h]].any(axis=1, keepdims=True)
    out = rotations.copy()
    if not which.any():
        return out, asked
    hinged, _ = clamp_hinges(rotations, which, limits, max_deg=360.0)
    for upper, hinge, *_ in LIMB_CHAINS:      # clamp_hinges turns the upper joint too: where it was asked for
        u, h = J[upper], J[hinge]
        both, alone = which[:, u] & which[:, h], ~which[:, u] & which[:, h]
        out[both, u], out[both, h] = hinged[both, u], hinged[both, h]
        limit = limits.get(hinge)
        if alone.any() and limit is not None and limit.flexion is not None:
            channel, sign = HINGE_CHANNEL[hinge]
            out[alone, h, channel] = sign * np.clip(sign * rotations[alone, h, channel], *limit.flexion)
    out = _nearest_balls(out, which, limits)
    # A hinge bent the wrong way is, with its upper joint turned half a turn about itself, the same limb
    # bent the right way (solve_full_body's two ways to bend): of that and the clamp, the one whose
    # middle and end stay nearer the given limb's
    flipped = _nearest_balls(clamp_hinges(_flip_limbs(rotations, which, limits), which, limits, max_deg=360.0)[0],
                             which, limits)
    flipped_ok = check_full_body_limits(flipped, limits)
    for upper, hinge, *_ in LIMB_CHAINS:
        u, h = J[upper], J[hinge]
        rows = which[:, u] & which[:, h]
        if not rows.any() or limits.get(upper) is None or limits[upper].axis is None:
            continue
        r = np.asarray(limits[upper].axis, np.float64)
        given, a, b = (_limb_points(x[rows, u], x[rows, h], r) for x in (rotations, out, flipped))
        better = (np.linalg.norm(b - given, axis=2).sum(axis=1) < np.linalg.norm(a - given, axis=2).sum(axis=1)) \
            & flipped_ok[rows, u] & flipped_ok[rows, h]
        pick = np.flatnonzero(rows)[better]
        out[pick, u], out[pick, h] = flipped[pick, u], flipped[pick, h]
    ok = check_full_body_limits(out, limits) & asked
    out = np.where((asked & ~ok)[..., None], rotations, out)
    return out, ok


def _nearest_balls(rotations, which, limits) -> np.ndarray:
    """rotations with each ball joint of ``which`` moved to the nearest its limit allows (_nearest_ball)."""
    out = rotations.copy()
    for name, limit in limits.items():
        j = J[name]
        rows = which[:, j] & np.isfinite(rotations[:, j]).all(axis=1)
        if limit.axis is None or not rows.any():
            continue
        out[rows, j] = _euler_nearest(_nearest_ball(euler_zxy_matrix(rotations[rows, j]), limit), rotations[rows, j])
    return out


def _flip_limbs(rotations, which, limits) -> np.ndarray:
    """rotations with each limb of ``which`` (its upper joint and hinge both) bent the other way: the hinge's
    angle negated, the upper joint turned half a turn about its segment (the middle and end unmoved)."""
    out = rotations.copy()
    for upper, hinge, *_ in LIMB_CHAINS:
        u, h = J[upper], J[hinge]
        rows = which[:, u] & which[:, h] & np.isfinite(rotations[:, u]).all(axis=1)
        if not rows.any() or limits.get(upper) is None or limits[upper].axis is None:
            continue
        r = np.asarray(limits[upper].axis, np.float64)
        half = 2.0 * np.outer(r, r) - np.eye(3)          # half a turn about r
        out[rows, u] = _euler_nearest(euler_zxy_matrix(rotations[rows, u]) @ half, rotations[rows, u])
        channel, _ = HINGE_CHANNEL[hinge]
        out[rows, h, channel] = -rotations[rows, h, channel]
    return out


def _limb_points(upper, hinge, r) -> np.ndarray:
    """(N, 2, 3) a limb's middle and end in its upper joint's parent frame, both segments of unit length."""
    U = euler_zxy_matrix(upper)
    mid = U @ r
    return np.stack([mid, mid + U @ euler_zxy_matrix(hinge) @ r], axis=1)


def _refit_rotations(stamps, angles, keep, **fit) -> tuple[np.ndarray, np.ndarray]:
    """(Z, X, Y degrees (N, 3), fitted (N,)): a joint's rotations (N, 3) re-fitted from its `keep`
    frames (motion.curves.splines.fit_bspline's `fit` options) as unit quaternions, not as Euler
    angles. Near X = ±90° (an arm raised sideways) a rotation's Euler triples swing by a hundred
    degrees between nearly equal rotations, and a spline through them sweeps the limb through poses
    neither end has: on the rendered walk a forearm rejected for three frames put its hand 0.5 m
    from the IK's 3-8 cm (bench/RESULTS.md). Each frame takes the Euler triple nearer the nearest
    kept frame's."""
    from scipy.spatial.transform import Rotation

    n = len(angles)
    q = np.full((n, 4), np.nan)
    if keep.any():
        kq = Rotation.from_matrix(euler_zxy_matrix(angles[keep])).as_quat()
        # q and -q are one rotation: the kept frames on one hemisphere along time, so the spline
        # between two of them stays near both (between q and -q it would pass through zero)
        turn = np.sign(np.einsum("ij,ij->i", kq[1:], kq[:-1]))
        kq *= np.r_[1.0, np.cumprod(np.where(turn == 0, 1.0, turn))][:, None]
        q[keep] = kq
    fitted, ok = fit_bspline(stamps, q, keep, stamps, **fit)
    norm = np.linalg.norm(fitted, axis=1)
    ok = ok & np.isfinite(norm) & (norm > 1e-6)
    out = np.full((n, 3), np.nan)
    if ok.any():
        near = _nearest_fill(np.where(keep[:, None], angles, np.nan), keep, 0.0)
        r = Rotation.from_quat(fitted[ok] / norm[ok, None]).as_matrix()
        out[ok] = _euler_nearest(r, near[ok])
    return out, ok


_LIMB_PAIRS = {(J[upper], J[hinge]) for upper, hinge, *_ in LIMB_CHAINS}
# A limb's upper joint and hinge -> its end's joint (hand, foot).
_LIMB_ENDS = {J[x]: J[end] for upper, hinge, end, *_ in LIMB_CHAINS for x in (upper, hinge)}


def _keep_world_rotations(before, out, rejected, keep, moved_by_any: bool = False) -> None:
    """In place: a kept joint under a rejected one keeps its world rotation, its local rotation
    recomputed under the re-fitted parent. The IK put each limb at its keypoints in the world; a
    trunk re-fitted over a few frames (a Spine twisted past its range by a hip landmark off for a
    moment) would otherwise swing both arms with it: on the rendered walk's cam3 + cam4 a hand the
    IK held within 3 cm went 0.5 m off (bench/RESULTS.md "Against the truth"). ``moved_by_any``: every
    joint of ``rejected`` whose output differs from ``before`` (rejected, clamped, held, filled) moves
    its kept children, and a child's own change (a clamp's turn, ``out``) is kept under the IK's parent
    (the live no-lag stage: a clavicle held while its arm was clamped put the walk's hand 0.5 m off)."""
    moved = np.zeros(out.shape[:2], bool)          # frames a joint's world rotation differs from the IK's
    if moved_by_any:
        rejected = rejected & (np.abs(wrap180(_finite(out) - _finite(before))) > 1e-6).any(axis=2)
    if not rejected.any():
        return
    L0, L1 = euler_zxy_matrix(_finite(before)), euler_zxy_matrix(_finite(out))
    W0, W1 = np.empty_like(L0), np.empty_like(L1)
    for j in range(len(HUMANOID_JOINTS)):
        p = HUMANOID_PARENTS[j]
        if p < 0:
            W0[:, j], W1[:, j] = L0[:, j], L1[:, j]
            moved[:, j] = rejected[:, j]
            continue
        W0[:, j] = W0[:, p] @ L0[:, j]
        fix = moved[:, p] & keep[:, j]
        if moved_by_any and (p, j) in _LIMB_PAIRS:
            fix = np.zeros_like(fix)      # a hinge clamped with its upper joint: the pair's turns are one (clamp_hinges)
        if fix.any():
            # moved_by_any: the child's own (clamped) turn kept under the IK's parent
            world = W0[fix, p] @ L1[fix, j] if moved_by_any else W0[fix, j]
            local = np.swapaxes(W1[fix, p], -1, -2) @ world
            out[fix, j] = _euler_nearest(local, before[fix, j])
            L1[fix, j] = local
        W1[:, j] = W1[:, p] @ L1[:, j]
        moved[:, j] = (moved[:, p] & ~fix) | rejected[:, j]


def _hold_world_rotations(stamps, out, holding) -> None:
    """In place: the top joint of a held chain (held, its parent not) holds the world rotation of the
    frame it holds (the gap's nearer end, as the hold chose), its local rotation recomputed under its
    parent's rotation of the frame: a limb held in its local angles swings with its parent. On the
    dance's back views the pelvis turned 130° for half a second (the detector's hips swapped), the
    legs were rejected and held, and the held legs swung the feet 0.4 m in a frame."""
    n = len(stamps)
    L = euler_zxy_matrix(_finite(out))
    W = np.empty_like(L)
    for j in range(len(HUMANOID_JOINTS)):
        p = HUMANOID_PARENTS[j]
        if p < 0:
            W[:, j] = L[:, j]
            continue
        W[:, j] = W[:, p] @ L[:, j]
        top = holding[:, j] & ~holding[:, p]
        if not top.any():
            continue
        h = np.r_[False, top, False].astype(np.int8)
        for s, e in zip(np.flatnonzero(np.diff(h) == 1), np.flatnonzero(np.diff(h) == -1)):
            if s == 0 and e >= n:
                continue
            mid = 0.5 * (stamps[max(s - 1, 0)] + stamps[min(e, n - 1)])
            f = np.arange(s, e)
            src = np.where((s > 0) & ((stamps[f] <= mid) | (e >= n)), s - 1, e)
            if e >= n:
                src[:] = s - 1
            elif s == 0:
                src[:] = e
            local = np.swapaxes(W[f, p], -1, -2) @ W[src, j]
            out[f, j] = _euler_nearest(local, out[f, j])
            L[f, j] = local
            W[f, j] = W[f, p] @ local


def _euler_nearest(r, near) -> np.ndarray:
    """(N, 3, 3) rotations -> Z, X, Y degrees: of each rotation's two Euler triples the one nearer `near` (N, 3)."""
    a = matrix_euler_zxy(r)
    b = wrap180(np.stack([a[:, 0] + 180.0, 180.0 - a[:, 1], a[:, 2] + 180.0], axis=1))
    da = np.abs(wrap180(a - near)).sum(axis=1)
    db = np.abs(wrap180(b - near)).sum(axis=1)
    return np.where((db < da)[:, None], b, a)


# A joint's angles changing by more than this across a bridged gap: its two ends are different
# poses (a limb's bend plane turned over, a near-straight knee's twist), not one motion.
POSE_CHANGE_DEG = 90.0


def _hold_across_pose_changes(stamps, rotations, keep, out, max_change_deg: float = POSE_CHANGE_DEG,
                              limits: Mapping[str, JointLimit] | None = None, bridged=None,
                              clamp_deg: float = HINGE_CLAMP_MAX_DEG) -> np.ndarray:
    """(N, J) the frames held; in place: across a gap whose two ends' rotations differ by more than ``max_change_deg`` at any joint of
    the joint's group (LIMIT_GROUPS, or the joint alone), the group holds the nearer end's angles
    (motion.body.limits.hold_across_pose_changes' rule: a spline between two poses sweeps the limb
    through poses neither has). ``bridged`` (N, J) bool (the frames the re-fit filled): a limb whose
    two ends are one pose once one end is bent the other way (_flip_limbs: the same middle and end,
    the upper joint half a turn about itself: the IK's other branch) is not two poses but one motion
    whose branch the IK changed; where the re-fit filled the whole gap, its frames go from the one end
    to the other's flipped pose (_bridge_limb; its hinge bent past its range by no more than ``clamp_deg``,
    what the clamp takes for a near-straight limb's noise), not held: the held limb stepped
    from one end's place to the other's in one frame (the rendered dance's cam1 + cam2 left hand, 1.9x
    the truth's jitter; bench/RESULTS.md "Jitter: the limit stage's holds ...")."""
    grouped = {j for g in LIMIT_GROUPS for j in (J[x] for x in g)}
    groups = [[J[x] for x in g] for g in LIMIT_GROUPS] + [[j] for j in range(len(HUMANOID_JOINTS)) if j not in grouped]
    limits = FULL_BODY_LIMITS if limits is None else limits
    held = np.zeros(keep.shape, bool)
    for idx in groups:
        ok = np.flatnonzero(keep[:, idx].all(axis=1))
        limb = len(idx) == 2 and (idx[0], idx[1]) in _LIMB_PAIRS
        for k0, k1 in zip(ok[:-1], ok[1:]):
            if k1 == k0 + 1:
                continue
            a, b = rotations[k0, idx], rotations[k1, idx]
            # the rotation between the ends, not their Euler angles' difference: near X = ±90° one
            # rotation's Euler triples differ by 180° and near ones by a hundred degrees
            if rotation_difference_deg(b, a).max() <= max_change_deg:
                continue
            gap = slice(k0 + 1, k1)
            if limb and bridged is not None and bridged[gap, idx].all() and \
                    _bridge_limb(stamps, rotations, keep, out, idx, k0, k1, limits, max_change_deg, clamp_deg):
                continue
            mid = 0.5 * (stamps[k0] + stamps[k1])
            for f in range(k0 + 1, k1):
                out[f, idx] = a if stamps[f] <= mid else b
            held[gap, idx] = True
    return held


# The most a limb's two gap ends may differ, one of them bent the other way, for _bridge_limb to take them
# for one motion in two branches: the rendered dance's two such gaps (cam1 + cam2, cam3 + cam4, the left
# arm) differ by 42° and 35°; a thigh turned 120° about itself with its knee bent 40° (a pose change) by 80°.
BRIDGE_CHANGE_DEG = 45.0


def _bridge_limb(stamps, rotations, keep, out, idx, k0, k1, limits, max_change_deg, clamp_deg, reach: int = 3) -> bool:
    """In place: a limb's (upper joint, hinge) frames k0+1 .. k1-1 re-fitted from its kept frames on both
    sides of the gap (up to ``reach`` + 1 each side, those of one pose with the end's), one side bent the
    other way (_flip_limbs) so that the gap's ends differ by at most BRIDGE_CHANGE_DEG (the nearer of
    the two ways): the re-fit's interpolating spline (_refit_rotations) through one branch, or with too
    few such frames for it, each joint from end to end by the shorter rotation in proportion to time.
    False (nothing changed): neither way brings the ends that near with the flipped end's hinge at most
    ``clamp_deg`` past its range (a limb bent the other way by more is not the same limb: a knee bent
    backwards)."""
    n = len(stamps)
    which = np.zeros(rotations.shape[:2], bool)
    which[:, idx] = True
    lo, hi = max(0, k0 - reach), min(n, k1 + reach + 1)
    win = rotations[lo:hi]
    flipped = _flip_limbs(win, which[lo:hi], limits)
    a0, b0 = k0 - lo, k1 - lo
    options = [np.where((np.arange(hi - lo) >= b0)[:, None, None], flipped, win),     # the far side flipped
               np.where((np.arange(hi - lo) <= a0)[:, None, None], flipped, win)]     # ... or the near side
    change = [rotation_difference_deg(r[b0, idx], r[a0, idx]).max() for r in options]
    hinge = HUMANOID_JOINTS[idx[1]]
    channel, sign = HINGE_CHANNEL[hinge]
    flexion = limits[hinge].flexion if limits.get(hinge) is not None else None
    lo_deg, hi_deg = flexion if flexion is not None else (-180.0, 180.0)
    for c, f in ((0, b0), (1, a0)):        # the flipped end's bend: no farther past its range than the clamp takes
        flex = sign * options[c][f, idx[1], channel]
        if not lo_deg - clamp_deg <= flex <= hi_deg + clamp_deg:
            change[c] = np.inf
    best = int(np.argmin(change))
    if not change[best] <= BRIDGE_CHANGE_DEG:
        return False
    r = options[best]
    use = np.zeros(hi - lo, bool)
    for end, side in ((a0, range(a0, -1, -1)), (b0, range(b0, hi - lo))):
        for f in side:              # the end and its kept neighbours of the same pose
            if not keep[lo + f, idx].all() or rotation_difference_deg(r[f, idx], r[end, idx]).max() > max_change_deg:
                break
            use[f] = True
    gap = np.arange(a0 + 1, b0)
    span = float(stamps[hi - 1] - stamps[lo])
    fits = [_refit_rotations(stamps[lo:hi], r[:, j], use, smoothing=None, max_gap_s=span) for j in idx]
    if all(ok[gap].all() for _, ok in fits):
        for j, (fitted, _) in zip(idx, fits):
            out[lo + gap, j] = fitted[gap]
        return True
    # too few frames of one pose beside the gap for the spline: from end to end by the shorter rotation
    from scipy.spatial.transform import Rotation, Slerp

    s = (stamps[lo + gap] - stamps[k0]) / (stamps[k1] - stamps[k0])
    for j in idx:
        turn = Slerp([0.0, 1.0], Rotation.from_matrix(euler_zxy_matrix(r[[a0, b0], j])))(s).as_matrix()
        out[lo + gap, j] = _euler_nearest(turn, np.broadcast_to(r[a0, j], (len(gap), 3)))
    return True


# The first eight BODY_POINTS are the limbs' bases and middles (motion.body.model's LIMB_BASES and
# LIMB_MIDDLES, in LIMBS order), the keypoints a mocap clip's rig names.
LIMB_KEYPOINTS = EFFECTORS + BODY_POINTS[:8]


def keypoints_from_limbs(effectors, bases, middles) -> np.ndarray:
    """(N, 13, 3) points in LIMB_KEYPOINTS order from the five effectors (N, 5, 3) and the limbs'
    bases and middles (N, 4, 3) in LIMBS order (motion.formats.bvh.EffectorTracks' arrays)."""
    effectors, bases, middles = (np.asarray(a, dtype=np.float64) for a in (effectors, bases, middles))
    n = effectors.shape[0]
    if effectors.shape != (n, 5, 3) or bases.shape != (n, 4, 3) or middles.shape != (n, 4, 3):
        raise FullBodyError(f"keypoints_from_limbs: effectors (N, 5, 3), bases and middles (N, 4, 3) expected, "
                            f"got {effectors.shape}, {bases.shape}, {middles.shape}")
    return np.concatenate([effectors, bases[:, :2], middles[:, :2], bases[:, 2:], middles[:, 2:]], axis=1)
