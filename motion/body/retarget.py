"""Retargeting the actor's end-effectors onto a character of other proportions (issue #10.2).

This module owns the mapping from the actor's body (``motion.body.actor``) to a chosen character:

- ``head_height`` (the seed): every position times s = character head height / actor head
  height, about the world origin (floor stays at Y = 0). A character whose limbs are longer or
  shorter *relative to its height* than the actor's then gets hands and feet its limbs cannot
  reach, or never stretches them.
- ``limbs`` (the default for a named character): the head scaled by s as the seed does, then
  each hand and foot placed from the *character's* limb base in the direction it had from the
  *actor's* base, at the same fraction of the limb's length: reach / actor limb -> x character
  limb. A straight arm stays straight, a bent one keeps its bend, whatever the proportions; a
  frame is out of the character's reach exactly when it was out of the actor's.

- ``pose``: the actor's joint angles (the seed's IK on the actor's body) put on the character
  (its FK), the head scaled by s: the same pose, so the joint limits judge the character's frame
  exactly as the actor's; a bent limb's reach fraction and direction then change a little where
  the two bodies split their limbs differently (upper arm : forearm, thigh : shin). On
  characters/default.yaml it rejects 0.54 % instead of 1.08 % of the clean run 16_36's limb-frames,
  but the IK passes 20-25 % more noise through, with heavier tails.

Pure and per frame (the same on a clip and on a live window). NaN stays NaN; a frame without
its head (no bases) falls back to the seed's scaling for its hands and feet.
"""
from __future__ import annotations

import numpy as np

from motion.body.model import Character, forward_kinematics, limb_bases
from motion.body.ik import solve_ik
from motion.body.lengths import limb_reach_ratio
from motion.body.scaling import head_height_scale, scale_positions

__all__ = ["RetargetError", "RETARGET_MODES", "retarget_positions", "retarget_pose", "noise_on_character", "onto_character", "retarget_plan"]

RETARGET_MODES = ("limbs", "pose", "head_height")


class RetargetError(ValueError):
    """Bad input to retargeting."""


def retarget_positions(positions, actor: Character, character: Character, mode: str = "limbs"
                       ) -> tuple[np.ndarray, float]:
    """(positions on the character (..., 5, 3), the head-height scale s) from the actor's (..., 5, 3)."""
    positions = np.asarray(positions, dtype=np.float64)
    if positions.ndim < 2 or positions.shape[-2:] != (5, 3):
        raise RetargetError(f"positions: expected shape (..., 5, 3) in EFFECTORS order, got {positions.shape}")
    for name, c in (("actor", actor), ("character", character)):
        if not isinstance(c, Character):
            raise RetargetError(f"{name}: expected a motion.body.model.Character, got {type(c).__name__}")
    if mode not in RETARGET_MODES:
        raise RetargetError(f"mode: expected one of {RETARGET_MODES}, got {mode!r}")
    s = head_height_scale(character.head_height, actor.head_height)
    if mode == "head_height":
        return scale_positions(positions, s), s
    if actor == character:
        return positions.copy(), s
    if mode == "pose":
        flat = positions.reshape(-1, 5, 3)
        return retarget_pose(flat, actor, character)[0].reshape(positions.shape), s
    head = positions[..., 0, :]
    v = positions[..., 1:, :] - limb_bases(head, actor)                      # (..., 4, 3)
    frac = 1.0 / actor.limb_lengths().sum(axis=1)                            # per metre of the actor's limb
    out = np.empty_like(positions)
    out[..., 0, :] = head * s
    out[..., 1:, :] = limb_bases(head * s, character) + v * (frac * character.limb_lengths().sum(axis=1))[:, None]
    # Without the head a frame's limb bases are unknown: its hands and feet get the seed's
    # scaling rather than being lost (the head is bridged later by the spline).
    no_head = ~np.isfinite(head).all(axis=-1)
    out[no_head, 1:, :] = positions[no_head, 1:, :] * s
    return out, s


