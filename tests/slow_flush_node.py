"""A node type for tests/test_launch.py: passes its effectors on and, at the end of its stream,
takes `flush_s` seconds over its flush (as a long take's stages and sink do) before publishing
how many it saw; `message_s` seconds over each message (a stage that falls behind on a loaded
machine and works through a backlog after the sources stop); `pass_s` seconds after passing each
message straight on (a node killed after it sent its output, before it finished the input);
`fail_every` N: raises ValueError on every Nth message, before passing it on (a node that raises;
tests/test_container.py); it logs its process's niceness at setup."""
from __future__ import annotations

import os
import time

from bus.node import Node
from bus.params import Param
from msgs import EffectorFrame


class SlowFlush(Node):
    type_name = "slow_flush"
    inputs = {"effectors": EffectorFrame}
    outputs = {"effectors": EffectorFrame}
    params = {"flush_s": Param(float, 9.0, "seconds the flush takes"),
              "message_s": Param(float, 0.0, "seconds each message takes"),
              "pass_s": Param(float, -1.0, "if >= 0: pass each message on at once, then take this long"),
              "fail_every": Param(int, 0, "if > 0: raise ValueError on every Nth message (its seq)")}

    def setup(self) -> None:
        self.held = []
        self.log.info("niceness %d", os.nice(0))     # a graph's `nice:` (tests/test_container.py)

    def on_message(self, input_name: str, msg: EffectorFrame) -> None:
        if self.p["fail_every"] > 0 and msg.seq % self.p["fail_every"] == 0:
            raise ValueError(f"seq {msg.seq}: every {self.p['fail_every']}th message fails here")
        if self.p["pass_s"] >= 0:
            self.publish("effectors", msg)
            time.sleep(self.p["pass_s"])
            return
        time.sleep(self.p["message_s"])
        self.held.append(msg)

    def on_end(self) -> None:
        time.sleep(self.p["flush_s"])
        for m in self.held:
            self.publish("effectors", m)
