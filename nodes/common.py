"""What several nodes share: building messages from arrays, buffering a clip, publishing blocks."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from bus.params import Param
from msgs import EffectorFrame, Flag, JointFrame
from msgs.types import KeypointFrame

# The offline block size every filtering node publishes in (results do not depend on it).
BLOCK_PARAM = Param(int, 240, "offline: frames per published message (live: one)")
# Where a take's heels and toes come from: their planted height and contact thresholds
# (motion.body.contacts.SOLE_MODELS), for the floor under the feet and the contacts.
SOLES_PARAM = Param(str, "mediapipe", "the take's heels and toes: mediapipe (the pose detector's heel and foot-index "
                    "landmarks) or vertices (points on the sole, 22 mm up: a render's, markers on the sole)",
                    ("mediapipe", "vertices"))


def _point_arrays(stamps, positions, valid, confidence=None, flags=None) -> tuple:
    """(stamps, positions, valid, confidence, flags) of a block of points; invalid positions NaN (never zero)."""
    stamps = np.asarray(stamps, dtype=np.float64).reshape(-1)
    valid = np.asarray(valid, dtype=bool) & np.isfinite(positions).all(axis=-1)
    positions = np.where(valid[..., None], positions, np.nan)
    if confidence is None:
        confidence = valid.astype(np.float32)
    if flags is None:
        flags = np.where(valid, Flag.OK, Flag.MISSING).astype(np.uint8)
    return stamps, positions, valid, np.asarray(confidence, dtype=np.float32), np.asarray(flags, dtype=np.uint8)


def effector_frame(stamps, positions, valid, confidence=None, flags=None, scale=float("nan"),
                   source: str = "", character: str = "") -> EffectorFrame:
    """An EffectorFrame from arrays; invalid positions become NaN (never zero)."""
    stamps, positions, valid, confidence, flags = _point_arrays(stamps, positions, valid, confidence, flags)
    return EffectorFrame(stamp=float(stamps[0]) if len(stamps) else 0.0, stamps=stamps, positions=positions,
                         valid=valid, confidence=confidence, flags=flags, scale=float(scale), source=source,
                         character=character)


def keypoint_frame(names, stamps, positions, valid, confidence=None, flags=None, scale=float("nan"),
                   source: str = "", character: str = "") -> KeypointFrame:
    """A KeypointFrame of the K named points from arrays, as effector_frame (invalid positions NaN)."""
    stamps, positions, valid, confidence, flags = _point_arrays(stamps, positions, valid, confidence, flags)
    return KeypointFrame(stamp=float(stamps[0]) if len(stamps) else 0.0, names=list(names), stamps=stamps,
                         positions=positions, valid=valid, confidence=confidence, flags=flags, scale=float(scale),
                         source=source, character=character)


def joint_frame(stamps, values, valid, flags=None, scale=float("nan"), names=None, character: str = "") -> JointFrame:
    """A JointFrame from arrays; invalid values become NaN."""
    from motion.body.model import JOINT_COLUMNS

    stamps = np.asarray(stamps, dtype=np.float64).reshape(-1)
    valid = np.asarray(valid, dtype=bool) & np.isfinite(values)
    values = np.where(valid, values, np.nan)
    if flags is None:
        flags = np.where(valid, Flag.OK, Flag.MISSING).astype(np.uint8)
    return JointFrame(stamp=float(stamps[0]) if len(stamps) else 0.0, names=list(names or JOINT_COLUMNS),
                      stamps=stamps, values=values, valid=valid, flags=np.asarray(flags, dtype=np.uint8),
                      scale=float(scale), character=character)


def sanitize_effectors(msg: EffectorFrame) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Positions, valid, flags of a received frame; non-finite values become invalid (MISSING)."""
    pos = np.array(msg.positions, dtype=np.float64)
    finite = np.isfinite(pos).all(axis=-1)
    valid = np.asarray(msg.valid, dtype=bool) & finite
    flags = np.array(msg.flags, dtype=np.uint8)
    flags[~valid & (flags == Flag.OK)] = Flag.MISSING
    pos[~valid] = np.nan
    return pos, valid, flags


class ClipBuffer:
    """Collects the blocks of a stream (offline nodes work on the whole clip at end of stream).

    Every COMPACT_PARTS blocks of a field are joined into one array: a live take is one frame a
    message, and each kept block was a small array (and a view holding its whole received message):
    a 10-minute live take grew the sink by 68 MB."""

    COMPACT_PARTS = 256

    def __init__(self):
        self.parts: dict[str, list] = {}
        self.frames = 0   # frames added (the length of the first array of each add)

    def add(self, **arrays) -> None:
        for i, (k, v) in enumerate(arrays.items()):
            v = np.asarray(v)
            part = self.parts.setdefault(k, [])
            part.append(v)
            if len(part) > self.COMPACT_PARTS:
                self.parts[k] = [np.concatenate(part)]
            if i == 0:
                self.frames += len(v)

    def __len__(self) -> int:
        return self.frames

    def get(self, name: str) -> np.ndarray:
        return np.concatenate(self.parts[name]) if self.parts.get(name) else np.empty((0,))


