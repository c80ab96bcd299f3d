"""Calibration from the person: two or more cameras' poses and focal lengths from the body keypoints of a take.

No board: the moving person's keypoints are correspondences in every frame. `calibrate_from_person`
takes the cameras' keypoints over the take (motion.capture.pose.limb_points: the five effectors, the
shoulders, elbows, hips and knees) and

1. starts each camera from a pinhole of the given focal length (`focal_from_fov`: the field of view
   across the image's longer side; the principal point at the centre, no distortion), or, with
   `focal_search` (no focal known), of the one a search over fields of view finds (each a short
   adjustment with the focal lengths free, the least cost's; `_searched_focal`), refined after;
   only where the person's distance from the first camera varies FOCAL_DEPTH_RATIO-fold (else the
   given ones are kept and `focal_note` says so), and a focal adjusted out of any field of view is
   refused: the take does not determine it;
2. finds the second camera's pose against the first from the essential matrix (cv2.findEssentialMat
   with RANSAC over the confident keypoints of the whole take), each further camera's by PnP
   (cv2.solvePnPRansac) on the midpoints of the left/right pairs the first two triangulate (a
   detector's left/right swaps do not move them); where a further camera fits no pose against the
   first two, each other pair seeds them in turn (_initial_cameras_any_seed);
3. undoes the detector's single-view left/right swaps over the take with that geometry
   (motion.capture.pose.left_right_of_views);
4. bundle-adjusts the cameras (rotation, translation, one focal length each, or with same_cameras one per image size: focal_groups) and every frame's 3D
   keypoints together (scipy.optimize.least_squares, a sparse Jacobian, the soft_l1 loss against
   the detector's outliers; with extra_keypoints the heels and toes reprojected too), the
   person's bones (`PERSON_BONES`) holding one length each over the take — the constraint that ties
   the frames into one body — and, with floor_term, the floor: the planted ankles, heels and toes
   (`_stance`) each kind at one height above one plane; with principal_sigma_px the principal points
   too, about the image centre (off by default: MediaPipe's view-to-view offsets, not the cameras'
   centres, are what they take up);
   and says how well the take determines each camera's rotation against the first (rotation_spread_deg:
   the adjustment's covariance; spread_note where it exceeds MAX_ROTATION_SPREAD_DEG, as for a person
   who stays in one place, whose cameras' orbits about them only the body's own depth shows);
5. scales it: the first two cameras `baseline_m` apart (a tape) or the person `height_m` tall: with
   the silhouette's top above the head in the views (`head_top_px`, motion.capture.pose.head_top_px)
   the top of the head above the floor of the planted soles (`stature_from_silhouette`); without it
   (the ear rule) their upright ears' height above the planted ankles
   (motion.body.scaling.estimate_actor_head_height) taken as HEAD_ABOVE_ANKLES_OF_STATURE of their
   stature; `scale_note` says which. Either measures the height the person stands at in the take, so
   `height_m` needs a moment of them upright (`posture`: both knees near straight, the trunk near
   vertical) and a take without one is refused;
6. places the world from the planted feet (motion.capture.stereo.world_from_feet, as tools.floor
   does: +Y up, floor Y = 0, +Z the direction of travel, or toward the cameras when the person
   does not travel).

A take that cannot calibrate is refused with the reason (`CalibrationError`): no person in a
camera, too few frames both cameras see, a person who barely moves, too little parallax (cameras
side by side looking the same way, too close together for the person's distance), or two videos
whose keypoints fit no one epipolar geometry or no one body of constant bone lengths (different
scenes, or unsynchronised videos), a stated height with the person never upright. Pure numpy / OpenCV / SciPy on
arrays; the camera model is motion.capture.multiview.CameraGroup.
"""
from __future__ import annotations

import itertools
from dataclasses import replace
from typing import NamedTuple, Sequence

import cv2
import numpy as np
from scipy.optimize import least_squares
from scipy.sparse import coo_matrix
from scipy.spatial.transform import Rotation

from motion.capture.multiview import Camera, CameraGroup, median_reprojection_px
from motion.capture.stereo import FACING_CAMERA_ROTATION, CalibrationError, stance_frames, world_from_feet
from motion.capture.sync import motion_extent

# Over motion.capture.pose.limb_points (Head, LeftHand, RightHand, LeftFoot, RightFoot, then the
# left/right shoulders, elbows, hips, knees): head to shoulders, shoulder and hip widths, the torso's
# sides, upper arms, forearms, thighs, shins.
PERSON_BONES = ((0, 5), (0, 6), (5, 6), (9, 10), (5, 9), (6, 10), (5, 7), (6, 8), (7, 1), (8, 2),
                (9, 11), (10, 12), (11, 3), (12, 4))
