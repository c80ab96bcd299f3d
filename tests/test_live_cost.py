"""The live stages made cheaper (issue #28) compute what they did: the bone hold's analytic Jacobian,
the left/right window's reused per-frame terms and vectorised Viterbi, the IK's written-out helpers,
each against the previous way (kept here as the reference) on the walk and dance renders' MediaPipe
keypoints (../shared/data/render)."""
from __future__ import annotations

import numpy as np
import pytest

from motion.body import full
from motion.capture import multiview as mv
from motion.capture import pose

CLIPS = (("walk", ("cam1", "cam2")), ("dance", ("cam2", "cam3")))


def _take(shared_data, clip, cams):
    """The clip's cameras and its frames' PoseResults per view, from the precomputed landmarks."""
    from bench.renders import render_keypoints

    root = shared_data / "render"
    if not (root / clip / "mediapipe").is_dir():
        pytest.skip(f"the {clip} render is not at {root / clip}")
    group = mv.load_camera_group(root / clip / "calib.yaml", list(cams))
    kp = [render_keypoints(clip, c, 0, root) for c in cams]
    frames = [[pose.effectors_from_keypoints(kp[v][0][f], kp[v][1][f], group.cameras[v].width,
                                             group.cameras[v].height, 0.5) for v in range(len(cams))]
              for f in range(len(kp[0][0]))]
    return group, kp, frames


def _live(group, frames, **kw):
    """Every frame through LivePoseTriangulation: (positions (T, 5, 3), held limbs (T, 8, 3), swaps (T, 2, 2))."""
    live = pose.LivePoseTriangulation(group, **kw)
    positions, limbs, swaps = [], [], []
    for rs in frames:
        r = live.push(*(np.stack([getattr(x, a) for x in rs]) for a in
                        ("effectors_px", "effectors_conf", "effectors_reason", "keypoints_px", "keypoints_conf")))
        positions.append(r.positions)
        limbs.append(live.held_limbs)
        swaps.append(r.swapped)
    return np.array(positions), np.array(limbs), np.array(swaps)


# ---- the bone hold: the analytic Jacobian -------------------------------------------------------

def _numeric_jacobian(monkeypatch, checked):
    """scipy's least_squares as refine_with_bone_lengths called it before: a 2-point numeric Jacobian
    (dense, or over the same sparsity pattern), the analytic one compared with it at the start."""
    import scipy.optimize
    from scipy.optimize._numdiff import approx_derivative

    real = scipy.optimize.least_squares

    def numeric(fun, x0, jac, **kw):
        J0 = jac(x0)
        dense = isinstance(J0, np.ndarray)
        checked.append(np.max(np.abs((J0 if dense else J0.toarray()) - approx_derivative(fun, x0, method="3-point")))
                       / max(np.max(np.abs(J0 if dense else J0.toarray())), 1e-12))
        pattern = None
        if not dense:
            pattern = J0.copy()
            pattern.data[:] = 1.0
        return real(fun, x0, jac="2-point", jac_sparsity=pattern, **kw)

    monkeypatch.setattr(scipy.optimize, "least_squares", numeric)


@pytest.mark.parametrize("clip,cams", CLIPS)
def test_bone_hold_with_the_analytic_jacobian_places_the_points_the_numeric_one_did(shared_data, monkeypatch,
                                                                                     clip, cams):
    # Live (one frame a solve, dense) and over the take (200 frames a solve, sparse): within 0.1 mm.
    group, _, frames = _take(shared_data, clip, cams)
    results = [pose.triangulate_pose_views(group, *(np.stack([getattr(x, a) for x in rs]) for a in (
        "effectors_px", "effectors_conf", "effectors_reason", "keypoints_px", "keypoints_conf")))
        for rs in frames]
    live_new, limbs_new, _ = _live(group, frames)
    take_new = pose.take_holding_bone_lengths(group, results)
    checked = []
    with monkeypatch.context() as m:
        _numeric_jacobian(m, checked)
        live_old, limbs_old, _ = _live(group, frames)
        take_old = pose.take_holding_bone_lengths(group, results)
    assert len(checked) > 50
    # The analytic Jacobian is the derivative (the 3-point difference's own error is ~1e-8 of it).
    assert max(checked) < 1e-5, max(checked)
    moved = np.isfinite(limbs_new).all(-1)
    assert moved.sum() > 500                       # the hold ran on most frames
    for new, old in ((live_new, live_old), (limbs_new, limbs_old), (take_new[0], take_old[0]),
                     (take_new[2], take_old[2])):
        np.testing.assert_array_equal(np.isnan(new), np.isnan(old))
        np.testing.assert_allclose(new, old, rtol=0, atol=1e-4)
    np.testing.assert_array_equal(take_new[1], take_old[1])


