"""Markerless 2D body keypoints in one camera's images: MediaPipe Pose -> the five end-effectors.

This module owns the mapping from a body-keypoint detector to the conventions' end-effectors
(``design/CONVENTIONS.md``, "Markerless"): Head = the midpoint of the two ears, hands = the
wrists, feet = the ankles, left and right being the person's own (MediaPipe's ``LEFT_*`` are the
person's left). A keypoint whose visibility is below `min_visibility`, or which lies outside the
image, is a missing sample: NaN pixels, never zero, with a reason code (`MISSING_REASONS`).

The detector is MediaPipe's legacy ``solutions.pose`` at ``model_complexity=1`` — the one model
shipped inside the mediapipe 0.10.21 wheel (complexities 0 and 2 download their model at run
time, which this project never does). In video mode (the default) it tracks one person from frame
to frame, so each camera needs its own `PoseDetector`.

Two people in view: MediaPipe Pose finds one person, and once it has one it keeps tracking that
one. When it loses the track it detects again and may pick up someone else. The detector
therefore keeps the tracked person's torso centre: a detection whose torso centre is farther than
`max_jump` torso lengths from the last accepted one is taken for another person — its effectors
are missing (reason `other_person`) — until the same new position has been seen for
`reacquire_frames` frames in a row (then it is the subject who really moved, or the subject is
gone and the new person is all there is).

The top of the head (`head_top_px`, with `PoseDetector(segmentation=True)`): the topmost point of
MediaPipe's person segmentation mask above the head's landmarks, what a stature is measured from
(motion.capture.self_calibration.stature_from_silhouette).

`detect_images` runs a detector over a sequence of images; `detect_video` over a video file (the
one reader of files here, kept so that benchmarks and tools share the loop that nodes run frame by
frame).

Two views of one instant: `triangulate_pose_views` undoes single-view left/right label swaps
(motion.capture.multiview.resolve_left_right, each limb decided whole over `limb_points`: LIMB_LEFT_RIGHT;
over a clip `left_right_of_views`) and triangulates the effectors (motion.capture.multiview's
confidence-weighted DLT, with an epipolar check); the head, hands, shoulders, elbows and knees can hold the
body's bone lengths (a limb's point the reprojection gate drops placed by them and judged), over a take its own (`take_holding_bone_lengths`), live each bone's from its first frames
(`BoneLengthHold`); over a take of two views, a head, foot, hip or knee the gates refused is let back in
where its track and bones say it is right (`rescued_by_track`, `take_rescued_by_track`), and a hand one view puts
on the other arm is refused (`hands_on_other_hand`: status "on the other hand");
`LivePoseTriangulation` carries all of it from frame to frame; `PAIR_STATUS` names why an effector is not
triangulated (which view did not see it and why, no partner frame, epipolar, reprojection).
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Iterable, Sequence

import cv2
import numpy as np

# MediaPipe Pose landmark indices (mediapipe.solutions.pose.PoseLandmark) of the keypoints kept.
KEYPOINTS = {
    "nose": 0, "left_ear": 7, "right_ear": 8,
    "left_shoulder": 11, "right_shoulder": 12, "left_elbow": 13, "right_elbow": 14,
    "left_wrist": 15, "right_wrist": 16, "left_hip": 23, "right_hip": 24,
    "left_knee": 25, "right_knee": 26, "left_ankle": 27, "right_ankle": 28,
    "left_heel": 29, "right_heel": 30, "left_foot_index": 31, "right_foot_index": 32,
}
KEYPOINT_NAMES = tuple(KEYPOINTS)
_MP_INDEX = np.array(list(KEYPOINTS.values()))
_K = {n: i for i, n in enumerate(KEYPOINT_NAMES)}
# Head, LeftHand, RightHand, LeftFoot, RightFoot as pairs of keypoints (averaged) or single ones.
EFFECTOR_KEYPOINTS = (("left_ear", "right_ear"), ("left_wrist",), ("right_wrist",), ("left_ankle",),
                      ("right_ankle",))

# Why an effector (or keypoint) is missing, by code in `effectors_reason` / `keypoints_reason`.
# other_person: the view sees someone, but not the actor (a jump to another person, or, with several
# people found, the actor lost in that view); ambiguous: more than one person could be the actor
# (motion.capture.people.ActorFollower).
OK, NO_PERSON, LOW_CONFIDENCE, OUTSIDE_IMAGE, OTHER_PERSON, AMBIGUOUS = 0, 1, 2, 3, 4, 5
MISSING_REASONS = ("ok", "no_person", "low_confidence", "outside_image", "other_person", "ambiguous")


@dataclass
class PoseResult:
    """One image's detection. Pixels are (x, y), NaN where missing; confidences 0..1 (0: no person)."""

    effectors_px: np.ndarray       # (5, 2) Head, LeftHand, RightHand, LeftFoot, RightFoot
    effectors_conf: np.ndarray     # (5,)   visibility; the head's is the smaller of the ears'
    effectors_reason: np.ndarray   # (5,)   uint8 code into MISSING_REASONS
    keypoints_px: np.ndarray       # (K, 2) KEYPOINT_NAMES order
    keypoints_conf: np.ndarray     # (K,)
    keypoints_reason: np.ndarray   # (K,)   uint8
    person: bool                   # a person was detected (even if taken for another one)
    keypoint_names: tuple = KEYPOINT_NAMES
    box: np.ndarray | None = None  # (4,) x0, y0, x1, y1 px of the detector's whole body (PeopleDetector)
    head_top_px: np.ndarray | None = None  # (2,) the silhouette's top above the head (segmentation), NaN none

    @property
    def found(self) -> np.ndarray:
        """(5,) bool: the effector was measured."""
        return self.effectors_reason == OK


def empty_result(reason: int = NO_PERSON) -> PoseResult:
    """A result with every effector and keypoint missing for `reason`."""
    k = len(KEYPOINT_NAMES)
    return PoseResult(np.full((5, 2), np.nan), np.zeros(5, np.float32), np.full(5, reason, np.uint8),
                      np.full((k, 2), np.nan), np.zeros(k, np.float32), np.full(k, reason, np.uint8), False)


def effectors_from_keypoints(px: np.ndarray, conf: np.ndarray, width: int, height: int,
                             min_visibility: float) -> PoseResult:
    """The five effectors of one image from its keypoints (K, 2) px and visibilities (K,).

    Pure: the mapping of the conventions, the visibility threshold and the image bounds.
    """
    px = np.array(px, dtype=np.float64).reshape(len(KEYPOINT_NAMES), 2)
    conf = np.nan_to_num(np.asarray(conf, dtype=np.float32).reshape(-1), nan=0.0)
    inside = np.isfinite(px).all(axis=1) & (px[:, 0] >= 0) & (px[:, 0] <= width - 1) \
        & (px[:, 1] >= 0) & (px[:, 1] <= height - 1)
    kreason = np.where(conf < min_visibility, LOW_CONFIDENCE, np.where(inside, OK, OUTSIDE_IMAGE)).astype(np.uint8)
    return result_from_keypoints(px, conf, kreason)


def result_from_keypoints(keypoints_px, keypoints_conf, keypoints_reason) -> PoseResult:
    """The five effectors of keypoints already judged (K, 2) px, (K,) confidences, (K,) MISSING_REASONS:
    what `effectors_from_keypoints` returns after its threshold (and what a CameraKeypoints' people carry)."""
    kreason = np.asarray(keypoints_reason, np.uint8).reshape(-1)
    conf = np.nan_to_num(np.asarray(keypoints_conf, dtype=np.float32).reshape(-1), nan=0.0)
    kpx = np.where((kreason == OK)[:, None], np.asarray(keypoints_px, np.float64).reshape(-1, 2), np.nan)
    epx = np.full((5, 2), np.nan)
    econf = np.zeros(5, np.float32)
    ereason = np.zeros(5, np.uint8)
    for e, names in enumerate(EFFECTOR_KEYPOINTS):
        idx = [_K[n] for n in names]
        econf[e] = conf[idx].min()
        bad = kreason[idx][kreason[idx] != OK]
        # A head with one ear hidden is missing: one ear alone is a few cm off the head's centre.
        ereason[e] = bad.max() if len(bad) else OK
        if ereason[e] == OK:
            epx[e] = kpx[idx].mean(axis=0)
    return PoseResult(epx, econf, ereason, kpx, conf, kreason, True)


def torso_centre_and_size(px: np.ndarray) -> tuple[np.ndarray, float]:
    """Centre of shoulders and hips and the torso length (shoulder to hip midpoints), px; NaN when
    any of the four is missing."""
    s = px[[_K["left_shoulder"], _K["right_shoulder"]]]
    h = px[[_K["left_hip"], _K["right_hip"]]]
    if not (np.isfinite(s).all() and np.isfinite(h).all()):
        return np.full(2, np.nan), float("nan")
    sm, hm = s.mean(axis=0), h.mean(axis=0)
    return 0.5 * (sm + hm), float(np.linalg.norm(sm - hm))


class PersonContinuity:
    """Keeps one person across frames: a detection far from the last accepted one is another person.

    `check(raw_px)` (raw keypoints, before the visibility threshold) returns True when the
    detection is the tracked person. Pure state machine, no detector inside (tested on its own).
    """

    def __init__(self, max_jump: float = 1.5, reacquire_frames: int = 5):
        if not max_jump > 0:
            raise ValueError(f"max_jump must be > 0 (torso lengths), got {max_jump}")
        if reacquire_frames < 1:
            raise ValueError(f"reacquire_frames must be >= 1, got {reacquire_frames}")
        self.max_jump, self.reacquire_frames = float(max_jump), int(reacquire_frames)
        self.reset()

    def reset(self) -> None:
        self.centre = None          # the tracked person's torso centre (px)
        self.size = float("nan")
        self.candidate = None       # a far-away detection seen in the last frames
        self.candidate_frames = 0
        self.switches = 0           # times a new person was accepted after a jump

    def check(self, raw_px: np.ndarray) -> bool:
        centre, size = torso_centre_and_size(raw_px)
        if not np.isfinite(size) or size <= 0:
            return True   # no torso to compare: nothing to say against it
        if self.centre is None or np.linalg.norm(centre - self.centre) <= self.max_jump * max(size, self.size):
            self.centre, self.size = centre, size
            self.candidate, self.candidate_frames = None, 0
            return True
        if self.candidate is not None and np.linalg.norm(centre - self.candidate) <= self.max_jump * size:
            self.candidate_frames += 1
        else:
            self.candidate_frames = 1
        self.candidate = centre
        if self.candidate_frames >= self.reacquire_frames:
            self.centre, self.size = centre, size
            self.candidate, self.candidate_frames = None, 0
            self.switches += 1
            return True
        return False

    def lost(self) -> None:
        """No person in this frame: the next detection is compared with the last accepted one."""
        self.candidate, self.candidate_frames = None, 0


def mediapipe_pose(what: str = "the pose detector"):
    """mediapipe's legacy ``solutions.pose`` module; ImportError saying how to get it."""
    try:
        from mediapipe.python.solutions import pose as mp_pose
    except ImportError as e:  # the optional dependency: say how to get it
        raise ImportError(f"{what} needs mediapipe 0.10.21 (pip install -e '.[pose]'): {e}") from None
    return mp_pose


def bgr_image(image_bgr) -> np.ndarray:
    """The image as a BGR uint8 (H, W, 3) array; ValueError saying what it is otherwise."""
    img = np.asarray(image_bgr)
    if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
        raise ValueError(f"expected a BGR uint8 image (H, W, 3), got {img.dtype} {img.shape}")
    return img


class MediaPipeHolder:
    """Owns a MediaPipe Pose graph (`_pose`): closed by `close` or at the end of a with block."""

    _pose = None

    def close(self) -> None:
        if self._pose is not None:
            self._pose.close()
            self._pose = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