# A bone's stretch (relative to its length) that costs what BONE_PX px of reprojection costs.
BONE_SIGMA, BONE_PX = 0.05, 3.0
# The ears' midpoint (the Head effector) standing upright, above the ankles, as a fraction of the
# stature: ear (tragion) height ~0.93, ankle ~0.04 of stature (Drillis and Contini's segment table).
HEAD_ABOVE_ANKLES_OF_STATURE = 0.89
# The focal length is weakly seen by two views of one person (a longer focal and a farther person
# fit the keypoints almost as well). Refined (refine_focal), it is held near the given one: a
# FOCAL_PRIOR_SIGMA change of log f costs what FOCAL_PRIOR_PX px of reprojection of one keypoint
# costs. Even so, on the demo's tuning pair cam03 + cam04 it drifted from 1507 to 2007-2077 px (the
# truth 1680) and the relative rotation from 1.9 to 8.0 deg off: the detector's keypoints, a few px
# apart from one view to the next, pull the focal long. So it is not refined by default.
FOCAL_PRIOR_SIGMA, FOCAL_PRIOR_PX = 0.1, 30.0
# The focal lengths searched (focal_search, tools.calibrate person without --fov or --focal-px): the
# fields of view tried, the frames and evaluations of each one's short adjustment, and the prior
# about the start of the adjustments (wide: the start is a guess).
FOCAL_SEARCH_FOV_DEG = (20, 25, 30, 40, 50, 60, 70, 80, 90)
FOCAL_SEARCH_FRAMES, FOCAL_SEARCH_NFEV, FOCAL_SEARCH_SIGMA = 60, 30, 0.5
# The focal is estimated only when the person's distance from the first camera varies at least this
# many times over the take (10th to 90th percentile): the walk render 1.5-fold, where it comes
# within 2-7 %; a person in place (the demo's bowing, the dance) about 1.1-fold, where it ran 56 %
# long (the demo's cam03 + cam04, the rotation 19 deg off) or out of any field of view (the dance).
FOCAL_DEPTH_RATIO = 1.3
# The bones of a body that fits both views stretch 2-3 % (median) from frame to frame on the demo's
# tuning pairs, 7 % on the synthetic walk paired with itself played backwards, 44 % on cam01 with
# cam02 backwards: above this, the videos are taken for different scenes.
MAX_BONE_STRETCH = 0.05
FEET = (3, 4)
# MediaPipe's heels and foot indices (motion.capture.pose.KEYPOINT_NAMES): the soles.
SOLE_KEYPOINTS = ("left_heel", "right_heel", "left_foot_index", "right_foot_index")
# How far the lowest planted sole keypoint (the foot index: the toes' tip, halfway up the shoe)
# stands above the floor: 35 mm on the walk render with the true cameras (both feet; the dance,
# held out, 32 and 41 mm; the heels 50-53 mm, 60-85 mm). bench/height.py.
SOLE_KEYPOINT_ABOVE_FLOOR_M = 0.035
# Fewer frames with the silhouette's top than this and the stature falls back to the ear rule.
MIN_STATURE_FRAMES = 10
# The scale from the stated height needs the person upright in the take: a frame where both knees
# bend less than UPRIGHT_KNEE_DEG from straight (the hip-knee-ankle angle) and the trunk (the hips'
# midpoint to the shoulders') leans less than UPRIGHT_TRUNK_DEG from the vertical, in at least
# MIN_UPRIGHT_FRAMES of the frames used. Chosen on the walks: the walk render (the person's
# calibration: the worse knee 6 deg at its straightest, 54 of 120 frames upright in runs every half
# stride) and the tests' synthetic walker (both knees always 21 deg or more; 19 of 180 frames); the
# dance render, held out (arms up, knees bent: its stature -7.3 % even with the true cameras), is at
# its straightest 31 deg (the true cameras' triangulation 37), no frame; so is the Pose2Sim demo (a
# step, then bowing: the four lab cameras' knees 22 deg at the straightest, the trunk 27 deg from the
# vertical at the median; its scale from --height was 5-9 % off). A knee bent 25 deg shortens a leg
# of equal thigh and shin by 2.4 %. bench/RESULTS.md "No equipment: an upright moment for --height".
UPRIGHT_KNEE_DEG, UPRIGHT_TRUNK_DEG, MIN_UPRIGHT_FRAMES = 25.0, 15.0, 3
# Over limb points: (hip, knee, ankle) of each leg, the shoulders, the hips.
_LEGS, _SHOULDERS, _HIPS = ((9, 11, 3), (10, 12, 4)), (5, 6), (9, 10)
# Keypoints beyond the limb points that the bundle adjustment can reproject too (each a point of the
# frame; no bone holds them), each with the limb swap group a view's left/right fix moves it with,
# and the floor term's kind of each sole point (the ankles are kind 0).
HEELS_AND_TOES = (("left_heel", 1), ("right_heel", 1), ("left_foot_index", 1), ("right_foot_index", 1))
SOLE_KIND = {"left_heel": 1, "right_heel": 1, "left_foot_index": 2, "right_foot_index": 2}
# None by default: the heels and toes took the walk render's four cameras from 0.73, 0.54, 0.97 deg to
# 0.74, 0.44, 0.93 (tuning) but the held-out dance's (the true focal lengths given) from 1.35, 5.35,
# 2.87 to 3.69, 6.29, 2.85 deg: MediaPipe's heels and toes there are 7-29 px off the truth's
# (bench/RESULTS.md "No equipment: the heels and toes and the floor in the bundle adjustment").
ADJUST_EXTRA_KEYPOINTS: tuple = ()
# The floor term (calibrate_from_person's floor_term): a planted sole point off its kind's plane by
# FLOOR_SIGMA of the median bone costs what FLOOR_PX px of reprojection costs; the slowest
# FLOOR_STANCE_FRACTION of each foot point's frames are taken as planted. Off by default: on the walk
# render it moved no camera by more than 0.01 deg (sigma 0.05 or 0.01), on the demo none by more
# than 0.02 deg: the planted soles already lie on a plane in the cameras the keypoints give
# (bench/RESULTS.md "No equipment: the heels and toes and the floor in the bundle adjustment").
FLOOR_SIGMA, FLOOR_PX, FLOOR_STANCE_FRACTION, ADJUST_FLOOR = 0.05, 3.0, 0.4, False
ADJUST_LOSS = "soft_l1"
# The principal points (calibrate_from_person's principal_sigma_px): None holds them at the image
# centre (the default); a number frees each camera's about the centre with a prior of that many px
# costing what PRINCIPAL_PRIOR_PX px of reprojection costs (bench/RESULTS.md "No equipment: the
# principal points in the bundle adjustment"). Off: with the truth's own points projected a 3 px prior
# finds the walk's principal points within 0.7-2.6 px and its rotations within 0.2 deg, but with
# MediaPipe's keypoints they run 7-23 px off and the worst rotation goes 0.97 -> 0.99-1.37 deg (walk,
# 0.5-3 px), the held-out dance's 5.36 -> 5.73-8.87, the demo's 2.07 -> 3.44 (3 px).
ADJUST_PRINCIPAL_SIGMA_PX: float | None = None
PRINCIPAL_PRIOR_PX = 1.0
# How well the take determines each camera's rotation against the first (1 sd, deg: _rotation_spread_deg),
# above which the calibration says so (spread_note). Started at the true cameras with MediaPipe's keypoints,
# the walk render's is 0.38-0.56 deg (its errors 0.55-1.03), the dancer in place 3.5-3.9 (errors 1.4-5.1):
# each camera's orbit about a person who stays in a 1 m space is seen only through the body's own depth,
# against the detector's 8-17 px (bench/RESULTS.md "No equipment: why the dance's cameras are ten times
# worse"). Twice the walk's.
MAX_ROTATION_SPREAD_DEG = 1.0
# Image sides that differ by at most this share are one camera model's (same_cameras).
SAME_SIZE_SHARE = 0.01
ESSENTIAL_METHOD = cv2.USAC_MAGSAC
HEAD = 0
MIN_FOV_DEG, MAX_FOV_DEG = 20.0, 150.0
DEFAULT_FOV_DEG = 65.0   # a typical phone's or webcam's field of view across the long side


class PersonCalibration(NamedTuple):
    group: CameraGroup             # the cameras in the world of the floor (+Y up), metres
    reprojection_px: np.ndarray    # (V,) median reprojection error per camera after the adjustment
    points: np.ndarray             # (F, 13, 3) the adjusted keypoints of the frames used, world, NaN unseen
    frames: np.ndarray             # (F,) the take's frame indices used
    inlier_share: float            # of the essential matrix's correspondences
    parallax_deg: float            # median angle between the first two cameras' rays at the person
    scale_note: str                # how the metric scale was set
    world_note: str                # how the world was placed
    bone_lengths_m: np.ndarray     # (len(PERSON_BONES),)
    bone_stretch: float            # median |length / the take's length - 1| of the bones over the frames
    focal_note: str = ""           # how the focal lengths were set
    rotation_spread_deg: np.ndarray | None = None   # (V,) how well the take determines each camera's
    #                                 rotation against the first (deg, 1 sd; the first 0): _rotation_spread_deg
    spread_note: str = ""          # said where a spread exceeds MAX_ROTATION_SPREAD_DEG


def focal_from_fov(fov_deg: float, width: int, height: int) -> float:
    """Focal length (px) of a pinhole whose field of view across the image's longer side is fov_deg."""
    if not (np.isfinite(fov_deg) and MIN_FOV_DEG <= fov_deg <= MAX_FOV_DEG):
        raise CalibrationError(f"field of view {fov_deg!r} deg is outside {MIN_FOV_DEG:g}-{MAX_FOV_DEG:g} deg")
    return 0.5 * max(width, height) / np.tan(np.radians(fov_deg) / 2.0)


def pinhole(focal_px: float, width: int, height: int) -> np.ndarray:
    """K of a pinhole with the principal point at the image centre."""
    return np.array([[focal_px, 0.0, (width - 1) / 2.0], [0.0, focal_px, (height - 1) / 2.0], [0.0, 0.0, 1.0]])


def angle_between_cameras_deg(a: Camera, b: Camera) -> float:
    """Angle between two cameras' optical axes (degrees)."""
    za, zb = a.R[2], b.R[2]
    return float(np.degrees(np.arccos(np.clip(za @ zb, -1.0, 1.0))))


def _ray_angles_deg(group: CameraGroup, X: np.ndarray, i: int = 0, j: int = 1) -> np.ndarray:
    u = X - group.cameras[i].centre()
    w = X - group.cameras[j].centre()
    cos = np.sum(u * w, axis=-1) / (np.linalg.norm(u, axis=-1) * np.linalg.norm(w, axis=-1))
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def _group(names, Ks, Rs, ts, sizes, rms=0.0) -> CameraGroup:
    return CameraGroup(tuple(Camera(n, K, np.zeros(5), R, t, w, h) for n, K, R, t, (w, h) in
                             zip(names, Ks, Rs, ts, sizes)), rms=rms, source="calibration from the person")


