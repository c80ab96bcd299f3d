"""The triangulate gates widened by each point's own epipolar scatter over the take
(motion.capture.pose.scatter_gates; triangulate_take's scatter_k, graphs/video.yaml's
epipolar_scatter_k): on the renders' precomputed MediaPipe landmarks (issue #25)."""
import numpy as np

from motion.capture.multiview import load_camera_group
from motion.capture.pose import scatter_gates
from motion.capture.take import triangulate_take
from tests.test_cameras import _render_take

# Feet (effectors 3, 4) and knees (body points 6, 7), in bench.cameras.POINTS order 3, 4, 11, 12.
LEGS = (3, 4, 11, 12)


def _legs(clip, cameras, k):
    """(valid (T, 4), error mm (T, 4) after each point's constant offset) of the feet and knees."""
    from bench.cameras import truth

    group = load_camera_group(clip / "calib.yaml").subset(cameras)
    t = triangulate_take(group, _render_take(clip, cameras), cameras, 15.0, 30.0, True, k)
    est = np.array([np.vstack([r.positions, b[0][:11]]) for r, b in zip(t.results, t.body)])
    valid = np.array([np.concatenate([r.valid, b[1][:11]]) for r, b in zip(t.results, t.body)])
    d = est - truth(clip)[:len(est)]
    e = 1000 * np.linalg.norm(d - np.nanmedian(d, axis=0), axis=-1)
    return valid[:, LEGS], e[:, LEGS]


def test_gate_widens_only_for_a_point_that_scatters(shared_data):
    group = load_camera_group(shared_data / "render" / "dance" / "calib.yaml").subset(("cam3", "cam4"))
    rng = np.random.default_rng(0)
    T = 60
    pts = np.stack([rng.uniform(-0.3, 0.3, T), rng.uniform(0.2, 1.6, T), rng.uniform(-0.3, 0.3, T)], -1)
    px = group.project(np.stack([pts, pts], axis=1))          # (2 views, T, 2 points, 2)
    px[1, :, 1] += rng.normal(0, 12, (T, 2))                  # the second point scatters 12 px in one view
    px[1, 5, 0] += 200.0                                       # one far-off frame does not widen the first's
    gates = scatter_gates(group, px, 30.0, 4.0)
    assert gates[0] == 30.0 and gates[1] > 30.0, gates
    assert np.all(scatter_gates(group, px, 30.0, 0.0) == 30.0)


def test_the_dance_keeps_its_right_legs_and_the_walk_is_unchanged(shared_data):
    render = shared_data / "render"
    before_v, before_e = _legs(render / "dance", ("cam3", "cam4"), 0.0)
    after_v, after_e = _legs(render / "dance", ("cam3", "cam4"), 4.0)
    right_before = (before_v & (before_e < 60)).sum()
    right_after = (after_v & (after_e < 60)).sum()
    wrong_after = (after_v & ~(after_e < 150)).sum() - (before_v & ~(before_e < 150)).sum()
    assert right_after >= right_before + 25, (right_before, right_after)
    assert wrong_after <= 5, wrong_after
    # The walk scatters 3 px: its gates stay fixed, its far-off keypoints still set aside.
    wv0, _ = _legs(render / "walk", ("cam3", "cam4"), 0.0)
    wv4, _ = _legs(render / "walk", ("cam3", "cam4"), 4.0)
    assert np.array_equal(wv0, wv4)
