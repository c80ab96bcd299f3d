"""The character drawn as a 3D skeleton, the detected markers on camera images, and the MP4.

Frames are drawn with cv2 (fast enough for every frame of a clip): a pinhole camera looks at the
character from the front, the side or three-quarters, a floor grid at Y = 0 (world-fixed, so it
slides by as the camera follows the walk), the limbs' shadows on the floor, the limbs coloured per
side and the end-effectors in their marker colours (``CONVENTIONS.md``). The video puts the
skeleton beside the two camera views when they are given.

MP4 encoding: cv2.VideoWriter with fourcc ``mp4v`` (MPEG-4 Part 2: the one MP4 encoder this
opencv-contrib-python-headless build opens; its H.264 goes through a v4l2 device that does not
exist). Players and OpenCV read it; browsers do not. ``codec="h264"`` writes H.264 (yuv420p,
browser-playable) through the ffmpeg binary of imageio-ffmpeg; it is also the fallback when cv2
cannot open its writer.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Iterable

import cv2
import numpy as np

from motion.body.model import EFFECTORS, JOINT_COLUMNS, LIMB_BASES, LIMB_MIDDLES, Character, skeleton_points

VIEWS = ("front", "side", "three_quarter")
# Direction from the look-at point to the camera per view. Front: in front of the character (+Z),
# its left on the image's right. Side: on the character's right (-X), so walking forward (+Z) runs
# to the image's right. Three-quarter: front-right, from above.
VIEW_DIRECTIONS = {
    "front": np.array([0.0, 0.12, 1.0]),
    "side": np.array([-1.0, 0.12, 0.0]),
    "three_quarter": np.array([-0.75, 0.45, 0.95]),
}
# Marker colours of CONVENTIONS.md (OpenCV hues 0, 60, 120, 30, 150 at full saturation) in BGR.
EFFECTOR_COLOURS = {
    name: tuple(int(c) for c in cv2.cvtColor(np.uint8([[[hue, 255, 255]]]), cv2.COLOR_HSV2BGR)[0, 0])
    for name, hue in zip(EFFECTORS, (0, 60, 120, 30, 150))
}
EFFECTOR_LABELS = {"Head": "H", "LeftHand": "LH", "RightHand": "RH", "LeftFoot": "LF", "RightFoot": "RF"}
SIDE_COLOURS = {"left": (40, 160, 255), "right": (255, 170, 60), "centre": (225, 225, 225)}  # BGR
BACKGROUND = (32, 30, 28)
GRID_COLOUR = (78, 76, 72)
GRID_MAJOR_COLOUR = (110, 108, 104)
SHADOW_COLOUR = (52, 50, 48)
HEAD_RADIUS_M = 0.10
GRID_STEP_M = 0.5
GRID_HALF_EXTENT_M = 4.0
NEAR_M = 0.05
FOCAL_OF_HEIGHT = 1.2          # focal length in units of the image height (vertical FOV ≈ 45°)
FRAMING_MARGIN = 1.45          # the character's height times this fills the image height

# Drawn segments: (from, to, side). Neck and pelvis are the centres of the shoulders and hips.
SEGMENTS = (
    ("Head", "Neck", "centre"), ("Neck", "Pelvis", "centre"),
    ("Neck", "LeftShoulder", "left"), ("Neck", "RightShoulder", "right"),
    ("Pelvis", "LeftHip", "left"), ("Pelvis", "RightHip", "right"),
) + tuple(
    seg for base, mid, end, side in zip(LIMB_BASES, LIMB_MIDDLES, EFFECTORS[1:], ("left", "right", "left", "right"))
    for seg in ((base, mid, side), (mid, end, side))
)


class VideoInputError(ValueError):
    """Input the renderer cannot draw (names the argument and frame)."""


@dataclass(frozen=True)
class Camera:
    """A pinhole camera in the world frame; ``rotation`` rows are the image's right, down, forward."""

    position: np.ndarray
    rotation: np.ndarray
    focal: float
    centre: tuple[float, float]

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World points (..., 3) -> pixels (..., 2) and depth (..., ) along the optical axis."""
        cam = (np.asarray(points, dtype=np.float64) - self.position) @ self.rotation.T
        depth = cam[..., 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            px = self.focal * cam[..., :2] / depth[..., None] + np.asarray(self.centre)
        return px, depth


def camera_for_view(view: str, target, size: tuple[int, int], height_m: float) -> Camera:
    """A camera looking at ``target`` from ``view``, far enough to show ``height_m`` metres of height."""
    if view not in VIEWS:
        raise VideoInputError(f"view must be one of {VIEWS}, got {view!r}")
    width, height = size
    focal = FOCAL_OF_HEIGHT * height
    distance = FOCAL_OF_HEIGHT * FRAMING_MARGIN * height_m
    direction = VIEW_DIRECTIONS[view] / np.linalg.norm(VIEW_DIRECTIONS[view])
    position = np.asarray(target, dtype=np.float64) + distance * direction
    forward = -direction
    right = np.cross(forward, [0.0, 1.0, 0.0])
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    return Camera(position, np.stack([right, down, forward]), focal, (width / 2.0, height / 2.0))


def _points(joints_row: np.ndarray, character: Character) -> dict[str, np.ndarray]:
    pts = skeleton_points(joints_row, character)
    pts["Neck"] = 0.5 * (pts["LeftShoulder"] + pts["RightShoulder"])
    pts["Pelvis"] = 0.5 * (pts["LeftHip"] + pts["RightHip"])
    return pts


def _clip_segments(cam: Camera, a: np.ndarray, b: np.ndarray):
    """Cut world segments (M, 3) at the near plane: pixel end points of the visible ones, and which."""
    da = (a - cam.position) @ cam.rotation[2]
    db = (b - cam.position) @ cam.rotation[2]
    keep = (da > NEAR_M) | (db > NEAR_M)
    a, b, da, db = a[keep], b[keep], da[keep], db[keep]
    with np.errstate(divide="ignore", invalid="ignore"):
        # An end behind the near plane moves along the segment onto it (the other end is in front).
        ta = ((NEAR_M - da) / (db - da))[:, None]
        tb = ((NEAR_M - db) / (da - db))[:, None]
        a2 = np.where((da < NEAR_M)[:, None], a + ta * (b - a), a)
        b2 = np.where((db < NEAR_M)[:, None], b + tb * (a - b), b)
    return cam.project(a2)[0], cam.project(b2)[0], keep


def _pt(p) -> tuple[int, int]:
    return int(round(float(p[0]) * 16)), int(round(float(p[1]) * 16))   # 4 fractional bits (shift=4)


def _draw_floor(img: np.ndarray, cam: Camera, centre_xz) -> None:
    step = GRID_STEP_M
    cx, cz = (np.round(np.asarray(centre_xz) / step) * step)
    ticks = np.arange(-GRID_HALF_EXTENT_M, GRID_HALF_EXTENT_M + 1e-9, step)
    lo, hi = -GRID_HALF_EXTENT_M, GRID_HALF_EXTENT_M
    a = np.concatenate([np.column_stack([cx + ticks, np.zeros_like(ticks), np.full_like(ticks, cz + lo)]),
                        np.column_stack([np.full_like(ticks, cx + lo), np.zeros_like(ticks), cz + ticks])])
    b = np.concatenate([np.column_stack([cx + ticks, np.zeros_like(ticks), np.full_like(ticks, cz + hi)]),
                        np.column_stack([np.full_like(ticks, cx + hi), np.zeros_like(ticks), cz + ticks])])
    # Whole metres are drawn brighter: the world-fixed grid shows how far the character travels.
    major = np.concatenate([np.isclose((cx + ticks) % 1.0, 0) | np.isclose((cx + ticks) % 1.0, 1),
                            np.isclose((cz + ticks) % 1.0, 0) | np.isclose((cz + ticks) % 1.0, 1)])
    pa, pb, visible = _clip_segments(cam, a, b)
    for p, q, m in zip(pa, pb, major[visible]):
        if np.all(np.isfinite(p)) and np.all(np.isfinite(q)):
            cv2.line(img, _pt(p), _pt(q), GRID_MAJOR_COLOUR if m else GRID_COLOUR, 1, cv2.LINE_AA, shift=4)


def render_skeleton_frame(joints_row, character: Character, view: str = "front", size=(480, 480),
                          camera: Camera | None = None, time: float | None = None,
                          title: str | None = None) -> np.ndarray:
    """One BGR image (H, W, 3) of the character at ``joints_row`` (15,) seen from ``view``.

    ``camera`` overrides the default view camera (which looks at the head's floor position).
    Limbs with a non-finite angle are left out; a non-finite root draws the floor and "no pose".
    """
    row = np.asarray(joints_row, dtype=np.float64)
    if row.shape != (len(JOINT_COLUMNS),):
        raise VideoInputError(f"joints_row must have shape ({len(JOINT_COLUMNS)},), got {row.shape}")
    width, height = int(size[0]), int(size[1])
    if width < 16 or height < 16:
        raise VideoInputError(f"size must be at least 16x16 pixels, got {size}")
    root_ok = bool(np.all(np.isfinite(row[:3])))
    if camera is None:
        head_xz = row[[0, 2]] if root_ok else np.zeros(2)
        camera = camera_for_view(view, [head_xz[0], 0.5 * _figure_height(character), head_xz[1]],
                                 (width, height), _figure_height(character))
    pts = _points(row, character) if root_ok else None
    return _render_figure(pts, SEGMENTS, ("Neck", "Pelvis") + LIMB_BASES + LIMB_MIDDLES, (width, height), camera,
                          row[[0, 2]] if root_ok else None, view, time, title)


def _render_figure(pts, segments, joints, size, camera, floor_xz, view, time, title) -> np.ndarray:
    """The frame around a figure: background, floor (centred at `floor_xz`, else ahead of the
    camera), the figure (`pts` None: "no pose"), the view and time captions and the side legend."""
    width, height = size
    img = np.empty((height, width, 3), np.uint8)
    img[:] = BACKGROUND
    centre = camera.position + camera.rotation[2] * 3.0
    _draw_floor(img, camera, floor_xz if floor_xz is not None else centre[[0, 2]])
    scale = height / 480.0
    thick = max(2, int(round(4 * scale)))
    if pts is not None:
        _draw_figure(img, camera, pts, segments, joints, thick)
    else:
        _text(img, "no pose", (width // 2 - int(45 * scale), height // 2), 0.8 * scale, (120, 120, 255))
    _text(img, title if title is not None else view.replace("_", "-") + " view", (10, int(24 * scale)), 0.6 * scale)
    if time is not None and np.isfinite(time):
        _text(img, f"t = {time:7.3f} s", (10, int(48 * scale)), 0.6 * scale)
    y = height - int(12 * scale)
    _text(img, "left", (10, y), 0.55 * scale, SIDE_COLOURS["left"])
    _text(img, "right", (10 + int(52 * scale), y), 0.55 * scale, SIDE_COLOURS["right"])
    return img


def _draw_figure(img, camera: "Camera", pts: dict, segments, joints, thick: int) -> None:
    """The figure's segments (from, to, side) over `pts` {name: (3,)} with shadows, far to near, its
    `joints` as dots and the end-effectors (EFFECTORS among pts) in their marker colours."""
    segs = [(a, b, s) for a, b, s in segments if np.all(np.isfinite(pts[a])) and np.all(np.isfinite(pts[b]))]
    if segs:
        A = np.array([pts[a] for a, _, _ in segs])
        B = np.array([pts[b] for _, b, _ in segs])
        # Shadows first (straight down onto the floor), then limbs far to near.
        floor = np.array([1.0, 0.0, 1.0])
        sa, sb, _ = _clip_segments(camera, A * floor, B * floor)
        for p, q in zip(sa, sb):
            cv2.line(img, _pt(p), _pt(q), SHADOW_COLOUR, thick + 2, cv2.LINE_AA, shift=4)
        pa, da = camera.project(A)
        pb, db = camera.project(B)
        for k in np.argsort(-(da + db)):
            if da[k] > NEAR_M and db[k] > NEAR_M:
                cv2.line(img, _pt(pa[k]), _pt(pb[k]), SIDE_COLOURS[segs[k][2]], thick, cv2.LINE_AA, shift=4)
    for name in joints:
        p, d = camera.project(pts[name])
        if d > NEAR_M and np.all(np.isfinite(p)):
            cv2.circle(img, _pt(p), int(round(thick * 0.9 * 16)), (240, 240, 240), -1, cv2.LINE_AA, shift=4)
    for name in EFFECTORS:
        if name not in pts:
            continue
        p, d = camera.project(pts[name])
        if not (d > NEAR_M and np.all(np.isfinite(p))):
            continue
        colour = EFFECTOR_COLOURS[name]
        if name == "Head":
            r = camera.focal * HEAD_RADIUS_M / d
            cv2.circle(img, _pt(p), int(round(r * 16)), colour, thick, cv2.LINE_AA, shift=4)
        else:
            cv2.circle(img, _pt(p), int(round(thick * 1.6 * 16)), colour, -1, cv2.LINE_AA, shift=4)


def _side(name: str) -> str:
    return "left" if name.startswith("Left") else "right" if name.startswith("Right") else "centre"


def body_segments(joint_names, parents) -> tuple:
    """(from, to, side) of a skeleton given by its joint names and parent indices (-1: the root)."""
    return tuple((joint_names[p], j, _side(j)) for j, p in zip(joint_names, parents) if p >= 0)


def render_body_frame(positions, joint_names, parents, view: str = "front", size=(480, 480),
                      camera: "Camera | None" = None, time: float | None = None, figure_height: float = 1.8,
                      title: str | None = None) -> np.ndarray:
    """One BGR image (H, W, 3) of a skeleton of any joints: positions (J, 3) world (NaN: not drawn) of
    `joint_names` with `parents` (e.g. motion.body.full's HUMANOID_JOINTS, HUMANOID_PARENTS)."""
    pos = np.asarray(positions, dtype=np.float64)
    if pos.shape != (len(joint_names), 3) or len(parents) != len(joint_names):
        raise VideoInputError(f"positions must have shape ({len(joint_names)}, 3) with a parent per joint, got "
                              f"{pos.shape} and {len(parents)} parents")
    width, height = int(size[0]), int(size[1])
    if width < 16 or height < 16:
        raise VideoInputError(f"size must be at least 16x16 pixels, got {size}")
    root_ok = bool(np.all(np.isfinite(pos[0])))
    if camera is None:
        xz = pos[0, [0, 2]] if root_ok else np.zeros(2)
        camera = camera_for_view(view, [xz[0], 0.5 * figure_height, xz[1]], (width, height), figure_height)
    pts = dict(zip(joint_names, pos)) if root_ok else None
    return _render_figure(pts, body_segments(joint_names, parents), [j for j in joint_names if j not in EFFECTORS],
                          (width, height), camera, pos[0, [0, 2]] if root_ok else None, view, time, title)


def _figure_height(character: Character) -> float:
    return character.head_height + HEAD_RADIUS_M


def _text(img, text, org, scale, colour=(235, 235, 235), outline: bool = False) -> None:
    scale = max(scale, 0.35)
    thickness = max(1, int(round(scale * 1.6)))
    if outline:   # readable on a busy camera image: the same glyphs shifted by a pixel, in black
        for dx, dy in ((-1, -1), (-1, 1), (1, -1), (1, 1), (0, 2), (2, 0), (0, -2), (-2, 0)):
            cv2.putText(img, text, (org[0] + dx, org[1] + dy), cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 0, 0),
                        thickness, cv2.LINE_AA)
    cv2.putText(img, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, colour, thickness, cv2.LINE_AA)


def _as_bgr(image, what: str) -> np.ndarray:
    img = np.asarray(image)
    if img.dtype != np.uint8:
        raise VideoInputError(f"{what} must be a uint8 image, got dtype {img.dtype}")
    if img.ndim == 2:
        return cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    if img.ndim == 3 and img.shape[2] == 3:
        return img.copy()
    if img.ndim == 3 and img.shape[2] == 1:
        return cv2.cvtColor(img[:, :, 0], cv2.COLOR_GRAY2BGR)
    raise VideoInputError(f"{what} must be (H, W) or (H, W, 3), got shape {img.shape}")


def draw_detections(image, centres, found, why=None) -> np.ndarray:
    """A BGR copy of ``image`` with the five detected markers drawn (EFFECTORS order).

    centres (5, 2) pixels (x, y); found (5,) bool. A found marker gets a ring and a cross in its
    marker colour and its label; markers not found are listed in the image's bottom-left corner,
    each with its reason from `why` (5 short strings, optional: "low conf", "no person", ...).
    """
    img = _as_bgr(image, "image")
    c = np.asarray(centres, dtype=np.float64)
    f = np.asarray(found).astype(bool)
    if c.shape != (len(EFFECTORS), 2):
        raise VideoInputError(f"centres must have shape ({len(EFFECTORS)}, 2), got {c.shape}")
    if f.shape != (len(EFFECTORS),):
        raise VideoInputError(f"found must have shape ({len(EFFECTORS)},), got {f.shape}")
    h = img.shape[0]
    scale = max(h / 480.0, 0.5)
    r = max(6, int(round(10 * scale)))
    missing = []
    for k, name in enumerate(EFFECTORS):
        if not f[k] or not np.all(np.isfinite(c[k])):
            if f[k]:
                missing.append(f"{EFFECTOR_LABELS[name]} (no centre)")
            elif why is not None and why[k]:
                missing.append(f"{EFFECTOR_LABELS[name]} ({why[k]})")
            else:
                missing.append(EFFECTOR_LABELS[name])
            continue
        p = _pt(c[k])
        colour = EFFECTOR_COLOURS[name]
        cv2.circle(img, p, (r + 2) * 16, (0, 0, 0), 4, cv2.LINE_AA, shift=4)
        cv2.circle(img, p, r * 16, colour, 2, cv2.LINE_AA, shift=4)
        x, y = int(round(c[k, 0])), int(round(c[k, 1]))
        cv2.line(img, (x - r // 2, y), (x + r // 2, y), colour, 1, cv2.LINE_AA)
        cv2.line(img, (x, y - r // 2), (x, y + r // 2), colour, 1, cv2.LINE_AA)
        _text(img, EFFECTOR_LABELS[name], (x + r + 3, y - r), 0.5 * scale, colour, outline=True)
    if missing:
        _text(img, "not found: " + " ".join(missing), (8, h - 10), 0.5 * scale, (90, 90, 255), outline=True)
    return img


# Body-keypoint bones drawn under the effectors (names of motion.capture.pose.KEYPOINT_NAMES), per side.
KEYPOINT_BONES = (
    ("left_ear", "right_ear", "centre"), ("left_shoulder", "right_shoulder", "centre"),
    ("left_hip", "right_hip", "centre"), ("left_shoulder", "left_hip", "left"), ("right_shoulder", "right_hip", "right"),
    ("left_shoulder", "left_elbow", "left"), ("left_elbow", "left_wrist", "left"),
    ("right_shoulder", "right_elbow", "right"), ("right_elbow", "right_wrist", "right"),
    ("left_hip", "left_knee", "left"), ("left_knee", "left_ankle", "left"),
    ("right_hip", "right_knee", "right"), ("right_knee", "right_ankle", "right"),
)


def draw_keypoints(image, keypoints_px, keypoint_names, centres, found, why=None) -> np.ndarray:
    """A BGR copy of ``image`` with a person's body keypoints (bones coloured per side, the person's
    own left in SIDE_COLOURS["left"]) and the five effectors over them (`draw_detections`).

    keypoints_px (K, 2) pixels, NaN where missing; keypoint_names (K,) names as motion.capture.pose's.
    """
    img = _as_bgr(image, "image")
    kp = np.asarray(keypoints_px, dtype=np.float64)
    names = list(keypoint_names)
    if kp.shape != (len(names), 2):
        raise VideoInputError(f"keypoints_px must have shape ({len(names)}, 2) like keypoint_names, got {kp.shape}")
    at = {n: kp[i] for i, n in enumerate(names)}
    width = max(1, int(round(img.shape[0] / 320)))
    for a, b, side in KEYPOINT_BONES:
        pa, pb = at.get(a), at.get(b)
        if pa is None or pb is None or not (np.isfinite(pa).all() and np.isfinite(pb).all()):
            continue
        cv2.line(img, _pt(pa), _pt(pb), (0, 0, 0), width + 2, cv2.LINE_AA, shift=4)
        cv2.line(img, _pt(pa), _pt(pb), SIDE_COLOURS[side], width, cv2.LINE_AA, shift=4)
    for p in kp:
        if np.isfinite(p).all():
            cv2.circle(img, _pt(p), (width + 1) * 16, (235, 235, 235), -1, cv2.LINE_AA, shift=4)
    return draw_detections(img, centres, found, why)


def _fit_height(img: np.ndarray, height: int, width: int | None = None) -> np.ndarray:
    if width is None:
        width = max(2, int(round(img.shape[1] * height / img.shape[0])))
    if img.shape[:2] == (height, width):
        return img
    return cv2.resize(img, (width, height), interpolation=cv2.INTER_AREA)


def _blank(height: int, width: int, text: str) -> np.ndarray:
    img = np.zeros((height, width, 3), np.uint8)
    _text(img, text, (10, height // 2), 0.6 * height / 480.0, (150, 150, 150))
    return img


class _Ffmpeg:
    """H.264 MP4 through imageio-ffmpeg's ffmpeg binary."""

    def __init__(self, path: Path, fps: float, size: tuple[int, int]):
        import imageio_ffmpeg

        self._gen = imageio_ffmpeg.write_frames(str(path), size, fps=fps, codec="libx264",
                                                pix_fmt_in="bgr24", pix_fmt_out="yuv420p",
                                                macro_block_size=2, quality=7)
        self._gen.send(None)

    def write(self, frame: np.ndarray) -> None:
        self._gen.send(np.ascontiguousarray(frame))

    def release(self) -> None:
        self._gen.close()


def _open_writer(path: Path, fps: float, size: tuple[int, int], codec: str):
    if codec == "mp4v":
        writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, size)
        if writer.isOpened():
            return writer, "mp4v"
        writer.release()
    return _Ffmpeg(path, fps, size), "h264"


@dataclass(frozen=True)
class VideoInfo:
    path: Path
    frames: int
    width: int
    height: int
    fps: float
    codec: str


def _smooth_follow(xz: np.ndarray, window: int) -> np.ndarray:
    """A moving average of the head's floor position (NaN frames filled from their neighbours)."""
    n = len(xz)
    out = xz.copy()
    ok = np.all(np.isfinite(xz), axis=1)
    if not ok.any():
        return np.zeros_like(xz)
    idx = np.arange(n)
    for k in range(2):
        out[:, k] = np.interp(idx, idx[ok], xz[ok, k])
    if window > 1:
        pad = window // 2
        padded = np.pad(out, ((pad, pad), (0, 0)), mode="edge")
        kernel = np.ones(window) / window
        out = np.column_stack([np.convolve(padded[:, k], kernel, mode="valid")[:n] for k in range(2)])
    return out


def _camera_panel(im, name: str, height: int, width: int, where: str) -> np.ndarray:
    """One camera's panel: its image fitted to height x width (a placeholder when None), a seam at
    its left edge and its name."""
    panel = _blank(height, width, f"no {name} image") if im is None else _fit_height(_as_bgr(im, where), height, width)
    panel[:, :2] = BACKGROUND   # a seam between panels
    _text(panel, f"{name} camera", (10, int(24 * height / 480)), 0.6 * height / 480, outline=True)
    return panel


def _tiled(panels: list, rows: int) -> np.ndarray:
    """Equal panels in `rows` rows, filled row by row (a blank panel completes the last)."""
    cols = -(-len(panels) // rows)
    blank = np.full_like(panels[0], BACKGROUND)
    grid = panels + [blank] * (rows * cols - len(panels))
    return np.vstack([np.hstack(grid[r * cols:(r + 1) * cols]) for r in range(rows)])


def _write_frames(path: Path, n: int, render, camera_frames, fps: float, height: int, codec: str) -> VideoInfo:
    """Write n frames: `render(i)` (the figure's panel) beside the camera views of `camera_frames`:
    each a (left, right) pair, or {camera: image} of any number of cameras (two side by side as a
    pair, three or more tiled in two rows of half the height), None for a missing image."""
    frames_iter = iter(camera_frames) if camera_frames is not None else None
    path.parent.mkdir(parents=True, exist_ok=True)
    writer = None
    panel_size: tuple[int, int] | None = None      # (height, width) of a camera's panel
    names: list | None = None
    used = "none"
    try:
        for i in range(n):
            panels = [render(i)]
            if frames_iter is not None:
                try:
                    views = next(frames_iter)
                except StopIteration:
                    raise VideoInputError(f"camera_frames ended after {i} pairs; joints has {n} frames") from None
                if not isinstance(views, dict):
                    left, right = (None, None) if views is None else views
                    views = {"left": left, "right": right}
                if names is None:
                    names = list(views)
                    tile_h = height if len(names) <= 2 else (height // 2) - (height // 2) % 2
                    ref = next((im for im in views.values() if im is not None), None)
                    w = (int(round(np.asarray(ref).shape[1] * tile_h / np.asarray(ref).shape[0]))
                         if ref is not None else tile_h * 4 // 3)
                    panel_size = (tile_h, w + w % 2)
                cams = [_camera_panel(views.get(c), c, *panel_size, f"camera_frames[{i}] {c}") for c in names]
                if len(cams) <= 2:
                    panels += cams
                else:
                    grid = _tiled(cams, 2)
                    pad = height - grid.shape[0]          # an odd half height: the grid a row short
                    panels.append(np.vstack([grid, np.full((pad, grid.shape[1], 3), BACKGROUND, np.uint8)]) if pad else grid)
            frame = np.hstack(panels)
            if writer is None:
                writer, used = _open_writer(path, float(fps), (frame.shape[1], frame.shape[0]), codec)
                frame_size = frame.shape
            writer.write(frame)
        if frames_iter is not None and next(frames_iter, None) is not None:
            raise VideoInputError(f"camera_frames has more than {n} pairs; joints has {n} frames")
    finally:
        if writer is not None:
            writer.release()
    return VideoInfo(path, n, frame_size[1], frame_size[0], float(fps), used)


def _video_settings(path, times, n: int, view: str, fps, height: int, codec: str) -> tuple:
    """(path, times, fps, height) checked: an .mp4 path, a known codec and view, n times, fps
    (default 1 / the median time step) > 0, an even height of at least 32 px."""
    path = Path(path)
    if path.suffix.lower() != ".mp4":
        raise VideoInputError(f"{path}: the skeleton video must be an .mp4 file")
    if codec not in ("mp4v", "h264"):
        raise VideoInputError(f"codec must be 'mp4v' or 'h264', got {codec!r}")
    if view not in VIEWS:
        raise VideoInputError(f"view must be one of {VIEWS}, got {view!r}")
    t = np.asarray(times, dtype=np.float64)
    if t.shape != (n,):
        raise VideoInputError(f"times must have shape ({n},) like the poses, got {t.shape}")
    if fps is None:
        steps = np.diff(t)
        steps = steps[np.isfinite(steps) & (steps > 0)]
        fps = 1.0 / float(np.median(steps)) if steps.size else 30.0
    if not np.isfinite(fps) or fps <= 0:
        raise VideoInputError(f"fps must be a positive number, got {fps!r}")
    height = int(height) + int(height) % 2
    if height < 32:
        raise VideoInputError(f"height must be at least 32 pixels, got {height}")
    return path, t, float(fps), height


def _view_cameras(root, view: str, size, figure: float, fps: float, follow: bool) -> list:
    """A camera per frame looking at the figure whose root is `root` (N, 3): following its smoothed
    floor position, or framing the whole clip from its centre."""
    n = len(root)
    if follow:
        xz = _smooth_follow(root[:, [0, 2]], max(1, int(round(0.5 * fps)) | 1))
        return [camera_for_view(view, [x, 0.5 * figure, z], size, figure) for x, z in xz]
    ok = np.all(np.isfinite(root), axis=1)
    lo = np.nanmin(root[ok], axis=0) if ok.any() else np.zeros(3)
    hi = np.nanmax(root[ok], axis=0) if ok.any() else np.zeros(3)
    span = max(figure, float(np.hypot(hi[0] - lo[0], hi[2] - lo[2])) + 0.5)
    target = [0.5 * (lo[0] + hi[0]), 0.5 * figure, 0.5 * (lo[2] + hi[2])]
    return [camera_for_view(view, target, size, span)] * n


def write_skeleton_video(path, times, joints, character: Character,
                         camera_frames: Iterable | None = None, view: str = "front",
                         fps: float | None = None, height: int = 480, follow: bool = True,
                         codec: str = "mp4v") -> VideoInfo:
    """Write an MP4 of the skeleton (and the two camera views beside it when given).

    times (N,) s; joints (N, 15) in JOINT_COLUMNS units; camera_frames: None or an iterable of N
    (left, right) images or {camera: image} of any number of cameras (BGR or grey, e.g. from
    ``draw_detections``; None for a missing image; three or more tiled, _write_frames).
    fps: defaults to 1 / median time step. height: pixels of every panel. follow: the camera
    tracks the head's smoothed floor position (else it frames the whole clip from its centre).
    codec: "mp4v" (cv2) or "h264" (imageio-ffmpeg). Returns what was written.
    """
    j = np.asarray(joints, dtype=np.float64)
    if j.ndim != 2 or j.shape[1] != len(JOINT_COLUMNS) or j.shape[0] < 1:
        raise VideoInputError(f"joints must have shape (N >= 1, {len(JOINT_COLUMNS)}), got {j.shape}")
    n = j.shape[0]
    path, t, fps, height = _video_settings(path, times, n, view, fps, height, codec)
    size = (height, height)
    cameras = _view_cameras(j[:, :3], view, size, _figure_height(character), fps, follow)
    return _write_frames(path, n, lambda i: render_skeleton_frame(j[i], character, view, size, cameras[i], time=t[i]),
                         camera_frames, fps, height, codec)


def write_body_video(path, times, positions, joint_names, parents, camera_frames: Iterable | None = None,
                     view: str = "front", fps: float | None = None, height: int = 480, follow: bool = True,
                     codec: str = "mp4v") -> VideoInfo:
    """write_skeleton_video for a skeleton of any joints (the full body): positions (N, J, 3) world
    (NaN: not drawn; the first joint is the root the camera follows) of `joint_names` with `parents`."""
    pos = np.asarray(positions, dtype=np.float64)
    if pos.ndim != 3 or pos.shape[1:] != (len(joint_names), 3) or pos.shape[0] < 1:
        raise VideoInputError(f"positions must have shape (N >= 1, {len(joint_names)}, 3), got {pos.shape}")
    n = pos.shape[0]
    path, t, fps, height = _video_settings(path, times, n, view, fps, height, codec)
    size = (height, height)
    ok = np.isfinite(pos).all(axis=-1)
    figure = float(np.nanmax(pos[..., 1][ok])) + HEAD_RADIUS_M if ok.any() else 1.8
    cameras = _view_cameras(pos[:, 0], view, size, figure, fps, follow)
    return _write_frames(path, n, lambda i: render_body_frame(pos[i], joint_names, parents, view, size, cameras[i],
                                                             t[i], figure), camera_frames, fps, height, codec)


