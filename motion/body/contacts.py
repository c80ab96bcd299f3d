"""Foot contacts and the floor under them: when each foot is planted, and the plane the planted soles
stand on (issue #27).

Pure functions over a take's positions (world frame, metres, +Y up; NaN where unseen):

- ``foot_contacts``: per foot (left, right) and frame, planted or not. A foot's points are its ankle
  (the conventions' LeftFoot/RightFoot) and, where the input has them, its heel and toe (the
  conventions' LeftHeel/LeftToe..., MediaPipe 29-32; where they are seen the ankle is not used: they
  are what touches the floor). A point is *down* where it is low (its height
  above the plane its own planted samples lie on) and slow (its speed over ``speed_window_s``).
  Two thresholds each (hysteresis): a stretch of frames in which some point of the foot is down by
  the loose thresholds is a contact when at least one of its frames is down by the strict ones;
  gaps shorter than ``min_gap_s`` are closed and contacts shorter than ``min_contact_s`` dropped.
  The planted level of each kind of point (ankles, heels, toes) is a plane fitted to its slow
  samples, then to its contact samples (a take on a tilted or raised floor is judged the same).
- ``find_floor``: the plane of the planted soles over the take. With heels and toes and a sole model
  (``SoleModel``: where a source's planted heel, toe and ankle stand above the floor, and the
  thresholds its tracks are judged by; MEDIAPIPE_SOLES, the default, or SOLE_VERTICES): each kind's
  steady planted samples lowered by its kind's height, one footprint per planted stretch of a foot
  (their median), and the plane through the footprints with a tilt prior toward the calibration's
  up (``fit_footprints``: a tilt the footprints do not determine, a person in place, is refused and
  said in ``tilt_fit``). The contacts are then judged above that floor (each kind's planted level
  the floor raised by its median height above it over the take). Without heels and toes: the
  planted ankles lowered by the ankle's height above the sole. Returns its offset (height at the
  world origin) and tilt, and ``FloorPlane.leveled`` moves a take so that the floor is Y = 0.
  ``soles=None``: the rule before the models (each kind above its own planted plane, the floor the
  plane of the samples lowered by ``SOLE_POINT_HEIGHT_M``).
- ``foot_points``: a take's ankles, heels and toes (N, 2, 3) by the conventions' names (the video graph's
  keypoints carry MediaPipe's heels and foot indices; a five-point take the ankles alone).
- ``point_speed`` and ``fitted_speed``: a track's speed over a span, the chord between its ends or the slope
  of a line through every sample seen in it (``ContactSettings.speed_fit``; not the default: measured in
  bench/contact_errors.py).
- ``sole_contacts``: the plain rule the benchmark's truth uses (a sole point within a height of the
  floor and slower than a speed, no hysteresis), and ``contact_scores`` (precision, recall, F1).

Settings (ANKLE_SETTINGS for ankles only, SOLE_SETTINGS with the sole vertices) were chosen on the walk
render's truth and are reported on the dance render, MediaPipe's landmarks of both and the BVH
clips (bench/contacts.py, bench/RESULTS.md "Foot contacts and the floor"); MEDIAPIPE_SOLES' heights
and thresholds on the walk render's video-graph runs, the dance held out (bench/soles.py --tune,
bench/RESULTS.md "The floor and contacts from the detector's soles (issue #27)").
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

__all__ = ["ContactError", "ContactSettings", "FloorPlane", "Contacts", "FEET", "FOOT_POINTS", "foot_points", "point_speed", "fitted_speed",
           "foot_contacts", "find_floor", "fit_plane", "sole_contacts", "contact_scores", "contact_stretches",
           "SOLE_POINT_HEIGHT_M", "DEFAULT_ANKLE_HEIGHT_M", "ANKLE_SETTINGS", "SOLE_SETTINGS", "TUNED_CLIPS", "HELD_OUT_CLIPS",
           "SoleModel", "SOLE_VERTICES", "MEDIAPIPE_SOLES", "MEDIAPIPE_SETTINGS", "SOLE_MODELS", "TILT_PRIOR_DEG",
           "fit_footprints", "footprints", "floor_under_feet", "floor_record", "describe_floor"]

FEET = ("Left", "Right")
# The conventions' names of each foot's points: ankle, heel, toe.
FOOT_POINTS = {"Left": ("LeftFoot", "LeftHeel", "LeftToe"), "Right": ("RightFoot", "RightHeel", "RightToe")}
TUNED_CLIPS = ("render/walk",)
HELD_OUT_CLIPS = ("render/dance", "mocap/07_03", "mocap/16_15", "mocap/16_36", "mocap/13_32",
                  "mocap/xia_neutral_walk_01")
# A planted heel or toe point stands this high above the floor: the walk render's sole vertices in
# its contacts, median 22 mm (heel 22, toe 22; the held-out dance's 37 and 30: a person's shoes
# differ, and so does a detector's heel and foot-index point on the shoe's edge).
SOLE_POINT_HEIGHT_M = 0.022
# The ankle's height above the sole standing, where no heel or toe is given and the caller does not
# know it: the default character's (head_height - hip_drop - thigh - shin). A person's varies
# (the render's is 0.11-0.13 m with shoes): without sole points the floor is this uncertain.
DEFAULT_ANKLE_HEIGHT_M = 0.08
# A plane needs its points spread over an area: where their spread (standard deviation) across their
# main horizontal direction is below this (a straight walk's ankles, 0.1-0.2 m apart) only the tilt
# along it is fitted, and where it is below this along it too (a person in place) none.
_MIN_SPREAD_M = 0.05


class ContactError(ValueError):
    """Positions the contacts or the floor cannot be found from; the message names the argument."""


@dataclass(frozen=True)
class ContactSettings:
    """The detector's thresholds; the defaults are ANKLE_SETTINGS'."""

    speed_on_m_s: float = 0.45      # strict: slower than this ...
    height_on_m: float = 0.02       # ... and this low above the point's planted level
    speed_off_m_s: float = 0.9      # loose: a contact goes on while some point is slower and lower than these
    height_off_m: float = 0.04
    min_contact_s: float = 0.10
    min_gap_s: float = 0.0
    speed_window_s: float = 0.067   # the speed is taken over this span (two frames at 30 Hz)
    # How: False, the chord between the span's two end samples (point_speed); True, the slope of a
    # least-squares line through every sample seen in it (fitted_speed: a noisy track's speed with
    # less of its scatter, and where one end is unseen)
    speed_fit: bool = False

    def check(self) -> "ContactSettings":
        for k, v in vars(self).items():
            if k == "speed_fit":
                if not isinstance(v, (bool, np.bool_)):
                    raise ContactError(f"settings: speed_fit must be True or False, got {v!r}")
                continue
            if not (np.isfinite(v) and v >= 0):
                raise ContactError(f"settings: {k} must be a non-negative number, got {v!r}")
        if self.speed_off_m_s < self.speed_on_m_s or self.height_off_m < self.height_on_m:
            raise ContactError("settings: the loose thresholds (speed_off_m_s, height_off_m) must not be below the "
                               f"strict ones, got {self}")
        return self


# Chosen on the walk render's truth (bench/contacts.py --tune: the best mean F1 over its clean and
# noisy takes), one set for ankles only (what the pipeline carries) and one with heels and toes.
ANKLE_SETTINGS = ContactSettings()
SOLE_SETTINGS = ContactSettings(speed_on_m_s=0.45, height_on_m=0.02, speed_off_m_s=0.5, height_off_m=0.04,
                                min_contact_s=0.10, min_gap_s=0.10, speed_window_s=0.133)


@dataclass(frozen=True)
class SoleModel:
    """Where a source's heel, toe and ankle points stand above the floor on a planted foot (metres;
    median), and the contact thresholds its tracks are judged by. A property of the points' source:
    the renders' sole vertices lie 22 mm up; MediaPipe's heel and foot-index landmarks sit on the
    shoe's edge and higher, its scatter wider (bench/RESULTS.md "The floor and contacts from the
    detector's soles (issue #27)")."""

    name: str
    heel_m: float
    toe_m: float
    ankle_m: float
    settings: ContactSettings            # the contacts'
    floor_settings: ContactSettings = SOLE_SETTINGS   # the floor's samples: the steady ones

    def height(self, kind: str) -> float:
        return {"heel": self.heel_m, "toe": self.toe_m, "ankle": self.ankle_m}[kind]