def _initial_pair(px, ok, Ks, names, ransac_px, min_inlier_share):
    """Camera 2's pose against camera 1 from the essential matrix (RANSAC); (R, t unit, inlier share)."""
    both = ok[0] & ok[1]
    n = int(both.sum())
    if n < 30:
        raise CalibrationError(f"only {n} keypoints seen by both {names[0]} and {names[1]} (need 30)")
    norm = [cv2.undistortPoints(px[v][both].reshape(-1, 1, 2), Ks[v], None).reshape(-1, 2) for v in (0, 1)]
    thr = ransac_px / np.sqrt(Ks[0][0, 0] * Ks[1][0, 0])
    # MAGSAC++ (OpenCV's USAC): a threshold-free score, where plain RANSAC at a threshold wide enough
    # for the detector's scatter (ransac_px) takes the first of many near-fits (57 deg off on the
    # synthetic walk with 2 px noise).
    cv2.setRNGSeed(0)
    E, mask = cv2.findEssentialMat(norm[0], norm[1], np.eye(3), method=ESSENTIAL_METHOD, prob=0.9999,
                                   threshold=thr, maxIters=5000)
    if E is None or mask is None:
        raise CalibrationError(f"{names[0]} and {names[1]}: no essential matrix fits the keypoints")
    E = E[:3]
    share = float(mask.ravel().astype(bool).mean())
    if share < min_inlier_share:
        raise CalibrationError(f"{names[0]} and {names[1]}: only {share:.0%} of the keypoints seen by both fit one "
                               f"epipolar geometry (need {min_inlier_share:.0%}): the two videos do not show the "
                               "same person at the same moments (different scenes, or unsynchronised: run tools.sync)")
    _, R, t, _ = cv2.recoverPose(E, norm[0], norm[1], np.eye(3), mask=mask.copy())
    return R, t.reshape(3), share


def _stance(track: np.ndarray, stance_fraction: float = FLOOR_STANCE_FRACTION) -> np.ndarray:
    """The planted frames of a foot point's track (F, 3): motion.capture.stereo.stance_frames (the rule
    world_from_feet places the world by)."""
    return stance_frames(track, stance_fraction)


def focal_groups(sizes, same_cameras: bool) -> np.ndarray:
    """Each camera's focal parameter's index: its own, or with same_cameras (the user's word that the
    cameras are one model) one shared by every camera of the same image size, within SAME_SIZE_SHARE
    of each side (the demo's one model gives 1080 and 1088 rows: the codec's padding to 16)."""
    if not same_cameras:
        return np.arange(len(sizes))
    heads, out = [], []
    for sz in sizes:
        g = next((i for i, h in enumerate(heads)
                  if all(abs(a - b) <= SAME_SIZE_SHARE * max(a, b) for a, b in zip(sz, h))), None)
        if g is None:
            heads.append(tuple(sz)); g = len(heads) - 1
        out.append(g)
    return np.array(out)


def _adjust(px, conf, ok, Ks, Rs, ts, sizes, refine_focal, f_scale_px, max_nfev, focal_sigma=FOCAL_PRIOR_SIGMA,
            soles=None, groups=None, principal_sigma_px=None, spread=False):
    """Bundle adjustment; returns (Ks, Rs, ts, X (F, P, 3), bone lengths, the final cost), and with
    spread a seventh: each camera's rotation spread against the first (deg, _rotation_spread_deg).

    principal_sigma_px: each camera's principal point adjusted too, about its given one with a prior
    of this many px (None: held where given).

    groups: each camera's focal parameter (focal_groups; default its own); cameras of one group
    start at and keep one focal length (their given ones' geometric mean).

    soles: [(point index, kind)] of the foot points whose planted positions (_stance of the first
    triangulation) lie on one plane at one height above it per kind (ankle, heel, toe): the floor term."""
    V, F, P = px.shape[:3]
    views = ok.sum(axis=0)
    used = views >= 2
    pidx = -np.ones((F, P), int)
    pidx[used] = np.arange(int(used.sum()))
    n_pts = int(used.sum())
    bones = np.array(PERSON_BONES)
    # Bone terms: each frame where both ends are points of the adjustment.
    bf, bb = np.nonzero(used[:, bones[:, 0]] & used[:, bones[:, 1]])
    obs_v, obs_f, obs_p = np.nonzero(ok & used[None])
    w_obs = np.sqrt(np.clip(conf[obs_v, obs_f, obs_p], 0.05, 1.0))
    uv = px[obs_v, obs_f, obs_p]
    cx = np.array([K[0, 2] for K in Ks])
    cy = np.array([K[1, 2] for K in Ks])

    # Initial points: DLT of the initial cameras.
    group = _group([f"c{v}" for v in range(V)], Ks, Rs, ts, sizes)
    X0 = group.triangulate(np.where(ok[..., None], px, np.nan), conf * ok, max_reprojection_px=1e9).points
    X0 = X0[used]
    bad = ~np.isfinite(X0).all(axis=1)
    X0[bad] = 0.0
    d0 = np.linalg.norm(X0.reshape(-1, 3)[pidx[bf, bones[bb, 0]]] - X0.reshape(-1, 3)[pidx[bf, bones[bb, 1]]], axis=1)
    L0 = np.array([np.median(d0[bb == b]) if (bb == b).any() else 1.0 for b in range(len(bones))])
    L0 = np.where(np.isfinite(L0) & (L0 > 0), L0, 1.0)
    bone_scale = BONE_PX / (BONE_SIGMA * L0)

    # Floor terms: the planted sole points, each at its kind's height above one plane (n . X = h_kind),
    # n the first triangulation's stance plane's normal tipped by two small angles about it.
    fl_pt, fl_kind, n_kinds = np.zeros(0, int), np.zeros(0, int), 0
    if soles:
        Xfull = np.full((F, P, 3), np.nan)
        Xfull[used] = np.where(bad[:, None], np.nan, X0)
        pts, kinds = [], []
        for p, kind in soles:
            st = np.nonzero(_stance(Xfull[:, p]) & used[:, p])[0]
            pts.append(pidx[st, p]); kinds.append(np.full(len(st), kind))
        fl_pt, fl_kind = np.concatenate(pts).astype(int), np.concatenate(kinds).astype(int)
        n_kinds = int(fl_kind.max()) + 1 if len(fl_kind) >= 6 else 0
        if not n_kinds:
            fl_pt, fl_kind = fl_pt[:0], fl_kind[:0]
    if n_kinds:
        P0 = X0[fl_pt]
        _, _, vt = np.linalg.svd(P0 - P0.mean(axis=0), full_matrices=False)
        n0, e1, e2 = vt[2], vt[0], vt[1]
        h0 = np.array([np.median(P0[fl_kind == k] @ n0) if (fl_kind == k).any() else 0.0 for k in range(n_kinds)])
        floor_scale = FLOOR_PX / (FLOOR_SIGMA * float(np.median(L0)))

    groups = np.arange(V) if groups is None else np.asarray(groups, int)
    n_groups = int(groups.max()) + 1
    f_group = np.array([np.exp(np.mean(np.log([Ks[v][0, 0] for v in range(V) if groups[v] == g])))
                        for g in range(n_groups)])
    n_cam = V - 1                      # camera 0 fixed (gauge); the baseline's length fixed below
    nf = n_groups if refine_focal else 0
    off_f = 6 * n_cam
    off_x = off_f + nf
    off_l = off_x + 3 * n_pts
    off_n = off_l + len(bones)
    free_c = principal_sigma_px is not None
    off_c = off_n + (2 + n_kinds if n_kinds else 0)
    c_init = np.r_[cx, cy]
    x0 = np.concatenate([np.concatenate([np.r_[Rotation.from_matrix(Rs[v]).as_rotvec(), ts[v]] for v in range(1, V)]),
                         np.log(f_group) if refine_focal else np.zeros(0), X0.ravel(), L0,
                         np.r_[0.0, 0.0, h0] if n_kinds else np.zeros(0), c_init if free_c else np.zeros(0)])
    f_init = f_group
    base_len = float(np.linalg.norm(Rs[1].T @ ts[1] - Rs[0].T @ ts[0]))
    R0, t0 = Rs[0], ts[0]

    def unpack(x):
        rot = [R0] + [Rotation.from_rotvec(x[6 * i:6 * i + 3]).as_matrix() for i in range(n_cam)]
        tr = [t0] + [x[6 * i + 3:6 * i + 6] for i in range(n_cam)]
        f = np.exp(x[off_f:off_f + n_groups]) if refine_focal else f_init
        X = x[off_x:off_l].reshape(-1, 3)
        return rot, tr, f, X, x[off_l:off_n]

    def centres(x):
        c = x[off_c:off_c + 2 * V] if free_c else c_init
        return c[:V], c[V:]

    def residuals(x):
        rot, tr, f, X, L = unpack(x)
        cxs, cys = centres(x)
        Rm, tm = np.stack(rot)[obs_v], np.stack(tr)[obs_v]
        xc = np.einsum("nij,nj->ni", Rm, X[pidx[obs_f, obs_p]]) + tm
        z = np.where(np.abs(xc[:, 2]) < 1e-6, 1e-6, xc[:, 2])
        fo = f[groups[obs_v]]
        u = fo * xc[:, 0] / z + cxs[obs_v] - uv[:, 0]
        v = fo * xc[:, 1] / z + cys[obs_v] - uv[:, 1]
        d = np.linalg.norm(X[pidx[bf, bones[bb, 0]]] - X[pidx[bf, bones[bb, 1]]], axis=1)
        c1 = -rot[1].T @ tr[1] + rot[0].T @ tr[0]
        prior = (np.log(f) - np.log(f_init)) * (FOCAL_PRIOR_PX / focal_sigma) if refine_focal else np.zeros(0)
        floor = np.zeros(0)
        if n_kinds:
            a, b, h = x[off_n], x[off_n + 1], x[off_n + 2:]
            n = n0 + a * e1 + b * e2
            floor = (X[fl_pt] @ (n / np.linalg.norm(n)) - h[fl_kind]) * floor_scale
        centre = (_quadratic_under_loss((np.r_[cxs, cys] - c_init) * (PRINCIPAL_PRIOR_PX / principal_sigma_px),
                                        f_scale_px) if free_c else np.zeros(0))
        return np.concatenate([u * w_obs, v * w_obs, (d - L[bb]) * bone_scale[bb],
                               [(np.linalg.norm(c1) - base_len) * 1e3], prior, floor, centre])

    def sparsity():
        n_obs, n_b = len(obs_v), len(bf)
        rows, cols = [], []
        for k in range(2):
            r = np.arange(n_obs) + k * n_obs
            cam = obs_v - 1
            m = cam >= 0
            for j in range(6):
                rows.append(r[m]); cols.append(6 * cam[m] + j)
            if refine_focal:
                rows.append(r); cols.append(off_f + groups[obs_v])
            for j in range(3):
                rows.append(r); cols.append(off_x + 3 * pidx[obs_f, obs_p] + j)
            if free_c:
                rows.append(r); cols.append(off_c + k * V + obs_v)
        r = 2 * n_obs + np.arange(n_b)
        for end in (0, 1):
            for j in range(3):
                rows.append(r); cols.append(off_x + 3 * pidx[bf, bones[bb, end]] + j)
        rows.append(r); cols.append(off_l + bb)
        r_last = 2 * n_obs + n_b
        rows.append(np.full(6, r_last)); cols.append(np.arange(6))
        if refine_focal:
            rows.append(r_last + 1 + np.arange(nf)); cols.append(off_f + np.arange(nf))
        if n_kinds:
            r = r_last + 1 + nf + np.arange(len(fl_pt))
            for j in range(3):
                rows.append(r); cols.append(off_x + 3 * fl_pt + j)
            for j in range(2):
                rows.append(r); cols.append(np.full(len(r), off_n + j))
            rows.append(r); cols.append(off_n + 2 + fl_kind)
        n_rows = r_last + 1 + nf + len(fl_pt)
        if free_c:
            rows.append(n_rows + np.arange(2 * V)); cols.append(off_c + np.arange(2 * V))
            n_rows += 2 * V
        rows, cols = np.concatenate(rows), np.concatenate(cols)
        return coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(n_rows, len(x0))).tocsr()

    sol = least_squares(residuals, x0, jac_sparsity=sparsity(), loss=ADJUST_LOSS, f_scale=f_scale_px,
                        x_scale="jac", method="trf", max_nfev=max_nfev)
    rot, tr, f, X, L = unpack(sol.x)
    cxs, cys = centres(sol.x)
    Ks_out = [pinhole(f[groups[v]], *sizes[v]) for v in range(V)]
    for v, K in enumerate(Ks_out):
        K[0, 2], K[1, 2] = cxs[v], cys[v]
    Xf = np.full((F, P, 3), np.nan)
    Xf[used] = X
    if spread:
        n_obs = len(obs_v)
        lag = _lag_one_correlation(sol.fun[:2 * n_obs].reshape(2, n_obs), obs_v, obs_f, obs_p)
        sd = _rotation_spread_deg(sol, n_cam, off_x, off_l, np.nonzero(used)[0], lag)
        return Ks_out, rot, tr, Xf, L, float(sol.cost), sd
    return Ks_out, rot, tr, Xf, L, float(sol.cost)


