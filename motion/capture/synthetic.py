"""The synthetic source: a generated walk, a virtual stereo rig and a renderer of its two images.

With these the whole graph runs without any outside file, and its tests know the exact truth:
`generated_walk` builds a walk of a `motion.body.model.Character` from joint angles and runs them
through `motion.body.model.forward_kinematics` (the positions ARE the FK of the angles);
`default_rig` is two pinhole cameras with an exact calibration (a `motion.capture.multiview.CameraGroup`
of two, world included); `render_stereo_pair` draws a grey body and the five coloured markers as the
cameras would see them (depth-sized discs, painter's-order occlusion, noise, occluders). Any
effector track can be rendered, e.g. the real mocap clips for the benchmarks. What the stereo_capture
node's synthetic source renders: `walk_motion` (the generated walk) or `clip_on_walkway` (a BVH clip's
tracks, centred on the rig's walkway), drawn pair by pair by `SyntheticTake`.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping

import cv2
import numpy as np

from motion.body.model import (EFFECTORS, LIMB_BASES, LIMB_MIDDLES, Character, forward_kinematics, limb_bases,
                               skeleton_points)
from motion.capture.markers import EFFECTOR_HUES, marker_bgr
from motion.capture.multiview import Camera, CameraGroup

# ---- the generated walk ---------------------------------------------------------------------

def _min_jerk(u: np.ndarray) -> np.ndarray:
    return u ** 3 * (10.0 - 15.0 * u + 6.0 * u ** 2)


def _planar_leg_ik(dz: np.ndarray, dy: np.ndarray, l1: float, l2: float) -> tuple[np.ndarray, np.ndarray]:
    """(θ2, θ3) in degrees of a leg in its sagittal plane (θ1 = −90°) reaching hip + (dz fwd, dy up).

    The knee bends forward (θ3 ≤ 0: the shin turns back from the thigh). Out-of-reach targets are
    pulled in to 99.5 % of the leg length; the truth is the FK of the returned angles anyway.
    """
    r = np.hypot(dz, dy)
    r = np.clip(r, abs(l1 - l2) + 1e-6, 0.995 * (l1 + l2))
    phi = np.arctan2(dy, dz)
    c3 = np.clip((r ** 2 - l1 ** 2 - l2 ** 2) / (2 * l1 * l2), -1.0, 1.0)
    t3 = -np.arccos(c3)
    t2 = phi - np.arctan2(l2 * np.sin(t3), l1 + l2 * np.cos(t3))
    return np.degrees(t2), np.degrees(t3)


def _smooth_wobble(t: np.ndarray, rng: np.random.Generator, amplitude_deg: float) -> np.ndarray:
    """A slow non-periodic wobble (sum of three random sinusoids, 0.1–0.6 Hz), so no two strides are identical."""
    f = rng.uniform(0.1, 0.6, 3)
    p = rng.uniform(0, 2 * np.pi, 3)
    a = rng.uniform(0.5, 1.0, 3)
    return amplitude_deg * (a[:, None] * np.sin(2 * np.pi * f[:, None] * t + p[:, None])).sum(0) / a.sum()


def generated_walk(duration_s: float, fps: float, seed: int = 0, character: Character | None = None
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A straight walk along +Z of `character` (default Character), centred on the world origin.

    Returns (times (N,), joints (N, 15) in JOINT_COLUMNS units — m and degrees —, positions
    (N, 5, 3) = forward_kinematics(joints)). The head moves forward at about 1 m/s with a vertical
    bob (highest at mid-stance); the feet are planted on the floor during stance (the knee angle
    and hip angles come from a planar IK of the foot path) and swing forward with clearance; the
    arms swing opposite to the legs, in front of the shoulders, with a little elbow flexion (see
    the comment at the arms). Legs and arms keep θ1 constant (legs −90°: a sagittal plane; arms
    ∓12° out of it). `seed` varies speed, cadence, phase, arm
    swing and a slow wobble; the same seed gives the same walk.
    """
    if not np.isfinite(duration_s) or duration_s <= 0 or not np.isfinite(fps) or fps <= 0:
        raise ValueError(f"generated_walk: duration_s and fps must be positive, got {duration_s!r}, {fps!r}")
    ch = character or Character()
    rng = np.random.default_rng(seed)
    n = max(int(round(duration_s * fps)), 1)
    t = np.arange(n) / float(fps)

    leg = ch.thigh + ch.shin
    # Gait sizes scale with the leg so another character walks plausibly too.
    speed = rng.uniform(0.95, 1.05) * 1.15 * leg            # m/s (≈ 0.98 m/s for the default)
    cadence = rng.uniform(0.97, 1.03) * 0.9                 # strides per second
    stride = speed / cadence
    stance = 0.62                                           # stance fraction of a gait cycle
    phase0 = rng.uniform(0.0, 1.0)
    ankle = ch.head_height - ch.hip_drop - leg              # foot marker height standing
    clearance = 0.05 * leg / 0.85
    heel_rise = 0.04 * leg / 0.85
    bob = 0.028 * leg / 0.85                                # half the head's vertical range

    z0 = -0.5 * speed * duration_s
    cyc = cadence * t + phase0                              # gait cycles (left leg)
    head = np.zeros((n, 3))
    head[:, 2] = z0 + speed * t
    # Highest at each mid-stance (twice a cycle), nearly upright there (the standing head height,
    # less 6 mm: the stance knee is almost straight, as in real walking), lowest near heel strike,
    # low enough for the leg to reach the floor at heel strike and toe off.
    head[:, 1] = ch.head_height - 0.006 * leg / 0.85 - bob + bob * np.cos(4 * np.pi * (cyc - stance / 2))

    joints = np.zeros((n, 15))
    joints[:, 0:3] = head
    hips = limb_bases(head, ch)[:, 2:4, :]
    for side, offset in ((0, 0.0), (1, 0.5)):
        c = cyc + offset
        k = np.floor(c)
        psi = c - k
        foot_z = z0 + speed * (k + stance / 2 - phase0 - offset) / cadence
        foot_y = np.full(n, ankle)
        late = psi >= stance - 0.15
        in_stance = psi < stance
        rise = heel_rise * ((psi - (stance - 0.15)) / 0.15) ** 2
        foot_y = np.where(late & in_stance, ankle + rise, foot_y)
        u = np.clip((psi - stance) / (1 - stance), 0, 1)
        swing = ~in_stance
        foot_z = np.where(swing, foot_z + stride * _min_jerk(u), foot_z)
        foot_y = np.where(swing, ankle + heel_rise * (1 - _min_jerk(u)) + clearance * np.sin(np.pi * u) ** 2, foot_y)
        dz = foot_z - hips[:, side, 2]
        dy = foot_y - hips[:, side, 1]
        t2, t3 = _planar_leg_ik(dz, dy, ch.thigh, ch.shin)
        col = 9 + 3 * side
        joints[:, col] = -90.0
        joints[:, col + 1] = t2
        joints[:, col + 2] = t3

    # The arms swing about 9° forward of hanging, ±13° (more forward than back), the elbows
    # flexing 20-40° as they come forward, in planes turned 12° out of the sagittal one. The
    # model's shoulder sits at the head's depth, in front of a person's shoulder joint, so the
    # hands stay 2-35 cm in front of it (median 20) and up to 7 cm outside it (median 4; the real
    # walks, measured from the same model bases: median 0-12 cm in front, 4-9 cm outside). A
    # swing through the vertical would put each hand straight under its shoulder once a stride,
    # where its limb plane (θ1) is undefined, just when the hand is beside the hip and hidden from
    # the far camera: the earlier ±18° swing about 2° forward had 28 % of the hand samples hidden
    # and the bridged hands' θ1 off by 30° RMS in the default run.
    arm_amp = rng.uniform(0.85, 1.15) * 13.0
    for side, sign in ((0, 1.0), (1, -1.0)):
        # Each arm swings forward as the opposite leg does (max at the opposite heel strike).
        c = cyc + (0.5 if side == 0 else 0.0)
        swing = np.cos(2 * np.pi * c)
        col = 3 + 3 * side
        joints[:, col] = -90.0 + sign * 12.0
        joints[:, col + 1] = -81.0 + arm_amp * swing + _smooth_wobble(t, rng, 2.0)
        joints[:, col + 2] = 20.0 + 10.0 * (swing + 1.0) + _smooth_wobble(t, rng, 2.0)

    positions = forward_kinematics(joints, ch)
    return t, joints, positions