# MediaPipe's head landmarks (nose, eyes, ears, mouth): the columns the silhouette's top is looked for in.
HEAD_LANDMARKS = tuple(range(11))
# The segmentation mask's level taken for the person's outline. The mask runs soft at thin hair:
# at 0.5 the top of the walk render's hair buns read 0.8-6.6 px below the outline the rendered
# background gives (the view from behind the worst), at 0.1 -0.6 to +1.8 px (bench/height.py, the walk).
SILHOUETTE_LEVEL = 0.1


def head_top_px(mask: np.ndarray, landmarks_px: np.ndarray, level: float = SILHOUETTE_LEVEL) -> np.ndarray:
    """(2,) x, y px of the top of the person's silhouette above the head: the highest row where the
    segmentation `mask` (H, W, 0..1) reaches `level` in the columns of the head's landmarks (MediaPipe's
    33, (33, 2) px; HEAD_LANDMARKS) widened by the head's width on each side, to a fraction of a pixel
    (the crossing of `level` between that row and the one above), x the mean of the columns that reach
    it there. NaN when the head's landmarks are not all finite or the mask does not reach there."""
    m = np.asarray(mask, np.float32)
    head = np.asarray(landmarks_px, np.float64)[list(HEAD_LANDMARKS), :2]
    none = np.full(2, np.nan)
    if m.ndim != 2 or not np.isfinite(head).all():
        return none
    x0, x1 = head[:, 0].min(), head[:, 0].max()
    wide = max(x1 - x0, 5.0)
    c0, c1 = int(max(0, np.floor(x0 - wide))), int(min(m.shape[1] - 1, np.ceil(x1 + wide)))
    if c1 < c0:
        return none
    band = m[:, c0:c1 + 1] >= level
    hit = band.any(axis=0)
    if not hit.any():
        return none
    rows = np.where(hit, band.argmax(axis=0), m.shape[0])
    y = int(rows.min())
    cols = np.nonzero(rows == y)[0] + c0
    if y == 0:
        return np.array([cols.mean(), 0.0])
    above, at = m[y - 1, cols], m[y, cols]
    frac = np.where(at > above, (level - above) / np.maximum(at - above, 1e-6), 1.0)
    return np.array([cols.mean(), float(np.min(y - 1 + frac))])


def landmarks_box(landmarks_px: np.ndarray, width: int, height: int) -> np.ndarray:
    """(4,) x0, y0, x1, y1 px: the extent of all a detection's landmarks (L, 2), inside the image."""
    lo = np.clip(np.min(landmarks_px, axis=0), 0, [width - 1, height - 1])
    hi = np.clip(np.max(landmarks_px, axis=0), 0, [width - 1, height - 1])
    return np.r_[lo, hi]


class PoseDetector(MediaPipeHolder):
    """MediaPipe Pose (legacy solutions API, model_complexity=1) on BGR images of one camera.

    min_visibility: keypoints below it are missing. video: track from frame to frame (one
    detector per camera); False treats every image on its own. smooth: MediaPipe's own temporal
    smoothing — off by default, because its lag depends on each view's image motion, so the two
    views of one instant would be smoothed differently (the pipeline filters in 3D instead).
    max_jump / reacquire_frames: see `PersonContinuity` (max_jump <= 0 turns it off). segmentation:
    MediaPipe's person mask too, each result's `head_top_px` from it (`head_top_px`).
    """

    def __init__(self, min_visibility: float = 0.5, video: bool = True, smooth: bool = False,
                 min_detection_confidence: float = 0.5, min_tracking_confidence: float = 0.5,
                 max_jump: float = 1.5, reacquire_frames: int = 5, segmentation: bool = False):
        if not 0.0 <= min_visibility <= 1.0:
            raise ValueError(f"min_visibility must be in 0..1, got {min_visibility}")
        mp_pose = mediapipe_pose()
        self.min_visibility = float(min_visibility)
        self.segmentation = bool(segmentation)
        # model_complexity=1 only: its model ships in the wheel; 0 and 2 would download theirs.
        self._pose = mp_pose.Pose(static_image_mode=not video, model_complexity=1, smooth_landmarks=smooth,
                                  enable_segmentation=self.segmentation, min_detection_confidence=min_detection_confidence,
                                  min_tracking_confidence=min_tracking_confidence)
        self.continuity = PersonContinuity(max_jump, reacquire_frames) if max_jump > 0 else None
        self.frames = 0

    def detect(self, image_bgr: np.ndarray) -> PoseResult:
        """The person's keypoints and five effectors in one BGR uint8 image (H, W, 3)."""
        img = bgr_image(image_bgr)
        h, w = img.shape[:2]
        self.frames += 1
        out = self._pose.process(cv2.cvtColor(img, cv2.COLOR_BGR2RGB))
        if out.pose_landmarks is None:
            if self.continuity is not None:
                self.continuity.lost()
            return empty_result(NO_PERSON)
        every, raw, vis = landmarks_px(out.pose_landmarks.landmark, w, h)
        if self.continuity is not None and not self.continuity.check(raw):
            r = empty_result(OTHER_PERSON)
            r.person = True
            return r
        r = effectors_from_keypoints(raw, vis, w, h, self.min_visibility)
        r.box = landmarks_box(every, w, h)
        if self.segmentation and out.segmentation_mask is not None:
            r.head_top_px = head_top_px(out.segmentation_mask, every)
        return r


def landmarks_px(lm, width: int, height: int, x0: float = 0.0, y0: float = 0.0):
    """MediaPipe's normalised landmarks of an image (or of a crop `width` x `height` px at x0, y0 of
    a larger one) in pixels: every landmark (33, 2), the project's keypoints (K, 2) and their
    visibilities (K,) (KEYPOINT_NAMES)."""
    every = np.array([(p.x * width + x0, p.y * height + y0) for p in lm], dtype=np.float64)
    return every, every[_MP_INDEX], np.array([lm[i].visibility for i in _MP_INDEX], dtype=np.float32)


@dataclass
class PoseTrack:
    """Detections over a sequence of N images, stacked (same fields as PoseResult, plus N)."""

    effectors_px: np.ndarray      # (N, 5, 2)
    effectors_conf: np.ndarray    # (N, 5)
    effectors_reason: np.ndarray  # (N, 5)
    keypoints_px: np.ndarray      # (N, K, 2)
    keypoints_conf: np.ndarray    # (N, K)
    person: np.ndarray            # (N,)
    image_size: tuple = (0, 0)    # (width, height)
    keypoint_names: tuple = KEYPOINT_NAMES
    head_top_px: np.ndarray | None = None  # (N, 2) PoseResult.head_top_px (NaN none); None: no segmentation

    def __len__(self) -> int:
        return len(self.person)


def stack_tracks(tracks: Sequence[PoseTrack], keypoints: Sequence[str] = ("nose",), frames: int | None = None):
    """Several cameras' tracks of one take stacked for multi-view use (motion.capture.multiview).

    Returns (effector pixels (V, T, 5, 2), NaN where missing; their confidences (V, T, 5), 0 where
    missing; the named keypoints' pixels (V, T, K, 2); their confidences (V, T, K), 0 where
    missing), T = `frames` or the shortest track's length.
    """
    T = min(len(t) for t in tracks) if frames is None else int(frames)
    idx = [KEYPOINT_NAMES.index(k) for k in keypoints]
    px = np.stack([t.effectors_px[:T] for t in tracks])
    conf = np.where(np.isfinite(px).all(-1), np.stack([t.effectors_conf[:T] for t in tracks]), 0.0)
    kpx = np.stack([t.keypoints_px[:T][:, idx] for t in tracks])
    kconf = np.where(np.isfinite(kpx).all(-1), np.stack([t.keypoints_conf[:T][:, idx] for t in tracks]), 0.0)
    return px, conf, kpx, kconf


def detect_images(images: Iterable[np.ndarray], detector: PoseDetector | None = None,
                  max_frames: int = 0, **detector_kw) -> PoseTrack:
    """Runs one detector (a new one from `detector_kw` when None, closed at the end) over images."""
    own = detector is None
    det = PoseDetector(**detector_kw) if own else detector
    rows, size = [], (0, 0)
    try:
        for i, img in enumerate(images):
            if max_frames > 0 and i >= max_frames:
                break
            size = (img.shape[1], img.shape[0])
            rows.append(det.detect(img))
    finally:
        if own:
            det.close()
    k = len(KEYPOINT_NAMES)
    if not rows:
        return PoseTrack(np.empty((0, 5, 2)), np.empty((0, 5), np.float32), np.empty((0, 5), np.uint8),
                         np.empty((0, k, 2)), np.empty((0, k), np.float32), np.empty(0, bool), size)
    tops = None
    if getattr(det, "segmentation", False):
        tops = np.stack([np.full(2, np.nan) if r.head_top_px is None else r.head_top_px for r in rows])
    return PoseTrack(np.stack([r.effectors_px for r in rows]), np.stack([r.effectors_conf for r in rows]),
                     np.stack([r.effectors_reason for r in rows]), np.stack([r.keypoints_px for r in rows]),
                     np.stack([r.keypoints_conf for r in rows]), np.array([r.person for r in rows]), size,
                     head_top_px=tops)


def detect_video(path: str, detector: PoseDetector | None = None, max_frames: int = 0,
                 **detector_kw) -> PoseTrack:
    """`detect_images` over a video file's frames; ValueError naming the file when it cannot be read."""
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise ValueError(f"{path}: cannot be opened as a video")

    def frames():
        try:
            while True:
                ok, img = cap.read()
                if not ok:
                    return
                yield img
        finally:
            cap.release()

    track = detect_images(frames(), detector, max_frames, **detector_kw)
    if not len(track):
        raise ValueError(f"{path}: no frame could be read")
    return track


# Why an effector of a pair is not triangulated (PoseDetections.status), in the order checked: each
# view's MISSING_REASONS but ok, the left's then the right's, then the pair's own.
PAIR_STATUS = ("ok", *(f"{side}: {why.replace('_', ' ')}" for side in ("left", "right") for why in MISSING_REASONS[1:]),
               "no partner frame", "off epipolar line", "reprojection error", "on the other hand")
_VIEW_CODES = len(MISSING_REASONS) - 1
NO_PARTNER, OFF_EPIPOLAR, REPROJECTION = 1 + 2 * _VIEW_CODES, 2 + 2 * _VIEW_CODES, 3 + 2 * _VIEW_CODES
# A hand a view put on the other arm over a take (`hands_on_other_hand`; motion.capture.take.triangulate_take).
OTHER_HAND = 4 + 2 * _VIEW_CODES


def pair_status(left_reason: np.ndarray, right_reason: np.ndarray, off_epipolar: np.ndarray,
                bad_reprojection: np.ndarray) -> np.ndarray:
    """(…, 5) uint8 PAIR_STATUS codes from each view's MISSING_REASONS codes and the 3D checks:
    the left view's reason first, then the right's, then the epipolar and reprojection tests."""
    lr, rr = np.asarray(left_reason), np.asarray(right_reason)
    return np.select([lr != OK, rr != OK, off_epipolar, bad_reprojection],
                     [lr.astype(int), _VIEW_CODES + rr.astype(int), OFF_EPIPOLAR, REPROJECTION], OK).astype(np.uint8)


def status_counts(status: np.ndarray) -> dict:
    """{effector: {reason: frames}} over (N, 5) PAIR_STATUS codes (only reasons that occur, and ok)."""
    from motion.body.model import EFFECTORS

    s = np.asarray(status).reshape(-1, 5)
    return {e: {PAIR_STATUS[c]: int((s[:, i] == c).sum()) for c in range(len(PAIR_STATUS))
                if c == OK or (s[:, i] == c).any()} for i, e in enumerate(EFFECTORS)}


