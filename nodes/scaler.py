"""scaler: scales the actor to the character by head height (motion.scaling).

scale = character head_height / actor head height. Offline the actor's head height is estimated
over the whole clip; live from a warm-up window of `warmup_s` seconds, whose frames are held
back until the estimate exists (so every frame leaves with the same scale; a clip shorter than
the warm-up is estimated at its end, like offline). The factor travels in each message's `scale`
field. With an actor-fitted character (motion.bvh.fit_character_to_actor uses the same estimator
for its head_height) the scale of a clean clip is exactly 1.
"""
from __future__ import annotations

import numpy as np

from bus.node import Node, main
from bus.params import Param
from msgs import EffectorFrame

from .common import (BLOCK_PARAM, DEFAULT_CHARACTER, ClipBuffer, load_character, publish_effector_blocks,
                     sanitize_effectors)


# Fewest valid head samples the live warm-up waits for (the estimator's own minimum).
MIN_HEAD_SAMPLES = 10


class Scaler(Node):
    """Actor-to-character scaling by head height."""

    type_name = "scaler"
    inputs = {"effectors": EffectorFrame}
    outputs = {"effectors": EffectorFrame}
    params = {
        "character": Param(str, DEFAULT_CHARACTER, "character YAML"),
        "live": Param(bool, False, "estimate from a warm-up window instead of the whole clip"),
        "warmup_s": Param(float, 2.0, "live: seconds of warm-up"),
        "actor_head_height": Param(float, 0.0, "if > 0, use this actor head height (m) instead of estimating"),
        "block": BLOCK_PARAM,
    }

    def setup(self) -> None:
        self.character = load_character(self.p["character"])
        self.buf = ClipBuffer()
        self.scale = None
        if self.p["actor_head_height"] > 0:
            from motion.scaling import head_height_scale

            self.scale = head_height_scale(self.character.head_height, self.p["actor_head_height"])
        self.source = ""

    def _estimate(self) -> None:
        from motion.scaling import estimate_actor_head_height, head_height_scale

        pos, valid, t = self.buf.get("positions"), self.buf.get("valid"), self.buf.get("stamps")
        rate = 1.0 / float(np.median(np.diff(t))) if len(t) > 1 else None
        actor = estimate_actor_head_height(pos, valid, min_samples=MIN_HEAD_SAMPLES, rate_hz=rate)
        self.scale = head_height_scale(self.character.head_height, actor)
        self.log.info("actor head height %.3f m -> scale %.4f", actor, self.scale)

    def _publish(self, t, pos, valid, conf, flags) -> None:
        from motion.scaling import scale_positions

        out = scale_positions(pos, self.scale)
        publish_effector_blocks(self, "effectors", 1 if self.p["live"] else self.p["block"], t, out, valid, conf,
                                flags, self.scale, self.source)

    def on_message(self, input_name: str, msg: EffectorFrame) -> None:
        pos, valid, flags = sanitize_effectors(msg)
        self.source = msg.source
        if self.scale is not None:
            self._publish(msg.stamps, pos, valid, msg.confidence, flags)
            return
        if len(msg.stamps) == 0:
            return
        if not len(self.buf):
            self.warmup_start, self.head_samples = float(msg.stamps[0]), 0
        self.buf.add(stamps=msg.stamps, positions=pos, valid=valid, flags=flags, confidence=msg.confidence)
        # counted as the frames come, not re-read from the whole buffer at every message
        self.head_samples += int(valid[:, 0].sum())
        if (self.p["live"] and float(msg.stamps[-1]) - self.warmup_start >= self.p["warmup_s"]
                and self.head_samples >= MIN_HEAD_SAMPLES):
            self._flush_buffer()

    def _flush_buffer(self) -> None:
        if self.scale is None:
            self._estimate()
        self._publish(self.buf.get("stamps"), self.buf.get("positions"), self.buf.get("valid"),
                      self.buf.get("confidence"), self.buf.get("flags"))
        self.buf = ClipBuffer()

    def on_end(self) -> None:
        if len(self.buf):
            self._flush_buffer()


if __name__ == "__main__":
    raise SystemExit(main(Scaler))
