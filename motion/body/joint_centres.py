"""Joint centres from a detector's landmarks: where a source's hip and knee points lie relative to
the joints' centres of rotation, and the points moved there (issue #25).

A pose detector's hip and knee landmarks are not a rig's joint centres: triangulated from the
rendered walk's four cameras, MediaPipe's hips lie about 7 cm below and 3 cm in front of the rig's
hip joints and its knees about 7 cm down the shin from the rig's knees. The knee's offset turns with
the shin, so no constant offset in the body's frame removes it: the thigh comes out 2-3 % short,
the shin 14 % short and the knee 6-12 degrees less bent than it is. This module owns

- ``JointCentreModel``: a source's offsets, each in the frame of the segment it rides on and in
  thigh lengths (the landmarks' own hip-to-knee distance in that frame), so that they carry to a
  person of another size:
  - the hip joint from the hip landmark in the pelvis's frame: (outward, up, forward), outward the
    hips' line made horizontal (to the person's left for the left hip, right for the right), up +Y;
  - the knee joint from the knee landmark in the shin's frame: (along the shin, towards the ankle;
    the knee's forward, square to the shin in the plane of the shin and the hips' line's normal;
    outward, the hips' line square to the shin);
- the named models (``JOINT_CENTRE_MODELS``): ``mediapipe`` (fitted, below) and ``exact`` (points
  that are joint centres already: a render's rig joints, a BVH's, markers' midpoints);
- ``joint_centres``: the model applied to a take's points frame by frame (pure: arrays in, arrays
  out; live), ``take_joint_centres``: applied on the take's own pelvis (offline): the frames on the
  hips' line averaged over ``PELVIS_WINDOW_FRAMES`` (``steady_hips_line``: one frame's line turns
  10-15 degrees with the two landmarks' scatter) and the offsets in each side's median thigh over
  the take, and ``fit_joint_centres``: the model's offsets fitted from a take's landmarks and its
  true joints. Hips set rigidly at the take's width along the steady line (tried on the walk) made
  its back-view pairs' hips worse (a badly seen hip's error shared with the other through their
  midpoint, and the length check no longer told a wrong width): not kept (bench/RESULTS.md "The
  hips' joint centres on the take's pelvis (issue #25)").

The offsets are the mean over the frames (both sides pooled, mirrored) of the true joint in the
landmarks' frames; frames where a landmark is farther than ``FIT_MAX_ERROR_M`` from its joint (a
left/right swap) are left out. Offsets that change with the knee's bend (terms in the flexion in
either frame) were tried on the walk and gained under 0.1 degrees of knee flexion there: not kept.
Knee offsets fitted per take from the take's own geometry (the thigh and shin lengths kept constant over the bend,
no truth) were checked on the twelve pairs: the landmarks' 1-2 cm scatter, not the offset, sets those lengths' variance,
and the fits landed 2-5 times farther from the truth's offsets than this fixed model: not built (bench/RESULTS.md
"Knee joint centres fitted per take (issue #25)").
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

SIDES = ("Left", "Right")
# The points the model reads (per side: hip, knee, ankle; both hips give the hips' line).
NEEDED = ("LeftHip", "RightHip", "LeftKnee", "RightKnee", "LeftFoot", "RightFoot")
# Fit: a landmark this far from its true joint is a swap or a miss, not the source's bias.
FIT_MAX_ERROR_M = 0.15
_UP = np.array([0.0, 1.0, 0.0])
# Offline, the take's pelvis (take_joint_centres): the hips' line averaged over this many frames
# (0.3 s at 30 fps). Chosen on the walk, the dance held out (bench/RESULTS.md "The hips' joint centres
# on the take's pelvis (issue #25)").
PELVIS_WINDOW_FRAMES = 9


class JointCentreError(ValueError):
    """Points that cannot carry the model (names missing, shapes that disagree), said plainly."""


@dataclass(frozen=True)
class JointCentreModel:
    """Where a source's hip and knee joint centres lie from its landmarks, in thigh lengths (module docstring)."""

    name: str
    hip: tuple[float, float, float]     # pelvis frame: outward, up, forward
    knee: tuple[float, float, float]    # shin frame: along the shin, forward, outward
    fitted: str = ""                    # on what, how

    @property
    def identity(self) -> bool:
        return not (np.any(self.hip) or np.any(self.knee))