# The renders' exact sole vertices (bench/contacts.py: their contacts' median, walk).
SOLE_VERTICES = SoleModel("vertices", SOLE_POINT_HEIGHT_M, SOLE_POINT_HEIGHT_M, 0.12, SOLE_SETTINGS)
# MediaPipe's landmarks 27-32 triangulated from a pair (the video graph): fitted on render/walk's
# cam1+cam2 and cam3+cam4 runs (bench/soles.py --tune: the heights the floor's samples stand above
# the true floor, the thresholds the best mean F1); render/dance held out.
# Its tracks scatter by 1-2 cm a frame (the vertices' by none): a planted landmark's speed
# over 0.133 s reads up to 0.8 m/s. (The slope through every sample of a longer span, speed_fit,
# scatters less and takes the truth's 0.5 m/s, but measured on more inputs it is no better:
# bench/contact_errors.py, bench/RESULTS.md "Contacts: where the errors are (issue #27)".)
MEDIAPIPE_SETTINGS = ContactSettings(speed_on_m_s=0.8, height_on_m=0.02, speed_off_m_s=0.9, height_off_m=0.04,
                                     min_contact_s=0.10, min_gap_s=0.10, speed_window_s=0.133)
MEDIAPIPE_SOLES = SoleModel("mediapipe", 0.056, 0.033, 0.118, MEDIAPIPE_SETTINGS)
SOLE_MODELS = {m.name: m for m in (MEDIAPIPE_SOLES, SOLE_VERTICES)}
# The calibration's up is taken to be within about this of the person's floor's (a prior, one
# standard deviation): a tilt is the feet's only where their planted places determine it better
# than this, so a person in place (footprints a few cm apart, each point scattering by 1-3 cm)
# does not tilt the world by the scatter.
TILT_PRIOR_DEG = 2.0
# The cameras' level (cameras_up: cameras set up by hand roll their images by a degree or less) as
# that prior's centre: held tighter, chosen on render/walk from 0.5-2° (the dance held out; bench/
# RESULTS.md "The floor when the calibration's is not the person's (issue #27)").
CAMERAS_TILT_PRIOR_DEG = 0.5
# A footprint's height is the median of its planted samples; footprints scatter at least this much
# (a few steps' median residual is no measure of it).
_MIN_FOOTPRINT_SIGMA_M = 0.005
# A tilt needs at least this many footprints: a plane's 3 parameters and 2 more to measure their scatter by.
_MIN_TILT_FOOTPRINTS = 5


