"""The body model of the seed: five end-effectors, a character, limb bases and forward kinematics.

This module owns the shared conventions (``design/CONVENTIONS.md``) as code: effector order,
the paper's column names, the character's dimensions and the FK that *defines* the joint angles.
Everything else (IK, limits, length check, the renderer) takes its names and geometry from here.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from typing import Mapping

import numpy as np

EFFECTORS = ("Head", "LeftHand", "RightHand", "LeftFoot", "RightFoot")
LIMBS = ("LeftArm", "RightArm", "LeftLeg", "RightLeg")  # limb i ends at EFFECTORS[i + 1]
LIMB_BASES = ("LeftShoulder", "RightShoulder", "LeftHip", "RightHip")
LIMB_MIDDLES = ("LeftElbow", "RightElbow", "LeftKnee", "RightKnee")

POSITION_COLUMNS = tuple(f"{e}{a}" for e in EFFECTORS for a in "XYZ")
JOINT_COLUMNS = (
    "HeadX", "HeadY", "HeadZ",
    "L_Shoulder_Angle1", "L_Shoulder_Angle2", "L_Elbow_Angle",
    "R_Shoulder_Angle1", "R_Shoulder_Angle2", "R_Elbow_Angle",
    "L_Hip_Angle1", "L_Hip_Angle2", "L_Knee_Angle",
    "R_Hip_Angle1", "R_Hip_Angle2", "R_Knee_Angle",
)
# Columns of JOINT_COLUMNS that hold angles (degrees); the first three are the root position (m).
ANGLE_SLICE = slice(3, 15)


@dataclass(frozen=True)
class Character:
    """A character's dimensions in metres (the character YAML's fields, all required)."""

    head_height: float = 1.55
    shoulder_half_width: float = 0.18
    shoulder_drop: float = 0.13
    hip_half_width: float = 0.09
    hip_drop: float = 0.62
    upper_arm: float = 0.29
    forearm: float = 0.26
    thigh: float = 0.43
    shin: float = 0.42

    @classmethod
    def from_mapping(cls, data: Mapping, source: str = "character") -> "Character":
        """Build from a parsed YAML mapping; a missing, unknown or non-positive field is an error."""
        if not isinstance(data, Mapping):
            raise ValueError(f"{source}: expected a mapping of character fields, got {type(data).__name__}")
        names = [f.name for f in fields(cls)]
        unknown = sorted(set(data) - set(names))
        if unknown:
            raise ValueError(f"{source}: unknown character field(s) {unknown}; expected {names}")
        missing = [n for n in names if n not in data]
        if missing:
            raise ValueError(f"{source}: missing character field(s) {missing}")
        values = {}
        for n in names:
            v = data[n]
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v) or v <= 0:
                raise ValueError(f"{source}: field {n!r} must be a positive number of metres, got {v!r}")
            values[n] = float(v)
        return cls(**values)

    def to_dict(self) -> dict:
        return asdict(self)

    def ankle_height(self) -> float:
        """The ankle's height above the sole standing upright (m): the head's less the hip drop, thigh and shin."""
        return self.head_height - self.hip_drop - self.thigh - self.shin

    def limb_offsets(self) -> np.ndarray:
        """(4, 3) offsets from the head to LeftShoulder, RightShoulder, LeftHip, RightHip."""
        s, d = self.shoulder_half_width, self.shoulder_drop
        hw, hd = self.hip_half_width, self.hip_drop
        return np.array([[s, -d, 0.0], [-s, -d, 0.0], [hw, -hd, 0.0], [-hw, -hd, 0.0]])

    def limb_lengths(self) -> np.ndarray:
        """(4, 2) segment lengths (l1, l2) per limb in LIMBS order."""
        return np.array([
            [self.upper_arm, self.forearm], [self.upper_arm, self.forearm],
            [self.thigh, self.shin], [self.thigh, self.shin],
        ])


def limb_bases(head: np.ndarray, character: Character) -> np.ndarray:
    """Limb bases from head positions: (..., 3) -> (..., 4, 3) in LIMB_BASES order."""
    head = np.asarray(head, dtype=np.float64)
    return head[..., None, :] + character.limb_offsets()


def fk_limb(base: np.ndarray, l1: float, l2: float, theta_deg: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Forward kinematics of one limb (the conventions' definition of the angles).

    base (..., 3); theta_deg (..., 3) = (θ1, θ2, θ3) in degrees. Returns (middle joint, end-effector).
    """
    t = np.radians(np.asarray(theta_deg, dtype=np.float64))
    t1, t2, t3 = t[..., 0], t[..., 1], t[..., 2]
    h = np.stack([np.cos(t1), np.zeros_like(t1), -np.sin(t1)], axis=-1)
    y = np.array([0.0, 1.0, 0.0])
    u = np.cos(t2)[..., None] * h + np.sin(t2)[..., None] * y
    f = np.cos(t2 + t3)[..., None] * h + np.sin(t2 + t3)[..., None] * y
    middle = np.asarray(base) + l1 * u
    return middle, middle + l2 * f