# MediaPipe Pose (legacy, model complexity 1) landmarks 23-26, triangulated by a plain DLT from all
# four cameras of ../shared/data/render/walk with the true calibration, against truth_joints.csv's
# LeftHip ... RightKnee (bench/joint_centres.py --fit prints these; tests/test_joint_centres.py refits
# them). render/dance held out (bench/RESULTS.md "Joint centres from MediaPipe's landmarks").
MEDIAPIPE_CENTRES = JointCentreModel(
    "mediapipe", hip=(0.018, 0.186, -0.084), knee=(-0.196, -0.006, 0.065),
    fitted="render/walk, all four cameras' DLT of MediaPipe's landmarks against the rig's joints, 120 frames")
EXACT_CENTRES = JointCentreModel("exact", hip=(0.0, 0.0, 0.0), knee=(0.0, 0.0, 0.0),
                                 fitted="none: the points are joint centres already")
JOINT_CENTRE_MODELS = {m.name: m for m in (MEDIAPIPE_CENTRES, EXACT_CENTRES)}
# The source a pose_detector's triangulated keypoints carry (nodes/triangulate.py): MediaPipe's landmarks.
DETECTOR_SOURCE = "pose"


def model_for_source(setting: str, source: str) -> JointCentreModel:
    """The model a setting names (`auto`: mediapipe for the pose detector's points, exact for any other source)."""
    if setting == "auto":
        return MEDIAPIPE_CENTRES if source == DETECTOR_SOURCE else EXACT_CENTRES
    try:
        return JOINT_CENTRE_MODELS[setting]
    except KeyError:
        raise JointCentreError(f"joint centres: {setting!r} is not a model ({', '.join(JOINT_CENTRE_MODELS)}, auto)") from None


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        return v / n


def hips_line(left_hip: np.ndarray, right_hip: np.ndarray) -> np.ndarray:
    """(T, 3) unit vectors from the right hip to the left (NaN where either is missing or they coincide)."""
    return _unit(np.asarray(left_hip, float) - np.asarray(right_hip, float))


def pelvis_frames(left_hip: np.ndarray, right_hip: np.ndarray, side: str) -> np.ndarray:
    """(T, 3, 3) columns outward (the hips' line made horizontal, towards `side`), up (+Y), forward."""
    left = hips_line(left_hip, right_hip) * np.array([1.0, 0.0, 1.0])
    left = _unit(left)
    up = np.broadcast_to(_UP, left.shape)
    out = left if side == "Left" else -left
    return np.stack([out, up, np.cross(left, up)], axis=-1)


def shin_frames(left_hip: np.ndarray, right_hip: np.ndarray, knee: np.ndarray, ankle: np.ndarray,
                side: str) -> np.ndarray:
    """(T, 3, 3) columns along the shin (knee to ankle), the knee's forward, outward (module docstring)."""
    v = _unit(np.asarray(ankle, float) - np.asarray(knee, float))
    left = hips_line(left_hip, right_hip)
    m = _unit(left - np.einsum("ti,ti->t", left, v)[:, None] * v)
    f = np.cross(v, m)
    return np.stack([v, f, m if side == "Left" else -m], axis=-1)


def _frames(g: dict, side: str, line=None):
    """(pelvis frames, shin frames, thigh lengths) of one side from the landmarks `g` (NaN where a point is
    missing); ``line``: the hips' line to build the frames on (None: each frame's own)."""
    hip, knee, ankle = g[side + "Hip"], g[side + "Knee"], g[side + "Foot"]
    thigh = np.linalg.norm(knee - hip, axis=-1)
    if line is None:
        left_hip, right_hip = g["LeftHip"], g["RightHip"]
    else:   # the frames read only the line's direction: a unit step along it stands for the two hips
        left_hip, right_hip = np.asarray(line, float), np.zeros_like(line)
    return (pelvis_frames(left_hip, right_hip, side),
            shin_frames(left_hip, right_hip, knee, ankle, side), thigh)


