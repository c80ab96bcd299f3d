"""Planted feet held in place (issue #27): where a foot is planted (motion.body.contacts), its ankle
target is held at one place on the floor for the whole contact, never lower than the foot's planted
height (but for the leg's reach, below), and blended in and out so the leg does not snap.

``plant_feet`` is a pure function over a take's ankle tracks and its contacts:

- each contact is held from its first to its last frame slower than ``hold_speed_m_s``
  (``held_stretches``: the landing and the lift-off stay free);
- each held contact is cut into pieces where its ankle drifts farther than ``drift_m`` from the
  piece's mean (``drift_segments``: a foot swivelling or sliding slowly is not at one place);
- each held piece (a stretch of planted frames of one foot) gets one anchor: the median of its ankle
  samples across the floor (X, Z), and the ankles' planted height there (the plane the take's
  planted ankle samples lie on, motion.body.contacts.fit_plane), or the contact's own median height
  where that is higher (a foot planted on something above the floor);
- the ankle is moved towards the anchor with a weight that is 1 inside the contact and eases from 0
  to 1 (smoothstep) over ``blend_s`` centred on each of its ends (half a ramp inside the contact,
  half outside), so the foot lands on its anchor and lifts off it without a jump; where the ramps of
  two pieces overlap (one contact's pieces meet halfway between them) the target is their anchors
  averaged by their weights, the hold their sum (at most 1);
- every frame's ankle is lifted to at least the foot's planted height (``floor_clamp``): a foot
  below the plane its planted samples lie on is the detector's noise (a swing foot passes at least
  that high);
- with the hips given (``hips``: the hip keypoints), each moved target is put back at its own ankle
  keypoint's distance from the hip, on the line from the hip to the held place (``keep_reach``): the
  hold turns the leg towards its place and the knee and ankle keypoints keep the leg's reach (the
  knee's bend; its height then follows the keypoints' reach, not the clamp). Holding the reach too
  cost the walk's knees 0.7-4.4 mm (median, against unplanted): a stance leg is nearly straight,
  where a few mm of hip-to-ankle distance are centimetres of knee, and the held place's distance is
  not the person's (bench/RESULTS.md "Planted feet: the knees' cost").

The IK then fits the leg to the knee keypoint and the held target as it fits any other frame
(motion.body.full.solve_full_body, limbs "fit": both points weighed alike). Offline only: a
contact's anchor and its end need the frames after it. Settings chosen on the walk render
(bench/planting.py, bench/RESULTS.md "Planted feet").
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from motion.body.contacts import (Contacts, ContactError, FloorPlane, contact_stretches, fit_plane, foot_contacts,
                                  foot_points, point_speed)

__all__ = ["PlantedFeet", "plant_feet", "planted_points", "held_stretches", "drift_segments", "keep_reach", "BLEND_S",
           "HOLD_SPEED_M_S", "HOLD_WINDOW_S", "DRIFT_M"]

# The ease in and out of a contact, seconds (centred on its ends): chosen on the walk render
# (bench/planting.py --blends): the shortest blend meeting the travel and sink targets on both its
# pairs, 0.25 s (7-8 frames at 30 fps; 0.1 s left cam1+cam2's travel at 11.5 mm). The held-out dance's
# feet jitter 1.8-2.4x the truth's with 0.1 s, a held place eased in over 3 frames, and 0.9-1.3x with
# this (bench/RESULTS.md "Planted feet: the blend in and out (issue #27)").
BLEND_S = 0.25
# A contact is held from its first to its last frame whose ankle is slower than this (m/s, over
# HOLD_WINDOW_S): a contact's loose ends (the detector's hysteresis) are the foot landing and lifting,
# and holding those put the walk's ankles 12-37 mm further off in the frames the truth's foot had left (bench/planting.py, the walk: with 0.3 m/s the feet 27.8 mm median against 28.7
# unplanted and 29.5 holding whole contacts; 0.45 m/s 28.7, 0.2 m/s 28.5 and a travel beyond the truth's
# of 10.6 mm against 6.9).
HOLD_SPEED_M_S = 0.3
# ... the ankle's speed taken over this span (s): over two frames a detector's noise alone is 0.2-0.5 m/s.
HOLD_WINDOW_S = 0.2
# A held contact is cut into pieces, each held at its own place, where its ankle samples drift
# farther than this from their mean (drift_segments): a foot that slides or swivels slowly (slower
# than the hold speed) over seconds is not one place. 0.03 m: about twice the scatter of a pair's
# triangulated ankle after the spline; the walk's figures do not depend on it (bench/planting.py).
DRIFT_M = 0.03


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


def drift_segments(track, drift_m: float | None = DRIFT_M) -> list[tuple[int, int]]:
    """[start, stop) pieces of a held stretch's ankle samples (L, 3) (NaN rows allowed), each as long
    as its samples stay within ``drift_m`` of their mean (greedy, from the first frame); None: one piece."""
    p = np.asarray(track, np.float64)
    L = len(p)
    if drift_m is None or L < 2:
        return [(0, L)]
    fin = np.isfinite(p).all(axis=1)
    q = np.where(fin[:, None], p, 0.0)
    cuts, s0 = [], 0
    for i in range(1, L):
        k = fin[s0:i + 1]
        if k.sum() < 2:
            continue
        mean = q[s0:i + 1][k].mean(axis=0)
        if np.max(np.linalg.norm(q[s0:i + 1][k] - mean, axis=1)) > drift_m:
            cuts.append((s0, i))
            s0 = i
    cuts.append((s0, L))
    return cuts


def _ramps(t, s0, s1, up_at, down_at, blend_s) -> np.ndarray:
    """(N,) a held piece's weight: 1 over [s0, s1), eased from 0 to 1 over blend_s centred on up_at and
    from 1 to 0 centred on down_at (None: no ramp, the take's end)."""
    n = len(t)
    if blend_s <= 0:
        w = np.zeros(n)
        w[s0:s1] = 1.0
        return w
    half = 0.5 * blend_s
    up = np.ones(n) if up_at is None else _ease((t - (up_at - half)) / blend_s)
    down = np.ones(n) if down_at is None else _ease(((down_at + half) - t) / blend_s)
    return np.minimum(up, down)


def keep_reach(targets, feet, hips) -> np.ndarray:
    """(N, 2, 3) each target (N, 2, 3) moved along the line from its hip (``hips`` (N, 2, 3), left,
    right) to the ankle keypoint's own distance from that hip (``feet`` (N, 2, 3)): the target's
    direction from the hip, the keypoint's reach. A frame whose hip or ankle is unseen (NaN), or
    whose target is at the hip, keeps its target."""
    t = np.asarray(targets, np.float64)
    p, h = np.asarray(feet, np.float64), np.asarray(hips, np.float64)
    if not (t.shape == p.shape == h.shape) or t.shape[-2:] != (2, 3):
        raise ContactError(f"keep_reach: targets, feet and hips must be (N, 2, 3) alike, got {t.shape}, {p.shape}, {h.shape}")
    to_target = t - h
    dist = np.linalg.norm(to_target, axis=-1, keepdims=True)
    reach = np.linalg.norm(p - h, axis=-1, keepdims=True)
    ok = np.isfinite(dist) & np.isfinite(reach) & (dist > 1e-9)
    with np.errstate(invalid="ignore", divide="ignore"):
        moved = h + to_target * (reach / dist)
    return np.where(ok, moved, t)


def plant_feet(times, feet, planted, blend_s: float = BLEND_S, floor_clamp: bool = True,
               hold_speed_m_s: float | None = HOLD_SPEED_M_S, drift_m: float | None = DRIFT_M,
               hips=None) -> PlantedFeet:
    """The ankle targets (see the module docstring) of ankles ``feet`` (N, 2, 3) (left, right;
    world metres, +Y up; NaN where unseen) over ``times`` (N,) with contacts ``planted`` (N, 2) bool
    (motion.body.contacts.Contacts.planted). ``hips`` (N, 2, 3) (left, right hip keypoints; None:
    not used): each moved target put back at its ankle's reach from the hip (keep_reach). A frame
    with no ankle stays NaN (nothing is invented). ContactError names a bad argument."""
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
    for f in range(2):
        total = np.zeros(n)
        acc = np.zeros((n, 3))
        for a, b in contact_stretches(m[:, f]):
            cuts = drift_segments(p[a:b, f], drift_m)
            for i, (c0, c1) in enumerate(cuts):
                s0, s1 = a + c0, a + c1
                anchor = np.nanmedian(p[s0:s1, f], axis=0)
                if level is not None:
                    anchor[1] = max(float(anchor[1]), float(level.height_at(anchor[[0, 2]])))
                anchors[f].append((s0, s1, anchor))
                # The ramps run over blend_s centred on the contact's first and last frames (none at
                # the take's ends: a contact there was already on, or still is); between two pieces
                # of one contact, centred between them, so the two anchors' weights add up to 1.
                up_at = None if s0 == 0 else (t[s0] if i == 0 else 0.5 * (t[s0 - 1] + t[s0]))
                down_at = None if s1 == n else (t[s1 - 1] if i == len(cuts) - 1 else 0.5 * (t[s1 - 1] + t[s1]))
                w = _ramps(t, s0, s1, up_at, down_at, blend_s)
                total += w
                acc += w[:, None] * anchor
        use = (total > 0) & seen[:, f]
        w = np.minimum(total[use], 1.0)
        target = acc[use] / total[use, None]
        out[use, f] = (1.0 - w[:, None]) * p[use, f] + w[:, None] * target
        weight[use, f] = w
    if floor_clamp and level is not None:
        fin = np.isfinite(out).all(axis=-1)
        low = level.height_at(out[..., [0, 2]])
        out[..., 1] = np.where(fin, np.maximum(out[..., 1], np.nan_to_num(low, nan=-np.inf)), out[..., 1])
    if hips is not None:
        h = np.asarray(hips, np.float64)
        if h.shape != p.shape:
            raise ContactError(f"hips: expected shape {p.shape} to match the feet, got {h.shape}")
        moved = np.isfinite(out).all(axis=-1) & (np.abs(out - p) > 0).any(axis=-1)
        out = np.where(moved[..., None], keep_reach(out, p, h), out)
    return PlantedFeet(out, weight, anchors, level)


def planted_points(times, positions, valid, names, blend_s: float = BLEND_S):
    """A take's points (N, K, 3) named ``names`` (the conventions' names; LeftFoot and RightFoot
    needed, LeftHeel/RightHeel and LeftToe/RightToe used where given) with validity (N, K): the
    contacts found as contacts.csv's are (motion.body.contacts.foot_contacts on the ankles, the sole
    points where given) and the ankles held by ``plant_feet`` (their reach kept where the hips
    LeftHip, RightHip are among the names). Returns (points (N, K, 3), the plant weights (N, 2): how
    much of each frame's ankle is its held place, Contacts, PlantedFeet); invalid points are left as they are. ContactError where
    the contacts cannot be found (too few planted samples) or the feet are not among the names."""
    names = list(names)
    pos = np.asarray(positions, np.float64)
    ok = np.asarray(valid, bool)
    if pos.ndim != 3 or pos.shape[1:] != (len(names), 3) or ok.shape != pos.shape[:2]:
        raise ContactError(f"positions: expected (N, {len(names)}, 3) with valid (N, {len(names)}), "
                           f"got {pos.shape} and {ok.shape}")
    if "LeftFoot" not in names or "RightFoot" not in names:
        raise ContactError(f"names: LeftFoot and RightFoot needed to plant the feet, got {names}")
    # the points contacts.csv's contacts are found from (nodes.csv_sink: motion.body.contacts.foot_points)
    feet, heels, toes = foot_points(names, pos, ok)
    contacts: Contacts = foot_contacts(times, feet, heels, toes)
    hips = None
    if "LeftHip" in names and "RightHip" in names:    # the leg's reach kept (keep_reach)
        kh = [names.index("LeftHip"), names.index("RightHip")]
        hips = np.where(ok[:, kh, None], pos[:, kh], np.nan)
    held = plant_feet(times, feet, contacts.planted, blend_s, hips=hips)
    k = [names.index("LeftFoot"), names.index("RightFoot")]
    out = pos.copy()
    out[:, k] = np.where(ok[:, k, None], held.feet, pos[:, k])
    return out, held.weight, contacts, held