def _lag_one_correlation(r: np.ndarray, obs_v, obs_f, obs_p) -> float:
    """The reprojection residuals' correlation from one frame to the next of the same keypoint and
    view, pooled over u and v (r (2, n_obs), the observations in (view, frame, keypoint) order).
    MediaPipe's errors follow the body for several frames (0.7-0.9 on both renders), so the take's
    frames are fewer independent measurements than they are frames."""
    key = (obs_v * (obs_p.max() + 1) + obs_p) * (obs_f.max() + 2) + obs_f
    order = np.argsort(key, kind="stable")
    k, rr = key[order], r[:, order]
    nxt = np.diff(k) == 1                      # the next frame of the same view and keypoint
    a, b = rr[:, :-1][:, nxt], rr[:, 1:][:, nxt]
    den = float(np.sqrt((a * a).sum() * (b * b).sum()))
    return float(np.clip((a * b).sum() / den, 0.0, 0.95)) if den > 0 else 0.0


def _rotation_spread_deg(sol, n_cam: int, off_x: int, off_l: int, point_frames: np.ndarray, lag: float) -> np.ndarray:
    """How well the take determines each camera's rotation against the first (deg, (n_cam,)): the
    square root of the trace of its rotation vector's covariance, from the adjustment's Gauss-Newton
    Hessian (the robust loss's modified Jacobian) with the points marginalised (a Schur complement over
    each frame's points, which only the frame's own bones couple), the residuals' variance per degree
    of freedom, and each frame's measurements counted (1 - lag) / (1 + lag) times (AR(1) residuals)."""
    J = sol.jac.tocsc() if hasattr(sol.jac, "tocsc") else coo_matrix(sol.jac).tocsc()
    n = J.shape[1]
    pts = np.arange(off_x, off_l)
    rest = np.r_[np.arange(off_x), np.arange(off_l, n)]
    Jc, Jp = J[:, rest], J[:, pts]
    S = (Jc.T @ Jc).toarray()
    B = (Jc.T @ Jp).toarray()
    C = (Jp.T @ Jp).tocsr()
    cols = np.repeat(point_frames, 3)          # each point parameter's frame
    for f in np.unique(point_frames):
        i = np.nonzero(cols == f)[0]
        Cf = C[i][:, i].toarray()
        S -= B[:, i] @ np.linalg.pinv(Cf) @ B[:, i].T
    dof = max(J.shape[0] - n, 1)
    s2 = 2.0 * float(sol.cost) / dof * (1.0 + lag) / (1.0 - lag)
    cov = np.linalg.pinv(S) * s2
    return np.array([np.degrees(np.sqrt(max(np.trace(cov[6 * i:6 * i + 3, 6 * i:6 * i + 3]), 0.0)))
                     for i in range(n_cam)])


def _quadratic_under_loss(r: np.ndarray, f_scale: float) -> np.ndarray:
    """Residuals whose cost under ADJUST_LOSS (soft_l1) is r**2 / 2, as under the linear loss: a prior
    the robust loss would otherwise let go of where it is pulled far (the dance's principal points ran
    388 px from a 1 px prior)."""
    if ADJUST_LOSS != "soft_l1":
        return r
    return np.sign(r) * f_scale * np.sqrt((1.0 + 0.5 * (r / f_scale) ** 2) ** 2 - 1.0)


# limb_points' left/right pairs (hands, feet, shoulders, elbows, hips, knees); the head is index 0.
LEFT_RIGHT_PAIRS = ((1, 2), (3, 4), (5, 6), (7, 8), (9, 10), (11, 12))