def steady_hips_line(left_hip: np.ndarray, right_hip: np.ndarray, window: int) -> np.ndarray:
    """(T, 3) the hips' line (unit, right hip to left) averaged over the ``window`` frames centred on each
    frame that saw both hips (fewer at the take's ends; NaN where none did). One frame's line turns with
    both landmarks' scatter (2-3 cm each over a ~0.2 m width: 10-15 degrees); the pelvis turns a few
    degrees a frame (the walk's circle: 2.4), so a centred window keeps the turn and averages the scatter.
    ``window`` 1: each frame's own (hips_line)."""
    u = hips_line(left_hip, right_hip)
    window = int(window)
    if window < 1:
        raise JointCentreError(f"joint centres: the pelvis window must be at least 1 frame, got {window}")
    if window == 1 or not len(u):
        return u
    ok = np.isfinite(u).all(-1)
    c = np.concatenate([np.zeros((1, 3)), np.cumsum(np.where(ok[:, None], u, 0.0), 0)])
    n = np.concatenate([[0], np.cumsum(ok)])
    i = np.arange(len(u))
    lo, hi = np.clip(i - window // 2, 0, len(u)), np.clip(i + window // 2 + 1, 0, len(u))
    out = _unit(c[hi] - c[lo])
    out[n[hi] - n[lo] == 0] = np.nan
    return out


def _legs(points: np.ndarray, names) -> dict:
    names = list(names)
    missing = [n for n in NEEDED if n not in names]
    if missing:
        raise JointCentreError(f"joint centres: the points have no {', '.join(missing)} (names: {names})")
    return {n: np.asarray(points[:, names.index(n)], float) for n in NEEDED}


def joint_centres(points: np.ndarray, valid: np.ndarray, names, model: JointCentreModel,
                  thigh=None, shin=None, *, line=None, take_thigh=None) -> tuple[np.ndarray, np.ndarray]:
    """(points with the hips and knees moved to the model's joint centres, moved (T, 4) bool: LeftHip,
    RightHip, LeftKnee, RightKnee).

    points (T, K, 3) named `names` (must include NEEDED), valid (T, K). A hip moves where both hips
    and its knee are valid; a knee where both hips, its hip and its ankle are. Every frame is its own
    (the same live as offline); the other points, and an invalid point, are as they came.
    ``thigh``: (2,) the left and right landmarks' thigh lengths (m, NaN: none) to move a hip by where
    its knee is not valid (both hips are): without it such a hip stays at its landmark, ~7 cm below
    the other, moved, hip, and the pelvis through the two tilts by 30-50 degrees. ``shin``: (2, 3, 3)
    each side's shin frame (shin_frames; NaN: none) to move a knee along where its ankle is not
    valid. Both from the frames before (LegTrack), for a live scaler; bench/RESULTS.md "Live: the
    joint centres in the fast graph (issue #28)".

    The take's own pelvis (take_joint_centres passes these; None: each frame's own): ``line`` (T, 3)
    the hips' line the pelvis and shin frames are built on (steady_hips_line); ``take_thigh`` (2,)
    the thighs every frame's offsets are scaled by, its knee seen or not."""
    points = np.asarray(points, float)
    valid = np.asarray(valid, bool)
    if points.ndim != 3 or points.shape[-1] != 3 or valid.shape != points.shape[:2]:
        raise JointCentreError(f"joint centres: points {points.shape} and valid {valid.shape}: expected (T, K, 3) and (T, K)")
    out = points.copy()
    moved = np.zeros((len(points), 4), bool)
    if model.identity or not len(points):
        return out, moved
    names = list(names)
    known = None if thigh is None else np.asarray(thigh, float).reshape(-1)
    if known is not None and known.shape != (2,):
        raise JointCentreError(f"joint centres: thigh must be the left and right lengths, got shape {known.shape}")
    fixed = None if take_thigh is None else np.asarray(take_thigh, float).reshape(-1)
    if fixed is not None and fixed.shape != (2,):
        raise JointCentreError(f"joint centres: take_thigh must be the left and right lengths, got shape {fixed.shape}")
    if shin is not None:
        shin = np.asarray(shin, float)
        if shin.shape != (2, 3, 3):
            raise JointCentreError(f"joint centres: shin must be the left and right shin frames (2, 3, 3), got shape {shin.shape}")
    if line is not None:
        line = np.asarray(line, float)
        if line.shape != (len(points), 3):
            raise JointCentreError(f"joint centres: line must be ({len(points)}, 3), one per frame, got {line.shape}")
    g = _legs(np.where(valid[..., None], points, np.nan), names)
    ok = {n: np.isfinite(g[n]).all(-1) for n in NEEDED}
    for s, side in enumerate(SIDES):
        pelvis, shin_f, thigh = _frames(g, side, line)
        if fixed is not None and np.isfinite(fixed[s]) and fixed[s] > 0:
            thigh = np.full(len(points), fixed[s])
        if shin is not None and np.isfinite(shin[s]).all():
            shin_f = np.where(np.isfinite(shin_f).all((1, 2))[:, None, None], shin_f, np.asarray(shin[s], float))
        if known is not None and np.isfinite(known[s]) and known[s] > 0:
            # the knee not seen: the hip moved by the thigh the caller knows
            thigh = np.where(ok[side + "Knee"], thigh, known[s])
        hip_ok = ok["LeftHip"] & ok["RightHip"] & (thigh > 0)
        knee_ok = hip_ok & ok[side + "Knee"] & np.isfinite(shin_f).all((1, 2))
        hip_ok &= np.isfinite(pelvis).all((1, 2))
        h, k = names.index(side + "Hip"), names.index(side + "Knee")
        d_hip = np.einsum("tij,j->ti", pelvis, np.asarray(model.hip, float)) * thigh[:, None]
        d_knee = np.einsum("tij,j->ti", shin_f, np.asarray(model.knee, float)) * thigh[:, None]
        out[hip_ok, h] = points[hip_ok, h] + d_hip[hip_ok]
        out[knee_ok, k] = points[knee_ok, k] + d_knee[knee_ok]
        moved[:, s], moved[:, 2 + s] = hip_ok, knee_ok
    return out, moved


def take_joint_centres(points: np.ndarray, valid: np.ndarray, names, model: JointCentreModel,
                       window: int = PELVIS_WINDOW_FRAMES) -> tuple[np.ndarray, np.ndarray]:
    """joint_centres over a whole take (offline) on the take's own pelvis: the pelvis and shin frames
    on the hips' line averaged over ``window`` frames (steady_hips_line), each side's offsets in the
    take's median landmark thigh (the frames that saw its hip and knee: a hip whose knee is missing
    moves too, level with the other). window 1: each frame's own frames, the take's thigh."""
    points = np.asarray(points, float)
    valid = np.asarray(valid, bool)
    if points.ndim != 3 or points.shape[-1] != 3 or valid.shape != points.shape[:2]:
        raise JointCentreError(f"joint centres: points {points.shape} and valid {valid.shape}: expected (T, K, 3) and (T, K)")
    if model.identity or not len(points):
        return points.copy(), np.zeros((len(points), 4), bool)
    g = _legs(np.where(valid[..., None], points, np.nan), names)
    line = steady_hips_line(g["LeftHip"], g["RightHip"], window)
    thigh = np.full(2, np.nan)
    for s, side in enumerate(SIDES):
        d = np.linalg.norm(g[side + "Knee"] - g[side + "Hip"], axis=-1)
        d = d[np.isfinite(d) & (d > 0)]
        if len(d):
            thigh[s] = float(np.median(d))
    return joint_centres(points, valid, names, model, line=line, take_thigh=thigh)


class LegTrack:
    """A stream's legs as joint_centres needs them where a point is missing (a live stage's frames):
    ``update`` takes a message's frames and returns (thigh (2,): the left and right landmark thigh,
    hip to knee, the median over the last ``frames`` frames that saw the side's hip and knee, these
    included; shin (2, 3, 3): the side's last shin frame (shin_frames) if seen within ``hold_frames``
    frames, else NaN) -- joint_centres' ``thigh`` and ``shin``."""

    def __init__(self, frames: int = 150, hold_frames: int = 3):
        self.frames, self.hold_frames = int(frames), int(hold_frames)
        self.seen = [np.empty(0), np.empty(0)]
        self.shin = np.full((2, 3, 3), np.nan)
        self.shin_age = [np.inf, np.inf]      # frames since each side's shin was last seen

    def update(self, points: np.ndarray, valid: np.ndarray, names) -> tuple[np.ndarray, np.ndarray]:
        g = _legs(np.where(np.asarray(valid, bool)[..., None], np.asarray(points, float), np.nan), names)
        thigh, shin = np.full(2, np.nan), np.full((2, 3, 3), np.nan)
        for s, side in enumerate(SIDES):
            d = np.linalg.norm(g[side + "Knee"] - g[side + "Hip"], axis=-1)
            self.seen[s] = np.concatenate([self.seen[s], d[np.isfinite(d) & (d > 0)]])[-self.frames:]
            if len(self.seen[s]):
                thigh[s] = float(np.median(self.seen[s]))
            f = _frames(g, side)[1]
            good = np.where(np.isfinite(f).all((1, 2)))[0]
            if len(good):
                self.shin[s], self.shin_age[s] = f[good[-1]], len(f) - 1 - good[-1]
            else:
                self.shin_age[s] += len(f)
            if self.shin_age[s] <= self.hold_frames:
                shin[s] = self.shin[s]
        return thigh, shin

    def joint_centres(self, points: np.ndarray, valid: np.ndarray, names, model: JointCentreModel
                      ) -> tuple[np.ndarray, np.ndarray]:
        """joint_centres on a stream's next frames: a hip whose knee is not seen moved by the median
        landmark thigh of the frames before (offline: the take's, take_joint_centres) and a knee whose
        ankle is missing along its shin of up to ``hold_frames`` frames before (the identity model: as
        they are, nothing tracked)."""
        thigh = shin = None
        if not model.identity:
            thigh, shin = self.update(points, valid, names)
        return joint_centres(points, valid, names, model, thigh=thigh, shin=shin)


def hips_and_knees_given(valid: np.ndarray, names) -> int:
    """How many hip and knee points (the four of NEEDED's first) `valid` (N, K) holds: those joint_centres may move."""
    return int(np.asarray(valid, bool)[:, [list(names).index(n) for n in NEEDED[:4]]].sum())


def local_offsets(points: np.ndarray, truth: np.ndarray, names) -> dict:
    """{"hip": (N, 3), "knee": (N, 3)}: the true joints in the landmarks' frames, thigh lengths, both
    sides stacked, only the frames fit to fit on (every point finite, each landmark within FIT_MAX_ERROR_M)."""
    g, t = _legs(np.asarray(points, float), names), _legs(np.asarray(truth, float), names)
    out = {"hip": [], "knee": []}
    for side in SIDES:
        pelvis, shin, thigh = _frames(g, side)
        for joint, frames in (("hip", pelvis), ("knee", shin)):
            n = side + joint.capitalize()
            d = t[n] - g[n]
            local = np.einsum("tji,tj->ti", frames, d) / thigh[:, None]
            keep = np.isfinite(local).all(-1) & (np.linalg.norm(d, axis=-1) < FIT_MAX_ERROR_M)
            out[joint].append(local[keep])
    return {k: np.concatenate(v) for k, v in out.items()}


def fit_joint_centres(points: np.ndarray, truth: np.ndarray, names, name: str, fitted: str = "") -> JointCentreModel:
    """The model of a source from a take's landmarks `points` (T, K, 3) and the true joints `truth`
    (T, K, 3, the same names): each offset the mean of the true joint in its frame (module docstring),
    rounded to 3 decimals (a tenth of a percent of the thigh, ~0.4 mm)."""
    loc = local_offsets(points, truth, names)
    for k, v in loc.items():
        if len(v) < 10:
            raise JointCentreError(f"joint centres: {len(v)} frames to fit the {k} on (at least 10)")
    hip, knee = (tuple(float(x) for x in np.round(loc[k].mean(0), 3)) for k in ("hip", "knee"))
    return JointCentreModel(name, hip, knee, fitted)