# Keypoint chains a left/right swap of the hands or the feet carries with it (for drawing and for
# later stages: a detector that mirrors the labels mirrors the whole limb).
# The feet's chain ends in the heels and toes (the foot's own keypoints go where its ankle goes).
_SWAP_CHAINS = ((("left_shoulder", "right_shoulder"), ("left_elbow", "right_elbow"), ("left_wrist", "right_wrist")),
                (("left_hip", "right_hip"), ("left_knee", "right_knee"), ("left_ankle", "right_ankle"),
                 ("left_heel", "right_heel"), ("left_foot_index", "right_foot_index")))

# The left/right decision sees each limb whole: the effector pair and the rest of its chain. In two
# views a crossed pair of ankles can happen to fit the epipolar geometry better than the right one
# (on the demo's cam02 + cam03, frames 71-99: both feet near each other, each ankle detected
# 15-25 px off); that a crossed hip, knee and ankle all fit is unlikely. The chain's keypoints weigh
# LIMB_KEYPOINT_WEIGHT of an effector in the geometry, so that where a detector crosses the ankles
# alone (its knees and hips right) the ankles still decide. Chosen on the tuning pairs cam01 + cam02
# and cam03 + cam04 (0.1-0.5 alike there); bench/RESULTS.md "Markerless video".
LIMB_KEYPOINT_WEIGHT = 0.3
_LIMB_KEYPOINTS = [k for chain in _SWAP_CHAINS for pair in chain[:2] for k in pair]   # shoulders, elbows, hips, knees
# resolve_left_right's swap groups over `limb_points`: the hands with the shoulders and elbows, the
# feet with the hips and knees.
LIMB_SWAP_GROUPS = (((1, 2), (5, 6), (7, 8)), ((3, 4), (9, 10), (11, 12)))
# A view's limb is taken as swapped only where that earns 5 cm a frame: MediaPipe's labels are right
# far more often than not, and a side view's hidden arm lies on its other arm in the image, where
# crossed and uncrossed labels fit almost alike. Against the rendered truth's swaps (every pair of
# the walk, where it was chosen: 115 -> 38 wrong limb-frames; the dance, held out: 171 -> 93;
# bench/RESULTS.md "Against the truth").
LIMB_SWAP_COST_M = 0.05
# Over a whole take, the anatomy term (the left leg on the person's left of the facing from the nose
# and the ears) weighs this much per unit of the sine between the views' rays to the head
# (motion.capture.multiview.resolve_left_right_offline: views facing each other cannot tell a nose in
# front of the head from one behind it). Where a back view crosses a leg and the other view sees
# the legs one behind the other, the geometry fits the crossed legs as well as the right ones: on the
# rendered dance's cam2 + cam3 (frames 20-24) the flat 0.02 kept them crossed and the IK turned the
# pelvis to follow. Chosen on the dance (its legs right from 0.05 up; the facing pair cam1 + cam3
# goes wrong from 0.7), the walk held out: bench/RESULTS.md "Back views' left and right".
LIMB_ANATOMY_PER_SINE = 0.2
# Over a whole take a view's leg (hip, knee, ankle) decided whole is taken as swapped where that earns
# TAKE_LEG_SWAP_COST_M a frame: the arm's cost (live decisions keep it too). Its hips keep that decision;
# its knees and ankles (the foot's keypoints with them) are decided again without the hip, swapped where
# that earns TAKE_KNEE_SWAP_COST_M a frame (None: the leg whole), and that decision is taken in the frames
# where every view sees its legs apart (`legs_apart_in_view`: its two knee labels and its two ankle labels
# each at least KNEES_APART_TORSO of its torso's length apart in the image); elsewhere the knees keep the
# whole leg's. In a side view MediaPipe can carry both legs' labels across for several frames as the legs
# pass (the rendered walk's cam4, frames 107-112: its knees and ankles each 41-107 px from their own truth,
# 1-21 px from the other's) while the two views' geometry fits either labelling within 2-8 px: at 5 cm a
# frame the crossed legs were kept, the left knee 30-46 cm off the truth, bone lengths and all, so no later
# stage could tell. Taken whole at 2 cm (tried) the swap undid them but carried across hips that were right
# (the held-out dance's cam1 + cam2: hip flexion 6.4 -> 8.3°); the knees' own swap leaves the hips as they
# were. Taken in every frame (tried, 3 cm) it also swapped where a view's two labels lie on each other or on
# one leg and tell nothing of left and right (the walk's cam1 in frames 2-12, both its knee and ankle labels
# on the right leg, so the right-leg labels of cam4 fit them unswapped; the held-out dance's cam1 in
# 100-107, its knee labels 2-11 px apart): the dance's sets of three lost 1-9 mm of their legs' p95. Chosen
# on the walk: the knees' cost 3 cm (wrong leg-frames of its six pairs by 0.5-5 cm, flat over 1.5-4 cm);
# the legs apart by 0.1 / 0.15 / 0.2 / 0.3 of the torso (every view), walk cam1 + cam4's knees' p95
# 224 / 118 mm -> 96 / 114, 69 / 63, 69 / 63, 107 / 69 (in this view alone at 0.3: 96 / 114), the walk's
# other pairs as before; the dance held out: bench/RESULTS.md "The legs' left and right in a pair: the
# knees' own swap where every view sees the legs apart (issue #25)". `left_right_of_views(knee_swap_cost=None)`
# asks for the leg whole.
TAKE_LEG_SWAP_COST_M = LIMB_SWAP_COST_M
TAKE_KNEE_SWAP_COST_M = 0.03
KNEES_APART_TORSO = 0.2
LIMB_LEFT_RIGHT = {"swap_groups": LIMB_SWAP_GROUPS,
                   "point_weights": np.r_[np.ones(5), np.full(len(_LIMB_KEYPOINTS), LIMB_KEYPOINT_WEIGHT)],
                   "swap_cost": LIMB_SWAP_COST_M}
# Over a whole take the shoulders and the hips are decided apart from the rest of their limbs (four
# groups: the arm below the shoulder, the leg below the hip, the shoulders, the hips). In a side view
# MediaPipe crosses the knees and ankles where the legs pass each other (and a hidden arm's elbow and
# wrist) while its hips and shoulders, 18-38 px apart, stay right: decided whole, the limb's swap
# crossed them (the rendered walk's cam2 + cam3 and cam3 + cam4 in frames 96-113, the dance's
# cam1 + cam2 in 101-109: the triangulate stage's trunk twist worse than the plain DLT's). They keep
# their own labels unless their geometry, track and the facing say otherwise (the dance's back view
# cam3 crosses its hips with the legs). Chosen on the walk, the dance held out: bench/RESULTS.md
# "The shoulders' and hips' own left and right (issue #25)". An option (`left_right_of_views(trunk_apart=True)`,
# the triangulate node's `left_right_trunk_apart`, off by default): the triangulate stage's trunk gains,
# but the later stages made the output worse on several target pairs (same section). The live decision
# keeps them with their limbs (LIMB_SWAP_GROUPS).
LIMB_SWAP_GROUPS_APART = (((1, 2), (7, 8)), ((3, 4), (11, 12)), ((5, 6),), ((9, 10),))
# What a swap of a view's shoulders or hips alone must earn a frame (m; the limbs below them keep
# LIMB_SWAP_COST_M): their geometry in two views is weak (the crossing runs near the epipolar lines),
# so their track and the facing decide, and 5 cm never let a crossed pair be undone. On the walk (where
# it was chosen) 1-10 mm left 0-4 of the target pairs' hip-frames crossed (with the leg: 15), 5 mm
# none of the shoulders (with the arm: 3; the facing pair cam2 + cam4 21 -> 0); 5 mm taken.
TRUNK_SWAP_COST_M = 0.005
# Each group's effector pairs (motion.capture.multiview.EFFECTOR_SWAP_GROUPS' hands, feet) and keypoint
# pairs (KEYPOINT_NAMES), as `swap_view_labels` applies them, by the number of groups decided.
_GROUP_EFFECTORS = {2: (((1, 2),), ((3, 4),)), 4: (((1, 2),), ((3, 4),), (), ())}
_GROUP_CHAINS = {2: _SWAP_CHAINS, 4: (_SWAP_CHAINS[0][1:], _SWAP_CHAINS[1][1:], _SWAP_CHAINS[0][:1], _SWAP_CHAINS[1][:1])}


def limb_points(effectors_px, effectors_conf, keypoints_px, keypoints_conf) -> tuple[np.ndarray, np.ndarray]:
    """(pixels (..., 13, 2), confidences (..., 13)): the five effectors, then the shoulders, elbows,
    hips and knees (NaN and 0 where missing) — the points LIMB_LEFT_RIGHT's swap groups index.

    effectors_px (..., 5, 2), effectors_conf (..., 5), keypoints_px (..., K, 2) and keypoints_conf
    (..., K) in KEYPOINT_NAMES order, any leading shape (views, frames)."""
    idx = [_K[k] for k in _LIMB_KEYPOINTS]
    kpx = np.asarray(keypoints_px, np.float64)[..., idx, :]
    kconf = np.where(np.isfinite(kpx).all(-1), np.nan_to_num(np.asarray(keypoints_conf, np.float64)[..., idx]), 0.0)
    return (np.concatenate([np.asarray(effectors_px, np.float64), kpx], axis=-2),
            np.concatenate([np.asarray(effectors_conf, np.float64), kconf], axis=-1))


def _nose(keypoints_px, keypoints_conf) -> tuple[np.ndarray, np.ndarray]:
    """The nose's pixels (..., 2) and confidence (..., 0 where not seen) of keypoints (..., K, 2), (..., K)."""
    nose = np.asarray(keypoints_px, np.float64)[..., _K["nose"], :]
    return nose, np.where(np.isfinite(nose).all(-1), np.asarray(keypoints_conf, np.float64)[..., _K["nose"]], 0.0)


def legs_apart_in_view(keypoints_px, apart_torso: float | None = None) -> np.ndarray:
    """(...) bool: where a view's two knee labels and its two ankle labels each lie at least apart_torso
    (default KNEES_APART_TORSO) of its torso's length (the shoulders' midpoint to the hips') apart in the
    image, so that its labels can say which leg is which. keypoints_px (..., K, 2) in KEYPOINT_NAMES order, any leading shape (views,
    frames); False where a knee, an ankle or the torso is missing."""
    k = np.asarray(keypoints_px, np.float64)
    share = KNEES_APART_TORSO if apart_torso is None else float(apart_torso)
    torso = _torso_px(k)
    gap = np.fmin(*(np.linalg.norm(k[..., _K[f"left_{j}"], :] - k[..., _K[f"right_{j}"], :], axis=-1)
                    for j in ("knee", "ankle")))
    with np.errstate(invalid="ignore"):
        return gap >= share * torso


# A foot both of whose views say nothing of left and right (some view's legs together, not
# `legs_apart_in_view`) may be triangulated from wrong labels in both (walk cam1 + cam4's 2-12: one view's
# labels on one leg, the other's two ankles on each other between the legs: the foot 250-460 mm off,
# its bones right). Such a foot is refused where it also leaves its own track: a robust quadratic in time
# (Tukey-weighted, FOOT_TRACK_SCALE_M) through the foot's other points within FOOT_TRACK_HALF_WINDOW
# frames (those whose views all tell the legs apart weighing twice the others) passes more than
# FOOT_OFF_TRACK_M from it. Chosen on the walk; the dance held out (bench/RESULTS.md "A foot both of
# whose views are wrong, refused by its own track").
FOOT_TRACK_HALF_WINDOW = 6
# 0.2 m, not 0.1: a quadratic over 13 frames misses a walking foot's swing by 0.1-0.2 m, and at 0.1 the
# Tukey weights threw out the right trusted frames beside the point (walk cam3 + cam4's 85-86 and 33-36),
# the track bent away and right points were refused (its 30, 88, 89; cam1 + cam4's 60). At 0.2 every foot
# refused on the walk and the dance is 154-694 mm off the truth (bench/RESULTS.md, the section's amendment).
FOOT_TRACK_SCALE_M = 0.2
FOOT_OFF_TRACK_M = 0.15
FOOT_TRACK_EACH_SIDE = 2
# Nor within FOOT_TRACK_EDGE valid frames of the take's ends (the outlier filter's longest burst and one:
# a shorter run left at the take's start is set aside downstream, and the feet there are then extrapolated).
FOOT_TRACK_EDGE = 5