def _midpoints(points: np.ndarray) -> np.ndarray:
    """(..., 13, D) limb points -> (..., 7, D): the head and the midpoint of each left/right pair."""
    pairs = np.array(LEFT_RIGHT_PAIRS)
    return np.concatenate([points[..., :1, :], 0.5 * (points[..., pairs[:, 0], :] + points[..., pairs[:, 1], :])],
                          axis=-2)


def _initial_cameras(px, conf, ok, Ks, names, sizes, ransac_px, min_inlier_share, min_parallax_deg):
    """The cameras' first poses at the focal lengths of Ks: the second against the first from the
    essential matrix, each further one by PnP on the points the first two triangulate; (Rs, ts,
    the essential matrix's inlier share, the first two's parallax deg). Refusals: CalibrationError."""
    V = px.shape[0]
    flat_px = px.reshape(V, -1, 2)
    flat_ok = ok.reshape(V, -1)
    R, t, share = _initial_pair(flat_px, flat_ok, Ks, names, ransac_px, min_inlier_share)
    # A provisional world with the first camera level at its origin (as calibrate_stereo's).
    level = FACING_CAMERA_ROTATION.T
    Rs, ts = [level, R @ level], [np.zeros(3), t]
    group = _group(names[:2], Ks[:2], Rs, ts, sizes[:2])
    X = group.triangulate(np.where(ok[:2, ..., None], px[:2], np.nan), conf[:2] * ok[:2], max_reprojection_px=3 * ransac_px)
    good = X.valid & ok[0] & ok[1]
    if good.sum() < 30:
        raise CalibrationError(f"{names[0]} and {names[1]}: only {int(good.sum())} keypoints triangulate in front of "
                               "both cameras: the two videos do not show one scene")
    parallax = float(np.median(_ray_angles_deg(group, X.points[good])))
    if parallax < min_parallax_deg:
        raise CalibrationError(f"{names[0]} and {names[1]}: no parallax (their rays meet at the person at "
                               f"{parallax:.1f} deg median, need {min_parallax_deg:g}): cameras side by side looking "
                               "the same way must stand farther apart")
    # Further cameras by PnP on the midpoints of the left/right pairs (and the head): a detector's
    # single-view left/right swaps, fixed only later with the cameras known, do not move them (the
    # dance render's back view cam3 swaps in 11-32 % of the frames: 42 % of its keypoints fit a pose
    # at its true focal length, 79 % of the midpoints).
    mid_X = _midpoints(np.where(good[..., None], X.points, np.nan))
    for v in range(2, V):
        mid_px = _midpoints(np.where(ok[v][..., None], px[v], np.nan))
        pts = np.isfinite(mid_X).all(-1) & np.isfinite(mid_px).all(-1)
        if pts.sum() < 30:
            raise _FurtherCameraRefused(f"{names[v]}: only {int(pts.sum())} keypoints it sees are triangulated by "
                                   f"{names[0]} and {names[1]} (need 30)")
        okp, rvec, tvec, inl = cv2.solvePnPRansac(mid_X[pts], mid_px[pts], Ks[v], None, reprojectionError=ransac_px,
                                                  iterationsCount=500)
        if not okp or inl is None or len(inl) < 0.5 * pts.sum():
            raise _FurtherCameraRefused(f"{names[v]}: its keypoints fit no one pose against {names[0]} + {names[1]}")
        Rs.append(cv2.Rodrigues(rvec)[0])
        ts.append(tvec.reshape(3))

    return Rs, ts, share, parallax


def _extra_keypoints(keypoints_px, keypoints_conf, swapped, extra=HEELS_AND_TOES):
    """The keypoints `extra` ((name, swap group), as HEELS_AND_TOES) of keypoints (V, T, K, 2) and
    (V, T, K) in KEYPOINT_NAMES order, each left/right pair exchanged where its view's limb group
    was swapped (V, T, 2)."""
    from motion.capture.pose import KEYPOINT_NAMES

    idx = [KEYPOINT_NAMES.index(n) for n, _ in extra]
    epx = np.array(np.asarray(keypoints_px, np.float64)[..., idx, :])
    econf = np.where(np.isfinite(epx).all(-1), np.nan_to_num(np.asarray(keypoints_conf, np.float64)[..., idx]), 0.0)
    names = [n for n, _ in extra]
    for i, (n, g) in enumerate(extra):
        if not n.startswith("left_") or g is None:
            continue
        j = names.index("right_" + n[5:])
        m = np.asarray(swapped, bool)[..., g]
        epx[m, i], epx[m, j] = epx[m, j].copy(), epx[m, i].copy()
        econf[m, i], econf[m, j] = econf[m, j].copy(), econf[m, i].copy()
    return epx, econf


class _FurtherCameraRefused(CalibrationError):
    """A further camera's PnP against the first two failed (another pair may seed them all)."""


def _initial_cameras_any_seed(px, conf, ok, Ks, names, sizes, ransac_px, min_inlier_share, min_parallax_deg):
    """_initial_cameras, and where a further camera fits no pose against the first two (three or more
    cameras), the same seeded by each other pair in turn, the cameras' order kept in what it returns:
    on the Pose2Sim demo cam03 fits no pose against cam01 + cam02, nor cam04, but all four do seeded by
    cam01 + cam04. The first two cameras' refusals (parallax, no one scene) stand as they are."""
    try:
        return _initial_cameras(px, conf, ok, Ks, names, sizes, ransac_px, min_inlier_share, min_parallax_deg)
    except _FurtherCameraRefused as first:
        V = px.shape[0]
        for a, b in itertools.combinations(range(V), 2):
            if (a, b) == (0, 1):
                continue
            order = [a, b] + [v for v in range(V) if v not in (a, b)]
            try:
                Rs, ts, share, parallax = _initial_cameras(px[order], conf[order], ok[order], [Ks[v] for v in order],
                                                           [names[v] for v in order], [sizes[v] for v in order],
                                                           ransac_px, min_inlier_share, min_parallax_deg)
            except CalibrationError:
                continue
            back = np.argsort(order)
            return [Rs[k] for k in back], [ts[k] for k in back], share, parallax
        raise first


def _check_focal_determined(Ks, sizes, names) -> None:
    """A focal length adjusted out of MIN_FOV_DEG-MAX_FOV_DEG is one the take does not determine
    (a person in place far away: a longer focal and a farther person fit alike): refused."""
    for K, (w, h), name in zip(Ks, sizes, names):
        fov = float(np.degrees(2 * np.arctan(0.5 * max(w, h) / K[0, 0])))
        if not MIN_FOV_DEG <= fov <= MAX_FOV_DEG:
            raise CalibrationError(f"{name}: the take does not determine its focal length (the adjustment ran to "
                                   f"{K[0, 0]:.0f} px, a field of view of {fov:.1f} deg): the person should walk "
                                   "toward and away from the cameras and across, or give the field of view "
                                   "(--fov) or the focal length (--focal-px)")


def _searched_focal(px, conf, ok, sizes, names, fovs, ransac_px, min_inlier_share, min_parallax_deg, f_scale_px,
                    prior_focal, groups=None):
    """Every camera's starting focal length when none is known: for each field of view of `fovs`
    (the same for every camera, across its image's longer side) the first poses (_initial_cameras)
    and a short bundle adjustment with the focal lengths free about it (FOCAL_SEARCH_SIGMA); the
    focal lengths it ends at from the field of view whose adjustment ends at the least cost (the
    keypoints' reprojection and the bones' constancy). A field of view whose first poses are
    refused is passed over; all refused: the last refusal. Returns (the focal lengths, how many
    times the person's farthest distance from the first camera is their nearest (10th to 90th
    percentile of the frames' median depth, the first two cameras at `prior_focal`)); the focal
    lengths None when that is below FOCAL_DEPTH_RATIO: the take does not determine them."""
    Ks = [pinhole(f, *sz) for f, sz in zip(prior_focal, sizes)]
    R, t, _ = _initial_pair(px.reshape(px.shape[0], -1, 2), ok.reshape(ok.shape[0], -1), Ks, names, ransac_px,
                            min_inlier_share)
    level = FACING_CAMERA_ROTATION.T
    depth_ratio = _depth_ratio(px, conf, ok, Ks, [level, R @ level], [np.zeros(3), t], sizes)
    if depth_ratio < FOCAL_DEPTH_RATIO:
        return None, depth_ratio
    best, last = None, None
    frames = np.nonzero((ok.sum(axis=0) >= 2).sum(axis=1) >= 6)[0]
    frames = frames[np.linspace(0, len(frames) - 1, min(len(frames), FOCAL_SEARCH_FRAMES)).round().astype(int)]
    for fov in fovs:
        Ks = [pinhole(focal_from_fov(fov, *sz), *sz) for sz in sizes]
        try:
            Rs, ts, _, _ = _initial_cameras(px, conf, ok, Ks, names, sizes, ransac_px, min_inlier_share,
                                            min_parallax_deg)
        except CalibrationError as e:
            last = e
            continue
        Ks2, *_, cost = _adjust(px[:, frames], conf[:, frames], ok[:, frames], Ks, Rs, ts, sizes, True, f_scale_px,
                                FOCAL_SEARCH_NFEV, FOCAL_SEARCH_SIGMA, groups=groups)
        if best is None or cost < best[0]:
            best = (cost, [K[0, 0] for K in Ks2])
    if best is None:
        raise last
    return best[1], depth_ratio