@dataclass(frozen=True)
class FloorPlane:
    """A plane n·p = d with n the unit normal pointing up (n_y > 0)."""

    normal: np.ndarray
    d: float
    source: str = ""          # what it was fitted to: "soles", "ankles" or "" (given)
    points: int = 0           # samples it was fitted to
    residual_m: float = float("nan")   # robust spread of those samples about it (1.4826 MAD)
    tilt_fit: str = "plane"   # what the samples gave: "plane", "line" (the tilt along it only), "level";
    #                           from footprints (fit_footprints) "prior" where they determine no tilt
    footprints: int = 0       # fit_footprints: the planted places it was fitted to
    tilt_sigma_deg: float = float("nan")   # fit_footprints: the tilt's uncertainty (one standard deviation)

    @classmethod
    def level(cls, height_m: float = 0.0) -> "FloorPlane":
        return cls(np.array([0.0, 1.0, 0.0]), float(height_m))

    @classmethod
    def from_summary(cls, d: dict) -> "FloorPlane":
        """The plane of a to_dict() (summary.json's floor: its normal and offset_m)."""
        n = np.asarray(d["normal"], np.float64)
        return cls(n, float(d["offset_m"]) * float(n[1]))

    @property
    def offset_m(self) -> float:
        """The plane's height at the world origin (x = z = 0), along +Y."""
        return float(self.d / self.normal[1])

    @property
    def tilt_deg(self) -> float:
        """The angle between the plane's normal and +Y."""
        return float(np.degrees(np.arccos(np.clip(self.normal[1], -1.0, 1.0))))

    @property
    def tilt_toward_deg(self) -> float:
        """The direction the plane rises toward, degrees from +Z toward +X (0 when level)."""
        up = -self.normal[[0, 2]]
        return float(np.degrees(np.arctan2(up[0], up[1]))) if np.hypot(*up) > 1e-12 else 0.0

    def height(self, points) -> np.ndarray:
        """Signed distance of points (..., 3) above the plane."""
        return np.asarray(points, np.float64) @ self.normal - self.d

    def height_at(self, xz) -> np.ndarray:
        """The plane's Y at horizontal positions (..., 2)."""
        xz = np.asarray(xz, np.float64)
        n = self.normal
        return (self.d - n[0] * xz[..., 0] - n[2] * xz[..., 1]) / n[1]

    def rotation(self) -> np.ndarray:
        """(3, 3) the smallest rotation taking the normal to +Y (about the horizontal axis n x Y)."""
        n, y = self.normal, np.array([0.0, 1.0, 0.0])
        axis = np.cross(n, y)
        s, c = np.linalg.norm(axis), float(n @ y)
        if s < 1e-12:
            return np.eye(3)
        k = axis / s
        K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
        return np.eye(3) + s * K + (1 - c) * K @ K

    def leveled(self, points) -> np.ndarray:
        """Points (..., 3) moved so that this plane is Y = 0 (turned about the plane's point under the
        origin by the smallest rotation, then lowered): heights above the plane become their Y."""
        o = np.array([0.0, self.offset_m, 0.0])
        return (np.asarray(points, np.float64) - o) @ self.rotation().T

    def to_dict(self) -> dict:
        return {"offset_m": self.offset_m, "tilt_deg": self.tilt_deg, "tilt_toward_deg": self.tilt_toward_deg,
                "normal": [float(v) for v in self.normal], "source": self.source, "points": int(self.points),
                "residual_m": None if not np.isfinite(self.residual_m) else float(self.residual_m),
                "tilt_fit": self.tilt_fit, "footprints": int(self.footprints),
                "tilt_sigma_deg": None if not np.isfinite(self.tilt_sigma_deg) else float(self.tilt_sigma_deg)}


@dataclass(frozen=True)
class Contacts:
    planted: np.ndarray       # (N, 2) bool: left, right foot planted
    known: np.ndarray         # (N, 2) bool: the foot had a point seen (planted False where not known)

    def stretches(self, foot: int) -> list[tuple[int, int]]:
        return contact_stretches(self.planted[:, foot])

    def summary(self) -> dict:
        """{LeftFoot, RightFoot: {planted_frames, stretches, known_frames}} (summary.json's contacts)."""
        return {f"{side}Foot": {"planted_frames": int(self.planted[:, k].sum()), "stretches": len(self.stretches(k)),
                                "known_frames": int(self.known[:, k].sum())} for k, side in enumerate(FEET)}


def _check_times(times, n: int) -> np.ndarray:
    t = np.asarray(times, np.float64)
    if t.shape != (n,):
        raise ContactError(f"times: expected shape ({n},) to match the positions, got {t.shape}")
    if n > 1 and not np.all(np.diff(t) > 0):
        raise ContactError(f"times: must increase strictly; index {int(np.flatnonzero(np.diff(t) <= 0)[0]) + 1} does not")
    return t


def _check_points(name: str, p, n: int | None) -> np.ndarray:
    p = np.asarray(p, np.float64)
    if p.ndim != 3 or p.shape[1:] != (2, 3) or (n is not None and len(p) != n):
        raise ContactError(f"{name}: expected shape (N, 2, 3) (left, right foot){'' if n is None else f', N = {n}'}, "
                           f"got {p.shape}")
    return np.where(np.isfinite(p).all(axis=-1, keepdims=True), p, np.nan)


def _half_span_frames(t: np.ndarray, window_s: float) -> int:
    """The frames from a speed's span's centre to either end (at least one), at the take's median rate."""
    return max(1, int(round(0.5 * window_s / float(np.median(np.diff(t))))))