def feet_off_their_track(points, valid, told, half_window: int = FOOT_TRACK_HALF_WINDOW,
                         scale_m: float = FOOT_TRACK_SCALE_M, max_off_m: float = FOOT_OFF_TRACK_M,
                         min_each_side: int = FOOT_TRACK_EACH_SIDE, iterations: int = 5) -> np.ndarray:
    """(T,) bool: the frames whose point (a foot) is refused: valid, not `told` (some view's legs together),
    and more than max_off_m from its track at that frame — the quadratic in time fitted, Tukey-reweighted
    at scale_m, through the point's other valid frames within half_window (at least four, min_each_side
    of them on each side of the frame, one of them `told` on each side, and FOOT_TRACK_EDGE valid frames
    from either end of the take: the track bridges, never extrapolates; `told` ones weighing 1, the others 0.5),
    no refusal made in a stretch that would leave a short piece kept between refusals
    (`stretches_leaving_short_runs`). points (T, 3) m, valid and told (T,) bool."""
    X = np.asarray(points, np.float64)
    valid = np.asarray(valid, bool) & np.isfinite(X).all(-1)
    told = np.asarray(told, bool)
    T = len(X)
    out = np.zeros(T, bool)
    for t in np.nonzero(valid & ~told)[0]:
        s = np.arange(max(0, t - half_window), min(T, t + half_window + 1))
        s = s[(s != t) & valid[s]]
        if len(s) < 4 or min((s < t).sum(), (s > t).sum()) < min_each_side \
                or not (told[s] & (s < t)).any() or not (told[s] & (s > t)).any() \
                or min(valid[:t].sum(), valid[t + 1:].sum()) < FOOT_TRACK_EDGE:
            continue                                   # the track bridges, never extrapolates
        A = np.vander(s - t, 3, increasing=True).astype(np.float64)     # coef[0]: the track at frame t
        w = np.where(told[s], 1.0, 0.5)
        wi = w
        for _ in range(iterations):
            root = np.sqrt(wi)[:, None]
            coef, *_ = np.linalg.lstsq(A * root, X[s] * root, rcond=None)
            r = np.linalg.norm(A @ coef - X[s], axis=1)
            wi = w * np.clip(1.0 - (r / scale_m) ** 2, 0.0, None) ** 2
            if np.count_nonzero(wi) < 3:
                break
        out[t] = np.linalg.norm(coef[0] - X[t]) > max_off_m
    return out & ~stretches_leaving_short_runs(valid, out)


def stretches_leaving_short_runs(valid, refused, min_run: int = FOOT_TRACK_EDGE) -> np.ndarray:
    """(T,) bool: the `refused` frames of the stretches that would leave a short run kept inside them —
    refused frames chained by runs of fewer than min_run valid, unrefused frames (adjacent ones: a run of
    none) where one such run has a frame at least. Such a stretch is refused nowhere: its refusals thin the
    foot's track there to a few points between holes (walk cam3 + cam4's 7, 11 and 12 around a kept 8-10;
    a refused burst, 87-89, leaves no run and stays refused), and the outlier filter's first reference
    (motion.curves.outliers: a line through the 4 * max_burst + 1 valid samples around, its window shifted
    inward at the take's ends) then reaches past them: at walk cam3 + cam4's start it set aside all of the
    foot's frames 0-4 (0-2 right; without the refusals 0 and 4 only), and its spline, extrapolated back over
    a swinging foot, could not take them back (bench/RESULTS.md
    "A foot both of whose views are wrong, refused by its own track"). min_run: the edge rule's
    FOOT_TRACK_EDGE, the outlier filter's longest burst and one. valid, refused (T,) bool."""
    valid, refused = np.asarray(valid, bool), np.asarray(refused, bool)
    at = np.flatnonzero(refused)
    out = np.zeros(len(valid), bool)
    if at.size < 2:
        return out
    kept = np.cumsum(valid & ~refused)                  # kept frames up to and including each frame
    between = kept[at[1:]] - kept[at[:-1]]              # kept frames between consecutive refused ones
    link = between < min_run                            # the two refusals are one stretch
    start = 0
    for i in range(len(at)):                            # the chains of linked refusals
        if i == len(link) or not link[i]:
            if (between[start:i] > 0).any():            # a short run left inside the stretch
                out[at[start:i + 1]] = True
            start = i + 1
    return out


def left_right_of_views(group, effectors_px, effectors_conf, keypoints_px, keypoints_conf, trunk_apart: bool = False,
                        knee_swap_cost: float | None | str = "take", **resolve_kw):
    """The left/right fix of a clip seen by the cameras of `group`, each limb decided whole.

    effectors_px (V, T, 5, 2) (NaN: not seen), effectors_conf (V, T, 5), keypoints_px (V, T, K, 2)
    and keypoints_conf (V, T, K) in KEYPOINT_NAMES order. motion.capture.multiview.resolve_left_right_offline
    over `limb_points` (the facing from the nose and the head, weighed by LIMB_ANATOMY_PER_SINE; a view's arm
    swapped where that earns LIMB_SWAP_COST_M a frame, its leg TAKE_LEG_SWAP_COST_M), each
    limb whole (LIMB_SWAP_GROUPS) or, trunk_apart, the shoulders and hips decided apart from their limbs
    (LIMB_SWAP_GROUPS_APART); returns its LeftRight with the effectors alone (points_px (V, T, 5, 2),
    confidence, swapped (V, T, 2): the hand's limb, the foot's limb; or (V, T, 4) trunk_apart: the arm
    below the shoulder, the leg below the hip, the shoulders, the hips; points (T, 5, 3)).
    knee_swap_cost (m a frame; "take": TAKE_KNEE_SWAP_COST_M; None: the leg whole; not with trunk_apart):
    the knees and ankles decided apart from the hips at that cost, taken in the frames where every view
    sees its legs apart (`legs_apart_in_view`) and the whole leg's decision elsewhere, the hips and arms
    keeping the whole limbs' decision; swapped is then (V, T, 4) in LIMB_SWAP_GROUPS_APART's order, the
    shoulders' column the arm's.
    """
    from motion.capture.multiview import LeftRight, resolve_left_right_offline

    px, conf = limb_points(effectors_px, effectors_conf, keypoints_px, keypoints_conf)
    nose = _nose(keypoints_px, keypoints_conf)
    kw = {**LIMB_LEFT_RIGHT, "swap_cost": (LIMB_SWAP_COST_M, TAKE_LEG_SWAP_COST_M),
          "anatomy_per_sine": LIMB_ANATOMY_PER_SINE, **resolve_kw}
    if not trunk_apart:
        lr = resolve_left_right_offline(group, px, conf, *nose, **kw)
        if knee_swap_cost == "take":
            knee_swap_cost = TAKE_KNEE_SWAP_COST_M
        if knee_swap_cost is None:
            return LeftRight(lr.points_px[:, :, :5], lr.confidence[:, :, :5], lr.swapped, lr.points[:, :5])
        below = resolve_left_right_offline(group, px, conf, *nose, **{
            **kw, "swap_groups": LIMB_SWAP_GROUPS_APART[1:2], "swap_cost": knee_swap_cost})
        arm, leg = lr.swapped[..., :1], lr.swapped[..., 1:2]
        apart = legs_apart_in_view(keypoints_px).all(0)               # (T,) every view tells its legs apart
        knees = np.where(apart[None, :, None], below.swapped, leg)
        feet = slice(3, 5)                       # the feet's effectors follow the knees' decision
        points_px, confidence, points = lr.points_px[:, :, :5].copy(), lr.confidence[:, :, :5].copy(), lr.points[:, :5].copy()
        points_px[:, apart, feet] = below.points_px[:, apart, feet]
        confidence[:, apart, feet] = below.confidence[:, apart, feet]
        points[apart, feet] = below.points[apart, feet]
        return LeftRight(points_px, confidence, np.concatenate([arm, knees, arm, leg], -1), points)
    lr = resolve_left_right_offline(group, px, conf, *nose, **{**kw, "swap_groups": LIMB_SWAP_GROUPS_APART[:2]})
    trunk = resolve_left_right_offline(group, px, conf, *nose, **{**kw, "swap_groups": LIMB_SWAP_GROUPS_APART[2:],
                                                                  "swap_cost": TRUNK_SWAP_COST_M})
    return LeftRight(lr.points_px[:, :, :5], lr.confidence[:, :, :5], np.concatenate([lr.swapped, trunk.swapped], -1),
                     lr.points[:, :5])


def swap_limb_points(limb_px, limb_conf, swapped) -> tuple[np.ndarray, np.ndarray]:
    """`limb_points` (V, T, 13, 2) and (V, T, 13) with each view's swaps applied to whole limbs:
    swapped (V, T, 2) (LIMB_SWAP_GROUPS, each limb whole) or (V, T, 4) (LIMB_SWAP_GROUPS_APART)."""
    from motion.capture.multiview import _swap

    px, conf = np.array(limb_px, np.float64), np.array(limb_conf, np.float64)
    sw = np.asarray(swapped, bool)
    groups = LIMB_SWAP_GROUPS_APART if sw.shape[-1] == 4 else LIMB_SWAP_GROUPS
    for v in range(px.shape[0]):
        for g, pairs in enumerate(groups):
            px[v], conf[v] = _swap(px[v], pairs, sw[v, :, g]), _swap(conf[v], pairs, sw[v, :, g])
    return px, conf


# A hand one view puts on the other arm (a side view that gives one arm where the body has two: both its
# wrists on the one arm) triangulates at the other hand, on the other hand's side of the body: over a
# take of two views such a hand is refused (status OTHER_HAND), the run it starts with it.
# - the seed: the hand within OTHER_HAND_M of the other hand, and beyond the shoulders' midpoint on the
#   other hand's side by OTHER_SIDE half shoulder widths (the rendered walk's true hands are never
#   within 0.37 m of each other, the dance's 0.18; a hand that crosses to the other side, as the dance's
#   often do, is not near the other hand as well), and come there by a jump: farther than
#   OTHER_HAND_JUMP_M a frame from where it was triangulated last (within OTHER_HAND_BACK frames). A
#   label that moves to the other wrist jumps the hands' distance at once; hands brought together (a
#   clap, a clasp, holding something) come continuously, and are not refused. The walk's wrong seeds
#   jump 0.19-0.5 m, its facing pairs' ambiguous ones 0.05-0.13;
# - the run: the frames either side of a seed in which the view that put its two wrists nearest each
#   other at the seed still puts them within OTHER_WRISTS_TORSO of its torso's length (px): the view
#   still gives one wrist for two (across frames where the hand is not triangulated).
# Chosen on the rendered walk (its cam3 + cam4: cam4's right wrist on the left arm from frame 21), the
# dance held out: bench/RESULTS.md "The hands: a wrist on the other arm refused at the triangulate stage
# (issue #25)".
OTHER_HAND_M = 0.15
OTHER_SIDE = 0.0
OTHER_WRISTS_TORSO = 0.2
OTHER_HAND_JUMP_M = 0.15
OTHER_HAND_BACK = 5


