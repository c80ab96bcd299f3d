"""The BVH of a live take: stamps not evenly spaced (frames dropped by `mode: latest`) are put on
the take's own rate (motion.formats.character_bvh.uniform_frames) instead of failing the write
("BVH needs uniformly spaced frames"); the renderer says so in its log."""
from __future__ import annotations

import numpy as np
import pytest

from bus.harness import run_isolated
from motion.body.full import HUMANOID_JOINTS, FullBody
from motion.formats.bvh import parse_bvh
from motion.formats.character_bvh import CharacterBvhError, format_character_bvh, frame_time, uniform_frames
from nodes.ik_solver import body_pose_frame, full_body_text


def live_stamps(n=40, seed=3):
    """Frames at 30 fps with one to three frame periods between them (drops), grabbed up to 4 ms late."""
    rng = np.random.default_rng(seed)
    idx = np.cumsum(rng.integers(1, 4, n))
    return idx / 30.0 + rng.uniform(0, 0.004, n)


def test_uneven_stamps_are_resampled_to_the_nominal_rate_and_a_line_stays_a_line():
    t = live_stamps()
    with pytest.raises(CharacterBvhError, match="uniformly spaced"):
        frame_time(t, t.size)
    pos = np.stack([2 * t, 1 - t, np.full_like(t, 0.5)], axis=1)
    grid, (pos_u,), resampled = uniform_frames(t, [pos], nominal_frame_time=1 / 30)
    assert resampled and grid[0] == t[0] and grid[-1] <= t[-1] + 1e-9
    assert frame_time(grid, grid.size) == pytest.approx(1 / 30)
    assert grid.size == int(np.floor((t[-1] - t[0]) * 30 + 0.1)) + 1
    np.testing.assert_allclose(pos_u, np.stack([2 * grid, 1 - grid, np.full_like(grid, 0.5)], axis=1), atol=1e-12)
    # without a nominal rate: the median step
    grid2, _, _ = uniform_frames(t, [pos])
    assert grid2[1] - grid2[0] == pytest.approx(np.median(np.diff(t)))


def test_angles_are_interpolated_the_short_way_round_and_even_stamps_pass_unchanged():
    t = np.array([0.0, 1 / 30, 3 / 30, 4 / 30])
    ang = np.array([[170.0], [178.0], [-174.0], [-170.0]])     # through 180
    grid, (a,), resampled = uniform_frames(t, [ang], 1 / 30, angles=(0,))
    assert resampled and a[2, 0] == pytest.approx(182.0)           # halfway from 178 to 186 (-174), not near 0
    even = np.arange(5) / 30
    g, (same,), resampled = uniform_frames(even, [np.arange(5.0)])
    assert not resampled and g is not None and np.array_equal(g, even) and np.array_equal(same, np.arange(5.0))
    with pytest.raises(CharacterBvhError, match="times must increase"):
        uniform_frames(np.array([0.0, 0.1, 0.1]), [np.zeros(3)])


def test_the_writers_take_the_resampled_frames():
    from motion.body.model import Character

    t = live_stamps(20)
    joints = np.zeros((t.size, 15))
    joints[:, 1] = 1.6
    grid, (j,), _ = uniform_frames(t, [joints], 1 / 30)
    clip = parse_bvh(format_character_bvh(grid, j, Character()))
    assert clip.motion.shape[0] == grid.size and clip.frame_time == pytest.approx(1 / 30, abs=1e-6)


def test_the_renderer_writes_the_bvh_of_a_live_full_body_take_with_drops(tmp_path):
    t = live_stamps(30)
    n, j = t.size, len(HUMANOID_JOINTS)
    body = FullBody()
    root = np.stack([0.5 * t, np.full(n, 0.95), np.zeros(n)], axis=1)
    rot = np.zeros((n, j, 3))
    rot[:, 1, 0] = 20 * np.sin(2 * np.pi * t)          # the spine bends to and fro
    valid = np.ones((n, j), bool)
    flags = np.zeros((n, j), np.uint8)
    feed = [("limits/body", body_pose_frame(t[i:i + 1], root[i:i + 1], rot[i:i + 1], valid[i:i + 1], flags[i:i + 1],
                                            full_body_text(body))) for i in range(n)]
    res = run_isolated("renderer", "renderer", {"out_dir": str(tmp_path), "video": False, "plots": False}, feed,
                       {"body": "limits/body"}, timeout_s=90)
    assert res.returncode == 0, res.log[-3000:]
    assert "not evenly spaced" in res.log and "resampled to" in res.log and "the median step" in res.log, res.log
    clip = parse_bvh((tmp_path / "motion.bvh").read_text())
    dt = float(np.median(np.diff(t)))
    assert clip.frame_time == pytest.approx(dt, abs=1e-6)
    assert clip.motion.shape[0] == int(np.floor((t[-1] - t[0]) / dt + 0.1)) + 1
    # the root's X on the grid is the line it was
    grid = t[0] + dt * np.arange(clip.motion.shape[0])
    np.testing.assert_allclose(clip.motion[:, 0], 0.5 * grid, atol=2e-6)
