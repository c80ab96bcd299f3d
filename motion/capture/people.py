"""People, not a person: every person in each view, matched across two views, one actor followed.

With three or more cameras the actor is followed across the first two and found in each other view
as the person standing where the actor's torso projects (`actor_in_view`).

MediaPipe's legacy pose (motion.capture.pose) finds one person per image, the most prominent, and
in video mode keeps following whichever it found. With bystanders in the room each camera's detector
may follow someone else. This module owns the three steps that make a take follow one actor:

1. `PeopleDetector`: every person in one camera's images, with nothing but what the mediapipe
   0.10.21 wheel and OpenCV carry (no model fetched). Looking for people (`search`) proposes
   regions — the whole image with the people already found greyed out, OpenCV's built-in HOG
   people detector on the image at `hog_height` px, and overlapping square tiles (a person a
   quarter of the image's height is too small for the pose model on the whole image but not on a
   tile) — and runs MediaPipe Pose (static, model_complexity 1) on each region's crop. Between
   searches (every `search_every` frames, and a few frames after someone was lost) each person found
   is followed by the pose on a crop around their last box. The person MediaPipe's video mode
   follows on the whole image (motion.capture.pose.PoseDetector, the single-person detector) is
   one of them as that detector finds them, so a frame costs what the single-person detector
   costs plus one pose run per other person, and a take with one person gets the same keypoints.
2. `view_pairs`: the people of two views matched by epipolar consistency (the median distance of
   their keypoints seen in both to each other's epipolar line, motion.capture.stereo) and
   triangulated (motion.capture.multiview.CameraGroup: the torso's centre, its keypoints within the
   reprojection gate).
3. `ActorFollower`: over time, the actor is the pair whose torso centre is where the actor's was
   (within `gate_m` plus `step_m` a frame since last seen); chosen over the first `choose_frames`
   frames with a pair (`hold`: the frames wait for the choice), the most central and largest over
   them by default — each person followed through those frames in both views at once (a pair), their
   mean prominence, a frame they are not seen in counting 0, so one frame where a bystander happens
   to look bigger does not decide — (`person`: an index into that list, or an image position "x,y"
   in the left view inside a person's box at the first of those frames); `push` alone chooses at
   the first frame. A frame with no pair near
   the actor is `lost`; two pairs near it within `ambiguity_m` of each other, `ambiguous`; a pair
   that was seen apart from the actor (a bystander, remembered with its position) never becomes the
   actor, even after the actor was lost.

Arrays of one view's people (what CameraKeypoints' `people_*` fields carry): boxes (P, 4) x0, y0,
x1, y1 px; keypoints (P, K, 2) px (NaN missing), confidences (P, K), reasons (P, K)
(motion.capture.pose.MISSING_REASONS), K = motion.capture.pose.KEYPOINT_NAMES.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import cv2
import numpy as np

from motion.capture.pose import (AMBIGUOUS, KEYPOINT_NAMES, NO_PERSON, OTHER_PERSON, MediaPipeHolder,
                                 PoseResult, bgr_image, effectors_from_keypoints, empty_result, mediapipe_pose,
                                 landmarks_box, landmarks_px, result_from_keypoints, torso_centre_and_size)

_K = {n: i for i, n in enumerate(KEYPOINT_NAMES)}
_TORSO = [_K[n] for n in ("left_shoulder", "right_shoulder", "left_hip", "right_hip")]
# Each keypoint's mirror image (left_* <-> right_*).
_MIRROR = [_K[n.replace("left_", "@").replace("right_", "left_").replace("@", "right_")] for n in KEYPOINT_NAMES]


@dataclass
class ViewPeople:
    """One image's people as arrays (see the module docstring); `width`, `height` px of the image."""

    boxes: np.ndarray              # (P, 4)
    keypoints_px: np.ndarray       # (P, K, 2)
    keypoints_conf: np.ndarray     # (P, K)
    keypoints_reason: np.ndarray   # (P, K)
    width: int = 0
    height: int = 0

    def __len__(self) -> int:
        return len(self.boxes)

    def result(self, i: int) -> PoseResult:
        """Person i as a PoseResult (its five effectors from its keypoints)."""
        r = result_from_keypoints(self.keypoints_px[i], self.keypoints_conf[i], self.keypoints_reason[i])
        r.box = np.asarray(self.boxes[i], np.float64)
        return r

    @classmethod
    def of(cls, results: Sequence[PoseResult], width: int, height: int) -> "ViewPeople":
        k = len(KEYPOINT_NAMES)
        if not results:
            return cls(np.zeros((0, 4)), np.zeros((0, k, 2)), np.zeros((0, k), np.float32), np.zeros((0, k), np.uint8),
                       width, height)
        return cls(np.stack([r.box for r in results]), np.stack([r.keypoints_px for r in results]),
                   np.stack([r.keypoints_conf for r in results]), np.stack([r.keypoints_reason for r in results]),
                   width, height)