def _torso_px(keypoints_px) -> np.ndarray:
    """(...) the shoulders' midpoint to the hips' midpoint in a view's image (px; NaN where not seen)."""
    k = np.asarray(keypoints_px, np.float64)
    sh = (k[..., _K["left_shoulder"], :] + k[..., _K["right_shoulder"], :]) / 2
    hip = (k[..., _K["left_hip"], :] + k[..., _K["right_hip"], :]) / 2
    return np.linalg.norm(sh - hip, axis=-1)


def hands_on_other_hand(hands, shoulders, wrists_px, torso_px, near_m: float = OTHER_HAND_M,
                        side: float = OTHER_SIDE, wrists_torso: float = OTHER_WRISTS_TORSO,
                        jump_m: float = OTHER_HAND_JUMP_M) -> np.ndarray:
    """(T, 2) the left and right hands of a take to refuse as put on the other arm (see OTHER_HAND_M).

    hands (T, 2, 3): the triangulated left and right hands (NaN where not); shoulders (T, 2, 3): the left
    and right shoulders (NaN where not); wrists_px (V, T, 2, 2): each view's left and right wrist (px,
    after the left/right fix; NaN where not seen); torso_px (V, T): each view's torso length (px)."""
    X = np.asarray(hands, np.float64)
    S = np.asarray(shoulders, np.float64)
    W = np.asarray(wrists_px, np.float64)
    T = len(X)
    refused = np.zeros((T, 2), bool)
    if not T:
        return refused
    with np.errstate(invalid="ignore", divide="ignore"):
        axis = S[:, 0] - S[:, 1]                                             # towards the person's left
        half = np.linalg.norm(axis, axis=-1) / 2
        mid = S.mean(axis=1)
        lateral = np.einsum("thi,ti->th", X - mid[:, None], axis / (2 * half[:, None])) / half[:, None]
        apart = np.linalg.norm(X[:, 0] - X[:, 1], axis=-1)
        wrists = np.linalg.norm(W[:, :, 0] - W[:, :, 1], axis=-1) / np.asarray(torso_px, np.float64)   # (V, T)
    on_other_side = np.stack([lateral[:, 0] < -side, lateral[:, 1] > side], axis=1)
    seeds = (apart < near_m)[:, None] & on_other_side
    valid = np.isfinite(X).all(-1)
    for t, h in zip(*np.nonzero(seeds)):
        before = [s for s in range(t - 1, max(-1, t - 1 - OTHER_HAND_BACK), -1) if valid[s, h]]
        if not before or np.linalg.norm(X[t, h] - X[before[0], h]) <= jump_m * (t - before[0]):
            continue                                                      # came there, not jumped there
        refused[t, h] = True
        w = wrists[:, t]
        if not np.isfinite(w).any():
            continue
        v = int(np.nanargmin(w))
        for step in (-1, 1):
            s = t + step
            while 0 <= s < T and wrists[v, s] <= wrists_torso:       # across frames the hand is not given
                refused[s, h] |= valid[s, h]
                s += step
    return refused


# The bones over `limb_points` whose lengths over a take hold the head and the hands where two views
# see their depth poorly (cameras facing each other: on the demo's cam02 + cam04 the right hand went
# from 52 / 129 to 32 / 73 mm after the pipeline, on cam01 + cam03 the head from 39 / 132 to 25 / 117
# mm): the head (the ears' midpoint) to each shoulder, the upper arms, the
# forearms.
UPPER_BODY_BONES = ((0, 5), (0, 6), (5, 7), (6, 8), (7, 1), (8, 2))
UPPER_BODY_BONE_NAMES = ("head-left shoulder", "head-right shoulder", "left upper arm", "right upper arm",
                         "left forearm", "right forearm")
# The thighs and shins hold the knees, the hips and ankles their anchors: moving the feet too took
# the demo's tuning pairs' feet farther (cam01 + cam02's left foot 49 -> 55-62 mm median) and the
# rendered walk's (24 -> 28 mm), while the knees the legs' bones hold came nearer the truth (the
# walk's, where this was chosen: 46 -> 40 mm median on cam1 + cam2; bench/RESULTS.md "Against the truth").
LEG_BONES = ((9, 11), (10, 12), (11, 3), (12, 4))
LEG_BONE_NAMES = ("left thigh", "right thigh", "left shin", "right shin")
HELD_BONES = UPPER_BODY_BONES + LEG_BONES
HELD_BONE_NAMES = UPPER_BODY_BONE_NAMES + LEG_BONE_NAMES
# The points whose views the hold does not use, anchors of the legs' bones as triangulated: the feet
# (limb_points 3, 4) and the hips (9, 10), the skeleton's root, which the knees are not to pull about.
_ANCHORS = (3, 4, 9, 10)
# How far (m) a bone may stretch before it costs what 10 px of reprojection costs; chosen on the
# tuning pairs cam01 + cam02 and cam03 + cam04 (0.01-0.1 m alike there within a few mm).
BONE_LENGTH_SIGMA = 0.03
# Options of the whole take's hold (the triangulate node's hold_score_floor, hold_floor_bone_tolerance and
# head_bone_sigma_m), all off by the node's default: tried against the plain DLT's points, not a net gain on
# the walk (where they were tried) nor on the held-out dance (bench/RESULTS.md "The points the stages make
# worse than a plain DLT: why, and options of the bone hold tried (issue #25)"). With a hand one view puts on
# the other arm refused (`hands_on_other_hand`) the floor judged by the bones (1, 0.05) is a gain on the walk
# and graphs/video.yaml sets it (bench/RESULTS.md "The hands: a wrist on the other arm refused at the
# triangulate stage (issue #25)").
# - a score floor: the shoulders', elbows', hips' and knees' views weigh at least this in the hold (1:
#   alike, by their geometry alone; 0: by the detector's score). MediaPipe scores an elbow the body hides
#   from one view 0.02-0.09 where that keypoint is often right (the walk's cam1 + cam2 right elbow, frames
#   34-41: both views within 2-6 px of the plain DLT); at sqrt of that weight the bones turn it about the
#   other view's ray, 4-12 px off the low-scored keypoint. At 1 the walk's cam1 + cam2 and cam1 + cam4
#   right elbows came to their DLT's, but elsewhere the low scores were right to be low (walk cam1 + cam4's
#   left hand, the held-out dance's cam1 + cam2 right elbow p95 110 -> 141 mm). Judged by the bones
#   (hold_floor_bone_tolerance 0.05: the floor only where the keypoint's plain DLT keeps its bones within
#   5 % of the take's) the walk's cam1 + cam2 elbow still came to its DLT and the held-out dance stayed as
#   it was, but the walk's cam3 + cam4 right hand, beside a long wrong run, went 140 -> 285 mm p95 (the
#   outlier stage's bursts fell elsewhere).
# - the head's two "bones" (the ears' midpoint to each shoulder landmark) held more loosely: they are the
#   neck (the rendered dance's head-left shoulder spans 0.175-0.218 m, sd 12 mm; the walk's sd 1.5 mm);
#   at 6 cm the dance's heads came nearer their DLT at the triangulate stage, hardly in the character,
#   and the demo's facing cam01 + cam03 lost half of what the hold gives its head.


def _hold_sigmas(head_bone_sigma=None):
    """HELD_BONES' length_sigma (m): BONE_LENGTH_SIGMA, or (B,) with the head's two at head_bone_sigma."""
    if not head_bone_sigma:
        return BONE_LENGTH_SIGMA
    return np.array([head_bone_sigma if 0 in bone else BONE_LENGTH_SIGMA for bone in HELD_BONES])


def _limb_points_of(results) -> tuple[np.ndarray, np.ndarray]:
    """`limb_points` (V, T, 13, 2) and (V, T, 13) of T `triangulate_pose_views` results (their views'
    labels after the left/right fix)."""
    def stacked(field):                  # (V, T, ...)
        return np.stack([getattr(r, field) for r in results], axis=1)

    return limb_points(stacked("effectors_px"), stacked("effectors_conf"), stacked("keypoints_px"),
                       stacked("keypoints_conf"))


def _effectors_used(results) -> np.ndarray | None:
    """(V, T, 5) the effectors' views that T triangulations kept (three or more views: not set aside,
    motion.capture.take.ViewsTriangulation), None when none was set aside (a pair: every view)."""
    aside = [getattr(r, "set_aside", None) for r in results]
    if all(a is None for a in aside):
        return None
    V = np.shape(results[0].effectors_px)[0]
    return ~np.stack([np.zeros((V, 5), bool) if a is None else np.asarray(a, bool) for a in aside], axis=1)


def _bone_distances(limb_xyz: np.ndarray) -> np.ndarray:
    """(T, B) HELD_BONES' lengths (m) frame by frame, NaN where an end is not triangulated."""
    X = np.asarray(limb_xyz, np.float64)
    return np.stack([np.linalg.norm(X[:, a] - X[:, b], axis=-1) for a, b in HELD_BONES], axis=1)


def bone_lengths(limb_xyz: np.ndarray) -> np.ndarray:
    """(B,) HELD_BONES' lengths (m): the median over the frames where both ends are
    triangulated (NaN for a bone never seen whole). limb_xyz (T, 13, 3): `limb_points` triangulated."""
    d = _bone_distances(limb_xyz)
    ok = np.isfinite(d)
    return np.array([np.median(d[ok[:, i], i]) if ok[:, i].any() else np.nan for i in range(len(HELD_BONES))])


def _bones_refuse(before: np.ndarray, after: np.ndarray, chosen: np.ndarray, offset: int = 0) -> np.ndarray:
    """(T, P) the `chosen` points (T, P: limb_points offset.. offset+P) whose new place fits the
    HELD_BONES through them worse than their old place did: the summed |length - the take's median
    length (`bone_lengths` of `before`)| over the bones whose other end is triangulated. before/after
    (T, 13, 3) `limb_points`. A track through a run of wrong frames next to a right one (the run
    longer than its window) pulls it onto the run: the bones to its neighbours say which is right
    (the dance's cam1+cam3+cam4 right knee, frame 119: 21 + 20 mm -> 8 + 82 mm, 81 -> 199 mm from the truth)."""
    lengths = bone_lengths(before)
    refuse = np.zeros(chosen.shape, bool)
    for t, p in zip(*np.nonzero(chosen)):
        q = offset + p
        def misfit(X):
            return np.nansum([abs(np.linalg.norm(X[t, a] - X[t, b]) - lengths[k])
                              for k, (a, b) in enumerate(HELD_BONES) if q in (a, b)])
        refuse[t, p] = misfit(after) > misfit(before)
    return refuse