def point_speed(times, track, window_s: float = ContactSettings.speed_window_s) -> np.ndarray:
    """(N, ...) speed (m/s) of tracks (N, ..., 3): the distance between the samples half a window before
    and after each frame (at least one frame; shortened at the take's ends) over their time apart;
    NaN where either is unseen."""
    t = np.asarray(times, np.float64)
    p = np.asarray(track, np.float64)
    n = len(t)
    if n < 2:
        return np.full(p.shape[:-1], np.nan)
    k = _half_span_frames(t, window_s)
    i = np.arange(n)
    lo, hi = np.clip(i - k, 0, n - 1), np.clip(i + k, 0, n - 1)
    dt = (t[hi] - t[lo]).reshape((n,) + (1,) * (p.ndim - 2))
    return np.linalg.norm(p[hi] - p[lo], axis=-1) / dt


def fitted_speed(times, track, window_s: float = ContactSettings.speed_window_s) -> np.ndarray:
    """(N, ...) speed (m/s) of tracks (N, ..., 3): the slope of the least-squares line through every
    sample seen within half a window of each frame (the same span as point_speed's, shortened at the
    take's ends); NaN where the frame itself is unseen or fewer than 3 samples are."""
    t = np.asarray(times, np.float64)
    p = np.asarray(track, np.float64)
    n = len(t)
    if n < 3:
        return np.full(p.shape[:-1], np.nan)
    k = _half_span_frames(t, window_s)
    seen = np.isfinite(p).all(axis=-1)
    q = np.where(seen[..., None], p, 0.0)
    shape = (n,) + (1,) * (p.ndim - 2)
    s0 = np.zeros(p.shape[:-1])
    sx, sxx = np.zeros_like(s0), np.zeros_like(s0)
    sy, sxy = np.zeros(p.shape), np.zeros(p.shape)
    i = np.arange(n)
    for j in range(-k, k + 1):          # the window's offsets, each over every frame at once
        m = i + j
        inside = (m >= 0) & (m < n)
        mc = np.clip(m, 0, n - 1)
        w = seen[mc] & inside.reshape(shape)
        x = np.where(inside, t[mc] - t, 0.0).reshape(shape)
        s0 += w
        sx += w * x
        sxx += w * x * x
        sy += w[..., None] * q[mc]
        sxy += (w * x)[..., None] * q[mc]
    den = s0 * sxx - sx * sx
    with np.errstate(invalid="ignore", divide="ignore"):
        slope = (s0[..., None] * sxy - sx[..., None] * sy) / den[..., None]
    v = np.linalg.norm(slope, axis=-1)
    return np.where(seen & (s0 >= 3) & (den > 0), v, np.nan)


def _speeds(t, kinds, s: ContactSettings) -> list:
    """Each kind's speeds by the settings' span and way (speed_fit)."""
    speed = fitted_speed if s.speed_fit else point_speed
    return [speed(t, p, s.speed_window_s) for _, p in kinds]


def _normal(q: np.ndarray) -> tuple[np.ndarray, str]:
    """The up normal of points (M, 3) and how much of the tilt they give: "plane" (spread over an
    area), "line" (along one horizontal direction only, a straight walk: the tilt along it, none
    across) or "level" (a spot: none)."""
    c = q.mean(axis=0)
    _, hs, hvt = np.linalg.svd((q - c)[:, [0, 2]], full_matrices=False)
    spread = hs / np.sqrt(len(q))
    if spread[1] >= _MIN_SPREAD_M:
        n = np.linalg.svd(q - c, full_matrices=False)[2][2]
        return (n if n[1] > 0 else -n), "plane"
    if spread[0] >= _MIN_SPREAD_M:
        e = np.array([hvt[0, 0], 0.0, hvt[0, 1]])
        u = (q - c) @ e
        slope = float(u @ (q[:, 1] - c[1]) / (u @ u))      # Y rises this much per metre along e
        n = np.array([0.0, 1.0, 0.0]) - slope * e
        return n / np.linalg.norm(n), "line"
    return np.array([0.0, 1.0, 0.0]), "level"


def fit_plane(points, max_iter: int = 3) -> FloorPlane:
    """A plane through points (M, 3) (total least squares, samples farther than 3 robust sigmas (at
    least 5 mm) dropped and refitted). Points along one horizontal line (a straight walk, the feet
    0.1 m apart) give the tilt along it only; a spot (in place), a level plane (``tilt_fit``).
    ContactError with fewer than 3 points."""
    p = np.asarray(points, np.float64).reshape(-1, 3)
    p = p[np.isfinite(p).all(axis=1)]
    if len(p) < 3:
        raise ContactError(f"the floor: {len(p)} planted sample(s); a plane needs at least 3")
    keep = np.ones(len(p), bool)
    for _ in range(max_iter):
        q = p[keep]
        n, how = _normal(q)
        d = float(np.median(q @ n))
        r = p @ n - d
        sigma = 1.4826 * np.median(np.abs(r[keep] - np.median(r[keep])))
        new = np.abs(r - np.median(r[keep])) <= max(3.0 * sigma, 0.005)
        if new.sum() < 3 or (new == keep).all():
            break
        keep = new
    return FloorPlane(n, d, points=int(keep.sum()), residual_m=float(sigma), tilt_fit=how)


