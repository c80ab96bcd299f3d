"""Calibrations users already have: Qualisys QCA XML and Pose2Sim / Anipose TOML, text in, CameraGroup out.

This module owns the conversion of other tools' camera calibrations into the conventions' world
(+Y up, floor Y = 0, metres; `motion.capture.multiview.CameraGroup`) and back out to Pose2Sim's TOML.
The caller reads and writes the files; errors name the source and the camera and field.

The world: both formats describe a lab frame with +Z up (Qualisys' lab; Pose2Sim's world, the one
its Qualisys converter writes). It becomes ours by LAB_TO_WORLD: world X = lab X, world Y = lab Z
(up), world Z = −lab Y (right-handed); the origin and the floor (lab Z = 0 -> Y = 0) stay. Export
to Pose2Sim applies the inverse, so a round trip is exact.

Qualisys (QTM's .qca.txt XML), per <camera serial=NAME>:
- <intrinsic>: focalLengthU/V, centerPointU/V and the distortion terms are in sensor sub-pixel
  units (1/64 px): divided by 64; the principal point is then shifted by −fov_video left/top
  (the video window of the sensor). Distortion: (k1, k2, p1, p2, k3) = radialDistortion1, 2,
  tangentalDistortion1, 2, radialDistortion3.
- <transform>: the camera's pose in the lab, x, y, z in millimetres, and a rotation whose columns
  (camera axes in the lab) are (r11, r12, r13), (r21, r22, r23), (r31, r32, r33). QTM's camera
  looks along its −Z with +Y up; OpenCV's along +Z with +Y down: a rotation by π about X. So the
  OpenCV lab -> camera rotation is diag(1, −1, −1)·M with M the matrix of rows (r11, r12, r13), ….
  (Pose2Sim's converter: transpose, world -> camera, rotate by π about X — the same matrix.)
- The image size is the fov_video window (right − left + 1, bottom − top + 1). `rms` is 0
  (unknown): QTM's avg-residual is a 3D residual in millimetres, not a pixel RMS.

Pose2Sim / Anipose TOML: one table per camera with name, size [w, h], matrix (3x3), distortions
(k1, k2, p1, p2[, k3]), rotation (Rodrigues vector, world -> camera), translation (metres),
fisheye (false; a fisheye camera is refused), and an optional [metadata] table.
"""
from __future__ import annotations

import math
import tomllib
import xml.etree.ElementTree as ET

import cv2
import numpy as np

from motion.capture.multiview import CalibrationError, Camera, CameraGroup

# Lab (+Z up) -> the conventions' world (+Y up): X stays, Y = lab Z, Z = −lab Y.
LAB_TO_WORLD = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
# QTM camera axes (looking along −Z, +Y up) -> OpenCV camera axes (along +Z, +Y down).
_QTM_TO_OPENCV = np.diag([1.0, -1.0, -1.0])
QCA_SUBPIXEL = 64.0


def _from_lab(name: str, K, D, R_lab, t_lab, width, height, source: str) -> Camera:
    """A camera given world(lab) -> camera in the lab frame, as a camera of the conventions' world."""
    try:
        return Camera(name, K, D, np.asarray(R_lab) @ LAB_TO_WORLD.T, t_lab, width, height)
    except CalibrationError as exc:
        raise CalibrationError(f"{source}: {exc}") from None


def _chosen(found: dict, cameras: list[str] | None, source: str) -> list[str]:
    """The camera names asked for (default: all the file's, in file order); unknown ones are an error."""
    names = list(found) if cameras is None else list(cameras)
    missing = [n for n in names if n not in found]
    if missing:
        raise CalibrationError(f"{source}: no camera {', '.join(map(repr, missing))}; the file has {', '.join(found)}")
    return names