def _depth_ratio(px, conf, ok, Ks, Rs, ts, sizes) -> float:
    """The person's 90th- over 10th-percentile distance from the first camera (the frames' median
    keypoint depth, the first two cameras' triangulation)."""
    group = _group(["a", "b"], Ks[:2], Rs[:2], ts[:2], sizes[:2])
    X = group.triangulate(np.where(ok[:2, ..., None], px[:2], np.nan), conf[:2] * ok[:2], max_reprojection_px=1e9)
    z = (X.points @ Rs[0].T + ts[0])[..., 2]
    z = np.where(X.valid & ok[0] & ok[1] & (z > 0), z, np.nan)
    per_frame = np.nanmedian(np.where(np.isfinite(z).sum(axis=1, keepdims=True) >= 3, z, np.nan), axis=1)
    per_frame = per_frame[np.isfinite(per_frame)]
    if len(per_frame) < 10:
        return 1.0
    lo, hi = np.percentile(per_frame, [10, 90])
    return float(hi / lo) if lo > 0 else 1.0


def calibrate_from_person(limb_px: np.ndarray, limb_conf: np.ndarray, sizes: Sequence[tuple[int, int]],
                          names: Sequence[str], focal_px: Sequence[float], *, baseline_m: float | None = None,
                          height_m: float | None = None, refine_focal: bool = False, min_confidence: float = 0.5,
                          min_frames: int = 30, min_motion: float = 0.1, min_parallax_deg: float = 4.0,
                          min_inlier_share: float = 0.3, ransac_px: float = 15.0, f_scale_px: float = 5.0,
                          max_frames: int = 300, max_nfev: int = 100, max_bone_stretch: float = MAX_BONE_STRETCH, effectors_px=None, effectors_conf=None,
                          keypoints_px=None, keypoints_conf=None, focal_search: Sequence[float] | None = None,
                          head_top_px=None, rate_hz: float | None = None,
                          require_upright: bool = True, floor_term: bool | None = None,
                          extra_keypoints=None, same_cameras: bool = False,
                          principal_sigma_px: float | None = None) -> PersonCalibration:
    """Calibrate V >= 2 cameras from a take of a person; see the module.

    limb_px (V, T, 13, 2) and limb_conf (V, T, 13): motion.capture.pose.limb_points of the cameras' keypoint
    tracks, frame t of every camera the same instant (synchronised). sizes [(width, height)] and
    focal_px (the starting focal length of each camera) per camera. Exactly one of baseline_m (between
    the first two cameras) and height_m (the person's stature). effectors_px ... keypoints_conf: the
    tracks' stacked effectors and keypoints (motion.capture.pose.stack_tracks) for the left/right fix
    (left out: no fix). focal_search: fields of view (deg) to start from when the focal lengths are
    not known (_searched_focal; focal_px is then not used) and the focal lengths refined.
    head_top_px (V, T, 2): each view's silhouette top (motion.capture.pose.head_top_px, NaN none) for
    the scale from height_m (stature_from_silhouette; needs keypoints_px's soles), rate_hz the take's
    frame rate; without them, or too few tops, the ear rule. With height_m the take must show the person
    upright for a moment (posture; refused otherwise); require_upright=False measures it anyway (benches).
    floor_term: the floor term in the adjustment (default ADJUST_FLOOR); extra_keypoints: keypoints
    reprojected too, as HEELS_AND_TOES (default ADJUST_EXTRA_KEYPOINTS; needs keypoints_px).
    same_cameras: the cameras are one model (the user says so): those of one image size share one
    focal length (focal_groups), started at their given ones' geometric mean and refined together.
    principal_sigma_px: the principal points adjusted in the final adjustment, each about the image
    centre with a prior of this many px (default ADJUST_PRINCIPAL_SIGMA_PX: held at the centre).
    """
    px = np.asarray(limb_px, np.float64)
    conf = np.nan_to_num(np.asarray(limb_conf, np.float64))
    V, T = px.shape[:2]
    names = list(names)
    if (baseline_m is None) == (height_m is None):
        raise CalibrationError("give exactly one of the baseline (m) and the person's height (m) for the scale")
    for what, v in (("baseline", baseline_m), ("height", height_m)):
        if v is not None and not (np.isfinite(v) and v > 0):
            raise CalibrationError(f"the {what} must be a positive number of metres, got {v!r}")
    if principal_sigma_px is None:
        principal_sigma_px = ADJUST_PRINCIPAL_SIGMA_PX
    if principal_sigma_px is not None and not (np.isfinite(principal_sigma_px) and principal_sigma_px > 0):
        raise CalibrationError(f"the principal points' prior must be a positive number of px, got {principal_sigma_px!r}")
    if V < 2 or len(names) != V or len(sizes) != V or len(focal_px) != V:
        raise CalibrationError(f"expected 2 or more cameras with a name, size and focal each, got {V} views, "
                               f"{len(names)} names, {len(sizes)} sizes, {len(focal_px)} focals")
    ok = (conf >= min_confidence) & np.isfinite(px).all(-1)
    for v in range(V):
        seen = int((ok[v].sum(axis=1) >= 6).sum())
        if seen == 0:
            raise CalibrationError(f"{names[v]}: no person found in its {T} frames")
    for v in range(1, V):
        both = int(((ok[0].sum(axis=1) >= 6) & (ok[v].sum(axis=1) >= 6)).sum())
        if both < min_frames:
            raise CalibrationError(f"only {both} frames in which both {names[0]} and {names[v]} see the person "
                                   f"(need {min_frames}): the person must be in view of both cameras for longer")
    for v in range(V):
        ext = motion_extent(px[v], conf[v], min_confidence)
        if ext < min_motion:
            raise CalibrationError(f"{names[v]}: too little motion (the keypoints spread {ext:.2f} torso lengths, "
                                   f"need {min_motion:g}): the person should walk about and move their arms")

    groups = focal_groups(sizes, same_cameras)
    shared = same_cameras and len(set(groups.tolist())) < V
    if shared:
        refine_focal = True
        focal_px = [float(np.exp(np.mean(np.log([focal_px[u] for u in range(V) if groups[u] == groups[v]]))))
                    for v in range(V)]
    focal_sigma, focal_note = FOCAL_PRIOR_SIGMA, "focal lengths as given" + (", refined" if refine_focal else "")
    if focal_search:
        searched, depth_ratio = _searched_focal(px, conf, ok, sizes, names, focal_search, ransac_px, min_inlier_share,
                                                min_parallax_deg, f_scale_px, focal_px, groups)
        if searched is not None:
            focal_px, focal_sigma, refine_focal = searched, FOCAL_SEARCH_SIGMA, True
            focal_note = (f"focal lengths estimated (the person's distance from {names[0]} varies "
                          f"{depth_ratio:.2f}-fold)")
        else:
            focal_note = (f"focal lengths NOT estimated: the person's distance from {names[0]} varies only "
                          f"{depth_ratio:.2f}-fold (need {FOCAL_DEPTH_RATIO:g}; a longer focal and a farther person "
                          "fit alike): the given ones kept" + (", refined" if refine_focal else ""))
    if shared:
        focal_note += ", one shared by the cameras of each image size (same cameras)"
    Ks = [pinhole(f, *sizes[v]) for v, f in enumerate(focal_px)]
    Rs, ts, share, parallax = _initial_cameras_any_seed(px, conf, ok, Ks, names, sizes, ransac_px, min_inlier_share,
                                               min_parallax_deg)

    # The detector's left/right swaps, undone with this geometry over the whole take.
    if effectors_px is not None:
        from motion.capture.pose import left_right_of_views, swap_limb_points

        g = _group(names, Ks, Rs, ts, sizes)
        lr = left_right_of_views(g, effectors_px, effectors_conf, keypoints_px, keypoints_conf)
        px, conf = swap_limb_points(px, conf, lr.swapped)
        ok = (conf >= min_confidence) & np.isfinite(px).all(-1)
        swapped = lr.swapped
    else:
        swapped = np.zeros((V, T, 2), bool)
    n_limb = px.shape[2]
    extra = ADJUST_EXTRA_KEYPOINTS if extra_keypoints is None else tuple(extra_keypoints)
    if keypoints_px is not None and extra:
        epx, econf = _extra_keypoints(keypoints_px, keypoints_conf, swapped, extra)
        px, conf = np.concatenate([px, epx], axis=2), np.concatenate([conf, econf], axis=2)
        ok = (conf >= min_confidence) & np.isfinite(px).all(-1)

    frames = np.nonzero((ok[:, :, :n_limb].sum(axis=0) >= 2).sum(axis=1) >= 6)[0]
    if len(frames) > max_frames:
        frames = frames[np.linspace(0, len(frames) - 1, max_frames).round().astype(int)]
    soles = None
    if ADJUST_FLOOR if floor_term is None else floor_term:
        soles = [(p, 0) for p in FEET] + [(n_limb + i, SOLE_KIND[n]) for i, (n, _) in enumerate(extra)
                                          if n in SOLE_KIND and px.shape[2] > n_limb]
    Ks, Rs, ts, Xa, L, _, spread = _adjust(px[:, frames], conf[:, frames], ok[:, frames], Ks, Rs, ts, sizes,
                                           refine_focal, f_scale_px, max_nfev, focal_sigma, soles, groups,
                                           principal_sigma_px, spread=True)
    spread = np.r_[0.0, spread]
    loose = [f"{names[v]} {spread[v]:.1f}" for v in range(1, V) if spread[v] > MAX_ROTATION_SPREAD_DEG]
    spread_note = ("" if not loose else
                   f"the take determines the rotations against {names[0]} only to {', '.join(loose)} deg (1 sd; "
                   f"more than {MAX_ROTATION_SPREAD_DEG:g}) against the detector's error: a person in one place, or two "
                   "views, show each camera's orbit about them only through the body's own depth; film a walk "
                   "through the space the cameras see, or add a camera")
    if refine_focal:
        _check_focal_determined(Ks, sizes, names)
    Xa, px, conf, ok = Xa[:, :n_limb], px[:, :, :n_limb], conf[:, :, :n_limb], ok[:, :, :n_limb]
    bones = np.array(PERSON_BONES)
    stretch = float(np.nanmedian(np.abs(np.linalg.norm(Xa[:, bones[:, 0]] - Xa[:, bones[:, 1]], axis=-1) / L - 1)))
    if not stretch <= max_bone_stretch:
        raise CalibrationError(f"{', '.join(names)}: no one body fits the views (its bones stretch {stretch:.0%} "
                               f"median from frame to frame, more than {max_bone_stretch:.0%}): the videos do not show "
                               "the same person at the same moments (different scenes, or unsynchronised: run tools.sync)")

    # Metric scale.
    c0, c1 = -Rs[0].T @ ts[0], -Rs[1].T @ ts[1]
    base = float(np.linalg.norm(c1 - c0))
    feet = Xa[:, list(FEET)]
    if baseline_m is not None:
        s = baseline_m / base
        scale_note = f"scale from the baseline {names[0]}-{names[1]} = {baseline_m:g} m"
    else:
        from motion.body.scaling import estimate_actor_head_height

        R_w, t_w = world_from_feet(feet, stance_height=0.0, forward_camera=_toward_cameras(Rs, ts, feet))
        if require_upright:
            _check_upright(Xa @ R_w.T, (0.0, 1.0, 0.0), height_m)
        head = Xa[:, HEAD] @ R_w.T + t_w
        stature, why = None, "no silhouette"
        if head_top_px is not None and keypoints_px is not None:
            from motion.capture.pose import KEYPOINT_NAMES

            upright = _group(names, Ks, [R @ R_w.T for R in Rs], [t - R @ R_w.T @ t_w for R, t in zip(Rs, ts)], sizes)
            sole = [KEYPOINT_NAMES.index(k) for k in SOLE_KEYPOINTS]
            kconf = np.nan_to_num(np.asarray(keypoints_conf, np.float64)[:, frames][..., sole])
            # The take's rate over the frames used (every frame, or max_frames of them spread over it).
            rate = None if rate_hz is None else rate_hz * (len(frames) - 1) / max(frames[-1] - frames[0], 1)
            stature = stature_from_silhouette(upright, np.asarray(head_top_px, np.float64)[:, frames], head,
                                              np.asarray(keypoints_px, np.float64)[:, frames][..., sole, :],
                                              np.where(kconf >= min_confidence, kconf, 0.0), rate)
            why = "too few frames with the silhouette's top or planted soles"
        if stature is not None:
            s = (height_m - SOLE_KEYPOINT_ABOVE_FLOOR_M) / (stature.top - stature.floor)
            ears = np.nanmedian(head[:, 1]) * s + SOLE_KEYPOINT_ABOVE_FLOOR_M - stature.floor * s
            scale_note = (f"scale from the person's height {height_m:g} m as the top of the head (the silhouette in "
                          f"{stature.views} views, {stature.frames} frames) above the floor under the planted soles "
                          f"(their lowest keypoint + {SOLE_KEYPOINT_ABOVE_FLOOR_M * 1000:.0f} mm); the ears' median "
                          f"height {ears / height_m:.2f} of it")
        else:
            ok_h = np.isfinite(head).all(axis=1)
            h_unit = estimate_actor_head_height(np.where(ok_h[:, None], head, 0.0), ok_h, min_samples=10)
            s = HEAD_ABOVE_ANKLES_OF_STATURE * height_m / h_unit
            scale_note = (f"scale from the person's height {height_m:g} m by the ear rule ({why}): head "
                          f"{h_unit * s:.3f} m above the planted ankles, {HEAD_ABOVE_ANKLES_OF_STATURE:g} of the stature")
    ts = [t * s for t in ts]
    Xa, feet, L = Xa * s, feet * s, L * s

    # The world from the planted feet: +Z the direction of travel, else toward the cameras.
    try:
        R_w, t_w = world_from_feet(feet)
        world_note = "world from the planted feet, +Z the direction of travel"
    except CalibrationError:
        R_w, t_w = world_from_feet(feet, forward_camera=_toward_cameras(Rs, ts, feet))
        world_note = "world from the planted feet, +Z toward the cameras (the person does not travel)"
    # provisional -> world: X_w = R_w X + t_w, so world -> camera v: R_v R_w^T, t_v - R_v R_w^T t_w.
    Rs = [R @ R_w.T for R in Rs]
    ts = [t - R @ t_w for R, t in zip(Rs, ts)]
    Xw = Xa @ R_w.T + t_w
    group = _group(names, Ks, Rs, ts, sizes)
    rep = median_reprojection_px(group, np.where(ok[:, frames, :, None], px[:, frames], np.nan),
                                 conf[:, frames] * ok[:, frames])
    errs = np.linalg.norm(group.project(Xw) - px[:, frames], axis=-1)
    group = replace(group, rms=float(np.sqrt(np.nanmean(np.where(ok[:, frames], errs, np.nan) ** 2))))
    return PersonCalibration(group, rep, Xw, frames, share, parallax, scale_note, world_note, L, stretch, focal_note,
                             spread, spread_note)