def _limbs_triangulated(group, limb_px, limb_conf, effector_points, effector_valid, max_reprojection_px,
                        effector_used=None, set_aside_px=None, track_jump_m=None):
    """(limb points (T, 13, 3), used (V, T, 13), recovered (T, 13)): the effectors as triangulated
    (NaN unless valid) and the rest of `limb_points` triangulated here (a view off by more than
    max_reprojection_px dropped). A shoulder, elbow, hip or knee seen by two views or more that the
    gate leaves untriangulated is `recovered`: its plain DLT from every view that sees it, for the
    bone hold to place (`_holding`) and judge (`_judged`) — a partly hidden limb's landmark off by a
    few tens of px in one view still has its other view and its bones. effector_used (V, T, 5): the
    effectors' views their triangulation kept (three or more views: those not set aside; default every
    view), the only ones the hold fits them to; set_aside_px: motion.capture.multiview.triangulate_views'
    (three or more views, None: not used); track_jump_m (three or more views): a point that leaves its
    track has its views chosen again by it (motion.capture.multiview.views_by_track; None: not)."""
    valid = np.asarray(effector_valid, bool)
    chain = group.triangulate(limb_px[:, :, 5:], limb_conf[:, :, 5:], max_reprojection_px=max_reprojection_px,
                              set_aside_px=set_aside_px)
    seen = (np.isfinite(limb_px[:, :, 5:]).all(-1) & (limb_conf[:, :, 5:] > 0))
    points, used, chain_valid = chain.points, chain.used, chain.valid
    if track_jump_m is not None and len(group) >= 3:
        from motion.capture.multiview import views_by_track

        c = views_by_track(group, limb_px[:, :, 5:], limb_conf[:, :, 5:], points, used, max_reprojection_px,
                           track_jump_m)
        eff = np.where(valid[..., None], np.asarray(effector_points, np.float64), np.nan)
        kept = c.chosen & ~_bones_refuse(np.concatenate([eff, points], axis=1),
                                         np.concatenate([eff, c.points], axis=1), c.chosen, offset=5)
        points = np.where(kept[..., None], c.points, points)
        used = np.where(kept[None], c.used, used)
    recovered = (seen.sum(axis=0) >= 2) & ~chain_valid
    if recovered.any():
        plain = group.triangulate(limb_px[:, :, 5:], limb_conf[:, :, 5:], max_reprojection_px=np.inf)
        recovered &= plain.valid
        points = np.where(recovered[..., None], plain.points, points)
        used = used | (recovered[None] & seen)
    X = np.concatenate([np.where(valid[..., None], np.asarray(effector_points, np.float64), np.nan), points], axis=1)
    none = np.zeros(valid.shape, bool)
    eff_used = np.ones(limb_px.shape[:2] + (5,), bool) if effector_used is None else np.asarray(effector_used, bool)
    return (X, np.concatenate([eff_used, used], axis=2),
            np.concatenate([none, recovered], axis=1))


def _holding(group, limb_px, limb_conf, X, used, lengths, block, score_floor: float = 0.0,
             sigmas=BONE_LENGTH_SIGMA, floor_bone_tolerance: float = 0.0) -> np.ndarray:
    """`limb_points` triangulated (`X`, `used`: `_limbs_triangulated`) with the points of HELD_BONES
    moved to hold `lengths` (T, 13, 3), `block` frames a solve; the feet and hips (_ANCHORS) stay as triangulated.
    score_floor: the chain's views weigh at least this (1: alike; 0: by their score), where
    floor_bone_tolerance > 0 only where their plain DLT keeps its bones within it (`_plain_keeps_bones`);
    sigmas: the bones' length_sigma (m, one or (B,))."""
    from motion.capture.multiview import refine_with_bone_lengths

    used = np.array(used, bool)
    used[:, :, list(_ANCHORS)] = False
    conf = np.array(limb_conf, np.float64)
    if score_floor:                     # the shoulders, elbows, hips and knees; the effectors by their score
        floor = np.where(conf[..., 5:] > 0, np.maximum(conf[..., 5:], score_floor), 0.0)
        if floor_bone_tolerance:        # only where the plain DLT keeps the point's bones
            ok = _plain_keeps_bones(group, limb_px, lengths, floor_bone_tolerance)[None, :, 5:]
            floor = np.where(ok, floor, conf[..., 5:])
        conf[..., 5:] = floor
    return np.concatenate([refine_with_bone_lengths(group, limb_px[:, b:b + block], conf[:, b:b + block],
                                                    X[b:b + block], HELD_BONES, lengths,
                                                    used=used[:, b:b + block], length_sigma=sigmas)
                           for b in range(0, len(X), block)]) if len(X) else X


def _plain_keeps_bones(group, limb_px, lengths, tolerance: float, max_reprojection_px: float = 15.0) -> np.ndarray:
    """(T, 13) the `limb_points` whose plain DLT (every view alike, within max_reprojection_px) keeps each of
    its HELD_BONES with a known length and a triangulated other end within `tolerance` (a share) of it,
    and has at least one such bone: a keypoint the geometry and the bones say is right, whatever its score."""
    plain = group.triangulate(limb_px, None, max_reprojection_px=max_reprojection_px)
    X = np.where(plain.valid[..., None], plain.points, np.nan)
    ok = plain.valid.copy()
    judged = np.zeros_like(ok)
    for i, (a, b) in enumerate(HELD_BONES):
        if not np.isfinite(lengths[i]):
            continue
        d = np.linalg.norm(X[:, a] - X[:, b], axis=-1)
        known = np.isfinite(d)
        for q in (a, b):
            ok[:, q] &= ~known | (np.abs(d / lengths[i] - 1.0) <= tolerance)
            judged[:, q] |= known
    return ok & judged


def _judged(group, limb_px, limb_conf, held, recovered, max_reprojection_px) -> np.ndarray:
    """`held` (T, 13, 3) with each recovered point kept only where its most confident view reprojects
    it within max_reprojection_px after the hold (NaN elsewhere): the hold moves it along the rays its
    bones allow, and a point that fits no view it is seen in is not where that view says."""
    if not recovered.any():
        return held
    err = np.linalg.norm(group.project(held) - limb_px, axis=-1)                    # (V, T, 13)
    conf = np.where(np.isfinite(err), limb_conf, -1.0)
    best = np.take_along_axis(err, conf.argmax(axis=0)[None], axis=0)[0]
    return np.where((recovered & ~(best <= max_reprojection_px))[..., None], np.nan, held)


def _held_effectors(moved, effector_points, effector_valid) -> np.ndarray:
    """effector_points (T, 5, 3) with the valid head and hands taken from `moved` (`_holding`)."""
    out = np.array(effector_points, np.float64)
    valid = np.asarray(effector_valid, bool)
    out[:, :3] = np.where(valid[:, :3, None], moved[:, :3], out[:, :3])
    return out


# The shoulders, elbows, hips and knees: in `limb_points` (5-12) and among BODY_POINT_KEYPOINTS (0-7).
# The bone hold moves them with the head and hands; where two cameras face each other their depth is
# held as the hands' is (on the demo's cam02 + cam04 the right shoulder's p95 from the four cameras
# went 122 -> 83 mm, the elbows' 144 / 166 -> 107 / 154; on the tuning pairs cam01 + cam02 and cam03 +
# cam04 they move a few mm either way, medians within 2 mm).
HELD_LIMB_POINTS = (5, 6, 7, 8, 9, 10, 11, 12)


def effectors_holding_bone_lengths(group, limb_px, limb_conf, effector_points, effector_valid, lengths=None,
                                   max_reprojection_px: float = 15.0, block: int = 200) -> tuple[np.ndarray, np.ndarray]:
    """The triangulated head and hands moved to hold the upper body's bone lengths
    (motion.capture.multiview.refine_with_bone_lengths over HELD_BONES).

    limb_px (V, T, 13, 2) and limb_conf (V, T, 13): `limb_points` with the left/right fix applied;
    effector_points (T, 5, 3) and effector_valid (T, 5): their effectors' triangulation (from every
    view that sees them: a pair's). lengths (B,): HELD_BONES' lengths (default: `bone_lengths`
    of this clip). The other limb keypoints are triangulated here (a view off by more than
    max_reprojection_px dropped); an effector not triangulated stays missing, and only the head and
    the hands move. Solved `block` frames at a time (they are independent): one sparse solve per
    block, not one per frame (~5 ms a frame dense, minutes on a long take; live, BoneLengthHold, one
    frame is all there is). The problem is not convex (a wrist may settle on either side of its
    elbow), so a rare frame settles differently with another block size (4 of 1500 coordinates on
    the demo's cam02 + cam04). Returns (effector points (T, 5, 3),
    lengths (6,)).
    """
    held, lengths = limbs_holding_bone_lengths(group, limb_px, limb_conf, effector_points, effector_valid, lengths,
                                               max_reprojection_px, block)
    return _held_effectors(held, effector_points, effector_valid), lengths


