"""A take of pose keypoints from several cameras, as the triangulate node (detector `pose`) runs it.

What is here is the node's logic over arrays, so that the node only decodes, calls and publishes
(motion.capture.take_stream.PoseTakeStream strings it together, message by message, as the node runs it):

- `FrameJoin`: the cameras' one-frame rows joined by frame index. The streams come in frame order,
  so a frame still waiting when a camera it lacks has gone past it (or has ended, or more than
  `max_pending` frames wait) can no longer be completed: it goes out with the views it has.
- `ActorQueue`: several people in both views (detectors with `people` > 1): each frame's people
  matched across the two views and one actor followed (motion.capture.people.ActorFollower.hold);
  the frames before the actor is chosen wait here and come out in order once it is
  (`followed_frames`: the joined frames through it).
- `triangulate_take`: a recorded take decided whole (left_right_window 0): the left/right labels
  over all of it (motion.capture.pose.left_right_over_take), each frame triangulated with them (two
  cameras, other_hand: a hand one view puts on the other arm refused, `hands_refused`), the
  head, hands, shoulders, elbows and knees holding the take's bone lengths
  (motion.capture.pose.take_holding_bone_lengths), with two cameras the points the gates refused
  that their track and bones say are right let back in (rescue_by_track: motion.capture.pose.
  take_rescued_by_track), and the whole-body points (body_points_of).
  `off_epipolar_share` tells a take filmed by other cameras than the calibrated ones.
- `triangulate_views`: one instant over every view: two, the pair's triangulation as before
  (motion.capture.pose.triangulate_pose_views, its epipolar check); three or more, one score-weighted
  DLT of every view that saw an effector, a view that disagrees set aside per effector and frame
  (`ViewsTriangulation.set_aside`; over a recorded take, against the others' fit by its own scatter:
  `views_set_aside_px`, and an effector that leaves its track with a view left out fitted again to
  the views the track chooses: `effectors_by_track`; a hand off its forearm, to the views the forearm
  chooses: `effectors_by_bone`). A frame two or more of three or more cameras gave is triangulated
  from those (a camera whose video ended or whose detector is down leaves the take to the others).
- `pose_frame`: one frame's effectors, body points, status and views (a `PoseFrame`), from the whole
  take's result, from the live triangulation (motion.capture.pose.LivePoseTriangulation), or all
  missing (status "no partner frame") when one camera alone gave it.
- `TakeTally`: what the take's frames were (valid effectors and body points per frame, reasons,
  left/right swaps, frames without a partner, each camera's whole-view misses), and what the node
  says of them: its counts and stats, the end's summary, the take's faults (motion.capture.take_faults)
  and why nothing could be triangulated.
- `check_params` (the triangulate node's parameters that do not go together), `live_pose_triangulation`
  (the live triangulation its parameters set), the whole take's sentences (`TakeTriangulation.notes`,
  `off_epipolar_text`, `frame_by_frame_text`: the fallback when the whole take cannot be decided).

A frame's views (`got`): {camera: row}, a row a dict of "stamp", "px" (5, 2), "conf" (5,),
"reason" (5,) (motion.capture.pose.MISSING_REASONS), "kpx" (K, 2), "kconf" (K,), "names" (the
keypoint names), "people" (motion.capture.people.ViewPeople or None).
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass, replace

import numpy as np

from .multiview import BONE_CHOICE_TOLERANCE, TRACK_JUMP_M, views_by_bone, views_by_track
from .pose import (_K, _VIEW_CODES, AMBIGUOUS, feet_off_their_track, legs_apart_in_view, _limb_points_of, _torso_px, OTHER_HAND,
                   hands_on_other_hand, BODY_POINT_KEYPOINTS, HELD_LIMB_POINTS, KEYPOINT_NAMES, NO_PARTNER, NO_PERSON, OFF_EPIPOLAR, OK,
                   PAIR_STATUS, REPROJECTION, LivePoseTriangulation, PoseTriangulation, body_points_of, left_right_over_take,
                   pair_status, swap_view_labels, take_holding_bone_lengths, take_rescued_by_track, triangulate_pose_views,
                   usable_views)

FOOT_EFFECTORS = (3, 4)          # the effectors' left and right foot (motion.capture.pose's order)

# A frame's views as the pose functions take them (motion.capture.pose.triangulate_pose_views' order).
VIEW_FIELDS = ("px", "conf", "reason", "kpx", "kconf")

# A recorded take in which more than this share of the effectors both cameras saw are off the
# epipolar line does not fit the calibration (the demo's six pairs, frame by frame: 1-13 % with their
# own calibration; cam02+cam04 with cam01+cam03's 86 %, cam01+cam02 with cam03+cam04's 56 %).
MAX_OFF_EPIPOLAR_SHARE = 0.5
MIN_FIT_SAMPLES = 20


def check_params(p: dict, views) -> None:
    """The triangulate node's parameters (`p`) checked together for its camera inputs `views`:
    ValueError naming the parameter that is out of range."""
    for name in ("max_reprojection_px", "max_epipolar_px"):
        if not p[name] > 0:
            raise ValueError(f"parameter {name} must be > 0, got {p[name]}")
    if p["cameras"] and (len(p["cameras"]) != len(views) or not all(isinstance(c, str) for c in p["cameras"])):
        raise ValueError(f"parameter cameras must be {len(views)} camera names (one per input: {list(views)}), got "
                         f"{p['cameras']!r}")
    if p["left_right_window"] < 0:
        raise ValueError(f"parameter left_right_window must be >= 0 (0: the whole take), got {p['left_right_window']}")
    if p["bone_warmup"] < 1:
        raise ValueError(f"parameter bone_warmup must be >= 1 frame, got {p['bone_warmup']}")
    if p["max_pending"] < 1:
        raise ValueError(f"parameter max_pending must be >= 1, got {p['max_pending']}")


def live_pose_triangulation(group, params: dict):
    """The live triangulation as the triangulate node's params set it (`params`: the node's,
    bus.params.resolve_params of its Param table): motion.capture.pose.LivePoseTriangulation for a
    pair, LiveViewsTriangulation for three or more cameras."""
    live = LivePoseTriangulation if len(group) == 2 else LiveViewsTriangulation
    return live(group, params["max_reprojection_px"], params["max_epipolar_px"], params["left_right"],
                params["left_right_window"], params["hold_bone_lengths"], params["bone_warmup"])


def _in_keypoint_order(row: dict) -> dict:
    """A view's row with its keypoints (named by its "names") in KEYPOINT_NAMES order, those it lacks
    missing (a detector or a recording from before the heels and toes were kept)."""
    names = list(row["names"] or KEYPOINT_NAMES)
    if names == list(KEYPOINT_NAMES):
        return row
    kpx, kconf = np.full((len(KEYPOINT_NAMES), 2), np.nan), np.zeros(len(KEYPOINT_NAMES), np.float32)
    at = [(i, _K[n]) for i, n in enumerate(names) if n in _K]
    if at:
        src, dst = map(list, zip(*at))
        kpx[dst], kconf[dst] = np.asarray(row["kpx"], np.float64)[src], np.asarray(row["kconf"], np.float32)[src]
    return {**row, "kpx": kpx, "kconf": kconf, "names": list(KEYPOINT_NAMES)}


def stack_views(got: dict, cameras) -> dict:
    """The views' fields (px, conf, reason, kpx, kconf) stacked in `cameras`' order, the keypoints in
    KEYPOINT_NAMES order; a camera missing from `got` all missing (no person)."""
    k = len(KEYPOINT_NAMES)
    blank = {"px": np.full((5, 2), np.nan), "conf": np.zeros(5, np.float32), "reason": np.full(5, NO_PERSON, np.uint8),
             "kpx": np.full((k, 2), np.nan), "kconf": np.zeros(k, np.float32), "names": list(KEYPOINT_NAMES)}
    rows = [_in_keypoint_order(got[c]) if c in got else blank for c in cameras]
    return {f: np.stack([r[f] for r in rows]) for f in VIEW_FIELDS}


class FrameJoin:
    """The cameras' rows joined by frame index, out in frame order (see the module docstring).

    `add(camera, index, row)` keeps a row (False: its frame was already published, so it is late);
    `end(camera)` marks a stream ended; `ready(everything)` pops the frames that are complete or can
    no longer be ([(index, {camera: row})]). `last_published` is the caller's: the last frame it put out.
    """

    def __init__(self, cameras, max_pending: int):
        self.cameras = tuple(cameras)
        self.max_pending = int(max_pending)
        self.pending: dict[int, dict] = {}
        self.latest = {c: -1 for c in self.cameras}
        self.ended: set[str] = set()
        self.last_published = -1

    def add(self, camera: str, index: int, row: dict) -> bool:
        if index <= self.last_published:
            return False
        self.pending.setdefault(index, {})[camera] = row
        self.latest[camera] = max(self.latest[camera], index)
        return True

    def end(self, camera: str) -> None:
        self.ended.add(camera)

    def ready(self, everything: bool = False) -> list[tuple[int, dict]]:
        out = []
        while self.pending:
            idx = min(self.pending)
            got = self.pending[idx]
            lacking = [c for c in self.cameras if c not in got]
            hopeless = (everything or len(self.pending) > self.max_pending
                        or all(c in self.ended or self.latest[c] > idx for c in lacking))
            if not hopeless:
                # A camera has not reached this frame yet. Every later frame waits too: frames go
                # out in frame order (stamps only increase downstream).
                break
            del self.pending[idx]
            # in the cameras' order, not the rows' arrival order: a take's numbers must not depend on
            # which detector answered first (a 3-camera run and its replay differed by 4e-15 rad)
            out.append((idx, {c: got[c] for c in self.cameras if c in got}))
        return out


class ActorQueue:
    """Several people in every view (the actor followed across the first two cameras, found in the
    others by where it stands): each view's row replaced by the followed actor's (or all
    missing, and why), the frames before the actor is chosen held (see the module docstring).
    `push(index, got)` and, at the end of the take, `release()` give the frames out now, in order;
    both raise motion.capture.people.PersonChoiceError when `person` matches no one."""

    def __init__(self, group, person: str, max_epipolar_px: float, max_reprojection_px: float,
                 cameras=("left", "right")):
        self.group, self.person, self.cameras = group, person, tuple(cameras)
        self.max_epipolar_px, self.max_reprojection_px = max_epipolar_px, max_reprojection_px
        self.follower = None                        # motion.capture.people.ActorFollower, at the first people
        self.waiting: list[tuple[int, dict]] = []   # frames waiting for the actor's choice (in order)
        self.listed: str | None = None              # set once: the people found at the start, for the log

    def push(self, idx: int, got: dict) -> list[tuple[int, dict]]:
        from motion.capture.people import ActorFollower, PersonChoiceError

        # every camera's people: the actor followed across the first two (three or more: found in the
        # others where its torso projects, motion.capture.people.actor_in_view)
        people = len(got) == len(self.cameras) and all(got[c]["people"] is not None for c in self.cameras)
        if people and self.follower is None:
            self.follower = ActorFollower(self.group.stereo(0, 1), self.person, self.max_epipolar_px,
                                          self.max_reprojection_px)
        if self.follower is None or not (people or self.waiting):
            return [(idx, got)]
        self.waiting.append((idx, got))
        if not people:
            return []
        try:
            decided = dict(self.follower.hold(idx, *(got[c]["people"] for c in self.cameras[:2])))
        except PersonChoiceError:
            self.waiting = []
            raise
        return self._actor_views(decided)

    def release(self) -> list[tuple[int, dict]]:
        from motion.capture.people import PersonChoiceError

        if self.follower is None or not self.waiting:
            return []
        try:
            decided = dict(self.follower.release())
        except PersonChoiceError:
            self.waiting = []
            raise
        return self._actor_views(decided, everything=True)

    def _actor_views(self, decided: dict, everything: bool = False) -> list[tuple[int, dict]]:
        """The waiting frames out, in order, up to the last one `decided` ({frame: ActorChoice}) covers
        (frames without people among them as they are); each decided frame's views the actor's."""
        from motion.capture.people import actor_result_in_view, actor_results

        last = max(decided) if decided else -1
        out = []
        while self.waiting and (everything or self.waiting[0][0] <= last):
            idx, got = self.waiting.pop(0)
            choice = decided.get(idx)
            if choice is None:
                out.append((idx, got))
                continue
            if choice.pair is not None and self.listed is None:
                self.listed = f"frame {idx}: people seen by both cameras: {self.follower.listing}"
            views = {}
            results = list(actor_results(*(got[c]["people"] for c in self.cameras[:2]), choice))
            results += [actor_result_in_view(self.group.cameras[k], got[c]["people"], choice)
                        for k, c in enumerate(self.cameras) if k >= 2]
            for side, r in zip(self.cameras, results):
                views[side] = {**got[side], "px": r.effectors_px, "conf": r.effectors_conf,
                               "reason": r.effectors_reason, "kpx": r.keypoints_px, "kconf": r.keypoints_conf}
            out.append((idx, views))
        return out


def followed_frames(join: FrameJoin, actors: ActorQueue, everything: bool = False):
    """The frames out now, in order: those `join` has ready (FrameJoin.ready(everything)), each
    through `actors` (ActorQueue.push: the actor's views, or held until it is chosen). Raises
    motion.capture.people.PersonChoiceError as ActorQueue does (the frames after it are dropped)."""
    for idx, got in join.ready(everything):
        yield from actors.push(idx, got)


@dataclass
class ViewsTriangulation(PoseTriangulation):
    """A PoseTriangulation of three or more views, with each view's effectors set aside (V, 5): seen,
    but their reprojection disagreed with the other views' by more than max_reprojection_px; by_track
    (5,): the effectors whose views their track chose (`effectors_by_track`), by_bone (5,): the hands
    whose views their forearm chose (`effectors_by_bone`); None: none judged."""

    set_aside: np.ndarray | None = None
    by_track: np.ndarray | None = None
    by_bone: np.ndarray | None = None


def triangulate_views(group, effectors_px, effectors_conf, effectors_reason, keypoints_px, keypoints_conf,
                      swapped, max_reprojection_px: float = 15.0, max_epipolar_px: float = 30.0,
                      set_aside_px=None) -> PoseTriangulation:
    """One instant seen by the V views of `group` (their left/right `swapped` (V, G) decided, e.g. over
    the take): two views, motion.capture.pose.triangulate_pose_views (its epipolar check); three or
    more, every view that saw an effector in one DLT weighted by the detector's score
    (motion.capture.multiview.triangulate_views), a view whose reprojection disagrees with the others'
    set aside per effector and frame (`set_aside`). Not triangulated: seen in fewer than two views
    (status: the first two views' reasons, as the pair's PAIR_STATUS says them) or no fit within
    max_reprojection_px (status reprojection error). Fields as PoseTriangulation's, V views.
    set_aside_px (V,) px (three or more views; `views_set_aside_px`): a view is set aside, too, where its
    error against the fit of the others exceeds its own (None: only beyond max_reprojection_px)."""
    V = len(group)
    if V == 2:
        return triangulate_pose_views(group, effectors_px, effectors_conf, effectors_reason, keypoints_px,
                                      keypoints_conf, None, max_reprojection_px, max_epipolar_px, swapped=swapped)
    reason = np.array(effectors_reason, np.uint8).reshape(V, 5)
    px, conf = usable_views(np.reshape(effectors_px, (V, 5, 2)), np.reshape(effectors_conf, (V, 5)), reason)
    k = len(KEYPOINT_NAMES)
    kpx = np.array(keypoints_px, np.float64).reshape(V, k, 2)
    kconf = np.array(keypoints_conf, np.float32).reshape(V, k)
    swapped = np.array(swapped, bool).reshape(V, -1)
    for v in range(V):
        px[v], conf[v], reason[v], kpx[v], kconf[v] = swap_view_labels(swapped[v], px[v], conf[v], reason[v],
                                                                       kpx[v], kconf[v])
    r = group.triangulate(px, conf, max_reprojection_px=max_reprojection_px, set_aside_px=set_aside_px)
    err = np.nanmax(np.where(np.isfinite(r.errors), r.errors, -np.inf), axis=0)
    err = np.where(np.isfinite(err), err, np.nan)
    seen = (reason == OK).sum(axis=0) >= 2
    status = np.where(seen, np.where(r.valid, OK, REPROJECTION), pair_status(reason[0], reason[1], False, False))
    status = status.astype(np.uint8)
    valid = r.valid & (status == OK)
    out_conf = np.where(valid, np.where(r.used, conf, np.inf).min(axis=0), 0.0).astype(np.float32)
    return ViewsTriangulation(np.where(valid[:, None], r.points, np.nan), valid, out_conf, np.where(seen, err, np.nan),
                              status, px, reason, conf.astype(np.float32), kpx, kconf, swapped,
                              set_aside=np.asarray(r.dropped, bool))


# Three or more views of a recorded take: a view is set aside where its error against the other views'
# fit exceeds this many times its own typical error over the take (its median reprojection error
# with every view in the fit: the detector's scatter in that camera's pixels, 2 px on the rendered
# walk's 640 px images, 6-10 px on the dance's 960). Chosen on the walk (4, 5.5, 6.5, 8 tried; 6.5 the
# best mean p95 over its five sets), the dance held out: bench/RESULTS.md "N views: a view that
# disagrees set aside (issue #26)".
SET_ASIDE_SCATTERS = 6.5


def views_set_aside_px(group, effectors_px, effectors_conf, effectors_reason) -> np.ndarray | None:
    """(V,) px: each view's set-aside threshold over a take of three or more views (SET_ASIDE_SCATTERS
    times its median reprojection error, motion.capture.multiview.median_reprojection_px, of the take's
    effectors (V, T, 5, 2), their scores and reasons (V, T, 5)); None for a pair, or where a view's
    scatter cannot be measured (then only max_reprojection_px sets a view aside)."""
    from .multiview import median_reprojection_px

    if len(group) < 3:
        return None
    px, conf = usable_views(effectors_px, effectors_conf, effectors_reason)
    with warnings.catch_warnings():           # a view that saw nothing: its median NaN, said below
        warnings.simplefilter("ignore", RuntimeWarning)
        scatter = median_reprojection_px(group, px, conf)
    if not (np.isfinite(scatter).all() and (scatter > 0).all()):
        return None
    return SET_ASIDE_SCATTERS * scatter


def effectors_by_track(group, results, max_reprojection_px: float, jump_m: float = TRACK_JUMP_M) -> list:
    """A take's ViewsTriangulations (None: a frame not triangulated) with each effector that leaves its
    track fitted again to the views the track chooses (motion.capture.multiview.views_by_track): its
    position, views set aside, reprojection error and confidence (the smallest of its views')."""
    idx = [i for i, r in enumerate(results) if r is not None and getattr(r, "set_aside", None) is not None]
    if not idx:
        return results
    rs = [results[i] for i in idx]
    px, conf, seen, X, used = _effector_views(rs, _EFFECTORS)
    c = views_by_track(group, px, conf, X, used, max_reprojection_px, jump_m)
    return _with_choice(group, results, idx, c, px, conf, seen, _EFFECTORS, said_by="by_track")


_EFFECTORS = list(range(5))


def _effector_views(rs, which) -> tuple:
    """ViewsTriangulations' effectors `which` over a take: (px (V, T, E, 2), conf (V, T, E), seen (V, T, E),
    points (T, E, 3) NaN unless valid, used (V, T, E): seen, valid and not set aside)."""
    px = np.stack([np.asarray(r.effectors_px, np.float64) for r in rs], axis=1)[:, :, which]
    conf = np.stack([np.asarray(r.effectors_conf, np.float64) for r in rs], axis=1)[:, :, which]
    seen = np.isfinite(px).all(axis=-1) & (conf > 0)
    valid = np.stack([np.asarray(r.valid, bool) for r in rs])[:, which]
    X = np.where(valid[..., None], np.stack([np.asarray(r.positions, np.float64) for r in rs])[:, which], np.nan)
    used = seen & ~np.stack([np.asarray(r.set_aside, bool) for r in rs], axis=1)[:, :, which] & valid[None]
    return px, conf, seen, X, used


def _with_choice(group, results, idx, c, px, conf, seen, which, said_by: str) -> list:
    """`results` with the effectors `which` of frames `idx` that a choice of views `c`
    (multiview.TrackChoice over `_effector_views`' px, conf, seen) chose: their position, views set
    aside, reprojection error and confidence (the smallest of its views'); `said_by` (a ViewsTriangulation
    field, (5,)): the effectors chosen, added to those it already says."""
    if not c.chosen.any():
        return results
    errors = np.linalg.norm(px - group.project(np.where(c.chosen[..., None], c.points, 0.0)), axis=-1)
    out = list(results)
    for k, i in enumerate(idx):
        ch = c.chosen[k]
        if not ch.any():
            continue
        r, u = results[i], c.used[:, k]
        pos, err = np.array(r.positions, np.float64), np.array(r.reprojection_error, np.float64)
        cf, aside = np.array(r.confidence, np.float32), np.array(r.set_aside, bool)
        pos[which] = np.where(ch[:, None], c.points[k], pos[which])
        err[which] = np.where(ch, np.where(u, errors[:, k], -np.inf).max(axis=0), err[which])
        cf[which] = np.where(ch, np.where(u, conf[:, k], np.inf).min(axis=0), cf[which])
        aside[:, which] = np.where(ch[None], seen[:, k] & ~u, aside[:, which])
        said = np.zeros(len(pos), bool) if getattr(r, said_by) is None else np.array(getattr(r, said_by), bool)
        said[which] |= ch
        out[i] = replace(r, positions=pos, reprojection_error=err, confidence=cf, set_aside=aside, **{said_by: said})
    return out


# The hands (effectors 1, 2), their elbows and shoulders (limb_points 7, 8 and 5, 6): `effectors_by_bone`.
_HAND_ELBOWS = ((1, 7, 5), (2, 8, 6))


def effectors_by_bone(group, results, max_reprojection_px: float, set_aside_px=None) -> list:
    """A take's ViewsTriangulations (None: a frame not triangulated) with each hand that lies off its
    forearm (its elbow triangulated from every view, those that disagree set aside by `set_aside_px`
    as the bone hold's chain is) fitted again to the views the forearm chooses
    (motion.capture.multiview.views_by_bone): its position, views set aside, reprojection error and
    confidence (the smallest of its views'). An elbow is an anchor only where three or more views
    agree on it and on its shoulder, and its upper arm is within the same tolerance of its length
    (motion.capture.multiview.BONE_CHOICE_TOLERANCE): two views alone can make a ghost elbow, and a
    hand fitted to it follows the ghost. Three or more views; a pair's results are returned as they are."""
    idx = [i for i, r in enumerate(results) if r is not None and getattr(r, "set_aside", None) is not None]
    if not idx or len(group) < 3:
        return results
    rs = [results[i] for i in idx]
    limb_px, limb_conf = _limb_points_of(rs)                                            # (V, T, 13, ...)
    hands, arm = [h for h, _, _ in _HAND_ELBOWS], [k for _, e, s in _HAND_ELBOWS for k in (e, s)]
    tri = group.triangulate(limb_px[:, :, arm], limb_conf[:, :, arm], max_reprojection_px=max_reprojection_px,
                            set_aside_px=set_aside_px)
    chain = np.where((tri.used.sum(axis=0) >= 3)[..., None], tri.points, np.nan)         # (T, 4, 3)
    elbow, shoulder = chain[:, 0::2], chain[:, 1::2]
    upper = np.linalg.norm(elbow - shoulder, axis=-1)                                     # (T, 2), NaN: unknown
    with warnings.catch_warnings():                                                      # an arm never seen whole
        warnings.simplefilter("ignore", RuntimeWarning)
        length = np.nanmedian(upper, axis=0)
    elbow = np.where((np.abs(upper - length) <= BONE_CHOICE_TOLERANCE * length)[..., None], elbow, np.nan)
    px, conf, seen, X, used = _effector_views(rs, hands)
    c = views_by_bone(group, px, conf, X, used, elbow, max_reprojection_px)
    return _with_choice(group, results, idx, c, px, conf, seen, hands, said_by="by_bone")


def hands_refused(group, results, max_reprojection_px: float) -> list:
    """A take's results (None: a frame not joined) with the hands a view put on the other arm
    (motion.capture.pose.hands_on_other_hand, over the hands as triangulated, the shoulders' DLT within
    max_reprojection_px and each view's wrists and torso) not triangulated: status OTHER_HAND."""
    rs = [r for r in results if r is not None]
    if not rs:
        return results
    limb_px, limb_conf = _limb_points_of(rs)                                      # (V, T, 13, ...)
    hands = np.stack([np.where(r.valid[1:3, None], r.positions[1:3], np.nan) for r in rs])
    sh = group.triangulate(limb_px[:, :, 5:7], limb_conf[:, :, 5:7], max_reprojection_px=max_reprojection_px)
    shoulders = np.where(sh.valid[..., None], sh.points, np.nan)
    torso = _torso_px(np.stack([r.keypoints_px for r in rs], axis=1))
    refused = iter(hands_on_other_hand(hands, shoulders, limb_px[:, :, 1:3], torso))
    return [None if r is None else _refused(r, np.r_[False, next(refused), False, False], OTHER_HAND)
            for r in results]


def _refused(r, off: np.ndarray, status):
    """The frame's result `r` with its effectors `off` (5,) not triangulated: no position, not valid, no
    confidence, `status` (a code, or (5,) codes) there; `r` itself where none is off."""
    if not off.any():
        return r
    return replace(r, positions=np.where(off[:, None], np.nan, r.positions), valid=r.valid & ~off,
                   confidence=np.where(off, 0.0, r.confidence).astype(r.confidence.dtype),
                   status=np.where(off, status, r.status).astype(r.status.dtype))


def _joined(got: dict, cameras) -> bool:
    """A frame the cameras saw together: both of a pair, two or more of three or more."""
    return len(got) == len(cameras) if len(cameras) == 2 else len(got) >= 2


@dataclass
class TakeTriangulation:
    """`triangulate_take`'s result: per frame of the take its PoseTriangulation (None: one camera
    alone) and whole-body points (points (15, 3), valid (15,), confidence (15,); None alike); the
    frames seen by the cameras together; the bone lengths held (B,: HELD_BONES) m, or None when not held;
    the points the gates refused that their track and bones let back in (T joined, 13: limb_points), or None."""

    results: list
    body: list
    joined: int
    lengths: np.ndarray | None
    rescued: np.ndarray | None = None

    def notes(self) -> list[str]:
        """What the log says of the whole-take decision (info lines)."""
        out = []
        if self.joined:
            out.append(f"left/right decided over the whole take ({self.joined} frames seen by both cameras)")
        if self.lengths is not None:
            out.append(f"bone lengths over the take: {bone_lengths_text(self.lengths)}")
        if self.rescued is not None:
            from motion.body.model import EFFECTORS

            names = (*EFFECTORS, *list(BODY_POINT_KEYPOINTS)[:len(HELD_LIMB_POINTS)])      # limb_points' order
            n = self.rescued.sum(axis=0)
            out.append("let back in by their track and bones (refused by the gates), frames: "
                       + (", ".join(f"{name} {k}" for name, k in zip(names, n) if k) or "none"))
        return out


def triangulate_take(group, take, cameras, max_reprojection_px: float, max_epipolar_px: float,
                     hold_bone_lengths: bool, rescue_by_track: bool = False,
                     trunk_apart: bool = False, track_jump_m: float | None = TRACK_JUMP_M,
                     hand_bones: bool = True, hold_score_floor: float = 0.0, head_bone_sigma: float | None = None,
                     hold_floor_bone_tolerance: float = 0.0, other_hand: bool = False,
                     feet_track: bool = True) -> TakeTriangulation:
    """A recorded take decided whole (see the module docstring): take [(index, got)] in frame order.
    rescue_by_track (two cameras, holding the bone lengths): the points the gates refused that their
    track and bones say are right let back in (motion.capture.pose.take_rescued_by_track). trunk_apart:
    the shoulders and hips decided left/right apart from their limbs (motion.capture.pose.left_right_of_views).
    track_jump_m (three or more views): an effector, shoulder, elbow, hip or knee with a view left out
    that leaves its track has its views chosen again by it (`effectors_by_track`, the bone hold's;
    motion.capture.multiview.views_by_track); None: not. hand_bones (three or more views): a hand off its
    forearm has its views chosen again by it (`effectors_by_bone`). hold_score_floor, head_bone_sigma (m),
    hold_floor_bone_tolerance: the bone hold's options, off by default (motion.capture.pose.
    limbs_holding_bone_lengths' score_floor, head_bone_sigma, floor_bone_tolerance). other_hand (two cameras):
    a hand a view put on the other arm refused before the hold (status "on the other hand": `hands_refused`).
    feet_track (two cameras): a foot whose views say nothing of left and right there and that leaves its own
    track refused (`feet_refused_by_track`)."""
    views = [stack_views(got, cameras) if _joined(got, cameras) else None for _, got in take]
    results = [None] * len(take)
    held_limbs = None                               # the shoulders, elbows, hips and knees holding the bones
    lengths = rescued = None
    joined = [v for v in views if v is not None]
    if joined:
        stacked = {k: np.stack([v[k] for v in joined], axis=1) for k in joined[0]}      # (V, T, ...)
        swapped = left_right_over_take(group, *(stacked[k] for k in VIEW_FIELDS), max_reprojection_px,
                                       trunk_apart)
        decided = iter(swapped.transpose(1, 0, 2))                                          # (T, V, G)
        aside = views_set_aside_px(group, stacked["px"], stacked["conf"], stacked["reason"])
        results = [None if v is None else triangulate_views(
            group, *(v[k] for k in VIEW_FIELDS), next(decided), max_reprojection_px, max_epipolar_px, aside)
            for v in views]
        if other_hand and len(group) == 2:
            results = hands_refused(group, results, max_reprojection_px)
        if len(group) >= 3 and track_jump_m is not None:
            results = effectors_by_track(group, results, max_reprojection_px, track_jump_m)
        if len(group) >= 3 and hand_bones:
            results = effectors_by_bone(group, results, max_reprojection_px, aside)
        if hold_bone_lengths:
            tri = [r for r in results if r is not None]
            held, lengths, held_limbs = take_holding_bone_lengths(group, tri, max_reprojection_px, aside,
                                                                  track_jump_m if len(group) >= 3 else None,
                                                                  hold_score_floor, head_bone_sigma,
                                                                  hold_floor_bone_tolerance)
            held = iter(held)
            results = [None if r is None else replace(r, positions=next(held)) for r in results]
            if rescue_by_track and len(group) == 2:
                tri, held_limbs, rescued = take_rescued_by_track(group, [r for r in results if r is not None],
                                                                 held_limbs, lengths)
                tri = iter(tri)
                results = [None if r is None else next(tri) for r in results]
    if joined and len(group) == 2 and feet_track:
        results = feet_refused_by_track(results, views)
    seen = [r for r in results if r is not None]
    body = iter(zip(*body_points_of(group, seen, max_reprojection_px, held=held_limbs,
                                    set_aside_px=aside))) if seen else iter(())
    return TakeTriangulation(results, [None if r is None else next(body) for r in results], len(joined), lengths,
                             rescued)


def feet_refused_by_track(results, views) -> list:
    """`results` (a pair's take, None where not joined) with each foot refused where some view's legs lie
    together (motion.capture.pose.legs_apart_in_view) and the foot leaves its own track
    (motion.capture.pose.feet_off_their_track); status "left: ambiguous" (or the right's: the first view whose
    legs lie together). views: the frames' stacked views (`stack_views`, None where not joined)."""
    at = [i for i, r in enumerate(results) if r is not None]
    if not at:
        return results
    apart = legs_apart_in_view(np.stack([views[i]["kpx"] for i in at], axis=1))      # (V, T)
    told = apart.all(0)
    X = np.stack([results[i].positions for i in at])                                  # (T, 5, 3)
    ok = np.stack([results[i].valid for i in at])
    out = list(results)
    for e in FOOT_EFFECTORS:
        refuse = feet_off_their_track(X[:, e], ok[:, e], told)
        foot = np.arange(ok.shape[1]) == e
        for j in np.nonzero(refuse)[0]:
            out[at[j]] = _refused(out[at[j]], foot, AMBIGUOUS if not apart[0, j] else _VIEW_CODES + AMBIGUOUS)
    return out


def off_epipolar_text(left: str, right: str, calibration: str, cameras, off: int, seen: int,
                      max_epipolar_px: float) -> str:
    """Why a recorded take (`left`, `right`: the cameras' videos) is not triangulated when most of its
    effectors are off the epipolar line (off_epipolar_share's (`off`, `seen`)): it does not fit
    `calibration` (its `cameras`, empty: cameras 1 and 2)."""
    cams = " and ".join(cameras) if cameras else "its cameras 1 and 2"
    return (f"{left} (left camera) and {right} (right camera) do not fit {calibration} ({cams}): {off} of the "
            f"{seen} effectors both cameras saw are off the epipolar line by more than {max_epipolar_px:g} px; "
            "nothing triangulated (a calibration of other cameras?)")


def frame_by_frame_text(error: BaseException, frames: int) -> str:
    """The take's fault when its whole-take work (left/right over the take, its bone lengths) failed
    with `error`, and its `frames` are triangulated frame by frame instead."""
    return (f"the whole-take left/right decision and bone lengths failed ({type(error).__name__}: {error}); "
            f"the {frames} frames are triangulated frame by frame instead")


def off_epipolar_share(results) -> tuple[int, int] | None:
    """(off the epipolar line, seen by the cameras together) over a take's effectors when most of
    them are off it (the take was not filmed by the calibrated cameras: a calibration of two others
    of the same image size); None when the take fits (or has too few samples to tell)."""
    st = np.array([r.status for r in results if r is not None]).reshape(-1)
    seen = int(np.isin(st, (0, OFF_EPIPOLAR, REPROJECTION)).sum())
    off = int((st == OFF_EPIPOLAR).sum())
    if seen < MIN_FIT_SAMPLES or off <= MAX_OFF_EPIPOLAR_SHARE * seen:
        return None
    return off, seen


@dataclass
class PoseFrame:
    """One frame as the node publishes it: effectors (positions (5, 3) NaN unless valid, valid,
    confidence, reprojection error px, status PAIR_STATUS), the views' labels after the left/right
    fix (views: px (V, 5, 2), reason (V, 5), kpx (V, K, 2), kconf (V, K)), the whole-body points
    (points (15, 3), valid (15,), confidence (15,): BODY_POINT_KEYPOINTS) and each view's swaps (V, 2), None
    without a partner."""

    positions: np.ndarray
    valid: np.ndarray
    confidence: np.ndarray
    error: np.ndarray
    status: np.ndarray
    views: dict
    body: tuple
    swapped: np.ndarray | None
    set_aside: np.ndarray | None = None
    by_track: np.ndarray | None = None
    by_bone: np.ndarray | None = None

    def points(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The effectors then the whole-body points (5 + 15: EFFECTORS, BODY_POINT_KEYPOINTS): positions
        (20, 3), valid (20,), confidence (20,)."""
        points, valid, conf = self.body
        return np.vstack([self.positions, points]), np.r_[self.valid, valid], np.r_[self.confidence, conf]

    def view_errors(self, group) -> tuple[np.ndarray, np.ndarray]:
        """(each view's effectors set aside (V, 5) bool, each view's reprojection error px (V, 5) of the
        effectors it gave that were triangulated and not set aside: multiview.view_reprojection_px)."""
        from .multiview import view_reprojection_px

        v = self.views
        aside = np.zeros((len(group), 5), bool) if self.set_aside is None else np.asarray(self.set_aside, bool)
        used = self.valid[None] & (v["reason"] == 0) & ~aside
        return aside, view_reprojection_px(group, self.positions, v["px"], used)


def pose_frame(group, got: dict, cameras, max_reprojection_px: float, result=None, body=None,
               live=None) -> PoseFrame:
    """A frame's PoseFrame: `result` (and `body`) from the whole take, or else pushed through `live`
    (a LivePoseTriangulation, its bone hold's shoulders and elbows used); one camera alone: all missing."""
    if _joined(got, cameras):
        if result is None:
            views = stack_views(got, cameras)
            result = live.push(*(views[k] for k in VIEW_FIELDS))
        r = result
        if body is None:                # live: the shoulders and elbows as the bone hold moved them
            held = live.held_limbs[None] if live is not None else None
            body = tuple(a[0] for a in body_points_of(group, [r], max_reprojection_px, held=held))
        return PoseFrame(r.positions, r.valid, r.confidence, r.reprojection_error, r.status,
                         {"px": r.effectors_px, "reason": r.effectors_reason, "kpx": r.keypoints_px,
                          "kconf": r.keypoints_conf}, body, r.swapped, getattr(r, "set_aside", None),
                         getattr(r, "by_track", None), getattr(r, "by_bone", None))
    nb = len(BODY_POINT_KEYPOINTS)
    return PoseFrame(np.full((5, 3), np.nan), np.zeros(5, bool), np.zeros(5, np.float32), np.full(5, np.nan),
                     np.full(5, NO_PARTNER, np.uint8), stack_views(got, cameras),
                     (np.full((nb, 3), np.nan), np.zeros(nb, bool), np.zeros(nb, np.float32)), None)


class TakeTally:
    """What a take's frames were, frame by frame (`add`): effectors valid (`valid`) and per
    PAIR_STATUS reason (`status`), whole-body points valid (`body_valid`), frames whose hands or feet
    labels a view exchanged (`swaps`), frames of a camera with no partner (`no_partner`) and, when
    `whole_views`, each camera's whole-view reason per frame (`view_missing`: "no frame", "no person"
    or "" when it gave a person) for the take's faults."""

    def __init__(self, cameras, whole_views: bool):
        self.cameras = tuple(cameras)
        self.frames = 0
        self.valid = np.zeros(5, np.int64)
        self.status = np.zeros((len(PAIR_STATUS), 5), np.int64)
        self.body_valid = np.zeros(len(BODY_POINT_KEYPOINTS), np.int64)
        self.swaps = {c: 0 for c in self.cameras}
        self.no_partner = {c: 0 for c in self.cameras}
        self.whole_views = whole_views
        self.view_missing: list[tuple] = []      # (frame, each camera's whole-view reason or "")
        self.set_aside = np.zeros((len(self.cameras), 5), np.int64)   # three or more views: effectors set aside
        self.by_track = np.zeros(5, np.int64)                         # ... and their views chosen by the track
        self.by_bone = np.zeros(5, np.int64)                          # ... or, the hands, by the forearm

    def add(self, idx: int, got: dict, f: PoseFrame) -> None:
        self.frames += 1
        if f.swapped is not None:
            for v, c in enumerate(self.cameras):
                self.swaps[c] += bool(f.swapped[v].any())
        else:
            self.no_partner[next(iter(got))] += 1
        if self.whole_views:
            # Live (a trailing left/right window) not kept: detectors drop the frames they cannot keep up with by design.
            self.view_missing.append((idx, *("no frame" if c not in got else "no person"
                                             if (f.views["reason"][v] == NO_PERSON).all() else ""
                                             for v, c in enumerate(self.cameras))))
        self.valid += f.valid
        for c in range(self.status.shape[0]):
            self.status[c] += f.status == c
        self.body_valid += f.body[1]
        if f.set_aside is not None:
            self.set_aside += f.set_aside
        if f.by_track is not None:
            self.by_track += f.by_track
        if f.by_bone is not None:
            self.by_bone += f.by_bone

    def counts(self) -> dict:
        """Per effector: frames valid and not triangulated by reason ({effector: {"valid": n, reason: n}},
        PAIR_STATUS's reasons)."""
        from motion.body.model import EFFECTORS

        return {e: {"valid": int(self.valid[i]),
                    **{why: int(self.status[c, i]) for c, why in enumerate(PAIR_STATUS) if c}}
                for i, e in enumerate(EFFECTORS)}

    def stats(self, follower) -> dict:
        """The take's figures for the node's status: the actor followed (`follower`: its counts, when
        one is), each camera's frames with labels exchanged and without a partner, and with three or
        more cameras each camera's effectors set aside and each effector's frames whose views its track
        chose (motion.capture.multiview.views_by_track) and each hand's whose views its forearm chose
        (motion.capture.multiview.views_by_bone)."""
        from motion.body.model import EFFECTORS

        s = {} if follower is None else {"actor": dict(follower.counts)}
        s["left_right_swaps"] = dict(self.swaps)
        s["no_partner"] = dict(self.no_partner)
        if len(self.cameras) > 2:
            s["set_aside"] = {c: {e: int(n) for e, n in zip(EFFECTORS, row)}
                              for c, row in zip(self.cameras, self.set_aside)}
            s["chosen_by_track"] = {e: int(n) for e, n in zip(EFFECTORS, self.by_track)}
            s["chosen_by_forearm"] = {e: int(n) for e, n in zip(EFFECTORS[1:3], self.by_bone[1:3])}
        return s

    def faults(self, names) -> list[str]:
        """The take's faults (runs of frames a camera gave no frame or no person for, frames no camera
        saw a person in: motion.capture.take_faults), `names` each camera's as the faults say it."""
        from .take_faults import view_faults, views_faults

        if not self.view_missing:      # offline only (whole_views)
            return []
        frames, *views = zip(*self.view_missing)
        return view_faults(frames, *views, names) if len(views) == 2 else views_faults(frames, views, names)

    def nothing_triangulated(self, names) -> str | None:
        """When the take had frames but no effector could be triangulated in any: one line why (the
        frames, the cameras `names`, the commonest reasons); None otherwise."""
        from .take_faults import commonest_reasons

        if not self.frames or self.valid.any():
            return None
        counts: dict = {}
        for c in self.counts().values():
            for k, v in c.items():
                if k != "valid":
                    counts[k] = counts.get(k, 0) + v
        return (f"no frame could be triangulated: {self.frames} frame(s) of {' and '.join(names)}, "
                f"effectors missing for: {commonest_reasons(counts)}")

    def summary(self, follower, left_right: bool, max_reprojection_px: float) -> list[tuple[str, str]]:
        """The take's end in (log level, line) pairs: the actor followed (`follower`, an ActorFollower or
        None), the label swaps, the body points per frame, the effectors set aside, frames without a partner."""
        from motion.body.model import EFFECTORS

        out = []
        if follower is not None:
            c = follower.counts
            out.append(("info", f"actor followed in {c['actor']} frame(s); lost in {c['lost']}, ambiguous in "
                                f"{c['ambiguous']}, not chosen yet in {c['not chosen yet']} (both views missing "
                                f"there); {len(follower.bystanders)} bystander(s) seen"))
        if left_right and self.frames:
            out.append(("info", "left/right labels exchanged (hands or feet) in frames: " +
                        ", ".join(f"{c} camera {n}" for c, n in self.swaps.items())))
        if self.frames:
            out.append(("info", "whole-body points triangulated per frame: " + ", ".join(
                f"{n} {c}/{self.frames}" for n, c in zip(BODY_POINT_KEYPOINTS, self.body_valid))))
        if self.set_aside.any():
            out.append(("info", f"effectors set aside (their view disagreed with the others' by more than "
                                f"{max_reprojection_px:g} px, or, over a recorded take, with the others' fit by "
                                f"more than {SET_ASIDE_SCATTERS:g} times its own scatter): " + "; ".join(
                                    f"{c} " + ", ".join(f"{e} {n}" for e, n in zip(EFFECTORS, row) if n)
                                    for c, row in zip(self.cameras, self.set_aside) if row.any())))
        if any(self.no_partner.values()):
            out.append(("warning", "frames with no partner frame: " +
                        ", ".join(f"{c} camera {n}" for c, n in self.no_partner.items())))
        return out


def bone_lengths_text(lengths) -> str:
    """'head-left shoulder 0.262 m, ...' (- for a bone not measured) for the log."""
    from .pose import HELD_BONE_NAMES

    return ", ".join(f"{n} {'-' if not np.isfinite(x) else f'{x:.3f} m'}" for n, x in zip(HELD_BONE_NAMES, lengths))


class LiveViewsTriangulation(LivePoseTriangulation):
    """Three or more views' frames triangulated one at a time, as they come (live): what
    motion.capture.pose.LivePoseTriangulation does for a pair, over every view — the left/right
    decision over a trailing window of `window` frames (each limb whole, facing from the nose and the
    head; 1 or less: the previous frame's positions as the reference), `triangulate_views`, and the
    head, hands, shoulders, elbows and knees holding each bone's length after its first `bone_warmup`
    frames (BoneLengthHold). `push` and `held_limbs`, `bones` as LivePoseTriangulation's."""

    def _swapped(self, px, conf, kpx, kconf) -> np.ndarray:
        """(V, G) this frame's left/right decision per view."""
        from motion.capture.multiview import EFFECTOR_SWAP_GROUPS, facing_from_views, resolve_left_right

        from .pose import _LIMB_KEYPOINTS, LIMB_LEFT_RIGHT, _nose, limb_points

        V = len(self.group)
        if not self.fix_left_right or not (conf > 0).any():
            return np.zeros((V, len(EFFECTOR_SWAP_GROUPS)), bool)
        nose, nconf = _nose(kpx[:, None], kconf[:, None])
        facing = facing_from_views(self.group, px[:, None, 0], conf[:, None, 0], nose, nconf, self.max_reprojection_px)
        lpx, lconf = limb_points(px, conf, kpx, kconf)
        if self.window is not None:
            return self.window.push(lpx, lconf, facing[0]).swapped[:, 0]
        prev = np.vstack([self.previous, np.full((len(_LIMB_KEYPOINTS), 3), np.nan)])
        return resolve_left_right(self.group, lpx[:, None], lconf[:, None], facing=facing, previous=prev,
                                  track_max_px=self.max_reprojection_px, **LIMB_LEFT_RIGHT).swapped[:, 0]

    def push(self, effectors_px, effectors_conf, effectors_reason, keypoints_px, keypoints_conf) -> PoseTriangulation:
        V = len(self.group)
        px, conf = usable_views(np.reshape(effectors_px, (V, 5, 2)), np.reshape(effectors_conf, (V, 5)),
                                np.reshape(effectors_reason, (V, 5)))
        kpx = np.asarray(keypoints_px, np.float64).reshape(V, -1, 2)
        kconf = np.asarray(keypoints_conf, np.float32).reshape(V, -1)
        return self._carried(triangulate_views(self.group, effectors_px, effectors_conf, effectors_reason, keypoints_px,
                                               keypoints_conf, self._swapped(px, conf, kpx, kconf),
                                               self.max_reprojection_px, self.max_epipolar_px))