def fit_footprints(prints, tilt_prior_deg: float = TILT_PRIOR_DEG, max_iter: int = 3) -> FloorPlane:
    """The floor through footprints (M, 3) (one point per planted stretch of a foot: where its sole
    stood), its tilt held toward level (the calibration's up) by a prior of ``tilt_prior_deg`` (one
    standard deviation): least squares of Y on X, Z with the slopes' prior (ridge), footprints farther
    than 3 robust sigmas dropped and refitted. The tilt is the feet's along a direction where their
    places spread wide enough to determine it better than the prior (a walk) and there are at least
    5 of them; along any other it is refused, level (a person in place: a few footprints a few cm
    apart, whose scatter would give any tilt). ``tilt_fit``: "plane" (both directions the feet's),
    "line" (one), "prior" (neither); ``tilt_sigma_deg`` its uncertainty (the prior's and the feet's).
    ContactError without a footprint."""
    q = np.asarray(prints, np.float64).reshape(-1, 3)
    q = q[np.isfinite(q).all(axis=1)]
    if not len(q):
        raise ContactError("the floor: no planted footprint in the take")
    if not (np.isfinite(tilt_prior_deg) and tilt_prior_deg > 0):
        raise ContactError(f"tilt_prior_deg: expected a positive angle in degrees, got {tilt_prior_deg!r}")
    prior = np.tan(np.radians(tilt_prior_deg))
    keep = np.ones(len(q), bool)
    sigma = _MIN_FOOTPRINT_SIGMA_M      # first the prior at its weakest: a tilt would inflate a level fit's spread
    for _ in range(max_iter):
        c = q[keep].mean(axis=0)
        X = q[keep][:, [0, 2]] - c[[0, 2]]
        info = X.T @ X
        A = info + (sigma / prior) ** 2 * np.eye(2)
        slope = np.linalg.solve(A, X.T @ (q[keep][:, 1] - c[1]))
        r = q[:, 1] - c[1] - (q[:, [0, 2]] - c[[0, 2]]) @ slope
        sigma = max(1.4826 * float(np.median(np.abs(r[keep] - np.median(r[keep])))), _MIN_FOOTPRINT_SIGMA_M)
        new = np.abs(r - np.median(r[keep])) <= 3.0 * sigma
        if not new.any() or (new == keep).all():
            break
        keep = new
    c = q[keep].mean(axis=0)
    lam = (sigma / prior) ** 2
    # A direction the footprints' spread determines less well than the prior gets no tilt (refused,
    # not shrunk: a person in place has few footprints and a tilt from them is their scatter).
    w, e = np.linalg.eigh(info)
    # and fewer than _MIN_TILT_FOOTPRINTS leave no freedom to measure their scatter by (3 fit a plane exactly)
    determined = (w > lam) & (int(keep.sum()) >= _MIN_TILT_FOOTPRINTS)
    slope = e[:, determined] @ (e[:, determined].T @ slope)
    n = np.array([-slope[0], 1.0, -slope[1]])
    n /= np.linalg.norm(n)
    cov = sigma ** 2 * np.linalg.inv(info + lam * np.eye(2))
    determined = int(determined.sum())
    return FloorPlane(n, float(n @ c), points=int(keep.sum()), residual_m=float(sigma),
                      tilt_fit=("prior", "line", "plane")[determined], footprints=int(keep.sum()),
                      tilt_sigma_deg=float(np.degrees(np.arctan(np.sqrt(np.linalg.eigvalsh(cov).max())))))


def contact_stretches(mask) -> list[tuple[int, int]]:
    """[start, stop) of the runs of True in a (N,) mask."""
    m = np.concatenate([[False], np.asarray(mask, bool), [False]])
    edges = np.flatnonzero(np.diff(m.astype(np.int8)))
    return list(zip(edges[::2].tolist(), edges[1::2].tolist()))


def _hysteresis(strict: np.ndarray, loose: np.ndarray, times: np.ndarray, s: ContactSettings) -> np.ndarray:
    """The runs of `loose` that hold a `strict` frame, gaps < min_gap_s closed, runs < min_contact_s dropped."""
    out = np.zeros(len(loose), bool)
    for a, b in contact_stretches(loose | strict):
        if strict[a:b].any():
            out[a:b] = True
    dt = float(np.median(np.diff(times))) if len(times) > 1 else 0.0
    runs = contact_stretches(out)
    for (a0, b0), (a1, _) in zip(runs, runs[1:]):     # close short gaps (the time the gap's frames span)
        if (a1 - b0) * dt < s.min_gap_s:
            out[b0:a1] = True
    for a, b in contact_stretches(out):
        if (b - a) * dt < s.min_contact_s:
            out[a:b] = False
    return out


def _points(feet, heels, toes, n):
    """[(kind, (N, 2, 3))] for the point kinds given: ankle always, heel and toe where given."""
    kinds = [("ankle", _check_points("feet", feet, n))]
    for name, p in (("heel", heels), ("toe", toes)):
        if p is not None:
            kinds.append((name, _check_points(f"{name}s", p, n)))
    return kinds


def _levels(kinds, down) -> dict:
    """Per point kind, the plane its samples (N, 2, 3) lie on where `down` (N, 2) (else its slowest)."""
    out = {}
    for kind, p in kinds:
        q = p[down]
        q = q[np.isfinite(q).all(axis=1)]
        if len(q) < 3:
            raise ContactError(f"the feet: {len(q)} planted {kind} sample(s) in the take; the planted level needs 3")
        out[kind] = fit_plane(q)
    return out