def test_the_jacobian_check_sees_a_wrong_derivative(shared_data, monkeypatch):
    # The comparison above can fail: the walk's problems (one frame, and 40 frames at once, sparse)
    # with one bone's row of the analytic Jacobian halved are seen at once.
    import scipy.optimize
    from scipy.optimize._numdiff import approx_derivative

    group, _, frames = _take(shared_data, *CLIPS[0])
    results = [pose.triangulate_pose_views(group, *(np.stack([getattr(x, a) for x in rs]) for a in (
        "effectors_px", "effectors_conf", "effectors_reason", "keypoints_px", "keypoints_conf")))
        for rs in frames[:40]]
    problems = []
    real = scipy.optimize.least_squares

    def capture(fun, x0, jac, **kw):
        problems.append((fun, x0, jac))
        return real(fun, x0, jac=jac, **kw)

    with monkeypatch.context() as m:
        m.setattr(scipy.optimize, "least_squares", capture)
        pose.take_holding_bone_lengths(group, results)
        hold = pose.BoneLengthHold(group, warmup=1)
        hold.hold(results[0])
    assert len(problems) == 2
    for fun, x0, jac in problems:
        J = jac(x0)
        J = J.copy() if isinstance(J, np.ndarray) else J.toarray()
        numeric = approx_derivative(fun, x0, method="3-point")
        assert np.max(np.abs(J - numeric)) < 1e-5 * np.max(np.abs(J))
        J[-1] *= 0.5
        assert np.max(np.abs(J - numeric)) > 1e-3 * np.max(np.abs(J))


# ---- the left/right window ----------------------------------------------------------------------

def _old_weighted_mean(d, weights=None):
    w = np.where(np.isfinite(d), 1.0 if weights is None else np.asarray(weights, np.float64), 0.0)
    total = w.sum(-1)
    return np.where(total > 0, (w * np.nan_to_num(d)).sum(-1) / np.where(total > 0, total, 1.0), 0.0)


def _old_swap(arr, pairs, mask):
    out = arr.copy()
    for a, b in pairs:
        out[mask, a], out[mask, b] = arr[mask, b], arr[mask, a]
    return out


def _old_viterbi(X, unary, previous, states=None, step=None, weights=None):
    """The Viterbi as it was: state by state, every reference by itself."""
    S, T = unary.shape
    trans = None
    if step is not None:
        si = states.astype(int)
        trans = np.stack([step[v][:, si[:, v]][:, :, si[:, v]] for v in range(si.shape[1])]).mean(axis=0)
        unary = unary.copy()
        unary[:, 0] += trans[0, 0]

    def moved(ref, cur):
        return _old_weighted_mean(np.linalg.norm(cur[None] - ref, axis=-1), weights)

    cost = unary[:, 0].copy()
    if previous is not None:
        cost += np.array([moved(previous[None], X[s, 0])[0] for s in range(S)])
        refs = np.stack([np.where(np.isfinite(X[s, 0]), X[s, 0], previous) for s in range(S)])
    else:
        refs = X[:, 0].copy()
    back = np.zeros((T, S), int)
    for t in range(1, T):
        new_cost, new_refs = np.empty(S), np.empty_like(refs)
        for s in range(S):
            cand = cost + moved(refs, X[s, t])
            if trans is not None:
                cand = cand + trans[t, :, s]
            p = int(np.argmin(cand))
            back[t, s] = p
            new_cost[s] = cand[p] + unary[s, t]
            new_refs[s] = np.where(np.isfinite(X[s, t]), X[s, t], refs[p])
        cost, refs = new_cost, new_refs
    path = np.zeros(T, int)
    s = int(np.argmin(cost))
    for t in range(T - 1, -1, -1):
        path[t] = s
        s = back[t, s]
    return path