def blocks(n: int, size: int):
    """Slices cutting n frames into blocks of `size` (size <= 0: one block)."""
    size = n if size <= 0 else size
    for i in range(0, n, max(size, 1)):
        yield slice(i, min(i + size, n))


def publish_effector_blocks(node, output: str, block: int, stamps, positions, valid, confidence=None, flags=None,
                            scale=float("nan"), source: str = "", character: str = "", names=None) -> None:
    """Publish a whole clip of effectors on `output` as messages of `block` frames (<= 0: one).

    `names` (the K point names of a KeypointFrame input, see point_inputs): the clip is K points;
    each block goes out whole on `keypoints` and its five end-effectors on `output`."""
    for sl in blocks(len(stamps), block):
        conf, flg = None if confidence is None else confidence[sl], None if flags is None else flags[sl]
        if names is not None:
            node.publish("keypoints", keypoint_frame(names, stamps[sl], positions[sl], valid[sl], conf, flg, scale,
                                                     source, character))
            conf, flg = None if conf is None else conf[:, :5], None if flg is None else flg[:, :5]
        node.publish(output, effector_frame(stamps[sl], positions[sl][:, :5], valid[sl][:, :5], conf, flg, scale,
                                            source, character))


def spec_field(spec, name: str) -> dict:
    """A node spec's `params` or `inputs` (`name`; the spec a graph's node, a process spec dict, or
    None: none known), {} when it has none."""
    if spec is None:
        return {}
    value = spec.get(name) if isinstance(spec, dict) else getattr(spec, name, None)
    return value or {}


def wired_inputs(spec) -> set:
    """The input names a node spec connects (a graph's node, a process spec dict, or None: none known)."""
    return set(spec_field(spec, "inputs"))


# The filtering stages (outlier_filter, scaler, length_check, spline_fitter) take either the five
# end-effectors (`effectors`, the seed) or K named body points (`keypoints`, the whole body: the
# five first); with `keypoints` in, each publishes the K points on `keypoints` and their first
# five on `effectors` (for the five's consumers: the seed's IK, the renderer's curves and flags).
POINT_OUTPUTS = {"effectors": EffectorFrame, "keypoints": KeypointFrame}


def point_inputs(spec) -> dict:
    """A filtering stage's input declaration for `spec`: `keypoints` (KeypointFrame) when the graph
    connects it, else `effectors` (EffectorFrame)."""
    if "keypoints" in wired_inputs(spec):
        return {"keypoints": (KeypointFrame, True)}
    return {"effectors": (EffectorFrame, True)}


def point_names(msg):
    """The K point names of a KeypointFrame (checked: the five effectors first), None for an EffectorFrame."""
    if not isinstance(msg, KeypointFrame):
        return None
    from motion.body.model import EFFECTORS

    names = list(msg.names)
    k = np.shape(msg.positions)[1]
    if tuple(names[:5]) != tuple(EFFECTORS) or len(set(names)) != len(names) or len(names) != k:
        raise ValueError(f"KeypointFrame seq {msg.seq}: names {names}: expected {k} distinct names (one per point), "
                         f"the five effectors {list(EFFECTORS)} first")
    return names


DEFAULT_CHARACTER = str(Path(__file__).resolve().parents[1] / "characters" / "default.yaml")
# `character: auto` (every node's default): the actor's own body, estimated from the capture by the
# scaler (motion.body.actor) and carried to the later stages in each message's `character` field.
AUTO = "auto"


def character_param(doc: str = "character YAML, or auto: the body the scaler estimated (in the messages)"):
    return Param(str, AUTO, doc)


def body_json(character, actor=None, noise_m=float("nan"), retarget: str = "", heading_deg=float("nan"),
              actor_fields: dict | None = None, full_body=None, floor: dict | None = None,
              joint_centres: str | None = None) -> str:
    """The `character` field of EffectorFrame/JointFrame: the body the values are on (JSON);
    `heading_deg` (only when the scaler turned the take) the turn about +Y it applied; `floor` (the
    scaler's) where the take's floor came from and the plane it moved to Y = 0 (offset_m, tilt_deg);
    `actor_fields` (an estimated actor) each field's "measured" or "assumed"; `full_body`
    (a motion.body.full.FullBody, only with whole-body keypoints) the skeleton's bone lengths on the
    character, its `measured` fields named); `joint_centres` (the scaler's, whole-body keypoints) the
    model that moved the hips and knees to the joint centres (motion.body.joint_centres)."""
    import json

    body = {"character": character.to_dict(), "actor": None if actor is None else actor.to_dict(),
            "noise_m": None if not np.isfinite(noise_m) else float(noise_m), "retarget": retarget}
    if actor_fields:
        body["actor_fields"] = dict(actor_fields)
    if np.isfinite(heading_deg):
        body["heading_deg"] = float(heading_deg)
    if full_body is not None:
        body["full_body"] = full_body.to_dict()
    if floor is not None:
        body["floor"] = dict(floor)
    if joint_centres is not None:
        body["joint_centres"] = joint_centres
    return json.dumps(body, sort_keys=True)