def walk_motion(duration_s: float, fps: float, seed: int, character: Character):
    """The synthetic source's generated walk (generated_walk): (stamps (N,), truth effectors (N, 5, 3),
    body points {name: (N, 3)} for the renderer (motion.body.model.skeleton_points), joints (N, 15))."""
    stamps, joints, truth = generated_walk(duration_s, fps, seed, character)
    return stamps, truth, skeleton_points(joints, character), joints


def clip_on_walkway(times: np.ndarray, positions: np.ndarray, bases: np.ndarray, middles: np.ndarray,
                    clip_fps: float, fps: float):
    """A clip's tracks (motion.formats.bvh.EffectorTracks' times (N,), effectors (N, 5, 3), limb
    bases and middles (N, 4, 3)) as the synthetic source renders them: every round(clip_fps / fps)-th
    frame, shifted horizontally so the middle of their X and Z extent is the rig's walkway centre
    (a clip walks off from its first frame; un-centred, it would leave the cameras' view).
    Returns (stamps, truth effectors (M, 5, 3), body points {name: (M, 3)}, None: no true joints)."""
    keep = np.arange(0, len(times), max(1, int(round(clip_fps / fps))))
    every = np.concatenate([positions, bases, middles], axis=1)[keep]
    lo, hi = np.nanmin(every.reshape(-1, 3), axis=0), np.nanmax(every.reshape(-1, 3), axis=0)
    shift = np.array([0.5 * (lo[0] + hi[0]), 0.0, 0.5 * (lo[2] + hi[2])])
    every = every - shift
    body = {name: every[:, i] for i, name in enumerate(EFFECTORS + LIMB_BASES + LIMB_MIDDLES)}
    return np.asarray(times)[keep], every[:, :5], body, None