def prominence(boxes, width: int, height: int) -> np.ndarray:
    """(P,) how central and large each box is in its image: its height over the image's, times one
    less its centre's distance from the image's centre over half the diagonal (1 is a person filling
    the image's height at its centre)."""
    b = np.asarray(boxes, np.float64).reshape(-1, 4)
    centre = 0.5 * (b[:, :2] + b[:, 2:])
    off = np.linalg.norm(centre - [0.5 * width, 0.5 * height], axis=1) / (0.5 * np.hypot(width, height))
    return np.clip((b[:, 3] - b[:, 1]) / height, 0, 1) * np.clip(1 - off, 0, 1)


def _same_person(a: PoseResult, b: PoseResult) -> bool:
    """Two detections of one person: torso centres within half a torso length (else boxes mostly shared)."""
    ca, sa = torso_centre_and_size(a.keypoints_px)
    cb, sb = torso_centre_and_size(b.keypoints_px)
    if np.isfinite(sa) and np.isfinite(sb):
        return bool(np.linalg.norm(ca - cb) < 0.5 * max(sa, sb))
    x0, y0 = np.maximum(a.box[:2], b.box[:2])
    x1, y1 = np.minimum(a.box[2:], b.box[2:])
    inter = max(0.0, x1 - x0) * max(0.0, y1 - y0)
    small = min(np.prod(a.box[2:] - a.box[:2]), np.prod(b.box[2:] - b.box[:2]))
    return bool(small > 0 and inter / small > 0.6)


def _inside(box, boxes) -> bool:
    """The centre of `box` lies inside one of `boxes`."""
    c = 0.5 * (np.asarray(box[:2]) + np.asarray(box[2:]))
    return any(b[0] <= c[0] <= b[2] and b[1] <= c[1] <= b[3] for b in boxes)


def square_crop(box, width: int, height: int, margin: float = 0.3, min_side: int = 128) -> tuple[int, int, int, int]:
    """(x0, y0, x1, y1) integer square crop around `box` with `margin` of its larger side each way,
    inside the image (MediaPipe's pose detector letterboxes its input to a square anyway)."""
    x0, y0, x1, y1 = np.asarray(box, np.float64)
    side = max(x1 - x0, y1 - y0, min_side) * (1 + 2 * margin)
    cx, cy = 0.5 * (x0 + x1), 0.5 * (y0 + y1)
    a0, b0 = int(max(0, cx - side / 2)), int(max(0, cy - side / 2))
    a1, b1 = int(min(width, cx + side / 2)), int(min(height, cy + side / 2))
    return a0, b0, a1, b1