class _RecomputingWindow(mv.LeftRightWindow):
    """LeftRightWindow as it was: resolve_left_right over the whole window at every push."""

    def push(self, points_px, confidence=None, facing=None):
        self._px.append(np.asarray(points_px, np.float64))
        self._conf.append(np.ones(points_px.shape[:2]) if confidence is None else np.asarray(confidence, np.float64))
        self._facing.append(np.full(3, np.nan) if facing is None else np.asarray(facing, np.float64).reshape(3))
        if len(self._px) > self.window:
            del self._px[0], self._conf[0], self._facing[0]
        lr = mv.resolve_left_right(self.group, np.stack(self._px, axis=1), np.stack(self._conf, axis=1),
                                   facing=np.stack(self._facing), **self.resolve_kw)
        return mv.LeftRight(lr.points_px[:, -1:], lr.confidence[:, -1:], lr.swapped[:, -1:], lr.points[-1:])


@pytest.mark.parametrize("clip,cams", CLIPS)
def test_left_right_window_decides_as_it_did_recomputing_every_frame(shared_data, monkeypatch, clip, cams):
    group, _, frames = _take(shared_data, clip, cams)
    pushes = []
    real_push = mv.LeftRightWindow.push

    def spy(self, *a):
        pushes.append(a)
        return real_push(self, *a)

    with monkeypatch.context() as m:
        m.setattr(mv.LeftRightWindow, "push", spy)
        _live(group, frames, hold_bone_lengths=False)
    assert len(pushes) == len(frames)
    kw = dict(track_max_px=15.0, **pose.LIMB_LEFT_RIGHT)
    window = mv.LeftRightWindow(group, 30, **kw)
    new = [window.push(*a) for a in pushes]
    with monkeypatch.context() as m:
        m.setattr(mv, "_viterbi", _old_viterbi)
        m.setattr(mv, "_weighted_mean", _old_weighted_mean)
        m.setattr(mv, "_swap", _old_swap)
        old_window = _RecomputingWindow(group, 30, **kw)
        old = [old_window.push(*a) for a in pushes]
    swaps = 0
    for a, b in zip(new, old):
        np.testing.assert_array_equal(a.swapped, b.swapped)
        np.testing.assert_array_equal(a.points_px, b.points_px)
        np.testing.assert_array_equal(a.confidence, b.confidence)
        np.testing.assert_allclose(a.points, b.points, rtol=0, atol=1e-9)
        swaps += int(a.swapped.sum())
    print(f"{clip}: {swaps} swaps over {len(new)} frames, the same")
    # After a reset the window starts again (nothing carried from before).
    window.reset()
    np.testing.assert_array_equal(window.push(*pushes[5]).swapped,
                                  _RecomputingWindow(group, 30, **kw).push(*pushes[5]).swapped)


# ---- the IK on one frame ------------------------------------------------------------------------

def _old_unit(v):
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        return v / n


def _old_nearest_fill(values, ok, default):
    out = np.array(values, dtype=np.float64, copy=True)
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


_MP = {"LeftHand": "left_wrist", "RightHand": "right_wrist", "LeftFoot": "left_ankle", "RightFoot": "right_ankle",
       "LeftShoulder": "left_shoulder", "RightShoulder": "right_shoulder", "LeftElbow": "left_elbow",
       "RightElbow": "right_elbow", "LeftHip": "left_hip", "RightHip": "right_hip", "LeftKnee": "left_knee",
       "RightKnee": "right_knee", "Nose": "nose", "LeftEar": "left_ear", "RightEar": "right_ear"}