def _contacts_on(times, kinds, levels, speeds, s: ContactSettings) -> Contacts:
    strict = np.zeros(speeds[0].shape, bool)
    loose = np.zeros_like(strict)
    known = np.zeros_like(strict)
    # The sole points are what touches the floor: the ankle speaks for a foot only in the frames
    # where none of its sole points is seen (a swivel on the ball of the foot keeps the ankle slow).
    sole_seen = np.zeros_like(strict)
    for (kind, p), v in zip(kinds, speeds):
        if kind != "ankle":
            sole_seen |= np.isfinite(p).all(axis=-1) & np.isfinite(v)
    for (kind, p), v in zip(kinds, speeds):
        h = levels[kind].height(p)
        ok = np.isfinite(h) & np.isfinite(v) & (~sole_seen if kind == "ankle" else True)
        known |= ok
        strict |= ok & (h < s.height_on_m) & (v < s.speed_on_m_s)
        loose |= ok & (h < s.height_off_m) & (v < s.speed_off_m_s)
    planted = np.stack([_hysteresis(strict[:, f], loose[:, f], times, s) for f in range(2)], axis=1)
    return Contacts(planted & known, known)


def _sole_samples(kinds, speeds, levels, contacts, s: ContactSettings, soles: SoleModel):
    """[(mask (N, 2), the points lowered to the floor (N, 2, 3))] of each sole kind: its samples in
    contact that are themselves down (low and slow by the loose thresholds), each lowered by its
    kind's height above the floor (``soles``)."""
    out = []
    for (kind, p), v in zip(kinds, speeds):
        if kind == "ankle":
            continue
        ok = contacts.planted & (levels[kind].height(p) < s.height_off_m) & (v < s.speed_off_m_s)
        out.append((ok & np.isfinite(p).all(axis=-1), p - np.array([0.0, soles.height(kind), 0.0])))
    return out


def footprints(planted, samples) -> np.ndarray:
    """(M, 3) one point per planted stretch of each foot (`planted` (N, 2)): the mean over the sole
    kinds of the median of that kind's samples in it (`samples`: [(mask (N, 2), points (N, 2, 3))]).
    One per stretch, not one per sample: a stance's samples are one place seen many times."""
    prints = []
    planted = np.asarray(planted, bool)
    for foot in range(2):
        for a, b in contact_stretches(planted[:, foot]):
            meds = [np.median(p[a:b, foot][ok[a:b, foot]], axis=0) for ok, p in samples if ok[a:b, foot].any()]
            if meds:
                prints.append(np.mean(meds, axis=0))
    return np.array(prints).reshape(-1, 3)


def _levels_on(floor: FloorPlane, kinds, planted, soles: SoleModel) -> dict:
    """Per point kind, its planted level: the floor raised by the kind's median height above it over
    the take's contacts (the take's own: a person's shoes and stance differ from the model's), or
    by the model's height where the kind has fewer than 3 planted samples."""
    out = {}
    for kind, p in kinds:
        h = floor.height(p[planted])
        h = h[np.isfinite(h)]
        lift = float(np.median(h)) if len(h) >= 3 else soles.height(kind)
        out[kind] = FloorPlane(floor.normal, floor.d + lift)
    return out


def _sole_floor(kinds, speeds, levels, contacts, s, soles, tilt_prior_deg) -> FloorPlane:
    samples = _sole_samples(kinds, speeds, levels, contacts, s, soles)
    plane = fit_footprints(footprints(contacts.planted, samples), tilt_prior_deg)
    return replace(plane, source="soles", points=int(sum(ok.sum() for ok, _ in samples)))


def _self_levels(t, kinds, s: ContactSettings):
    """(speeds, levels, contacts) with each kind judged above its own planted level: first the slow
    samples give each kind's planted level, then the contacts found on it give it again."""
    speeds = _speeds(t, kinds, s)
    slow = np.zeros((len(t), 2), bool)
    for v in speeds:
        slow |= np.nan_to_num(v, nan=np.inf) < s.speed_on_m_s
    levels = _levels(kinds, slow)
    contacts = _contacts_on(t, kinds, levels, speeds, s)
    if contacts.planted.sum() >= 3:
        levels = _levels(kinds, contacts.planted)
        contacts = _contacts_on(t, kinds, levels, speeds, s)
    return speeds, levels, contacts


def _detect(times, feet, heels, toes, settings, soles: SoleModel | None = None, tilt_prior_deg: float = TILT_PRIOR_DEG):
    feet = np.asarray(feet, np.float64)
    n = len(feet)
    t = _check_times(times, n)
    has_soles = heels is not None or toes is not None
    if soles is not None and not isinstance(soles, SoleModel):
        raise ContactError(f"soles: expected a SoleModel ({', '.join(SOLE_MODELS)}), got {soles!r}")
    if settings is None:
        settings = ANKLE_SETTINGS if not has_soles else (soles or SOLE_VERTICES).settings
    s = settings.check()
    kinds = _points(feet, heels, toes, n)
    if not (has_soles and soles is not None):
        speeds, levels, contacts = _self_levels(t, kinds, s)
        return t, kinds, speeds, levels, contacts, s, None
    # The detector's soles: the floor from their footprints (the steadiest samples: the model's floor
    # settings), then each point judged by its height above that floor less its kind's planted
    # height (one plane for every kind: a kind's own plane tilts with its scatter).
    fs = soles.floor_settings
    speeds, levels, contacts = _self_levels(t, kinds, fs)
    floor = None
    for _ in range(2):
        if not contacts.planted.any():
            break
        floor = _sole_floor(kinds, speeds, levels, contacts, fs, soles, tilt_prior_deg)
        levels = _levels_on(floor, kinds, contacts.planted, soles)
        contacts = _contacts_on(t, kinds, levels, speeds, fs)
    if s != fs:
        speeds = _speeds(t, kinds, s)
    contacts = _contacts_on(t, kinds, levels, speeds, s)
    return t, kinds, speeds, levels, contacts, s, floor


