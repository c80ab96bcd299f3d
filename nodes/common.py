"""What several nodes share: building messages from arrays, buffering a clip, publishing blocks."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from bus.params import Param
from msgs import EffectorFrame, Flag, JointFrame
from msgs.types import KeypointFrame

# The offline block size every filtering node publishes in (results do not depend on it).
BLOCK_PARAM = Param(int, 240, "offline: frames per published message (live: one)")


def effector_frame(stamps, positions, valid, confidence=None, flags=None, scale=float("nan"),
                   source: str = "", character: str = "") -> EffectorFrame:
    """An EffectorFrame from arrays; invalid positions become NaN (never zero)."""
    stamps = np.asarray(stamps, dtype=np.float64).reshape(-1)
    valid = np.asarray(valid, dtype=bool) & np.isfinite(positions).all(axis=-1)
    positions = np.where(valid[..., None], positions, np.nan)
    n = len(stamps)
    if confidence is None:
        confidence = valid.astype(np.float32)
    if flags is None:
        flags = np.where(valid, Flag.OK, Flag.MISSING).astype(np.uint8)
    return EffectorFrame(stamp=float(stamps[0]) if n else 0.0, stamps=stamps, positions=positions, valid=valid,
                         confidence=np.asarray(confidence, dtype=np.float32), flags=np.asarray(flags, dtype=np.uint8),
                         scale=float(scale), source=source, character=character)


def keypoint_frame(names, stamps, positions, valid, confidence=None, flags=None, scale=float("nan"),
                   source: str = "", character: str = "") -> KeypointFrame:
    """A KeypointFrame of the K named points from arrays, as effector_frame (invalid positions NaN)."""
    e = effector_frame(stamps, positions, valid, confidence, flags, scale, source, character)
    return KeypointFrame(stamp=e.stamp, names=list(names), stamps=e.stamps, positions=e.positions, valid=e.valid,
                         confidence=e.confidence, flags=e.flags, scale=e.scale, source=source, character=character)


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
    """Collects the blocks of a stream (offline nodes work on the whole clip at end of stream)."""

    def __init__(self):
        self.parts: dict[str, list] = {}
        self.frames = 0   # frames added (the length of the first array of each add)

    def add(self, **arrays) -> None:
        for i, (k, v) in enumerate(arrays.items()):
            v = np.asarray(v)
            self.parts.setdefault(k, []).append(v)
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
                            scale=float("nan"), source: str = "", character: str = "") -> None:
    """Publish a whole clip of effectors on `output` as messages of `block` frames (<= 0: one)."""
    for sl in blocks(len(stamps), block):
        node.publish(output, effector_frame(stamps[sl], positions[sl], valid[sl],
                                            None if confidence is None else confidence[sl],
                                            None if flags is None else flags[sl], scale, source, character))


DEFAULT_CHARACTER = str(Path(__file__).resolve().parents[1] / "characters" / "default.yaml")
# `character: auto` (every node's default): the actor's own body, estimated from the capture by the
# scaler (motion.body.actor) and carried to the later stages in each message's `character` field.
AUTO = "auto"


def character_param(doc: str = "character YAML, or auto: the body the scaler estimated (in the messages)"):
    return Param(str, AUTO, doc)


def body_json(character, actor=None, noise_m=float("nan"), retarget: str = "", heading_deg=float("nan"),
              actor_fields: dict | None = None) -> str:
    """The `character` field of EffectorFrame/JointFrame: the body the values are on (JSON);
    `heading_deg` (only when the scaler turned the take) the turn about +Y it applied;
    `actor_fields` (an estimated actor) each field's "measured" or "assumed"."""
    import json

    body = {"character": character.to_dict(), "actor": None if actor is None else actor.to_dict(),
            "noise_m": None if not np.isfinite(noise_m) else float(noise_m), "retarget": retarget}
    if actor_fields:
        body["actor_fields"] = dict(actor_fields)
    if np.isfinite(heading_deg):
        body["heading_deg"] = float(heading_deg)
    return json.dumps(body, sort_keys=True)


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
                "actor_fields": dict(d.get("actor_fields") or {})}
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


def load_character(path: str):
    """A character YAML (safe_load) -> motion.body.model.Character; errors name the file."""
    import yaml

    from motion.body.model import Character

    if path == AUTO:
        raise ValueError("character: 'auto' is the body the scaler estimates, not a file")
    try:
        with open(path) as f:
            data = yaml.safe_load(f)
    except OSError as e:
        raise ValueError(f"{path}: cannot read the character file ({e.strerror})") from None
    except yaml.YAMLError as e:
        raise ValueError(f"{path}: not valid YAML ({e})") from None
    return Character.from_mapping(data, path)