# ---- Qualisys ----------------------------------------------------------------------------------
def parse_qca(text: str, source: str = "QCA", cameras: list[str] | None = None) -> CameraGroup:
    """Qualisys Track Manager calibration XML -> CameraGroup (the cameras named, or all, in file order)."""
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        line, col = exc.position
        raise CalibrationError(f"{source}: not valid XML at line {line}, column {col + 1} ({exc.msg if hasattr(exc, 'msg') else exc})") from None
    nodes = root.findall("./cameras/camera")
    if root.tag != "calibration" or not nodes:
        raise CalibrationError(f"{source}: not a Qualisys calibration (expected <calibration><cameras><camera …>, "
                               f"got <{root.tag}> with {len(nodes)} cameras)")
    found = {}
    for i, node in enumerate(nodes):
        name = node.get("serial") or f"camera{i + 1}"
        found[name] = node
    names = _chosen(found, cameras, source)
    cams = [_qca_camera(found[n], n, source) for n in names]
    # QTM's avg-residual is a 3D residual in mm, not the pixel RMS the conventions' `rms` is: 0 (unknown).
    return CameraGroup(tuple(cams), rms=0.0, source=source)


def _qca_camera(node: ET.Element, name: str, source: str) -> Camera:
    where = f"{source}: camera {name!r}"

    def attrs(tag: str, keys) -> dict[str, float]:
        el = node.find(tag)
        if el is None:
            raise CalibrationError(f"{where}: missing <{tag}>")
        out = {}
        for k in keys:
            v = el.get(k)
            if v is None:
                raise CalibrationError(f"{where}: <{tag}> has no attribute {k!r}")
            try:
                out[k] = float(v)
            except ValueError:
                raise CalibrationError(f"{where}: <{tag}> attribute {k!r} is not a number: {v!r}") from None
            if not math.isfinite(out[k]):
                raise CalibrationError(f"{where}: <{tag}> attribute {k!r} is not finite: {v!r}")
        return out

    fov = attrs("fov_video", ("left", "top", "right", "bottom"))
    intr = attrs("intrinsic", ("focalLengthU", "focalLengthV", "centerPointU", "centerPointV",
                               "radialDistortion1", "radialDistortion2", "radialDistortion3",
                               "tangentalDistortion1", "tangentalDistortion2"))
    rkeys = [f"r{i}{j}" for i in (1, 2, 3) for j in (1, 2, 3)]
    tr = attrs("transform", ["x", "y", "z"] + rkeys)
    s = QCA_SUBPIXEL
    K = np.array([[intr["focalLengthU"] / s, 0.0, intr["centerPointU"] / s - fov["left"]],
                  [0.0, intr["focalLengthV"] / s, intr["centerPointV"] / s - fov["top"]],
                  [0.0, 0.0, 1.0]])
    D = np.array([intr["radialDistortion1"], intr["radialDistortion2"], intr["tangentalDistortion1"],
                  intr["tangentalDistortion2"], intr["radialDistortion3"]]) / s
    M = np.array([tr[k] for k in rkeys]).reshape(3, 3)
    if np.abs(M @ M.T - np.eye(3)).max() > 1e-4 or abs(np.linalg.det(M) - 1) > 1e-4:
        raise CalibrationError(f"{where}: <transform> r11..r33 is not a rotation matrix")
    R_lab = _QTM_TO_OPENCV @ M                       # lab -> OpenCV camera
    centre = np.array([tr["x"], tr["y"], tr["z"]]) / 1000.0
    width = int(fov["right"] - fov["left"] + 1)
    height = int(fov["bottom"] - fov["top"] + 1)
    if width <= 0 or height <= 0:
        raise CalibrationError(f"{where}: <fov_video> gives an empty image ({width}x{height} px)")
    return _from_lab(name, K, D, R_lab, -R_lab @ centre, width, height, source)