def foot_points(names, positions, valid=None) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    """(feet, heels, toes) (N, 2, 3) of a take's named points (N, K, 3) (the conventions' names,
    FOOT_POINTS), NaN where not `valid` (N, K); heels or toes None where `names` has neither foot's
    (a five-point take: the ankles alone) or seen in fewer than 3 samples, for foot_contacts and find_floor."""
    names = list(names)
    pos = np.asarray(positions, np.float64)
    if pos.ndim != 3 or pos.shape[1:] != (len(names), 3):
        raise ContactError(f"positions: expected (N, {len(names)}, 3) for the {len(names)} names, got {pos.shape}")
    if valid is not None:
        pos = np.where(np.asarray(valid, bool)[..., None], pos, np.nan)
    out = []
    for k in range(3):
        cols = [FOOT_POINTS[f][k] for f in FEET]
        if k and not any(c in names for c in cols):
            out.append(None)
            continue
        if k == 0 and not all(c in names for c in cols):
            raise ContactError(f"positions: the names {names} lack the ankles {cols}")
        p = np.stack([pos[:, names.index(c)] if c in names else np.full((len(pos), 3), np.nan) for c in cols], axis=1)
        # heels or toes hardly ever seen (fewer than 3 samples) are none: the ankles speak for the feet
        out.append(p if k == 0 or np.isfinite(p).all(-1).sum() >= 3 else None)
    return out[0], out[1], out[2]


def foot_contacts(times, feet, heels=None, toes=None, settings: ContactSettings | None = None,
                  soles: SoleModel | None = MEDIAPIPE_SOLES, tilt_prior_deg: float = TILT_PRIOR_DEG) -> Contacts:
    """Per frame and foot (left, right), planted or not (see the module docstring).

    feet, heels, toes: (N, 2, 3) the ankles, heels and toes of the left and right foot (heels and
    toes optional), world frame, metres, NaN where unseen. ``soles``: where the heels and toes come
    from (MEDIAPIPE_SOLES, the pipeline's detector; SOLE_VERTICES; None: each kind judged above its
    own planted level, no floor); ``settings`` default: ANKLE_SETTINGS for ankles only, the sole
    model's with heels or toes. A take with fewer than 3 slow samples of a kind of point is an error
    (ContactError)."""
    return _detect(times, feet, heels, toes, settings, soles, tilt_prior_deg)[4]


def cameras_up(image_x_axes) -> np.ndarray:
    """(3,) the up that cameras' image rows are level to: the unit vector nearest perpendicular to each
    camera's image x axis in the world (V, 3; V >= 2, not all parallel; least squares), on the world's
    +Y side. Cameras set up by hand seldom roll their images by more than a degree (the renders':
    0.3-1.0), so where the world's floor is not the person's (a calibration's world raised, tilted)
    their rows still say where level is, for a tilt the feet do not determine (find_floor's ``up``)."""
    x = np.asarray(image_x_axes, np.float64)
    if x.ndim != 2 or x.shape[1] != 3 or len(x) < 2 or not np.isfinite(x).all():
        raise ContactError(f"cameras_up: expected two or more cameras' image x axes (V, 3), got shape {x.shape}")
    x = x / np.linalg.norm(x, axis=1, keepdims=True)
    _, sv, vt = np.linalg.svd(x)
    if sv[1] < 0.1:        # the axes (nearly) parallel: any up about them would do
        raise ContactError("cameras_up: the cameras' image rows are (nearly) parallel; they give no up")
    up = vt[-1]
    return up if up[1] > 0 else -up


def find_floor(times, feet, heels=None, toes=None, ankle_height_m: float | None = None,
               settings: ContactSettings | None = None, soles: SoleModel | None = MEDIAPIPE_SOLES,
               tilt_prior_deg: float = TILT_PRIOR_DEG, up=None) -> tuple[FloorPlane, Contacts]:
    """The plane of the planted soles over the take, and the contacts it was found from.

    With heels and toes: the plane of their samples in contact that are themselves down (low and
    slow by the loose thresholds), lowered by SOLE_POINT_HEIGHT_M. Without: the plane of the
    planted ankles lowered by ``ankle_height_m`` (default DEFAULT_ANKLE_HEIGHT_M: a prior, the
    floor is then as uncertain as a person's ankle height). A take whose planted samples lie along
    one horizontal line give its tilt along that line only, a spot (in place) a level plane (tilt_fit).
    With a sole model (``soles``, default MEDIAPIPE_SOLES) the heels and toes are lowered each by its
    kind's planted height and the plane is fitted to the take's footprints with a tilt prior
    (fit_footprints: "prior" where the feet do not determine a tilt), its samples chosen by the
    model's floor_settings (the steady ones; ``settings`` are the contacts'); ``soles=None``: the plane of
    the samples themselves lowered by SOLE_POINT_HEIGHT_M (the vertices' rule before the models).
    ``up`` (3,): the direction a tilt the feet do not determine is held near (the tilt prior's centre;
    default the world's +Y, the calibration's up; cameras_up: the cameras' level): the take turned so
    that it is +Y, fitted, the plane turned back."""
    if up is not None:
        u = np.asarray(up, np.float64).reshape(-1)
        if u.shape != (3,) or not np.isfinite(u).all() or u[1] <= 0:
            raise ContactError(f"up: expected a direction (3,) with a positive Y, got {up!r}")
        Q = FloorPlane(u / np.linalg.norm(u), 0.0).rotation()      # up -> +Y

        def turned(p):
            return None if p is None else np.asarray(p, np.float64) @ Q.T
        floor, contacts = find_floor(times, turned(feet), turned(heels), turned(toes), ankle_height_m, settings,
                                     soles, tilt_prior_deg)
        return replace(floor, normal=Q.T @ floor.normal), contacts
    t, kinds, speeds, levels, contacts, s, floor = _detect(times, feet, heels, toes, settings, soles, tilt_prior_deg)
    if floor is not None:
        return floor, contacts
    soles = [(p, v, levels[k]) for (k, p), v in zip(kinds, speeds) if k != "ankle"]
    if soles:
        pts = np.concatenate([p[contacts.planted & (lv.height(p) < s.height_off_m) & (v < s.speed_off_m_s)]
                              for p, v, lv in soles])
        lift, source = SOLE_POINT_HEIGHT_M, "soles"
    else:
        pts = kinds[0][1][contacts.planted]
        lift = DEFAULT_ANKLE_HEIGHT_M if ankle_height_m is None else float(ankle_height_m)
        if not (np.isfinite(lift) and lift >= 0):
            raise ContactError(f"ankle_height_m: expected a non-negative height in metres, got {ankle_height_m!r}")
        source = "ankles"
    plane = fit_plane(pts)
    return FloorPlane(plane.normal, plane.d - lift, source, plane.points, plane.residual_m, plane.tilt_fit), contacts


