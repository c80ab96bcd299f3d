"""Planted feet held in place (issue #27): where a foot is planted (motion.body.contacts), its ankle
target is held at one place on the floor for the whole contact, never lower than the foot's planted
height, and blended in and out so the leg does not snap.

``plant_feet`` is a pure function over a take's ankle tracks and its contacts:

- each contact is held from its first to its last frame slower than ``hold_speed_m_s``
  (``held_stretches``: the landing and the lift-off stay free);
- each held contact (a stretch of planted frames of one foot) gets one anchor: the median of its ankle
  samples across the floor (X, Z), and the ankles' planted height there (the plane the take's
  planted ankle samples lie on, motion.body.contacts.fit_plane), or the contact's own median height
  where that is higher (a foot planted on something above the floor);
- the ankle is moved towards the anchor with a weight that is 1 inside the contact and eases from 0
  to 1 (smoothstep) over ``blend_s`` centred on each of its ends (half a ramp inside the contact,
  half outside), so the foot lands on its anchor and lifts off it without a jump; where the ramps of two contacts of a foot overlap, the nearer
  contact's anchor is taken;
- every frame's ankle is lifted to at least the foot's planted height (``floor_clamp``): a foot
  below the plane its planted samples lie on is the detector's noise (a swing foot passes at least
  that high).

The IK then puts the leg's end on the held target (motion.body.full.solve_full_body's
``plant_weights``: the limb fit weighs the ankle that much more), so the thigh and shin take the
difference. Offline only: a contact's anchor and its end need the frames after it. Settings chosen on
the walk render (bench/planting.py, bench/RESULTS.md "Planted feet").
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from motion.body.contacts import ContactError, FloorPlane, contact_stretches, fit_plane, point_speed

__all__ = ["PlantedFeet", "plant_feet", "held_stretches", "BLEND_S", "HOLD_SPEED_M_S"]

# The ease in and out of a contact, seconds (centred on its ends): chosen on the walk render
# (bench/planting.py): 0.1 s (3 frames at 30 fps) keeps the leg from snapping at no cost in accuracy.
BLEND_S = 0.1
# A contact is held from its first to its last frame whose ankle is slower than this (m/s, over
# motion.body.contacts' speed window): a contact's loose ends (the detector's hysteresis) are the
# foot landing and lifting, and holding those put the walk's ankles 15-35 mm off where the truth's
# foot had already left (bench/planting.py, the walk: 0.3 m/s kept the feet's accuracy, 0.45 lost
# 0.5 mm of it, and the foot's travel in a contact beyond the truth's was 9 mm, 3.5 with 0.45, 12 with 0.2).
HOLD_SPEED_M_S = 0.3
# ... the ankle's speed taken over this span (s): over two frames a detector's noise alone is 0.2-0.5 m/s.
HOLD_WINDOW_S = 0.2


@dataclass(frozen=True)
class PlantedFeet:
    feet: np.ndarray          # (N, 2, 3) the ankle targets: held where planted, blended at the ends
    weight: np.ndarray        # (N, 2) how much of each frame's target is the anchor (0 free .. 1 held)
    anchors: list             # per foot, [(start, stop, (3,) anchor)] one a contact
    level: FloorPlane | None  # the ankles' planted plane (None: too few planted samples to fit one)


def _ease(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def held_stretches(times, feet, planted, hold_speed_m_s: float = HOLD_SPEED_M_S,
                   window_s: float = HOLD_WINDOW_S) -> np.ndarray:
    """(N, 2) bool: each contact of ``planted`` trimmed to its first to last frame whose ankle is
    slower than ``hold_speed_m_s`` over ``window_s`` (a contact with no such frame is not held); None:
    untrimmed."""
    m = np.asarray(planted, bool)
    if hold_speed_m_s is None:
        return m.copy()
    v = np.nan_to_num(point_speed(times, feet, window_s), nan=np.inf)
    out = np.zeros_like(m)
    for f in range(2):
        for a, b in contact_stretches(m[:, f]):
            slow = np.flatnonzero(v[a:b, f] < hold_speed_m_s)
            if slow.size:
                out[a + slow[0]:a + slow[-1] + 1, f] = True
    return out


def plant_feet(times, feet, planted, blend_s: float = BLEND_S, floor_clamp: bool = True,
               hold_speed_m_s: float | None = HOLD_SPEED_M_S) -> PlantedFeet:
    """The ankle targets (see the module docstring) of ankles ``feet`` (N, 2, 3) (left, right;
    world metres, +Y up; NaN where unseen) over ``times`` (N,) with contacts ``planted`` (N, 2) bool
    (motion.body.contacts.Contacts.planted). A frame with no ankle stays NaN (nothing is invented).
    ContactError names a bad argument."""
    t = np.asarray(times, np.float64)
    p = np.asarray(feet, np.float64)
    m = np.asarray(planted)
    n = len(t)
    if p.shape != (n, 2, 3):
        raise ContactError(f"feet: expected shape ({n}, 2, 3) to match the times, got {p.shape}")
    if m.shape != (n, 2):
        raise ContactError(f"planted: expected shape ({n}, 2) to match the times, got {m.shape}")
    if not (np.isfinite(blend_s) and blend_s >= 0):
        raise ContactError(f"blend_s: expected a non-negative number of seconds, got {blend_s!r}")
    if n > 1 and not np.all(np.diff(t) > 0):
        raise ContactError("times: must increase strictly")
    seen = np.isfinite(p).all(axis=-1)
    q = p[m.astype(bool) & seen]      # the planted level from every contact frame
    m = held_stretches(t, p, m.astype(bool) & seen, hold_speed_m_s) & seen
    level = fit_plane(q) if len(q) >= 3 else None
    out = p.copy()
    weight = np.zeros((n, 2))
    anchors = [[], []]
    half = 0.5 * blend_s
    for f in range(2):
        best_w = np.zeros(n)
        best_dist = np.full(n, np.inf)
        target = np.full((n, 3), np.nan)
        for a, b in contact_stretches(m[:, f]):
            s = p[a:b, f]
            anchor = np.median(s, axis=0)
            if level is not None:
                anchor[1] = max(float(anchor[1]), float(level.height_at(anchor[[0, 2]])))
            anchors[f].append((a, b, anchor))
            # The ramps run over blend_s centred on the contact's first and last frames (none at the
            # take's ends: a contact there was already on, or still is).
            t0, t1 = t[a], t[b - 1]
            w = ((t >= t0) & (t <= t1)).astype(float)
            if half > 0:
                up = np.ones(n) if a == 0 else _ease((t - (t0 - half)) / blend_s)
                down = np.ones(n) if b == n else _ease(((t1 + half) - t) / blend_s)
                w = np.minimum(up, down)
            dist = np.where(t < t0, t0 - t, np.where(t > t1, t - t1, 0.0))
            take = (w > 0) & (dist < best_dist)
            best_w[take], best_dist[take], target[take] = w[take], dist[take], anchor
        use = (best_w > 0) & seen[:, f]
        out[use, f] = (1.0 - best_w[use, None]) * p[use, f] + best_w[use, None] * target[use]
        weight[use, f] = best_w[use]
    if floor_clamp and level is not None:
        fin = np.isfinite(out).all(axis=-1)
        low = level.height_at(out[..., [0, 2]])
        out[..., 1] = np.where(fin, np.maximum(out[..., 1], np.nan_to_num(low, nan=-np.inf)), out[..., 1])
    return PlantedFeet(out, weight, anchors, level)