def _ik_points(group, kp):
    """The solver's KEYPOINTS (T, 16, 3) triangulated from the views' landmarks (visibility >= 0.5)."""
    K = {n: i for i, n in enumerate(pose.KEYPOINT_NAMES)}
    px = np.stack([k[0] for k in kp])
    conf = np.stack([np.where(k[1] >= 0.5, k[1], 0.0) for k in kp])
    r = group.triangulate(px, conf, max_reprojection_px=15.0)
    X = np.where(r.valid[..., None], r.points, np.nan)
    pts = np.stack([0.5 * (X[:, K["left_ear"]] + X[:, K["right_ear"]]) if n == "Head" else X[:, K[_MP[n]]]
                    for n in full.KEYPOINTS], axis=1)
    return pts, np.isfinite(pts).all(-1)


@pytest.mark.parametrize("clip,cams", CLIPS)
def test_live_ik_frame_by_frame_solves_as_with_numpys_helpers(shared_data, monkeypatch, clip, cams):
    group, kp, _ = _take(shared_data, clip, cams)
    pts, valid = _ik_points(group, kp)
    assert 0.5 < valid.mean() < 1.0              # some keypoints missing: the filled and held paths run too
    body = full.estimate_full_body(pts, valid)

    def live(limbs="fit"):
        prev, out = None, []
        for f in range(len(pts)):
            prev = full.solve_full_body(pts[f:f + 1], valid[f:f + 1], body, limbs=limbs, previous=prev)
            out.append(prev)
        return out

    new = live() + live("points")
    whole = full.solve_full_body(pts, valid, body)
    with monkeypatch.context() as m:
        m.setattr(full, "_cross", np.cross)
        m.setattr(full, "_finite", np.nan_to_num)
        m.setattr(full, "_unit", _old_unit)
        m.setattr(full, "_nearest_fill", _old_nearest_fill)
        old = live() + live("points")
        whole_old = full.solve_full_body(pts, valid, body)
    for a, b in list(zip(new, old)) + [(whole, whole_old)]:
        np.testing.assert_allclose(a.rotations, b.rotations, rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(a.root_position, b.root_position, rtol=1e-12, atol=1e-12)
        np.testing.assert_array_equal(a.valid, b.valid)
        np.testing.assert_array_equal(a.flags, b.flags)


def test_ik_helpers_are_numpys_on_real_vectors(shared_data):
    # _cross, _unit and _finite against np.cross, the errstate division and np.nan_to_num, NaN and
    # zero vectors included; broadcasting a fixed axis against frames as the solver does.
    group, kp, _ = _take(shared_data, *CLIPS[0])
    pts, _ = _ik_points(group, kp)
    a, b = pts[:, 1] - pts[:, 9], pts[:, 2] - pts[:, 10]          # hands from hips, some NaN
    a[3] = 0.0
    assert np.isnan(a).any()
    np.testing.assert_array_equal(full._cross(a, b), np.cross(a, b))
    np.testing.assert_array_equal(full._cross(np.array([1.0, 0, 0]), b), np.cross(np.array([1.0, 0, 0]), b))
    np.testing.assert_array_equal(full._unit(a), _old_unit(a))
    np.testing.assert_array_equal(full._finite(a), np.nan_to_num(a))
    np.testing.assert_array_equal(full._finite(b[~np.isnan(b).any(-1)]), b[~np.isnan(b).any(-1)])
    ok = np.isfinite(a).all(-1)
    np.testing.assert_array_equal(full._nearest_fill(a, ok, 0.0), _old_nearest_fill(a, ok, 0.0))
    np.testing.assert_array_equal(full._nearest_fill(a[ok], ok[ok], 0.0), a[ok])