# ---- the virtual rig --------------------------------------------------------------------------

def _look_at(centre: np.ndarray, target: np.ndarray, up=(0.0, 1.0, 0.0)) -> np.ndarray:
    """World -> OpenCV camera rotation (rows: image right, image down, optical axis)."""
    z = np.asarray(target, float) - np.asarray(centre, float)
    z /= np.linalg.norm(z)
    down = -np.asarray(up, float)
    x = np.cross(down, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return np.stack([x, y, z])


@dataclass(frozen=True)
class StereoRig:
    """Two virtual pinhole cameras and what the renderer needs to draw a body for them."""

    calibration: CameraGroup
    character: Character = field(default_factory=Character)
    background_grey: int = 96
    body_grey: int = 165

    @property
    def image_size(self) -> tuple[int, int]:
        return self.calibration.cameras[0].size

    @classmethod
    def looking_at(cls, centre_a, centre_b, target, image_size=(640, 480), focal_px: float = 554.0,
                   distortion=(0.0, 0.0, 0.0, 0.0, 0.0), target_b=None, **kwargs) -> "StereoRig":
        """Two cameras at world positions centre_a, centre_b aimed at target (camera b at target_b
        when given); the one whose partner is on its image right becomes the left camera (as in
        OpenCV's samples, T along −X). Both are level (no roll) and share K and distortion."""
        w, h = image_size
        K = np.array([[focal_px, 0, (w - 1) / 2.0], [0, focal_px, (h - 1) / 2.0], [0, 0, 1.0]])
        D = np.asarray(distortion, float)
        cams = []
        for c, tg in ((centre_a, target), (centre_b, target if target_b is None else target_b)):
            c = np.asarray(c, float)
            cams.append((_look_at(c, tg), c))
        (Ra, ca), (Rb, cb) = cams
        if (Ra @ (cb - ca))[0] < 0:       # b is on a's image left: swap
            (Ra, ca), (Rb, cb) = (Rb, cb), (Ra, ca)
        calib = CameraGroup((Camera("left", K, D, Ra, -Ra @ ca, w, h), Camera("right", K.copy(), D.copy(), Rb, -Rb @ cb, w, h)),
                            rms=0.0, source="synthetic rig")
        return cls(calibration=calib, **kwargs)


def default_rig(distortion=(0.0, 0.0, 0.0, 0.0, 0.0), character: Character | None = None,
                walkway_half_length: float = 3.0) -> StereoRig:
    """The synthetic rig: 640×480, f = 554 px (60° wide), cameras 1.3 m high, 5.5 m from the
    centre of the walkway (the Z axis), in front of the walker 40° to its left and to its right
    (a baseline of about 7 m): each side of the body is seen by both cameras most of the time
    (a rig of both cameras on one side loses the far hand and foot behind the body ~40 % of the
    time). Each camera is aimed at the point of the walkway that centres Z = ±walkway_half_length
    in its image, so the generated walk stays in view."""
    r, height, aim_y = 5.5, 1.3, 0.85
    ends = np.array([[0.0, aim_y, -walkway_half_length], [0.0, aim_y, walkway_half_length]])
    centres, targets = [], []
    for a in (-40.0, 40.0):
        c = np.array([-r * np.sin(np.radians(a)), height, r * np.cos(np.radians(a))])
        # The bisector of the directions to both ends, met on the walkway.
        d = ends - c
        bis = d[0] / np.linalg.norm(d[0]) + d[1] / np.linalg.norm(d[1])
        s = -c[0] / bis[0]
        centres.append(c)
        targets.append(c + s * bis)
    kw = {} if character is None else {"character": character}
    return StereoRig.looking_at(centres[0], centres[1], targets[0], target_b=targets[1], distortion=distortion, **kw)


# ---- rendering ----------------------------------------------------------------------------------

_SHIFT = 4                     # sub-pixel drawing: coordinates in 1/16 px
_SCALE = 1 << _SHIFT
LIMB_WIDTH_M = {"arm": 0.08, "leg": 0.12}
TORSO_WIDTH_M = 0.10
HEAD_RADIUS_M = 0.11


def body_from_effectors(effectors: np.ndarray, character: Character) -> dict[str, np.ndarray]:
    """Points to draw a body when only the five effectors are known: head, limb bases (from the
    head by the character's offsets) and the effectors; limbs are drawn base -> effector."""
    eff = np.asarray(effectors, float).reshape(5, 3)
    pts = {name: eff[i] for i, name in enumerate(EFFECTORS)}
    if np.all(np.isfinite(eff[0])):
        bases = limb_bases(eff[0], character)
        for i, name in enumerate(LIMB_BASES):
            pts[name] = bases[i]
    return pts


def _primitives(points: Mapping[str, np.ndarray]) -> list[tuple[str, list[str], float]]:
    """Body pieces as (kind, point names, width m): capsule chains for limbs, a torso polygon, the head."""
    prims = []
    if all(k in points for k in ("LeftShoulder", "RightShoulder", "RightHip", "LeftHip")):
        prims.append(("poly", ["LeftShoulder", "RightShoulder", "RightHip", "LeftHip"], TORSO_WIDTH_M))
    for i, limb in enumerate(("arm", "arm", "leg", "leg")):
        base, mid, end = LIMB_BASES[i], LIMB_MIDDLES[i], EFFECTORS[i + 1]
        chain = [base, mid, end] if mid in points else [base, end]
        if all(c in points for c in chain):
            for a, b in zip(chain[:-1], chain[1:]):
                prims.append(("line", [a, b], LIMB_WIDTH_M[limb]))
    if "Head" in points:
        prims.append(("disc", ["Head"], HEAD_RADIUS_M))
        if "LeftShoulder" in points and "RightShoulder" in points:
            prims.append(("neck", ["Head", "LeftShoulder", "RightShoulder"], 0.07))
    return prims


def _draw_scene(img: np.ndarray, view: int, rig: StereoRig, points: Mapping[str, np.ndarray],
                markers: np.ndarray, marker_radius_m: float) -> None:
    calibration = rig.calibration
    names = [k for k, v in points.items() if np.all(np.isfinite(v))]
    pts = np.array([points[k] for k in names]).reshape(-1, 3)
    camera = calibration.cameras[view]
    uv, z = camera.project(np.vstack([pts, markers]))
    f = camera.K[0, 0]
    index = {k: i for i, k in enumerate(names)}
    grey = (rig.body_grey,) * 3
    items = []          # (depth, draw)
    part_depth = {}     # effector name -> nearest depth of the parts that end at it
    for kind, pnames, width in _primitives({k: points[k] for k in names}):
        ids = [index[p] for p in pnames]
        if np.any(z[ids] <= 0.05) or not np.all(np.isfinite(uv[ids])):
            continue
        d = float(np.mean(z[ids]))
        q = np.round(uv[ids] * _SCALE).astype(np.int64)
        if kind == "line":
            thick = max(int(round(width * f / d)), 1)
            draw = lambda q=q, t=thick: cv2.line(img, tuple(q[0]), tuple(q[1]), grey, t, cv2.LINE_AA, _SHIFT)
        elif kind == "poly":
            draw = lambda q=q: cv2.fillPoly(img, [q.reshape(-1, 1, 2).astype(np.int32)], grey, cv2.LINE_AA, _SHIFT)
        elif kind == "disc":
            rad = int(round(width * f / d * _SCALE))
            draw = lambda q=q, r=rad: cv2.circle(img, tuple(q[0]), r, grey, -1, cv2.LINE_AA, _SHIFT)
        else:  # neck: head to the middle of the shoulders
            mid = np.round((uv[ids[1]] + uv[ids[2]]) * 0.5 * _SCALE).astype(np.int64)
            thick = max(int(round(width * f / d)), 1)
            draw = lambda a=q[0], b=mid, t=thick: cv2.line(img, tuple(a), tuple(b), grey, t, cv2.LINE_AA, _SHIFT)
        items.append((d, draw))
        for p in pnames:
            if p in EFFECTORS:
                part_depth[p] = min(part_depth.get(p, np.inf), d)
    for i, name in enumerate(EFFECTORS):
        j = len(names) + i
        if not np.all(np.isfinite(uv[j])) or z[j] <= 0.05:
            continue
        # A marker sits on the surface of its own body part: never behind that part, but hidden
        # by anything nearer the camera.
        d = min(float(z[j]) - marker_radius_m, part_depth.get(name, np.inf) - 1e-6)
        rad = max(int(round(marker_radius_m * f / z[j] * _SCALE)), _SCALE // 2)
        q = np.round(uv[j] * _SCALE).astype(np.int64)
        colour = marker_bgr(EFFECTOR_HUES[i])
        items.append((d, lambda q=q, r=rad, c=colour: cv2.circle(img, tuple(q), r, c, -1, cv2.LINE_AA, _SHIFT)))
    for _, draw in sorted(items, key=lambda it: -it[0]):   # painter's order: far to near
        draw()


def render_stereo_pair(rig: StereoRig, body_points_world: Mapping[str, np.ndarray] | None,
                       marker_positions: np.ndarray, marker_radius_m: float = 0.05,
                       noise_sigma: float = 0.0, rng: np.random.Generator | None = None,
                       occluders: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """One frame seen by both cameras of `rig` -> (left, right) uint8 BGR images.

    body_points_world: one frame of motion.body.model.skeleton_points (name -> (3,)), or None to draw
    the body from the effectors and the character's limb bases. marker_positions (5, 3) in
    EFFECTORS order; a NaN row draws no marker. Markers are discs of the conventions' colours,
    radius marker_radius_m·f/depth, drawn in painter's order with the grey body (a marker is
    never hidden by the part it is attached to, but is by anything in front of it). noise_sigma
    adds Gaussian image noise (grey levels); occluders adds that many random dark rectangles per
    image. rng drives both (default: a fresh generator seeded 0).
    """
    markers = np.asarray(marker_positions, float).reshape(-1, 3)
    if markers.shape[0] != 5:
        raise ValueError(f"render_stereo_pair: marker_positions must be (5, 3), got {np.shape(marker_positions)}")
    if rng is None:
        rng = np.random.default_rng(0)
    points = dict(body_points_world) if body_points_world is not None else body_from_effectors(markers, rig.character)
    points = {k: np.asarray(v, float).reshape(3) for k, v in points.items()}
    w, h = rig.image_size
    out = []
    for view in (0, 1):
        img = np.full((h, w, 3), rig.background_grey, np.uint8)
        _draw_scene(img, view, rig, points, markers, marker_radius_m)
        for _ in range(int(occluders)):
            ow, oh = rng.integers(20, 90, 2)
            x0, y0 = rng.integers(0, w - ow), rng.integers(0, h - oh)
            g = int(rng.integers(20, 70))
            cv2.rectangle(img, (int(x0), int(y0)), (int(x0 + ow), int(y0 + oh)), (g, g, g), -1)
        if noise_sigma > 0:
            noise = rng.standard_normal((h, w, 3), dtype=np.float32) * np.float32(noise_sigma)
            img = np.clip(img.astype(np.float32) + noise, 0, 255).astype(np.uint8)
        out.append(img)
    return out[0], out[1]


@dataclass
class SyntheticTake:
    """A motion in front of a rig, drawn pair by pair: what the stereo_capture node's synthetic source
    publishes (the node decodes its parameters, writes the calibration and publishes; this draws).

    stamps (N,), truth effectors (N, 5, 3), body points {name: (N, 3)} and true joints (N, 15) or None
    are what walk_motion or clip_on_walkway return. `pair(i)` is frame i seen by both cameras
    (render_stereo_pair) with the take's marker radius, image noise and occluders. One generator,
    seeded `seed`, drives the noise and occluders of every pair: pairs drawn in order 0..N-1 are the
    same on every run (drawn out of order, each is still a valid pair, with other noise)."""
    rig: StereoRig
    stamps: np.ndarray
    truth: np.ndarray
    bodies: Mapping[str, np.ndarray]
    truth_joints: np.ndarray | None = None
    marker_radius_m: float = 0.04
    noise_sigma: float = 0.0
    occluders: int = 0
    seed: int = 0
    rng: np.random.Generator = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self.rng = np.random.default_rng(self.seed)

    def __len__(self) -> int:
        return len(self.stamps)

    def body(self, i: int) -> dict[str, np.ndarray]:
        """Frame i's body points {name: (3,)}, as render_stereo_pair takes them."""
        return {k: v[i] for k, v in self.bodies.items()}

    def pair(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """Frame i as the (left, right) BGR images of the rig's two cameras."""
        return render_stereo_pair(self.rig, self.body(i), self.truth[i], self.marker_radius_m,
                                  self.noise_sigma, self.rng, self.occluders)


# ---- planar targets (calibration boards) -------------------------------------------------------

def chessboard_texture(cols: int, rows: int, square_px: int = 40, margin_px: int = 40) -> tuple[np.ndarray, float]:
    """A chessboard of cols × rows inner corners as a grey image, and the offset (in squares) of
    its top-left pixel corner from the first inner corner (board coordinates of ChessboardTarget)."""
    nx, ny = cols + 1, rows + 1
    img = np.full((ny * square_px + 2 * margin_px, nx * square_px + 2 * margin_px), 255, np.uint8)
    for j in range(ny):
        for i in range(nx):
            if (i + j) % 2 == 0:
                y0, x0 = margin_px + j * square_px, margin_px + i * square_px
                img[y0:y0 + square_px, x0:x0 + square_px] = 0
    return img, -(1.0 + margin_px / square_px)


_RAY_CACHE: dict[bytes, np.ndarray] = {}


def _pixel_rays(K: np.ndarray, D: np.ndarray, w: int, h: int, s: int) -> np.ndarray:
    """Camera-frame rays (x, y, 1) through every (sub)pixel centre, undistorted; cached per camera."""
    key = np.concatenate([K.ravel(), D.ravel(), [w, h, s]]).tobytes()
    rays = _RAY_CACHE.get(key)
    if rays is None:
        u, v = np.meshgrid((np.arange(w * s) + 0.5) / s - 0.5, (np.arange(h * s) + 0.5) / s - 0.5)
        pix = np.stack([u.ravel(), v.ravel()], axis=1)
        if np.any(D != 0):
            n = cv2.undistortPoints(pix.reshape(-1, 1, 2), K, D).reshape(-1, 2)
        else:
            n = (pix - K[:2, 2]) / np.array([K[0, 0], K[1, 1]])
        rays = np.column_stack([n, np.ones(len(n))])
        if len(_RAY_CACHE) > 8:
            _RAY_CACHE.clear()
        _RAY_CACHE[key] = rays
    return rays


def render_planar_target(rig: StereoRig, texture: np.ndarray, metres_per_pixel: float,
                         board_rotation: np.ndarray, board_translation: np.ndarray,
                         texture_origin_m: tuple[float, float] = (0.0, 0.0), supersample: int = 2,
                         noise_sigma: float = 0.0, rng: np.random.Generator | None = None
                         ) -> tuple[np.ndarray, np.ndarray]:
    """A flat textured board seen by both cameras -> (left, right) uint8 BGR images.

    Board coordinates (x, y, 0) map to the world by board_rotation·p + board_translation; the
    texture's top-left pixel corner is at board (x, y) = texture_origin_m and its pixels are
    metres_per_pixel wide (x along columns, y along rows). Each image pixel's ray (through the
    lens distortion) is intersected with the plane, sampled bilinearly, supersampled.
    """
    tex = texture if texture.ndim == 2 else cv2.cvtColor(texture, cv2.COLOR_BGR2GRAY)
    Rb = np.asarray(board_rotation, float).reshape(3, 3)
    tb = np.asarray(board_translation, float).reshape(3)
    w, h = rig.image_size
    s = int(supersample)
    out = []
    for camera in rig.calibration.cameras:
        rays = _pixel_rays(camera.K, camera.D, w, h, s)
        o_w = camera.centre()
        d_w = rays @ camera.R                                 # R^T · ray, row-wise: camera -> world
        o_b = Rb.T @ (o_w - tb)
        d_b = d_w @ Rb
        with np.errstate(divide="ignore", invalid="ignore"):
            t = -o_b[2] / d_b[:, 2]
        bx = o_b[0] + t * d_b[:, 0]
        by = o_b[1] + t * d_b[:, 1]
        mx = ((bx - texture_origin_m[0]) / metres_per_pixel - 0.5).astype(np.float32)
        my = ((by - texture_origin_m[1]) / metres_per_pixel - 0.5).astype(np.float32)
        bad = ~(t > 0)
        mx[bad] = -1e6
        my[bad] = -1e6
        big = cv2.remap(tex, mx.reshape(h * s, w * s), my.reshape(h * s, w * s), cv2.INTER_LINEAR,
                        borderMode=cv2.BORDER_CONSTANT, borderValue=rig.background_grey)
        img = cv2.resize(big, (w, h), interpolation=cv2.INTER_AREA) if s > 1 else big
        if noise_sigma > 0:
            rng = rng if rng is not None else np.random.default_rng(0)
            img = np.clip(img + rng.standard_normal(img.shape, dtype=np.float32) * noise_sigma, 0, 255).astype(np.uint8)
        out.append(cv2.cvtColor(img, cv2.COLOR_GRAY2BGR))
    return out[0], out[1]


def body_keypoints(joints: np.ndarray, character: Character | None = None) -> np.ndarray:
    """(N, K, 3) world positions of motion.capture.pose.KEYPOINT_NAMES for joints (N, 15) of `character`:
    what a body-keypoint detector would find on the synthetic walker. The wrists, ankles, shoulders,
    elbows, hips and knees are the skeleton's (motion.body.model.skeleton_points); the ears are
    EAR_HALF_WIDTH_M either side of the head along the shoulder line, the nose NOSE_FORWARD_M in
    front of the head (the facing: the shoulder line turned about +Y), the heels and toes
    HEEL_BELOW_ANKLE_M below the ankles, 0.05 m behind and 0.15 m ahead."""
    from motion.body.model import skeleton_points
    from motion.capture.pose import KEYPOINT_NAMES

    pts = skeleton_points(joints, character or Character())
    left = pts["LeftShoulder"] - pts["RightShoulder"]
    left = left / np.linalg.norm(left, axis=-1, keepdims=True)
    forward = np.cross(left, [0.0, 1.0, 0.0])
    forward = forward / np.linalg.norm(forward, axis=-1, keepdims=True)
    head = pts["Head"]
    named = {"nose": head + NOSE_FORWARD_M * forward, "left_ear": head + EAR_HALF_WIDTH_M * left,
             "right_ear": head - EAR_HALF_WIDTH_M * left}
    for side, s in (("left", "Left"), ("right", "Right")):
        named.update({f"{side}_shoulder": pts[f"{s}Shoulder"], f"{side}_elbow": pts[f"{s}Elbow"],
                      f"{side}_wrist": pts[f"{s}Hand"], f"{side}_hip": pts[f"{s}Hip"],
                      f"{side}_knee": pts[f"{s}Knee"], f"{side}_ankle": pts[f"{s}Foot"],
                      f"{side}_heel": pts[f"{s}Foot"] - [0.0, HEEL_BELOW_ANKLE_M, 0.0] - 0.05 * forward,
                      f"{side}_foot_index": pts[f"{s}Foot"] - [0.0, HEEL_BELOW_ANKLE_M, 0.0] + 0.15 * forward})
    return np.stack([named[n] for n in KEYPOINT_NAMES], axis=-2)


EAR_HALF_WIDTH_M, NOSE_FORWARD_M = 0.075, 0.10
HEEL_BELOW_ANKLE_M = 0.06      # the heel and toe points below the ankle (the toe 0.15 m ahead, the heel 0.05 m behind)