def forward_kinematics(joints: np.ndarray, character: Character) -> np.ndarray:
    """Joint frames (..., 15) in JOINT_COLUMNS units (m, degrees) -> end-effectors (..., 5, 3)."""
    joints = np.asarray(joints, dtype=np.float64)
    head = joints[..., 0:3]
    bases = limb_bases(head, character)
    lengths = character.limb_lengths()
    out = [head]
    for i in range(4):
        _, end = fk_limb(bases[..., i, :], lengths[i, 0], lengths[i, 1], joints[..., 3 + 3 * i: 6 + 3 * i])
        out.append(end)
    return np.stack(out, axis=-2)


def skeleton_points(joints: np.ndarray, character: Character) -> dict[str, np.ndarray]:
    """Every joint of the character for drawing: name -> (..., 3) (head, bases, middles, ends)."""
    joints = np.asarray(joints, dtype=np.float64)
    head = joints[..., 0:3]
    bases = limb_bases(head, character)
    lengths = character.limb_lengths()
    pts = {"Head": head}
    for i in range(4):
        mid, end = fk_limb(bases[..., i, :], lengths[i, 0], lengths[i, 1], joints[..., 3 + 3 * i: 6 + 3 * i])
        pts[LIMB_BASES[i]] = bases[..., i, :]
        pts[LIMB_MIDDLES[i]] = mid
        pts[EFFECTORS[i + 1]] = end
    return pts




def heading_rotation(left: np.ndarray) -> np.ndarray:
    """(3, 3) rotation about +Y that turns the person's average left to +X, so that they face +Z.

    left (..., 3): per frame, a left-minus-right vector of the body (e.g. left shoulder minus right
    shoulder plus left hip minus right hip, triangulated; NaN where unknown). The average is that
    of the horizontal unit vectors (each frame counts once, whatever its width), the conventions'
    "heading of real clips" (motion.formats.bvh turns BVH clips by the mean of the raw shoulder and hip
    vectors instead, so wide frames count more there). Apply it to points
    as `points @ R.T`; `@ R` turns them back. ValueError when no frame gives a direction.
    """
    v = np.asarray(left, np.float64).reshape(-1, 3)[:, [0, 2]]
    n = np.linalg.norm(v, axis=1)
    ok = np.isfinite(n) & (n > 1e-9)
    if not ok.any():
        raise ValueError("heading_rotation: no finite left-right vector to take the heading from")
    m = (v[ok] / n[ok, None]).mean(axis=0)
    if np.hypot(*m) < 1e-6:
        raise ValueError("heading_rotation: the left-right vectors cancel out; the heading is undefined")
    return rotation_about_y(np.degrees(np.arctan2(m[1], m[0])))


def facing_from_head(nose: np.ndarray, head_centre: np.ndarray, up=(0.0, 1.0, 0.0)) -> np.ndarray:
    """(..., 3) horizontal unit facing direction from the nose and the ears' midpoint (..., 3) (NaN where unknown).

    Neither moves when a detector swaps left and right, so the facing they give can decide which
    track is the person's left."""
    up = np.asarray(up, np.float64)
    d = np.asarray(nose, np.float64) - np.asarray(head_centre, np.float64)
    d = d - (d @ up)[..., None] * up
    n = np.linalg.norm(d, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 1e-6, d / n, np.nan)


def rotation_about_y(deg: float) -> np.ndarray:
    """(3, 3) the turn about +Y that heading_rotation gives (its angle: atan2(R[0, 2], R[0, 0]))."""
    phi = np.radians(float(deg))
    c, s = np.cos(phi), np.sin(phi)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def heading_deg(rotation) -> float:
    """The angle (degrees) of a turn about +Y (rotation_about_y's, facing_rotation's): atan2(R[0, 2], R[0, 0])."""
    r = np.asarray(rotation, np.float64)
    return float(np.degrees(np.arctan2(r[0, 2], r[0, 0])))


def facing_rotation(positions, valid) -> np.ndarray:
    """(3, 3) rotation about +Y that turns a capture of the five effectors to face +Z (apply as
    ``positions @ R.T``): the conventions' heading rule (:func:`heading_rotation`) on the person's
    left-right vector per frame, LeftHand - RightHand plus LeftFoot - RightFoot (either pair alone
    where only it is seen). A walk's hands and feet swing forward and back in turn, so their
    forward parts cancel over a clip and their sideways parts point to the person's left.
    ValueError when no frame sees a pair."""
    positions = np.asarray(positions, dtype=np.float64)
    valid = np.asarray(valid, dtype=bool) & np.isfinite(positions).all(axis=-1)
    left = np.zeros(positions.shape[:-2] + (3,))
    seen = np.zeros(positions.shape[:-2], bool)
    for a, b in ((1, 2), (3, 4)):
        ok = valid[..., a] & valid[..., b]
        left[ok] += positions[ok][:, a] - positions[ok][:, b]
        seen |= ok
    left[~seen] = np.nan
    return heading_rotation(left)
