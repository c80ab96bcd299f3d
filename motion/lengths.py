"""The seed's limb-length check (its eq. 1): a hand or foot out of its limb's reach is invalid.

This module owns the test of each frame against the character's limb lengths. The limb bases
come from the head by the character's fixed offsets (:func:`motion.body.limb_bases`: shoulders
and hips, no torso rotation); a hand farther from its shoulder than upper_arm + forearm, or a
foot farther from its hip than thigh + shin, by more than the factor (1 + tolerance), cannot be
reached by the character's IK and is marked invalid. The positions must already be scaled to
the character (:mod:`motion.scaling`). Per frame and stateless, so it runs the same on a clip
and on a live window.
"""
from __future__ import annotations

import numpy as np

from .body import Character, limb_bases

__all__ = ["LengthCheckError", "limb_reach_ratio", "check_limb_lengths"]


class LengthCheckError(ValueError):
    """Bad input to the limb-length check."""


def _check(positions, valid=None):
    positions = np.asarray(positions, dtype=np.float64)
    if positions.ndim < 2 or positions.shape[-2:] != (5, 3):
        raise LengthCheckError(f"positions: expected shape (..., 5, 3) in EFFECTORS order, got {positions.shape}")
    if valid is None:
        return positions, None
    valid = np.asarray(valid, dtype=bool)
    if valid.shape != positions.shape[:-1]:
        raise LengthCheckError(f"valid: expected shape {positions.shape[:-1]} to match positions, got {valid.shape}")
    return positions, valid


def limb_reach_ratio(positions, character: Character) -> np.ndarray:
    """(..., 4) distance from each limb's base to its end-effector over the limb's full length.

    Limbs in LIMBS order (LeftArm, RightArm, LeftLeg, RightLeg); NaN where the head or the
    effector is NaN. A ratio above 1 is beyond the character's reach.
    """
    positions, _ = _check(positions)
    bases = limb_bases(positions[..., 0, :], character)                  # (..., 4, 3)
    reach = np.linalg.norm(positions[..., 1:, :] - bases, axis=-1)        # (..., 4)
    return reach / character.limb_lengths().sum(axis=1)


def check_limb_lengths(positions, valid, character: Character, tolerance: float = 0.05) -> np.ndarray:
    """Mask (..., 5) of length violations: effectors beyond (1 + tolerance) x their limb's length.

    Only samples whose effector and head are both valid can be judged; the others are never
    flagged (they are already invalid or their base is unknown). The head column is always False.
    """
    positions, valid = _check(positions, valid)
    if not isinstance(character, Character):
        raise LengthCheckError(f"character: expected a motion.body.Character, got {type(character).__name__}")
    if not (np.isfinite(tolerance) and tolerance >= 0):
        raise LengthCheckError(f"tolerance: expected a fraction >= 0, got {tolerance!r}")
    with np.errstate(invalid="ignore"):
        beyond = limb_reach_ratio(positions, character) > 1.0 + tolerance   # NaN compares False
    judged = valid[..., 1:] & valid[..., :1]
    mask = np.zeros(valid.shape, dtype=bool)
    mask[..., 1:] = beyond & judged
    return mask