def floor_under_feet(times, positions, valid, names, ankle_height_m: float, soles: SoleModel | None = MEDIAPIPE_SOLES,
                     up=None) -> FloorPlane:
    """find_floor on a take's named points (N, K, 3) in time order (foot_points: the heels and toes where
    `names` has them, else the ankles lowered by ``ankle_height_m``, a negative one taken as 0), the tilt
    held near the world's +Y by TILT_PRIOR_DEG or, given a cameras' ``up`` (cameras_up), by the tighter
    CAMERAS_TILT_PRIOR_DEG. ContactError where the take has no planted foot."""
    feet, heels, toes = foot_points(names, positions, valid)
    prior = TILT_PRIOR_DEG if up is None else CAMERAS_TILT_PRIOR_DEG
    floor, _ = find_floor(times, feet, heels, toes, ankle_height_m=max(ankle_height_m, 0.0), soles=soles, up=up,
                          tilt_prior_deg=prior)
    return floor


def floor_record(floor: FloorPlane, soles: SoleModel, ankle_height_m: float, up: str) -> dict:
    """The floor found under the feet as a take's outputs carry it: the plane removed (FloorPlane.to_dict
    but its source), whether it came from the sole points (``sole_points``, then the sole model's name)
    or the ankles (then ``ankle_height_m``), and where a tilt the feet do not determine was held (``up``:
    calibration or cameras)."""
    from_soles = floor.source == "soles"
    return {"from": "feet", **{k: v for k, v in floor.to_dict().items() if k != "source"},
            "sole_points": from_soles, "soles": soles.name if from_soles else None,
            "ankle_height_m": None if from_soles else float(ankle_height_m), "up": up}


def describe_floor(floor: FloorPlane, soles: SoleModel, ankle_height_m: float, up: str) -> str:
    """One line on a floor found under the feet (floor_under_feet): what it was found from, the plane
    removed, and where a tilt the feet did not determine was held (``up``: calibration or cameras)."""
    from_soles = floor.source == "soles"
    lowered = (f"{soles.name}'s heel {soles.heel_m:.3f} m, toe {soles.toe_m:.3f} m above the sole" if from_soles
               else f"ankle {ankle_height_m:.3f} m above the sole")
    held = ("" if floor.tilt_fit == "plane" else f" (fitted: {floor.tilt_fit}; a tilt the planted feet do not "
            "determine is held near the " + ("calibration's up)" if up == "calibration" else "cameras' level)"))
    return ("under the planted %s (%d samples, %s): offset %.3f m, tilt %.2f deg%s; the take is moved so that it is "
            "Y = 0" % ("heels and toes" if from_soles else "ankles", floor.points, lowered, floor.offset_m,
                       floor.tilt_deg, held))


def sole_contacts(times, points, height_m: float = 0.05, speed_m_s: float = 0.5,
                  floor: FloorPlane | None = None, speed_window_s: float = ContactSettings.speed_window_s) -> np.ndarray:
    """(N, F) the plain contact rule: a foot is planted where one of its points (N, F, P, 3) is less
    than `height_m` above the floor (default Y = 0) and slower than `speed_m_s`. The benchmark's
    truth (the render's heel and toe vertices; the BVH clips' clean ankles above their planted level)."""
    p = np.asarray(points, np.float64)
    floor = floor or FloorPlane.level()
    v = point_speed(times, p, speed_window_s)
    return ((floor.height(p) < height_m) & (v < speed_m_s)).any(axis=-1)


def contact_scores(found, truth, where=None) -> dict:
    """Per-frame precision, recall and F1 of found contacts (N, F) against the truth's, over `where`
    (N, F) (default every frame); F1 is 1 when neither has a contact."""
    f, tr = np.asarray(found, bool), np.asarray(truth, bool)
    w = np.ones_like(f) if where is None else np.asarray(where, bool)
    tp, fp, fn = int((f & tr & w).sum()), int((f & ~tr & w).sum()), int((~f & tr & w).sum())
    p = tp / (tp + fp) if tp + fp else 1.0
    r = tp / (tp + fn) if tp + fn else 1.0
    return {"precision": p, "recall": r, "f1": 2 * p * r / (p + r) if p + r else 0.0, "frames": int(w.sum())}
