"""relay: passes every message of one type through unchanged (bench hops, test probes, slow consumers).

Its one input `in` and one output `out` carry the type named by the parameter `msg_type`; only
`seq` is renumbered (by `publish`), the stamp and every field go out as they came in. With
`delay_s` it sleeps that long per message: a deliberately slow consumer for testing latest-mode
inputs and back-pressure.
"""
from __future__ import annotations

import time

from msgs import MESSAGE_TYPES, EndOfStream, Message

from .node import Node, main
from .params import Param

DATA_TYPES = tuple(sorted(t for t in MESSAGE_TYPES if t != EndOfStream.TYPE))


def _msg_type(spec) -> type[Message]:
    params = getattr(spec, "params", None) if spec is not None and not isinstance(spec, dict) else \
        (spec or {}).get("params", {})
    name = (params or {}).get("msg_type", "EffectorFrame")
    return MESSAGE_TYPES.get(name, MESSAGE_TYPES["EffectorFrame"]) if isinstance(name, str) else \
        MESSAGE_TYPES["EffectorFrame"]


class Relay(Node):
    """Passes messages of one type through unchanged (optionally slowly)."""

    type_name = "relay"
    params = {
        "msg_type": Param(str, "EffectorFrame", "the message type passed through", DATA_TYPES),
        "delay_s": Param(float, 0.0, "sleep this long per message (a deliberately slow consumer)"),
    }

    @classmethod
    def input_types(cls, spec=None) -> dict:
        return {"in": (_msg_type(spec), True)}

    @classmethod
    def output_types(cls, spec=None) -> dict:
        return {"out": _msg_type(spec)}

    def on_message(self, input_name: str, msg: Message) -> None:
        if self.p["delay_s"] > 0:
            time.sleep(self.p["delay_s"])
        self.publish("out", msg)


if __name__ == "__main__":
    raise SystemExit(main(Relay))