def retarget_pose(positions, actor: Character, character: Character, theta1_prev=None
                  ) -> tuple[np.ndarray, float, np.ndarray]:
    """Mode ``pose`` with the IK's θ1 carried along a stream: (positions (N, 5, 3), s, theta1_last (4,)).

    The actor's joint angles (motion.body.ik.solve_ik on the actor's body, θ1 continuous from
    ``theta1_prev`` as the IK node keeps it) on the character (FK), the head scaled by s; an
    effector beyond the actor's reach stays beyond the character's by the same fraction."""
    positions = np.asarray(positions, dtype=np.float64)
    if positions.ndim != 3 or positions.shape[1:] != (5, 3):
        raise RetargetError(f"positions: expected shape (N, 5, 3) in EFFECTORS order, got {positions.shape}")
    s = head_height_scale(character.head_height, actor.head_height)
    valid = np.isfinite(positions).all(axis=-1)
    sol = solve_ik(positions, valid, actor, theta1_prev)
    last = np.where(np.isfinite(sol.theta1_last), sol.theta1_last,
                    np.full(4, np.nan) if theta1_prev is None else np.asarray(theta1_prev, dtype=np.float64))
    joints = sol.joints.copy()
    joints[:, 0:3] *= s
    out = forward_kinematics(joints, character)
    frac = limb_reach_ratio(positions, actor)
    base_c = limb_bases(positions[:, 0] * s, character)
    with np.errstate(invalid="ignore"):
        beyond = frac > 1.0
    out[:, 1:][beyond] = (base_c + (out[:, 1:] - base_c) * frac[..., None])[beyond]
    no_head = ~valid[:, 0]
    out[no_head] = positions[no_head] * s
    out[~valid] = np.nan
    return out, s, last


def noise_on_character(noise_m: float, actor: Character, character: Character | None, scale: float,
                       mode: str) -> float:
    """The actor's measured jitter (m) as it lands on the character: times the head-height scale,
    and with a per-limb retarget (``limbs``, ``pose``) times the largest ratio by which a limb is
    stretched beyond that (what the length check's tolerance is derived from). No character
    (``character: auto``): the actor's own."""
    if character is None:
        return noise_m
    noise = noise_m * scale
    if mode in ("limbs", "pose"):
        ratio = character.limb_lengths().sum(axis=1) / (scale * actor.limb_lengths().sum(axis=1))
        noise *= float(ratio.max())
    return noise


def onto_character(positions, actor: Character | None, character: Character | None, mode: str, scale: float,
                   theta1_prev=None):
    """(positions on the character, the IK's θ1 to carry on) for the actor's positions: as they are
    where there is no named character (the actor is the character), every point times ``scale`` where
    only the actor's height is known (no ``actor``) or ``mode`` is head_height, else retarget_pose
    (``pose``: θ1 carried along a stream as the IK carries it) or retarget_positions (``limbs``)."""
    if character is None:
        return positions, theta1_prev
    if actor is None or mode == "head_height":
        return positions * scale, theta1_prev
    if mode == "pose":
        out, _, theta1 = retarget_pose(positions, actor, character, theta1_prev)
        return out, theta1
    out, _ = retarget_positions(positions, actor, character, mode)
    return out, theta1_prev


def retarget_plan(character: Character | None, actor: Character | None, actor_head_height: float, retarget: str,
                  whole_body: bool = False) -> tuple[Character | None, float, str]:
    """(the body the positions go onto, the scale, the mode onto_character takes): no named ``character``
    -- the actor itself, scale 1, no mode; else scale = character / actor head height (the actor's, or
    ``actor_head_height`` where the actor is not known) and ``retarget``, or head_height where the
    actor's limbs are not known (no ``actor``) or the points are a ``whole_body`` (scaled alike)."""
    if character is None:
        return actor, 1.0, ""
    actor_h = actor.head_height if actor is not None else actor_head_height
    mode = retarget if actor is not None and not whole_body else "head_height"
    return character, head_height_scale(character.head_height, actor_h), mode