class Posture(NamedTuple):
    knee_bend_deg: np.ndarray   # (T,) the more bent knee's angle from straight (NaN: a leg unseen)
    trunk_lean_deg: np.ndarray  # (T,) the trunk's angle from the vertical (NaN: unseen)
    upright: np.ndarray         # (T,) bool: both knees within UPRIGHT_KNEE_DEG, the trunk within UPRIGHT_TRUNK_DEG


def posture(points: np.ndarray, up=(0.0, 1.0, 0.0)) -> Posture:
    """How upright the person stands in each frame of limb points (T, 13, 3) (motion.capture.pose.limb_points'
    order; any scale), `up` the vertical in their frame: the knees' bend, the trunk's lean, and which frames
    are upright (see UPRIGHT_KNEE_DEG). Geometry alone: a frame with a leg or the trunk unseen is not upright."""
    P = np.asarray(points, np.float64)
    up = np.asarray(up, np.float64) / np.linalg.norm(up)

    def angle(a, b):
        cos = np.sum(a * b, axis=-1) / (np.linalg.norm(a, axis=-1) * np.linalg.norm(b, axis=-1))
        return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))

    with np.errstate(invalid="ignore", divide="ignore"):
        bends = [180.0 - angle(P[:, h] - P[:, k], P[:, a] - P[:, k]) for h, k, a in _LEGS]
        knee = np.maximum(*bends)               # NaN where either leg is unseen
        trunk = P[:, list(_SHOULDERS)].mean(axis=1) - P[:, list(_HIPS)].mean(axis=1)
        lean = angle(trunk, up[None])
        upright = (knee <= UPRIGHT_KNEE_DEG) & (lean <= UPRIGHT_TRUNK_DEG)
    return Posture(knee, lean, upright)


