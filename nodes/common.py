"""What several nodes share: building messages from arrays, buffering a clip, publishing blocks."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from bus.params import Param
from msgs import EffectorFrame, Flag, JointFrame

# The offline block size every filtering node publishes in (results do not depend on it).
BLOCK_PARAM = Param(int, 240, "offline: frames per published message (live: one)")


def effector_frame(stamps, positions, valid, confidence=None, flags=None, scale=float("nan"),
                   source: str = "") -> EffectorFrame:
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
                         scale=float(scale), source=source)


def joint_frame(stamps, values, valid, flags=None, scale=float("nan"), names=None) -> JointFrame:
    """A JointFrame from arrays; invalid values become NaN."""
    from motion.body import JOINT_COLUMNS

    stamps = np.asarray(stamps, dtype=np.float64).reshape(-1)
    valid = np.asarray(valid, dtype=bool) & np.isfinite(values)
    values = np.where(valid, values, np.nan)
    if flags is None:
        flags = np.where(valid, Flag.OK, Flag.MISSING).astype(np.uint8)
    return JointFrame(stamp=float(stamps[0]) if len(stamps) else 0.0, names=list(names or JOINT_COLUMNS),
                      stamps=stamps, values=values, valid=valid, flags=np.asarray(flags, dtype=np.uint8),
                      scale=float(scale))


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
                            scale=float("nan"), source: str = "") -> None:
    """Publish a whole clip of effectors on `output` as messages of `block` frames (<= 0: one)."""
    for sl in blocks(len(stamps), block):
        node.publish(output, effector_frame(stamps[sl], positions[sl], valid[sl],
                                            None if confidence is None else confidence[sl],
                                            None if flags is None else flags[sl], scale, source))


DEFAULT_CHARACTER = str(Path(__file__).resolve().parents[1] / "characters" / "default.yaml")


def load_character(path: str):
    """A character YAML (safe_load) -> motion.body.Character; errors name the file."""
    import yaml

    from motion.body import Character

    try:
        with open(path) as f:
            data = yaml.safe_load(f)
    except OSError as e:
        raise ValueError(f"{path}: cannot read the character file ({e.strerror})") from None
    except yaml.YAMLError as e:
        raise ValueError(f"{path}: not valid YAML ({e})") from None
    return Character.from_mapping(data, path)