def full_body_of(body: dict | None, where: str = "message field character"):
    """The motion.body.full.FullBody of a parsed body (parse_body), or None when it carries none."""
    if body is None or body.get("full_body") is None:
        return None
    from motion.body.full import FullBody

    try:
        return FullBody.from_dict(body["full_body"], f"{where}.full_body")
    except (ValueError, KeyError, TypeError) as e:
        raise ValueError(f"{where}.full_body: not a full body ({e})") from None


def parse_body(text: str, where: str = "message field character") -> dict | None:
    """The `character` field parsed: {"character": Character, "actor": Character | None,
    "noise_m": float (NaN unknown), "retarget": str, "heading_deg": float (NaN unknown)}; None for ''.
    Errors name the field."""
    import json

    from motion.body.model import Character

    if not text:
        return None
    try:
        d = json.loads(text)
        body = {"character": Character.from_mapping(d["character"], f"{where}.character"),
                "actor": None if d.get("actor") is None else Character.from_mapping(d["actor"], f"{where}.actor"),
                "noise_m": float("nan") if d.get("noise_m") is None else float(d["noise_m"]),
                "retarget": str(d.get("retarget", "")),
                "heading_deg": float("nan") if d.get("heading_deg") is None else float(d["heading_deg"]),
                "actor_fields": dict(d.get("actor_fields") or {}),
                "full_body": d.get("full_body"), "floor": d.get("floor"), "joint_centres": d.get("joint_centres")}
    except (ValueError, KeyError, TypeError) as e:
        raise ValueError(f"{where}: not a body description ({e})") from None
    return body


class CharacterSource:
    """A node's `character` parameter: a YAML file loaded at setup, or `auto`: the body in the
    messages (the first non-empty `character` field; the scaler fixes it for the take).
    `body_text`/`body`: the last non-empty `character` field seen, and it parsed (parse_body; parsed
    once per new text, None before any)."""

    def __init__(self, param: str):
        self.auto = param == AUTO
        self.character = None if self.auto else load_character(param)
        self.body_text = ""
        self.body = None

    def update(self, msg) -> None:
        text = getattr(msg, "character", "")
        if text and text != self.body_text:
            body = parse_body(text)
            self.body_text, self.body = text, body
            if self.auto:
                self.character = body["character"]

    def get(self, log=None):
        """The character; `auto` with no body in any message yet (no scaler upstream: a node fed
        directly) falls back to characters/default.yaml, said once on `log`."""
        if self.character is None:
            if log is not None:
                log.warning("character: auto, but no message carries a body (no scaler upstream?): "
                            "using %s", DEFAULT_CHARACTER)
            self.character = load_character(DEFAULT_CHARACTER)
        return self.character


def _character_mapping(path: str):
    """A character YAML's mapping (safe_load); errors name the file."""
    import yaml

    if path == AUTO:
        raise ValueError("character: 'auto' is the body the scaler estimates, not a file")
    try:
        with open(path) as f:
            return yaml.safe_load(f)
    except OSError as e:
        raise ValueError(f"{path}: cannot read the character file ({e.strerror})") from None
    except yaml.YAMLError as e:
        raise ValueError(f"{path}: not valid YAML ({e})") from None


# A character YAML's section of the full body's bone lengths (actor.yaml writes it when the take
# had whole-body keypoints); the 15-DOF body's fields are the rest.
FULL_BODY_KEY = "full_body"


def load_character(path: str):
    """A character YAML -> motion.body.model.Character (its `full_body:` section aside); errors name the file."""
    from motion.body.model import Character

    data = _character_mapping(path)
    if isinstance(data, dict):
        data = {k: v for k, v in data.items() if k != FULL_BODY_KEY}
    return Character.from_mapping(data, path)


def load_full_body(path: str):
    """The `full_body:` section of a character YAML as a motion.body.full.FullBody, None when it has none."""
    data = _character_mapping(path)
    if not isinstance(data, dict) or data.get(FULL_BODY_KEY) is None:
        return None
    from motion.body.full import FullBody

    try:
        return FullBody.from_dict(data[FULL_BODY_KEY], f"{path}: {FULL_BODY_KEY}")
    except (ValueError, KeyError, TypeError) as e:
        raise ValueError(f"{path}: {FULL_BODY_KEY}: not the full body's bone lengths ({e})") from None