def _check_upright(points: np.ndarray, up, height_m: float) -> None:
    """CalibrationError unless the person stands upright in MIN_UPRIGHT_FRAMES frames (posture): the
    stature measured is the height they stand at in the take, so a take with no upright moment scales
    them small (the dance render: -7.3 % with the true cameras)."""
    p = posture(points, up)
    n = int(p.upright.sum())
    if n >= MIN_UPRIGHT_FRAMES:
        return
    straightest = np.nanmin(p.knee_bend_deg) if np.isfinite(p.knee_bend_deg).any() else np.nan
    leg = (f"at the straightest the knees bend {straightest:.0f} deg" if np.isfinite(straightest)
           else "the legs are not seen")
    raise CalibrationError(
        f"--height {height_m:g}: the person is never upright in the take ({n} of {len(p.upright)} frames with both "
        f"knees within {UPRIGHT_KNEE_DEG:g} deg of straight and the trunk within {UPRIGHT_TRUNK_DEG:g} deg of the "
        f"vertical, need {MIN_UPRIGHT_FRAMES}; {leg}): the height they stand at here is not their height, and the "
        "scale from it would be several % small. Give --baseline (the distance between the first two cameras, "
        "a tape) instead, or film a moment of the person standing or walking upright in the take")


class Stature(NamedTuple):
    top: float          # the upright top of the head's height (the group's units and frame, +Y up)
    floor: float        # the planted soles' lowest keypoint's height (same), SOLE_KEYPOINT_ABOVE_FLOOR_M above the floor
    frames: int         # frames with a top in at least one view and a head
    views: int          # views with a top in at least MIN_STATURE_FRAMES of them


def head_top_heights(group: CameraGroup, head_top_px: np.ndarray, head: np.ndarray) -> np.ndarray:
    """(V, T) height (Y, the group's frame, +Y up) of each view's silhouette top brought to the
    head's vertical: the ray through the top pixel (head_top_px (V, T, 2), NaN none) where it passes
    closest to the vertical line through the triangulated head (head (T, 3)). A camera looking down
    by a reads a round head r across r (1 / cos a - 1) high (under 2 mm at 12 degrees, r 0.1 m); a
    top off the head's vertical by d, d tan a high or low by the side it is on, which views around
    the person cancel. NaN where the top, the head or the ray (horizontal) is missing."""
    tops = np.asarray(head_top_px, np.float64)
    head = np.asarray(head, np.float64)
    out = np.full(tops.shape[:2], np.nan)
    for v, cam in enumerate(group.cameras):
        n = cam.normalise(tops[v])
        d = np.c_[n, np.ones(len(n))] @ cam.R          # rays in the group's frame (R^T x, row-wise)
        c = cam.centre()
        hv = head - c
        dh = d[:, [0, 2]]
        lam = np.sum(hv[:, [0, 2]] * dh, axis=1) / np.maximum(np.sum(dh ** 2, axis=1), 1e-12)
        y = c[1] + lam * d[:, 1]
        ok = np.isfinite(tops[v]).all(axis=1) & np.isfinite(head).all(axis=1) & (lam > 0)
        out[v] = np.where(ok, y, np.nan)
    return out


def _planted_height(track: np.ndarray, stance_fraction: float = 0.4) -> float:
    """The median height (Y) of a (T, 3) point over its slowest stance_fraction of frames (planted)."""
    speed = np.full(len(track), np.nan)
    d = np.linalg.norm(np.diff(track, axis=0), axis=1)
    speed[1:] = d
    speed[:-1] = np.fmin(speed[:-1], d)
    ok = np.isfinite(speed) & np.isfinite(track).all(axis=1)
    if ok.sum() < 3:
        return np.nan
    return float(np.median(track[ok & (speed <= np.quantile(speed[ok], stance_fraction)), 1]))


def stature_from_silhouette(group: CameraGroup, head_top_px: np.ndarray, head: np.ndarray, sole_px: np.ndarray,
                            sole_conf: np.ndarray, rate_hz: float | None = None,
                            max_reprojection_px: float = 15.0) -> Stature | None:
    """The person's upright top of the head and the floor under their planted soles, in the group's
    frame (+Y up; any scale): the stature is SOLE_KEYPOINT_ABOVE_FLOOR_M (metres) plus their difference.

    head_top_px (V, T, 2): each view's silhouette top (motion.capture.pose.head_top_px; NaN none);
    head (T, 3) the head (the ears' midpoint) triangulated; sole_px (V, T, 4, 2), sole_conf (V, T, 4)
    the SOLE_KEYPOINTS. The top: each frame's median over the views of head_top_heights, its upright
    height over the take as the head's (motion.body.scaling.estimate_actor_head_height at rate_hz:
    the top of the bob near its mode, where a walker's head is at mid-stance); the floor: the lowest
    of the four sole keypoints' planted heights (each triangulated, its slowest 40 % of frames). None
    when fewer than MIN_STATURE_FRAMES frames have a top or no sole keypoint is planted."""
    from motion.body.scaling import ScalingError, estimate_actor_head_height

    heights = head_top_heights(group, head_top_px, head)
    seen = np.isfinite(heights)
    per_frame = np.full(heights.shape[1], np.nan)
    any_view = seen.any(axis=0)
    per_frame[any_view] = np.nanmedian(heights[:, any_view], axis=0)
    if any_view.sum() < MIN_STATURE_FRAMES:
        return None
    sole_conf = np.asarray(sole_conf, np.float64)
    soles = group.triangulate(np.asarray(sole_px, np.float64), np.where(np.isfinite(sole_conf), sole_conf, 0.0),
                              max_reprojection_px=max_reprojection_px).points
    floor = np.nanmin([_planted_height(soles[:, k]) for k in range(soles.shape[1])] + [np.inf])
    if not np.isfinite(floor):
        return None
    try:
        top = estimate_actor_head_height(np.c_[np.zeros(len(per_frame)), per_frame, np.zeros(len(per_frame))],
                                         any_view, min_samples=MIN_STATURE_FRAMES, rate_hz=rate_hz)
    except ScalingError:
        return None
    return Stature(top, float(floor), int(any_view.sum()), int((seen.sum(axis=1) >= MIN_STATURE_FRAMES).sum()))


def _toward_cameras(Rs, ts, feet) -> np.ndarray:
    """The direction from the feet's mean to the cameras' mean (provisional frame)."""
    centres = np.stack([-R.T @ t for R, t in zip(Rs, ts)])
    return centres.mean(axis=0) - np.nanmean(feet.reshape(-1, 3), axis=0)