class PeopleDetector(MediaPipeHolder):
    """Every person in one camera's BGR images (see the module docstring, step 1).

    max_people: people followed at most; search_every: frames between looks for new people (and
    search_every / 6 after someone was lost); min_height_frac: a person's box must be at least this share of
    the image's height (smaller ones are too few pixels for the pose model); min_torso_visibility:
    the mean visibility of the shoulders and hips a detection needs (a wall or a table taken for a
    body seldom has it). `detect(image)` returns the people as PoseResults (with `box`), the most
    central and largest first.
    """

    def __init__(self, min_visibility: float = 0.5, max_people: int = 4, search_every: int = 30,
                 hog_height: int = 480, min_height_frac: float = 0.12, min_torso_visibility: float = 0.6,
                 min_detection_confidence: float = 0.5, whole_image: bool = True):
        if max_people < 1:
            raise ValueError(f"max_people must be >= 1, got {max_people}")
        if search_every < 1:
            raise ValueError(f"search_every must be >= 1 frame, got {search_every}")
        mp_pose = mediapipe_pose("the people detector")
        self.min_visibility, self.max_people, self.search_every = float(min_visibility), int(max_people), int(search_every)
        self.hog_height, self.min_height_frac = int(hog_height), float(min_height_frac)
        self.min_torso_visibility = float(min_torso_visibility)
        # Static mode: each crop is its own image (a crop moves with its person; video mode's
        # tracking would carry one crop's region of interest into the next crop's coordinates).
        self._pose = mp_pose.Pose(static_image_mode=True, model_complexity=1, smooth_landmarks=False,
                                  enable_segmentation=False, min_detection_confidence=min_detection_confidence)
        # whole_image: the person MediaPipe's video mode follows on the whole image (the
        # single-person detector, without its jump rule) is one of them, as that detector finds
        # them; only the others cost a pose run on a crop each.
        self._whole = None
        if whole_image:
            from motion.capture.pose import PoseDetector

            self._whole = PoseDetector(min_visibility, max_jump=0, min_detection_confidence=min_detection_confidence)
        self._hog = cv2.HOGDescriptor()
        self._hog.setSVMDetector(cv2.HOGDescriptor_getDefaultPeopleDetector())
        self.people: list[PoseResult] = []
        self.frames = 0
        self.poses = 0            # pose model runs (a frame's cost in pose runs)
        self.searches = 0
        self._last_search = -self.search_every        # look at the first frame

    def _pose_in(self, img: np.ndarray, region) -> PoseResult | None:
        """The pose model on the BGR image's crop `region` (only the crop turned to RGB)."""
        x0, y0, x1, y1 = region
        if x1 - x0 < 32 or y1 - y0 < 32:
            return None
        h, w = img.shape[:2]
        self.poses += 1
        out = self._pose.process(cv2.cvtColor(img[y0:y1, x0:x1], cv2.COLOR_BGR2RGB))
        if out.pose_landmarks is None:
            return None
        every, raw, vis = landmarks_px(out.pose_landmarks.landmark, x1 - x0, y1 - y0, x0, y0)
        if vis[_TORSO].mean() < self.min_torso_visibility:
            return None
        box = landmarks_box(every, w, h)
        if box[3] - box[1] < self.min_height_frac * h:
            return None
        r = effectors_from_keypoints(raw, vis, w, h, self.min_visibility)
        r.box = box
        return r

    def _add(self, found: list, r: PoseResult | None) -> bool:
        if r is None or len(found) >= self.max_people:
            return False
        if any(_same_person(f, r) for f in found):    # the first found stays: the whole image's, then the followed
            return False
        found.append(r)
        return True

    def _search(self, img: np.ndarray, found: list) -> None:
        h, w = img.shape[:2]
        self.searches += 1
        greyed = [-1, img]   # [people greyed out, the image]: made again only when someone was found

        def masked():        # the people found greyed out: the pose model takes someone else
            if greyed[0] != len(found):
                m = img.copy()
                for f in found:     # the box itself, a little larger: not a square that would hide a neighbour
                    pad = 0.05 * (f.box[2:] - f.box[:2])
                    x0, y0 = np.maximum(0, f.box[:2] - pad).astype(int)
                    x1, y1 = np.minimum([w, h], f.box[2:] + pad).astype(int)
                    m[y0:y1 + 1, x0:x1 + 1] = 127
                greyed[:] = [len(found), m]
            return greyed[1]

        # The whole image (the most prominent person left), HOG's upright people found on a small
        # image (each region the pose model on its crop), then tiles.
        for _ in range(self.max_people):
            if not self._add(found, self._pose_in(masked(), (0, 0, w, h))):
                break
        s = min(1.0, self.hog_height / h)
        rects, _ = self._hog.detectMultiScale(cv2.resize(img, None, fx=s, fy=s) if s < 1 else img,
                                              winStride=(8, 8), padding=(8, 8), scale=1.05)
        for r in np.reshape(rects, (-1, 4)):
            box = np.r_[r[:2], r[:2] + r[2:]] / s
            if len(found) < self.max_people and not _inside(box, [f.box for f in found]):
                self._add(found, self._pose_in(img, square_crop(box, w, h)))
        side = int(min(w, h) * 2 / 3)
        for y in np.linspace(0, h - side, max(2, round(2 * h / side) - 1)).astype(int):
            for x in np.linspace(0, w - side, max(2, round(2 * w / side) - 1)).astype(int):
                if len(found) < self.max_people:
                    self._add(found, self._pose_in(masked(), (x, y, x + side, y + side)))

    def detect(self, image_bgr: np.ndarray) -> list[PoseResult]:
        img = bgr_image(image_bgr)
        h, w = img.shape[:2]
        found: list[PoseResult] = []
        if self._whole is not None:
            r = self._whole.detect(img)
            if r.person and r.box is not None:
                found.append(r)
        for prev in self.people:
            if not any(_same_person(prev, f) for f in found):
                self._add(found, self._pose_in(img, square_crop(prev.box, w, h)))
        # Looked for every search_every frames, and soon after someone was lost (not every frame
        # for a flickering one).
        since = self.frames - self._last_search
        if since >= self.search_every or (len(found) < len(self.people) and since >= max(1, self.search_every // 6)):
            self._search(img, found)
            self._last_search = self.frames
        self.frames += 1
        order = np.argsort(-prominence(np.array([f.box for f in found]).reshape(-1, 4), w, h), kind="stable")
        self.people = [found[i] for i in order]
        return list(self.people)

    def close(self) -> None:
        super().close()
        if self._whole is not None:
            self._whole.close()


# ---- two views -----------------------------------------------------------------------------------

@dataclass
class ViewPair:
    """Person `left` of the left view and `right` of the right view taken for one person."""

    left: int
    right: int
    epipolar_px: float        # median distance of their common keypoints to each other's epipolar line
    centre: np.ndarray        # (3,) world position of the torso's centre (NaN: not triangulated)
    prominence: float         # mean of both views' `prominence`


def view_pairs(group, left: ViewPeople, right: ViewPeople, max_epipolar_px: float = 30.0,
               max_reprojection_px: float = 15.0, min_common: int = 4) -> list[ViewPair]:
    """Every (left person, right person) whose keypoints seen in both (at least `min_common`) lie
    within `max_epipolar_px` (median) of each other's epipolar lines (the right's labels as they are
    or mirrored) and whose torso triangulates
    within `max_reprojection_px`, best first (smallest epipolar distance). group: the pair's
    motion.capture.multiview.CameraGroup (left camera first)."""
    out = []
    pl = prominence(left.boxes, left.width or 1, left.height or 1)
    pr = prominence(right.boxes, right.width or 1, right.height or 1)
    for i in range(len(left)):
        for j in range(len(right)):
            a = left.keypoints_px[i]
            best = None
            # A view may have the person's left and right exchanged (a back taken for a front):
            # matched as labelled and mirrored, the better kept.
            for b in (right.keypoints_px[j], right.keypoints_px[j][_MIRROR]):
                common = np.isfinite(a).all(1) & np.isfinite(b).all(1)
                if common.sum() < min_common:
                    continue
                epi = float(np.median(group.epipolar_distance(a[common], b[common])))
                if best is None or epi < best[0]:
                    best = (epi, b, common)
            if best is None or not best[0] <= max_epipolar_px:
                continue
            epi, b, common = best
            torso = [k for k in _TORSO if common[k]] or list(np.flatnonzero(common))
            tri = group.triangulate(np.stack([a[torso], b[torso]]), max_reprojection_px=max_reprojection_px)
            if not tri.valid.any():
                continue
            out.append(ViewPair(i, j, epi, tri.points[tri.valid].mean(axis=0), float(0.5 * (pl[i] + pr[j]))))
    return sorted(out, key=lambda p: p.epipolar_px)


def one_to_one(pairs: Sequence[ViewPair]) -> list[ViewPair]:
    """The pairs each person takes part in once, the most consistent first (greedy over epipolar distance)."""
    used_l, used_r, out = set(), set(), []
    for p in sorted(pairs, key=lambda p: p.epipolar_px):
        if p.left not in used_l and p.right not in used_r:
            used_l.add(p.left)
            used_r.add(p.right)
            out.append(p)
    return out


class PersonChoiceError(ValueError):
    """`person` matches no one of those found at the start; the message lists who was found."""


def parse_person(person) -> int | tuple[float, float]:
    """The `person` setting: '' (or None) -> 0, 'N' -> index N, 'X,Y' -> a left-view position (px)."""
    text = "" if person is None else str(person).strip()
    if not text:
        return 0
    parts = [p.strip() for p in text.strip("[]()").split(",")]
    try:
        if len(parts) == 1 and float(parts[0]).is_integer() and float(parts[0]) >= 0:
            return int(float(parts[0]))
        if len(parts) == 2:
            return float(parts[0]), float(parts[1])
    except ValueError:
        pass
    raise PersonChoiceError(f"person={person!r}: expected an index (0, 1, ... as listed at the start) or a "
                            f"left-image position 'x,y' in px")


def describe_pair(n: int, p: ViewPair, left: ViewPeople, right: ViewPeople) -> str:
    """'N: left box (x0,y0)-(x1,y1) px, right box ..., at (x, y, z) m' for logs and errors."""
    def box(b):
        return f"({b[0]:.0f},{b[1]:.0f})-({b[2]:.0f},{b[3]:.0f})"

    return (f"{n}: left box {box(left.boxes[p.left])} px, right box {box(right.boxes[p.right])} px, at "
            f"({p.centre[0]:.2f}, {p.centre[1]:.2f}, {p.centre[2]:.2f}) m")


def describe_pairs(pairs: Sequence[ViewPair], left: ViewPeople, right: ViewPeople) -> str:
    """'0: left box (x0,y0)-(x1,y1) px, right box ..., at (x, y, z) m; 1: ...' for logs and errors."""
    return "; ".join(describe_pair(n, p, left, right) for n, p in enumerate(pairs)) or "no one seen by both cameras"


# ActorFollower statuses of a frame.
ACTOR, LOST, AMBIGUOUS_ACTOR, NOT_CHOSEN = "actor", "lost", "ambiguous", "not chosen yet"


@dataclass
class ActorChoice:
    """A frame's actor: index into each view's people (None: not there), the status, the pair."""

    left: int | None
    right: int | None
    status: str
    pair: ViewPair | None = None


@dataclass
class _Bystander:
    centre: np.ndarray
    frame: int


class ActorFollower:
    """Follows one actor through a take (see the module docstring, step 3); pure state, no detector.

    `push(frame, left, right)` takes one frame's ViewPeople of both views and returns its
    ActorChoice. The actor is chosen at the first frame where someone is seen by both cameras
    (`listing`: who was found there, in the order `person` indexes); a `person` that matches no one
    there raises PersonChoiceError naming them. `counts`: frames per status.
    gate_m / step_m: the actor's torso centre may be this far (m) from where it was last, plus
    step_m for each frame since (capped at max_gate_m); ambiguity_m: a second pair within the gate
    nearer than this to the first makes the frame ambiguous; bystander_m: a pair this near a
    bystander's last position is that bystander.
    """

    def __init__(self, group, person="", max_epipolar_px: float = 30.0,
                 max_reprojection_px: float = 15.0, gate_m: float = 0.35, step_m: float = 0.05,
                 max_gate_m: float = 1.0, ambiguity_m: float = 0.25, bystander_m: float = 0.4,
                 choose_frames: int = 10):
        if int(choose_frames) != choose_frames or choose_frames < 1:
            raise ValueError(f"choose_frames must be a whole number of frames >= 1, got {choose_frames!r}")
        self.choose_frames = int(choose_frames)
        self.held: list[tuple] = []       # (frame, left, right, pairs) waiting for the choice (`hold`)
        self.chosen: tuple[int, np.ndarray] | None = None           # (frame, torso centre) chosen over them
        self.group = group
        self.person = parse_person(person)
        self.max_epipolar_px, self.max_reprojection_px = float(max_epipolar_px), float(max_reprojection_px)
        self.gate_m, self.step_m, self.max_gate_m = float(gate_m), float(step_m), float(max_gate_m)
        self.ambiguity_m, self.bystander_m = float(ambiguity_m), float(bystander_m)
        self.centre: np.ndarray | None = None    # the actor's torso centre when last seen
        self.last_frame = -1
        self.bystanders: list[_Bystander] = []
        self.listing = ""
        self.start_frame = -1
        self.counts = {ACTOR: 0, LOST: 0, AMBIGUOUS_ACTOR: 0, NOT_CHOSEN: 0}

    def _pairs(self, left: ViewPeople, right: ViewPeople) -> list[ViewPair]:
        # One pair per person (the most consistent first): a phantom pair, one view's person matched
        # with another person in the other view, gives way to their true pairs.
        return one_to_one([p for p in view_pairs(self.group, left, right, self.max_epipolar_px,
                                                 self.max_reprojection_px) if np.isfinite(p.centre).all()])

    def hold(self, frame: int, left: ViewPeople, right: ViewPeople) -> list[tuple[int, ActorChoice]]:
        """`push` with the actor chosen over the first `choose_frames` frames with a pair: until
        then the frames are held (nothing returned); then the actor is chosen over them and every
        held frame is followed and returned, [(frame, ActorChoice)] in order; after that each frame
        is returned as it comes. `release` gives what is still held at the end of a take."""
        if self.centre is not None or self.chosen is not None and not self.held:
            return [(frame, self.push(frame, left, right))]
        self.held.append((frame, left, right, self._pairs(left, right)))
        return self.release() if sum(bool(h[3]) for h in self.held) >= self.choose_frames else []

    def release(self) -> list[tuple[int, ActorChoice]]:
        """The held frames (`hold`) followed, the actor chosen over them (none with a pair: all not chosen)."""
        held, self.held = self.held, []
        if any(h[3] for h in held):
            self._choose_over(held)
        return [(f, self.push(f, lv, rv, ps)) for f, lv, rv, ps in held]

    def _choose_over(self, frames) -> None:
        """The actor over `frames` [(frame, left, right, their pairs)]: each person's pairs followed
        through them (the nearest within the actor's gate, greedily, the most prominent first),
        listed by their mean prominence over the frames with a pair; `person` picks from the list."""
        tracks: list[dict] = []        # {"first": (frame, pair, left, right), "centre", "last", "score"}
        with_pairs = 0
        for frame, left, right, pairs in frames:
            with_pairs += bool(pairs)
            used: set[int] = set()
            for p in sorted(pairs, key=lambda p: -p.prominence):
                gate = {k: min(self.max_gate_m, self.gate_m + self.step_m * (frame - tr["last"] - 1))
                        for k, tr in enumerate(tracks) if k not in used}
                near = [(float(np.linalg.norm(p.centre - tracks[k]["centre"])), k) for k in gate
                        if np.linalg.norm(p.centre - tracks[k]["centre"]) <= gate[k]]
                if near:
                    k = min(near)[1]
                    tracks[k].update(centre=p.centre, last=frame, score=tracks[k]["score"] + p.prominence)
                else:
                    k = len(tracks)
                    tracks.append({"first": (frame, p, left, right), "centre": p.centre, "last": frame,
                                   "score": p.prominence})
                used.add(k)
        tracks.sort(key=lambda tr: -tr["score"])
        start = min(tr["first"][0] for tr in tracks)
        self.listing = "; ".join(
            describe_pair(n, *tr["first"][1:]) + (f" (from frame {tr['first'][0]})" if tr["first"][0] != start else "")
            + f", prominence {tr['score'] / with_pairs:.2f}" for n, tr in enumerate(tracks))
        left = next(lv for f, lv, _, _ in frames if f == start)
        actor = self._pick(start, [tr["first"][1] for tr in tracks], left,
                           f" over frames {frames[0][0]}-{frames[-1][0]}",
                           [tr["first"][0] == start for tr in tracks])
        self.chosen = next((tr["first"][0], tr["first"][1].centre) for tr in tracks if tr["first"][1] is actor)

    def _choose(self, frame: int, pairs: list[ViewPair], left: ViewPeople, right: ViewPeople) -> ViewPair:
        listed = sorted(pairs, key=lambda p: -p.prominence)    # one to one already (_pairs)
        self.listing = describe_pairs(listed, left, right)
        return self._pick(frame, listed, left)

    def _pick(self, frame: int, listed: list[ViewPair], left: ViewPeople, over: str = "",
              at_frame: Sequence[bool] | None = None) -> ViewPair:
        """`person`'s pick from `listed` (frame: the first with a pair, `left` its left view; at_frame:
        which of `listed` are of that frame, the ones a left-image position can name)."""
        self.start_frame = frame
        if isinstance(self.person, int):
            if self.person < len(listed):
                return listed[self.person]
            raise PersonChoiceError(f"person={self.person}: frame {frame}, the first with someone seen by both "
                                    f"cameras, has {len(listed)} ({self.listing}){over}")
        x, y = self.person
        inside = [p for p, here in zip(listed, at_frame or [True] * len(listed)) if here
                  and left.boxes[p.left][0] <= x <= left.boxes[p.left][2]
                  and left.boxes[p.left][1] <= y <= left.boxes[p.left][3]]
        if not inside:
            raise PersonChoiceError(f"person={x:g},{y:g}: no one's box in the left image holds that position at "
                                    f"frame {frame}, the first with someone seen by both cameras ({self.listing}){over}")
        return min(inside, key=lambda p: np.prod(left.boxes[p.left][2:] - left.boxes[p.left][:2]))

    def _bystander_of(self, p: ViewPair, frame: int) -> _Bystander | None:
        """The bystander `p` is: the nearest within reach of where they were last, when nearer them than
        where the actor was (so a bystander's memory never swallows the actor)."""
        d_actor = np.inf if self.centre is None else np.linalg.norm(p.centre - self.centre)
        best, best_d = None, np.inf
        for b in self.bystanders:
            d = np.linalg.norm(p.centre - b.centre)
            if d < self.bystander_m + self.step_m * (frame - b.frame) and d < d_actor and d < best_d:
                best, best_d = b, d
        return best

    def _follow_bystanders(self, frame: int, others: Sequence[ViewPair], add: bool) -> None:
        """Each bystander moved to where they are now; with `add`, anyone else is a new bystander."""
        for p in others:
            b = self._bystander_of(p, frame)
            if b is not None:
                b.centre, b.frame = p.centre, frame
            elif add:
                self.bystanders.append(_Bystander(p.centre, frame))

    def push(self, frame: int, left: ViewPeople, right: ViewPeople,
             pairs: list[ViewPair] | None = None) -> ActorChoice:
        """The frame's choice; `pairs`: the frame's view pairs when already made (`hold`'s)."""
        pairs = self._pairs(left, right) if pairs is None else pairs
        if self.centre is None:
            if self.chosen is not None:         # chosen over the first frames (`hold`): from its first frame
                start, centre = self.chosen
                actor = min(pairs, key=lambda p: np.linalg.norm(p.centre - centre)) if frame >= start and pairs \
                    else None
                if actor is None:
                    self.counts[NOT_CHOSEN] += 1
                    return ActorChoice(None, None, NOT_CHOSEN)
            elif not pairs:
                self.counts[NOT_CHOSEN] += 1
                return ActorChoice(None, None, NOT_CHOSEN)
            else:
                actor = self._choose(frame, pairs, left, right)
            self._take(frame, actor, pairs)
            return ActorChoice(actor.left, actor.right, ACTOR, actor)
        gate = min(self.max_gate_m, self.gate_m + self.step_m * max(0, frame - self.last_frame - 1))
        dist = {id(p): float(np.linalg.norm(p.centre - self.centre)) for p in pairs}
        near = sorted((p for p in pairs if dist[id(p)] <= gate and self._bystander_of(p, frame) is None),
                      key=lambda p: dist[id(p)])
        if not near:
            self.counts[LOST] += 1
            self._follow_bystanders(frame, pairs, add=False)
            return ActorChoice(None, None, LOST)
        best = near[0]
        rivals = [p for p in near[1:] if np.linalg.norm(p.centre - best.centre) > 0.5 * self.ambiguity_m
                  and dist[id(p)] - dist[id(best)] < self.ambiguity_m]
        if rivals:
            self.counts[AMBIGUOUS_ACTOR] += 1
            self._follow_bystanders(frame, pairs, add=False)
            return ActorChoice(None, None, AMBIGUOUS_ACTOR)
        self._take(frame, best, pairs)
        return ActorChoice(best.left, best.right, ACTOR, best)

    def _take(self, frame: int, actor: ViewPair, pairs: Sequence[ViewPair]) -> None:
        self.centre, self.last_frame = actor.centre, frame
        self.counts[ACTOR] += 1
        # Everyone else seen with the actor is a bystander, from now on and for good.
        self._follow_bystanders(frame, [p for p in pairs if p is not actor], add=True)


def actor_results(left: ViewPeople, right: ViewPeople, choice: ActorChoice) -> tuple[PoseResult, PoseResult]:
    """Each view's PoseResult for the triangulation: the actor's, or all missing with why
    (ambiguous; other_person: people seen but not the actor; no_person)."""
    out = []
    for people, i in ((left, choice.left), (right, choice.right)):
        if i is not None:
            out.append(people.result(i))
            continue
        reason = AMBIGUOUS if choice.status == AMBIGUOUS_ACTOR else (OTHER_PERSON if len(people) else NO_PERSON)
        r = empty_result(reason)
        r.person = bool(len(people))
        out.append(r)
    return out[0], out[1]


# A third (fourth ...) camera's person is the actor when its torso centre lies within this many of
# its own torso lengths of the actor's torso centre (triangulated from the first two cameras)
# projected into that camera: a person beside the actor stands a torso length or more away.
VIEW_GATE_TORSOS = 0.5


def actor_in_view(camera, people: ViewPeople, centre: np.ndarray, gate_torsos: float = VIEW_GATE_TORSOS) -> int | None:
    """The person of one more camera's view (`camera`: its motion.capture.multiview.Camera) who is the
    actor whose torso centre is `centre` (3,) world (the first two cameras' ActorChoice.pair.centre):
    the person whose torso centre is nearest its projection, within gate_torsos of their torso
    length; None when no one is (or the centre is not known)."""
    if centre is None or not np.isfinite(centre).all() or not len(people):
        return None
    uv, depth = camera.project(np.asarray(centre, np.float64))
    if not np.isfinite(uv).all() or depth <= 0:
        return None
    best, best_d = None, np.inf
    for i in range(len(people)):
        c, size = torso_centre_and_size(np.asarray(people.keypoints_px[i], np.float64))
        d = float(np.linalg.norm(c - uv)) if np.isfinite(size) else np.inf
        if d <= gate_torsos * size and d < best_d:
            best, best_d = i, d
    return best


def actor_result_in_view(camera, people: ViewPeople, choice: ActorChoice) -> PoseResult:
    """One more camera's PoseResult for the triangulation (actor_results' for a third view): the
    person actor_in_view finds, or all missing with why (ambiguous, other_person, no_person)."""
    i = actor_in_view(camera, people, None if choice.pair is None else choice.pair.centre)
    if i is not None and choice.status != AMBIGUOUS_ACTOR:
        return people.result(i)
    r = empty_result(AMBIGUOUS if choice.status == AMBIGUOUS_ACTOR else (OTHER_PERSON if len(people) else NO_PERSON))
    r.person = bool(len(people))
    return r
