"""The conventions' heading rule on the five effectors (motion.body.model.facing_rotation)."""
from __future__ import annotations

import numpy as np
import pytest

from motion.body.model import facing_rotation, heading_rotation, rotation_about_y


def _walker(n=120, facing_deg=0.0, seed=0):
    """Hands and feet swinging forward and back in turn beside a body that faces +Z, then turned."""
    rng = np.random.default_rng(seed)
    ph = np.linspace(0, 4 * np.pi, n)
    pos = np.zeros((n, 5, 3))
    pos[:, 0] = [0.0, 1.5, 0.0]
    for k, (x, y, sign) in enumerate([(0.2, 0.8, 1), (-0.2, 0.8, -1), (0.1, 0.1, -1), (-0.1, 0.1, 1)]):
        pos[:, k + 1] = np.column_stack([np.full(n, x), np.full(n, y), 0.3 * sign * np.sin(ph)])
    pos += rng.normal(0, 0.01, pos.shape)
    return pos @ rotation_about_y(-facing_deg).T


@pytest.mark.parametrize("facing", [0.0, 35.0, -120.0, 179.0])
def test_a_walker_facing_anywhere_is_turned_to_face_plus_z(facing):
    pos = _walker(facing_deg=facing)
    R = facing_rotation(pos, np.ones(pos.shape[:2], bool))
    left = (pos[:, 1] - pos[:, 2]) @ R.T
    assert np.degrees(np.arctan2(R[0, 2], R[0, 0])) == pytest.approx(facing, abs=2.0)
    assert np.median(left[:, 0]) > 0.35 and abs(np.median(left[:, 2])) < 0.02


def test_either_pair_alone_gives_the_heading_and_none_is_an_error():
    pos = _walker(facing_deg=50.0)
    valid = np.ones(pos.shape[:2], bool)
    valid[:, 2] = False                                   # the right hand never seen: the feet say it
    R = facing_rotation(pos, valid)
    assert np.degrees(np.arctan2(R[0, 2], R[0, 0])) == pytest.approx(50.0, abs=2.0)
    valid[:, 4] = False
    with pytest.raises(ValueError, match="no finite left-right vector"):
        facing_rotation(pos, valid)
    np.testing.assert_allclose(heading_rotation(np.array([[1.0, 0.0, 0.0]])), np.eye(3), atol=1e-12)