class LiveMeter:
    """A live run's glass-to-pose latency, pose rate and lost frames, where its poses arrive
    (vmc_sender as it sends them, the sinks as they take them).

    A pose keeps its camera frames' stamp through every stage, and the capture says where its stamps'
    time 0 is on the machine's monotonic clock (Node.share_clock): a pose's latency is the time now
    less its frames' grab time. The figures are of the steady stream: the poses of frames grabbed
    after the first pose came out (before it, the live warm-ups hold frames back: the scaler's body
    estimate, the filters' windows; `first_pose_s` says how long the first pose took after the
    capture's first frame). `dropped`: the camera frames from the capture's first to the last pose
    that became no pose (a frame neither detector took: `mode: latest` drops the frames a detector
    cannot keep up with, from the start, while it loads), from the capture's frame period. Without
    a capture clock (offline, a capture on another machine) nothing is measured. Once a second a
    line in the node's log; `summary()` for summary.json's `live`."""

    LOG_PERIOD_S = 1.0

    def __init__(self, node, what: str = "poses"):
        self.node, self.what = node, what
        self.poses = 0
        self.latency_s: list[float] = []    # the steady poses'
        self.first_wall = self.steady_wall = self.last_wall = None
        self.last_stamp = None
        self._window: list[float] = []
        self._window_start = None

    def observe(self, stamps) -> None:
        """Poses of these stamps (the stream's seconds) arrive now."""
        import time

        clock = self.node.capture_clock()
        if clock is None or not len(stamps):
            return
        now = time.monotonic()
        stamps = np.asarray(stamps, np.float64)
        grabbed = clock["origin"] + stamps / clock["speed"]
        if self.first_wall is None:
            self.first_wall = self._window_start = now
        steady = grabbed >= self.first_wall
        if steady.any() and self.steady_wall is None:
            self.steady_wall = now
        lat = (now - grabbed[steady]).tolist()
        self.poses += len(stamps)
        self.latency_s.extend(lat)
        self._window.extend(lat)
        self.last_wall = now
        self.last_stamp = max(self.last_stamp if self.last_stamp is not None else -np.inf, float(stamps.max()))
        if now - self._window_start >= self.LOG_PERIOD_S:
            span = now - self._window_start
            w = np.array(self._window) * 1000
            lat_text = (f"glass-to-pose p50 {np.percentile(w, 50):.0f} ms, p95 {np.percentile(w, 95):.0f} ms"
                        if len(w) else "warming up")
            self.node.log.info("live: %.1f %s/s, %s (last %.1f s); %s frame(s) without a pose so far",
                               len(w) / span, self.what, lat_text, span, self._dropped())
            self._window, self._window_start = [], now

    def _dropped(self):
        clock = self.node.capture_clock()
        period = None if clock is None else clock.get("frame_period_s")
        first = None if clock is None else clock.get("first_stamp")
        if not period or first is None or self.last_stamp is None:
            return None
        return max(int(round((self.last_stamp - first) / period)) + 1 - self.poses, 0)

    def summary(self) -> dict | None:
        """{rate_hz, latency_ms_p50, latency_ms_p95, dropped, poses, first_pose_s}; None when nothing
        was measured (no capture clock)."""
        if self.first_wall is None:
            return None
        clock = self.node.capture_clock()
        first_frame = clock["origin"] + clock.get("first_stamp", 0.0) / clock["speed"]
        lat = np.array(self.latency_s) * 1000
        span = None if self.steady_wall is None else self.last_wall - self.steady_wall
        return {"rate_hz": round((len(lat) - 1) / span, 2) if span else None,
                "latency_ms_p50": round(float(np.percentile(lat, 50)), 1) if len(lat) else None,
                "latency_ms_p95": round(float(np.percentile(lat, 95)), 1) if len(lat) else None,
                "dropped": self._dropped(), "poses": self.poses, "steady_poses": int(len(lat)),
                "first_pose_s": round(self.first_wall - first_frame, 3)}


def nearest_index(times_src, times_dst) -> np.ndarray:
    """For each of `times_dst`, the index of the nearest of the sorted `times_src` (the sinks match
    frames of different inputs by stamp)."""
    times_src, times_dst = np.asarray(times_src), np.asarray(times_dst)
    idx = np.clip(np.searchsorted(times_src, times_dst), 0, len(times_src) - 1)
    prev = np.clip(idx - 1, 0, len(times_src) - 1)
    return np.where(np.abs(times_src[prev] - times_dst) < np.abs(times_src[idx] - times_dst), prev, idx)