# ---- Pose2Sim / Anipose TOML -----------------------------------------------------------------
def parse_pose2sim_toml(text: str, source: str = "TOML", cameras: list[str] | None = None) -> CameraGroup:
    """Pose2Sim / Anipose calibration TOML -> CameraGroup (cameras by their `name`, or all in file order)."""
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise CalibrationError(f"{source}: not valid TOML ({exc})") from None
    found = {}
    for key, table in doc.items():
        if key == "metadata":
            continue
        if not isinstance(table, dict):
            raise CalibrationError(f"{source}: top-level key {key!r} is not a camera table")
        name = table.get("name", key)
        if not isinstance(name, str) or not name:
            raise CalibrationError(f"{source}: [{key}] name must be a non-empty string, got {name!r}")
        if name in found:
            raise CalibrationError(f"{source}: camera name {name!r} appears twice")
        found[name] = (key, table)
    if len(found) < 2:
        raise CalibrationError(f"{source}: needs at least 2 camera tables, found {len(found)}")
    names = _chosen(found, cameras, source)
    cams = [_toml_camera(*found[n], n, source) for n in names]
    meta = doc.get("metadata", {})
    err = meta.get("error", 0.0) if isinstance(meta, dict) else 0.0
    rms = float(err) if isinstance(err, (int, float)) and not isinstance(err, bool) and err >= 0 else 0.0
    return CameraGroup(tuple(cams), rms=rms, source=source)


def _toml_camera(key: str, table: dict, name: str, source: str) -> Camera:
    where = f"{source}: [{key}]"

    def array(field, shape):
        if field not in table:
            raise CalibrationError(f"{where} missing key {field!r}")
        try:
            a = np.array(table[field], dtype=np.float64)
        except (TypeError, ValueError):
            raise CalibrationError(f"{where} {field} must be an array of numbers, got {table[field]!r}") from None
        if shape is not None and a.shape != shape:
            raise CalibrationError(f"{where} {field} must have shape {shape}, got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise CalibrationError(f"{where} {field} has non-finite values")
        return a

    if table.get("fisheye", False) not in (False,):
        raise CalibrationError(f"{where} fisheye = {table.get('fisheye')!r}: only the pinhole model is supported")
    size = array("size", (2,))
    K = array("matrix", (3, 3))
    D = array("distortions", None).reshape(-1)
    rvec = array("rotation", (3,))
    t = array("translation", (3,))
    if not all(float(v).is_integer() and v > 0 for v in size):
        raise CalibrationError(f"{where} size must be two positive whole numbers, got {table['size']!r}")
    R_lab, _ = cv2.Rodrigues(rvec)
    return _from_lab(name, K, D, R_lab, t, int(size[0]), int(size[1]), where)


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        # TOML basic string: quotes, backslashes and control characters escaped.
        esc = v.replace("\\", "\\\\").replace('"', '\\"')
        esc = "".join(c if ord(c) >= 0x20 and c != "\x7f" else f"\\u{ord(c):04x}" for c in esc)
        return f'"{esc}"'
    if isinstance(v, (list, tuple, np.ndarray)):
        return "[ " + ", ".join(_toml_value(x) for x in v) + "]"
    f = float(v)
    if not math.isfinite(f):
        raise ValueError(f"TOML writer: non-finite number {f!r}")
    return repr(f)


def format_pose2sim_toml(group: CameraGroup) -> str:
    """CameraGroup -> Pose2Sim calibration TOML text ([cam_01]… in order; world turned back to +Z up)."""
    lines = []
    for i, cam in enumerate(group.cameras, start=1):
        R_lab = cam.R @ LAB_TO_WORLD
        rvec, _ = cv2.Rodrigues(R_lab)
        lines += [f"[cam_{i:02d}]",
                  f"name = {_toml_value(cam.name)}",
                  f"size = {_toml_value([float(cam.width), float(cam.height)])}",
                  f"matrix = {_toml_value([list(r) for r in cam.K])}",
                  f"distortions = {_toml_value(list(cam.D))}",
                  f"rotation = {_toml_value(list(rvec.reshape(3)))}",
                  f"translation = {_toml_value(list(cam.t))}",
                  "fisheye = false",
                  ""]
    lines += ["[metadata]", "adjusted = false", f"error = {_toml_value(float(group.rms))}", ""]
    return "\n".join(lines)