def limbs_holding_bone_lengths(group, limb_px, limb_conf, effector_points, effector_valid, lengths=None,
                               max_reprojection_px: float = 15.0, block: int = 200,
                               effector_used=None, set_aside_px=None, track_jump_m=None, score_floor: float = 0.0,
                               head_bone_sigma=None, floor_bone_tolerance: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """`effectors_holding_bone_lengths`' solve, all of it: (`limb_points` triangulated (T, 13, 3), the
    head, hands, shoulders, elbows, hips and knees holding the bones, the recovered ones judged
    (`_limbs_triangulated`, `_judged`; the effectors NaN unless valid, the feet as triangulated; NaN
    where not triangulated), lengths (B,): HELD_BONES', measured on the gate's points alone);
    effector_used, set_aside_px, track_jump_m: `_limbs_triangulated`'s; score_floor, floor_bone_tolerance, head_bone_sigma (m,
    None: BONE_LENGTH_SIGMA): the options above `_hold_sigmas` (off by default)."""
    X, used, recovered = _limbs_triangulated(group, limb_px, limb_conf, effector_points, effector_valid,
                                             max_reprojection_px, effector_used, set_aside_px, track_jump_m)
    if lengths is None:
        lengths = bone_lengths(np.where(recovered[..., None], np.nan, X))
    held = _holding(group, limb_px, limb_conf, X, used, lengths, block, score_floor, _hold_sigmas(head_bone_sigma),
                    floor_bone_tolerance)
    return (_judged(group, limb_px, limb_conf, held, recovered, max_reprojection_px),
            np.asarray(lengths, np.float64))


class BoneLengthHold:
    """The bone-length hold frame by frame (live), with lengths measured from the take's first frames.

    A live graph has no take to measure the lengths over, so each of HELD_BONES is measured
    as its median over the first `warmup` frames in which both its ends are triangulated, then
    fixed, like the actor's body after the scaler's warm-up (a person who walks in late, or an arm
    hidden at the start, is measured when seen). `hold` takes one frame's `triangulate_pose_views`
    result and returns its effector positions (5, 3) and its shoulders, elbows, hips and knees (8, 3,
    HELD_LIMB_POINTS): the effectors as triangulated until a bone's length is known, then with the
    head and the hands holding the known lengths (one dense solve, ~5 ms); the limbs' points moved by
    the same solve, the recovered ones judged (NaN until a bone is known or where not triangulated:
    `body_points_of`'s `held` then keeps the triangulated point). `lengths` (B,) m, NaN while still measured.
    """

    def __init__(self, group, warmup: int = 30, max_reprojection_px: float = 15.0):
        if warmup < 1:
            raise ValueError(f"BoneLengthHold: warmup must be >= 1 frame, got {warmup}")
        self.group, self.warmup, self.max_reprojection_px = group, int(warmup), float(max_reprojection_px)
        self.lengths = np.full(len(HELD_BONES), np.nan)
        self._seen: list[list[float]] = [[] for _ in HELD_BONES]

    def hold(self, result: "PoseTriangulation") -> tuple[np.ndarray, np.ndarray]:
        limb_px, limb_conf = _limb_points_of([result])
        eff, valid = result.positions[None], result.valid[None]
        X, used, recovered = _limbs_triangulated(self.group, limb_px, limb_conf, eff, valid, self.max_reprojection_px,
                                                 _effectors_used([result]))
        for i, d in enumerate(_bone_distances(np.where(recovered[..., None], np.nan, X))[0]):
            if np.isnan(self.lengths[i]) and np.isfinite(d):
                self._seen[i].append(float(d))
                if len(self._seen[i]) == self.warmup:
                    self.lengths[i] = float(np.median(self._seen[i]))
        if not np.isfinite(self.lengths).any():
            return np.asarray(result.positions, np.float64), np.full((len(HELD_LIMB_POINTS), 3), np.nan)
        moved = _judged(self.group, limb_px, limb_conf, _holding(self.group, limb_px, limb_conf, X, used, self.lengths, 1),
                        recovered, self.max_reprojection_px)
        return _held_effectors(moved, eff, valid)[0], moved[0, list(HELD_LIMB_POINTS)]


def take_holding_bone_lengths(group, triangulations, max_reprojection_px: float = 15.0, set_aside_px=None,
                              track_jump_m=None, score_floor: float = 0.0,
                              head_bone_sigma=None, floor_bone_tolerance: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A take's frames (`triangulate_pose_views` results, left and right fixed) with the head, the hands,
    the shoulders, elbows, hips and knees holding the take's HELD_BONES lengths, measured over the take
    itself (`limbs_holding_bone_lengths`): (effector positions (T, 5, 3), lengths (B,) m, NaN for a bone
    never seen whole, the shoulders, elbows, hips and knees (T, 8, 3): HELD_LIMB_POINTS, NaN where not
    triangulated; `body_points_of`'s `held`). Three or more views: the effectors fitted to the views
    their triangulation kept, the chain's views set aside by `set_aside_px` (multiview.triangulate_views)
    and, where a point leaves its track, chosen again by it (`track_jump_m`: multiview.views_by_track).
    score_floor, head_bone_sigma, floor_bone_tolerance: `limbs_holding_bone_lengths`' options (off by default)."""
    rs = list(triangulations)
    if not rs:
        return np.zeros((0, 5, 3)), np.full(len(HELD_BONES), np.nan), np.zeros((0, len(HELD_LIMB_POINTS), 3))
    eff, valid = np.stack([r.positions for r in rs]), np.stack([r.valid for r in rs])
    held, lengths = limbs_holding_bone_lengths(group, *_limb_points_of(rs), eff, valid, None, max_reprojection_px,
                                               effector_used=_effectors_used(rs), set_aside_px=set_aside_px,
                                               track_jump_m=track_jump_m, score_floor=score_floor,
                                               head_bone_sigma=head_bone_sigma,
                                               floor_bone_tolerance=floor_bone_tolerance)
    return _held_effectors(held, eff, valid), lengths, held[:, list(HELD_LIMB_POINTS)]


# A recorded take of two cameras: a point both views give that the fixed gates refused (off its
# epipolar line, or reprojecting badly) is let back in when its geometry and its track say it is right
# (`rescued_by_track`): its plain DLT within TRACK_MAX_M of the straight line through its own kept
# positions TRACK_HALF_WINDOW frames either side, and every bone to a neighbour known in that frame
# within BONE_TOLERANCE of the take's length. The dance's keypoints scatter 2-3x the walk's, so right
# knees and feet fall outside the fixed gates; a wrist one view puts on the other arm lands far from
# its track and off its forearm's length. Chosen on the dance; the walk held out (bench/RESULTS.md
# "Coverage: the pair gate's second test by track and bones").
TRACK_HALF_WINDOW = 3
TRACK_MAX_M = 0.06
BONE_TOLERANCE = 0.2
# The points so judged (`limb_points` order): the head, feet, hips and knees. Not the hands: on the
# dance a wrist a view puts on the other arm lies as near its track and its forearm's length as a
# right one (the hands the gate refused: right ones 11-122 mm from their track, wrong ones 35-479 mm,
# their forearms 0.8-1.2 of the take's alike); not the elbows (none the gate refused was right), nor
# the shoulders (those let in on the dance's cam2 + cam3 moved its arms: left hand p95 171 -> 191 mm).
TRACK_POINTS = (0, 3, 4, 9, 10, 11, 12)


def rescued_by_track(kept: np.ndarray, candidates: np.ndarray, lengths: np.ndarray,
                     half_window: int = TRACK_HALF_WINDOW, max_off_track_m: float = TRACK_MAX_M,
                     bone_tolerance: float = BONE_TOLERANCE, points=TRACK_POINTS) -> np.ndarray:
    """(T, 13) the `limb_points` a whole take's gate refused that its track and bones let back in.

    kept (T, 13, 3): the points the gate kept (NaN elsewhere); candidates (T, 13, 3): the refused
    points' plain DLT (NaN where none); lengths (B,): HELD_BONES' lengths over the take (NaN: unknown);
    points: the indices that may be let in (the others stay refused). A candidate passes where at least two kept (or already let in) frames of its point lie within
    half_window frames of it, the straight line fitted through them passes within max_off_track_m of
    it, and at least one of its HELD_BONES has its other end known in that frame, each such bone
    within bone_tolerance (a share) of its length. Grown from the kept frames inward, round by round
    (a run of refused frames is judged from its ends), each round against the positions known before it."""
    X = np.array(kept, np.float64)
    cand = np.asarray(candidates, np.float64)
    T, P = X.shape[:2]
    known = np.isfinite(X).all(-1)
    open_ = np.isfinite(cand).all(-1) & ~known
    open_ &= np.isin(np.arange(P), points)
    rescued = np.zeros((T, P), bool)
    lengths = np.asarray(lengths, np.float64)
    offsets = np.array([d for d in range(-half_window, half_window + 1) if d])
    while open_.any():
        passed = np.zeros((T, P), bool)
        for t, p in zip(*np.nonzero(open_)):
            s = t + offsets
            s = s[(s >= 0) & (s < T)]
            s = s[known[s, p]]
            if len(s) < 2:
                continue
            A = np.stack([np.ones(len(s)), s - t], axis=1)
            line, *_ = np.linalg.lstsq(A, X[s, p], rcond=None)     # line[0]: the track at frame t
            if not np.linalg.norm(cand[t, p] - line[0]) <= max_off_track_m:
                continue
            judged = [(abs(np.linalg.norm(cand[t, p] - X[t, b + a - p]) / lengths[i] - 1.0) <= bone_tolerance)
                      for i, (a, b) in enumerate(HELD_BONES) if p in (a, b) and np.isfinite(lengths[i])
                      and known[t, b + a - p]]
            passed[t, p] = bool(judged) and all(judged)
        if not passed.any():
            break
        X[passed] = cand[passed]
        known |= passed
        rescued |= passed
        open_ &= ~passed
    return rescued


def take_rescued_by_track(group, triangulations, held_limbs: np.ndarray, lengths: np.ndarray, **track_kw):
    """A take of two views after the bone hold (`take_holding_bone_lengths`: its results' positions
    held, `held_limbs` (T, 8, 3), `lengths` (B,)) with the points the gate refused and `rescued_by_track`
    lets back in (track_kw: its thresholds): (the results, those effectors valid at their plain DLT,
    status ok, confidence the smaller of the views'; held_limbs with those shoulders, elbows, hips and
    knees at their plain DLT; rescued (T, 13) in `limb_points` order)."""
    rs = list(triangulations)
    if not rs:
        return rs, held_limbs, np.zeros((0, 13), bool)
    limb_px, limb_conf = _limb_points_of(rs)                                      # (2, T, 13, ...)
    eff = np.stack([np.where(r.valid[:, None], r.positions, np.nan) for r in rs])
    kept = np.concatenate([eff, np.full(eff.shape[:1] + (8, 3), np.nan)], axis=1)
    kept[:, list(HELD_LIMB_POINTS)] = held_limbs
    seen = (np.isfinite(limb_px).all(-1) & (limb_conf > 0)).all(axis=0)          # both views give it
    plain = group.triangulate(limb_px, limb_conf, max_reprojection_px=np.inf)
    cand = np.where((seen & plain.valid & ~np.isfinite(kept).all(-1))[..., None], plain.points, np.nan)
    rescued = rescued_by_track(kept, cand, lengths, **track_kw)
    held = np.where(rescued[:, list(HELD_LIMB_POINTS), None], cand[:, list(HELD_LIMB_POINTS)], held_limbs)
    err = np.nanmax(np.where(np.isfinite(plain.errors), plain.errors, -np.inf), axis=0)     # (T, 13)
    conf = limb_conf.min(axis=0)
    out = []
    for t, r in enumerate(rs):
        e = rescued[t, :5]
        if e.any():
            r = replace(r, positions=np.where(e[:, None], cand[t, :5], r.positions), valid=r.valid | e,
                        status=np.where(e, OK, r.status).astype(r.status.dtype),
                        confidence=np.where(e, conf[t, :5], r.confidence).astype(np.float32),
                        reprojection_error=np.where(e, err[t, :5], r.reprojection_error))
        out.append(r)
    return out, held, rescued


# The whole-body points after the five effectors (design/CONVENTIONS.md "The whole body": the order
# of motion.body.full.BODY_POINTS) by their MediaPipe keypoints: the shoulders, elbows, hips and
# knees of `limb_points` (the bone hold's), then the nose and ears that fix the head's orientation,
# then the heels and toes (MediaPipe's heel and foot index) the feet stand on.
BODY_POINT_KEYPOINTS = {"LeftShoulder": "left_shoulder", "RightShoulder": "right_shoulder",
                        "LeftElbow": "left_elbow", "RightElbow": "right_elbow", "LeftHip": "left_hip",
                        "RightHip": "right_hip", "LeftKnee": "left_knee", "RightKnee": "right_knee",
                        "Nose": "nose", "LeftEar": "left_ear", "RightEar": "right_ear",
                        "LeftHeel": "left_heel", "RightHeel": "right_heel", "LeftToe": "left_foot_index",
                        "RightToe": "right_foot_index"}
# The body points after the limbs' (shoulders .. knees): triangulated from the views' keypoints as they are.
_OTHER_BODY_KEYPOINTS = [_K[k] for k in list(BODY_POINT_KEYPOINTS.values())[len(HELD_LIMB_POINTS):]]


def body_points_of(group, triangulations, max_reprojection_px: float = 15.0, held: np.ndarray | None = None,
                   set_aside_px=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The whole-body points (BODY_POINT_KEYPOINTS) of T `triangulate_pose_views` results, triangulated
    from their views' labels after the left/right fix (a view off by more than max_reprojection_px
    dropped; seen in one view only or off in both: missing, NaN, never zero): (points (T, B, 3),
    valid (T, B), confidence (T, B): the smaller of the views' that were used, 0 where missing), B = 15.
    The shoulders, elbows, hips and knees are `limb_points`' chain, which the bone hold triangulates too;
    held (T, 8, 3): them holding the bones (`take_holding_bone_lengths`), used wherever given (the same
    triangulation, moved, and the points the hold recovered from the gate and judged; their
    confidence the smaller of their views'). set_aside_px: three or more views, a view set aside where
    it disagrees with the others' fit (motion.capture.multiview.triangulate_views; None: not used)."""
    rs = list(triangulations)
    nb = len(BODY_POINT_KEYPOINTS)
    if not rs:
        return np.zeros((0, nb, 3)), np.zeros((0, nb), bool), np.zeros((0, nb), np.float32)
    limb_px, limb_conf = _limb_points_of(rs)                                      # (V, T, 13, ...)
    kpx = np.stack([r.keypoints_px for r in rs], axis=1)[:, :, _OTHER_BODY_KEYPOINTS]   # (V, T, 7, 2)
    kconf = np.stack([r.keypoints_conf for r in rs], axis=1)[:, :, _OTHER_BODY_KEYPOINTS].astype(np.float64)
    kconf = np.where(np.isfinite(kpx).all(-1), np.nan_to_num(kconf), 0.0)
    px = np.concatenate([limb_px[:, :, 5:], kpx], axis=2)
    conf = np.concatenate([limb_conf[:, :, 5:], kconf], axis=2)
    r = group.triangulate(px, conf, max_reprojection_px=max_reprojection_px, set_aside_px=set_aside_px)
    used_conf = np.where(r.used, conf, np.inf).min(axis=0)
    confidence = np.where(r.valid & np.isfinite(used_conf), used_conf, 0.0).astype(np.float32)
    points = np.where(r.valid[..., None], r.points, np.nan)
    if held is not None:
        held = np.asarray(held, np.float64)
        if held.shape != (len(rs), len(HELD_LIMB_POINTS), 3):
            raise ValueError(f"body_points_of: held must be ({len(rs)}, {len(HELD_LIMB_POINTS)}, 3), got {held.shape}")
        k = len(HELD_LIMB_POINTS)
        moved = np.isfinite(held).all(-1)
        points[:, :k] = np.where(moved[..., None], held, points[:, :k])
        recovered = moved & ~r.valid[:, :k]
        seen_conf = np.where(np.isfinite(px[:, :, :k]).all(-1) & (conf[:, :, :k] > 0), conf[:, :, :k], np.inf).min(axis=0)
        confidence[:, :k] = np.where(recovered, np.where(np.isfinite(seen_conf), seen_conf, 0.0), confidence[:, :k])
        valid = np.asarray(r.valid, bool).copy()
        valid[:, :k] |= moved
        return points, valid, confidence
    return points, np.asarray(r.valid, bool), confidence


def left_right_window(group, window: int, max_reprojection_px: float = 15.0):
    """A motion.capture.multiview.LeftRightWindow that decides each limb whole, for `triangulate_pose_views`."""
    from motion.capture.multiview import LeftRightWindow

    return LeftRightWindow(group, window, track_max_px=max_reprojection_px, **LIMB_LEFT_RIGHT)


@dataclass
class PoseTriangulation:
    """One instant's effectors: world positions (5, 3) NaN unless valid, valid (5,), confidence (5,)
    (the smaller of the two views', 0 when invalid), reprojection error (5,) px, status (5,)
    PAIR_STATUS; and the views' labels after the left/right fix: effectors_px (V, 5, 2),
    effectors_reason (V, 5), effectors_conf (V, 5), keypoints_px (V, K, 2), keypoints_conf (V, K),
    swapped (V, 2) (hands, feet: that view's labels were exchanged)."""

    positions: np.ndarray
    valid: np.ndarray
    confidence: np.ndarray
    reprojection_error: np.ndarray
    status: np.ndarray
    effectors_px: np.ndarray
    effectors_reason: np.ndarray
    effectors_conf: np.ndarray
    keypoints_px: np.ndarray
    keypoints_conf: np.ndarray
    swapped: np.ndarray


def _swap_rows(a: np.ndarray, pairs, on: bool) -> np.ndarray:
    a = a.copy()
    if on:
        for i, j in pairs:
            a[[i, j]] = a[[j, i]]
    return a


def swap_view_labels(swapped, px, conf, reason, kpx, kconf) -> tuple[np.ndarray, ...]:
    """One view's effectors px (5, 2), conf and reason (5,) and keypoints kpx (K, 2), kconf (K,) with
    its left/right decision swapped (G,) applied: G = 2 (hands, feet, each with its whole chain: the
    live decision) or 4 (the arm below the shoulder, the leg below the hip, the shoulders, the hips:
    `left_right_of_views`)."""
    sw = np.asarray(swapped, bool).reshape(-1)
    for g, on in enumerate(sw):
        if on:
            pairs, chain = _GROUP_EFFECTORS[len(sw)][g], [(_K[a], _K[b]) for a, b in _GROUP_CHAINS[len(sw)][g]]
            px, conf, reason = (_swap_rows(a, pairs, True) for a in (px, conf, reason))
            kpx, kconf = _swap_rows(kpx, chain, True), _swap_rows(kconf, chain, True)
    return px, conf, reason, kpx, kconf


def usable_views(effectors_px, effectors_conf, effectors_reason) -> tuple[np.ndarray, np.ndarray]:
    """Pixels (NaN) and confidences (0) of the observations a view's reason rules out; any leading shape."""
    reason = np.asarray(effectors_reason, np.uint8)
    px = np.array(effectors_px, np.float64)
    px[reason != OK] = np.nan
    return px, np.where(reason == OK, np.nan_to_num(np.asarray(effectors_conf, np.float64)), 0.0)


def left_right_over_take(group, effectors_px, effectors_conf, effectors_reason, keypoints_px, keypoints_conf,
                         max_reprojection_px: float = 15.0, trunk_apart: bool = False) -> np.ndarray:
    """(2, T, G) the left/right swaps of two views over a whole take, for `triangulate_pose_views(swapped=...)`.

    effectors_px (2, T, 5, 2), effectors_conf and effectors_reason (2, T, 5), keypoints_px
    (2, T, K, 2) and keypoints_conf (2, T, K) in KEYPOINT_NAMES order: `left_right_of_views` of the
    usable observations, wrong matches judged by max_reprojection_px (trunk_apart: the shoulders and hips
    decided apart from their limbs, G = 4).
    """
    px, conf = usable_views(effectors_px, effectors_conf, effectors_reason)
    return left_right_of_views(group, px, conf, keypoints_px, keypoints_conf, trunk_apart,
                               track_max_px=max_reprojection_px).swapped


def triangulate_pose_views(group, effectors_px, effectors_conf, effectors_reason, keypoints_px=None,
                           keypoints_conf=None, previous=None, max_reprojection_px: float = 15.0,
                           max_epipolar_px: float = 30.0, fix_left_right: bool = True,
                           left_right_window=None, swapped=None) -> PoseTriangulation:
    """One instant seen by two views: undo single-view left/right swaps, then triangulate.

    group: the pair (a motion.capture.multiview.CameraGroup of two cameras, the left one first).
    effectors_px (2, 5, 2), effectors_conf (2, 5),
    effectors_reason (2, 5) (MISSING_REASONS) of the left and right view; keypoints_px (2, K, 2)
    and keypoints_conf (2, K) in KEYPOINT_NAMES order (the nose gives the facing direction).
    previous (5, 3): the effectors' last known world positions (NaN: unknown), the continuity
    reference of the swap decision; with `left_right_window` (`left_right_window(...)`, a
    motion.capture.multiview.LeftRightWindow) the decision is made over that trailing window instead. The fix
    is motion.capture.multiview.resolve_left_right (hands and feet independently, each limb whole: LIMB_LEFT_RIGHT;
    facing from the nose and the head), the triangulation the confidence-weighted DLT
    of motion.capture.multiview; an effector seen in both views but off its epipolar line by more than
    `max_epipolar_px`, or reprojecting worse than `max_reprojection_px`, is not triangulated.
    swapped (2, G): the left/right decision already made (e.g. over a
    whole take, `left_right_over_take`): applied as given, nothing decided.
    """
    from motion.capture.multiview import EFFECTOR_SWAP_GROUPS, facing_from_views, resolve_left_right

    reason = np.array(effectors_reason, np.uint8).reshape(2, 5)
    px, conf = usable_views(np.reshape(effectors_px, (2, 5, 2)), np.reshape(effectors_conf, (2, 5)), reason)
    k = len(KEYPOINT_NAMES)
    kpx = np.full((2, k, 2), np.nan) if keypoints_px is None else np.array(keypoints_px, np.float64).reshape(2, k, 2)
    kconf = np.zeros((2, k), np.float32) if keypoints_conf is None else \
        np.array(keypoints_conf, np.float32).reshape(2, k)
    decided = swapped is not None
    swapped = np.array(swapped, bool).reshape(2, -1) if decided else np.zeros((2, len(EFFECTOR_SWAP_GROUPS)), bool)
    if not decided and fix_left_right and (conf > 0).any():
        nose, nconf = _nose(kpx[:, None], kconf[:, None])
        facing = facing_from_views(group, px[:, None, 0], conf[:, None, 0], nose, nconf, max_reprojection_px)
        lpx, lconf = limb_points(px, conf, kpx, kconf)
        if left_right_window is not None:
            lr = left_right_window.push(lpx, lconf, facing[0])
        else:
            prev = None if previous is None else np.vstack([np.asarray(previous, np.float64).reshape(5, 3),
                                                            np.full((len(_LIMB_KEYPOINTS), 3), np.nan)])
            lr = resolve_left_right(group, lpx[:, None], lconf[:, None], facing=facing, previous=prev,
                                    track_max_px=max_reprojection_px, **LIMB_LEFT_RIGHT)
        swapped = lr.swapped[:, 0]
    for v in range(2):
        px[v], conf[v], reason[v], kpx[v], kconf[v] = swap_view_labels(swapped[v], px[v], conf[v], reason[v],
                                                                       kpx[v], kconf[v])
    both = (reason == OK).all(axis=0)
    epi = group.epipolar_distance(np.where(both[:, None], px[0], np.nan), np.where(both[:, None], px[1], np.nan))
    off_line = both & ~(epi <= max_epipolar_px)
    r = group.triangulate(np.where(off_line[None, :, None], np.nan, px), np.where(off_line[None], 0.0, conf),
                          max_reprojection_px=max_reprojection_px)
    err = np.nanmax(np.where(np.isfinite(r.errors), r.errors, -np.inf), axis=0)
    err = np.where(np.isfinite(err), err, np.nan)
    bad_fit = both & ~off_line & ~r.valid
    status = pair_status(reason[0], reason[1], off_line, bad_fit)
    valid = (status == OK) & r.valid
    out_conf = np.where(valid, conf.min(axis=0), 0.0).astype(np.float32)
    return PoseTriangulation(np.where(valid[:, None], r.points, np.nan), valid, out_conf,
                             np.where(both & ~off_line, err, np.nan), status, px, reason,
                             conf.astype(np.float32), kpx, kconf, swapped)



class LivePoseTriangulation:
    """Two views' frames triangulated one at a time, as they come (live): `triangulate_pose_views`
    with what it carries from frame to frame — the effectors' last known positions (the swap
    decision's continuity reference), the left/right decision's trailing window of `window` frames
    (`left_right_window`; 1 or less: the previous frame only) and the head and hands holding each bone's
    length after its first `bone_warmup` frames (`BoneLengthHold`, when `hold_bone_lengths`).
    What the triangulate node runs in its live modes, and the benches run beside it.

    `push` takes one frame's effectors_px (2, 5, 2), effectors_conf and effectors_reason (2, 5),
    keypoints_px (2, K, 2) and keypoints_conf (2, K) and returns its PoseTriangulation, the
    positions held; `held_limbs` (8, 3) is then that frame's shoulders, elbows, hips and knees holding the bones
    (`body_points_of`'s `held`; NaN where not held). `bones`: the BoneLengthHold (its `lengths`), or None.
    """

    def __init__(self, group, max_reprojection_px: float = 15.0, max_epipolar_px: float = 30.0,
                 fix_left_right: bool = True, window: int = 30, hold_bone_lengths: bool = True,
                 bone_warmup: int = 30):
        self.group = group
        self.max_reprojection_px, self.max_epipolar_px = float(max_reprojection_px), float(max_epipolar_px)
        self.fix_left_right = bool(fix_left_right)
        # Decided over a window, one wrong early decision (a back view's guessed nose) is outvoted
        # instead of carried on by continuity (bench/RESULTS.md "Markerless video").
        self.window = left_right_window(self.group, window, max_reprojection_px) \
            if fix_left_right and window > 1 else None
        self.bones = BoneLengthHold(self.group, bone_warmup, max_reprojection_px) if hold_bone_lengths else None
        self.previous = np.full((5, 3), np.nan)
        self.held_limbs = np.full((len(HELD_LIMB_POINTS), 3), np.nan)

    def push(self, effectors_px, effectors_conf, effectors_reason, keypoints_px, keypoints_conf) -> PoseTriangulation:
        return self._carried(triangulate_pose_views(self.group, effectors_px, effectors_conf, effectors_reason,
                                                    keypoints_px, keypoints_conf, self.previous,
                                                    self.max_reprojection_px, self.max_epipolar_px,
                                                    self.fix_left_right, self.window))

    def _carried(self, r: PoseTriangulation) -> PoseTriangulation:
        """One frame's triangulation with the bones held, and what the next frame takes from it."""
        if self.bones is not None:
            positions, self.held_limbs = self.bones.hold(r)
            r = replace(r, positions=positions)
        self.previous = np.where(np.isfinite(r.positions), r.positions, self.previous)
        return r
