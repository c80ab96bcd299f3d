"""vmc_sender: sends each full-body pose to an animation app as the VMC protocol (OSC over UDP).

Takes limit_filter's BodyPoseFrames (`body`) and sends every frame to `host`:`port` as one OSC
bundle: /VMC/Ext/Root/Pos, /VMC/Ext/Bone/Pos per bone (Unity's humanoid names, local rotations in
Unity's left-handed frame), /VMC/Ext/OK and /VMC/Ext/T (the pose's time, seconds from the start of
the capture). What goes in a frame and why is motion.formats.vmc's; this node decodes, calls it,
and sends with python-osc. VSeeFace, Warudo, VNyan, Blender's VMC4B, EVMC4U (Unity) and VMC4UE
(Unreal) receive it on 39539 by default.

UDP: a receiver that is not there costs nothing and holds nothing back (nothing waits for it);
a frame the network cannot take is counted (`send errors` in the log), never retried. A joint whose
rotation is not finite is left out of its frame (the app keeps its last), a frame whose root is not
finite is skipped and counted. In a live graph the poses go out as they come (`speed` 0); after an
offline graph's stages, which publish the whole take at its end, `speed: 1` plays it into the app
at its own rate (2 twice as fast).
"""
from __future__ import annotations

import json

import numpy as np
from pythonosc.osc_bundle_builder import IMMEDIATELY, OscBundleBuilder
from pythonosc.osc_message_builder import OscMessageBuilder
from pythonosc.udp_client import UDPClient

from bus.node import Node, main
from bus.params import Param
from motion.body.full import HUMANOID_JOINTS, FullBody
from motion.formats.vmc import DEFAULT_PORT, frame_messages, vmc_pose
from msgs.types import BodyPoseFrame

from .common import LiveMeter, full_body_of

_TAGS = {str: "s", float: "f", int: "i"}


def osc_bundle(messages):
    """One OSC bundle (time tag: immediately) of (address, arguments) messages (pythonosc's OscBundle)."""
    bundle = OscBundleBuilder(IMMEDIATELY)
    for address, args in messages:
        m = OscMessageBuilder(address=address)
        for a in args:
            m.add_arg(a, _TAGS[type(a)])
        bundle.add_content(m.build())
    return bundle.build()


class VmcSender(Node):
    """Sends the full body's pose as the VMC protocol over OSC/UDP."""

    type_name = "vmc_sender"
    inputs = {"body": BodyPoseFrame}
    outputs = {}
    params = {
        "host": Param(str, "127.0.0.1", "the receiving app's address (another machine: its IP)"),
        "port": Param(int, DEFAULT_PORT, "the receiving app's VMC port"),
        "speed": Param(float, 0.0, "0: send each pose as it comes (live); 1: at the poses' own rate (an offline take)"),
    }

    def setup(self) -> None:
        if not 0 < self.p["port"] < 65536:
            raise ValueError(f"parameter port must be 1..65535, got {self.p['port']}")
        if self.p["speed"] < 0:
            raise ValueError(f"parameter speed must be >= 0, got {self.p['speed']}")
        try:
            self.client = UDPClient(self.p["host"], self.p["port"])
        except OSError as e:   # a host name that does not resolve
            raise OSError(f"parameter host {self.p['host']!r}: {e}") from None
        self.body_text, self.body = None, None
        self.sent = self.skipped = self.send_errors = self._skips_logged = 0
        self.t0: list = []
        self.live = LiveMeter(self, "poses sent")   # glass-to-pose, in a live run (a capture's clock)

    def _body(self, msg: BodyPoseFrame, topic: str) -> FullBody:
        if msg.body != self.body_text or self.body is None:
            full = full_body_of(json.loads(msg.body), f"{topic} seq {msg.seq} body") if msg.body else None
            if full is None:
                self.log.warning("%s seq %d: no bone lengths in the pose; sending the default body's", topic, msg.seq)
            self.body, self.body_text = full or FullBody(), msg.body   # only once it could be read
        return self.body

    def on_message(self, input_name: str, msg: BodyPoseFrame) -> None:
        topic = self._subs[input_name].topic
        if list(msg.joints) != list(HUMANOID_JOINTS):
            raise ValueError(f"{topic} seq {msg.seq}: joints {list(msg.joints)} are not the humanoid skeleton's "
                             f"{list(HUMANOID_JOINTS)}")
        root = np.asarray(msg.root_position, np.float64)
        ok = np.isfinite(root).all(axis=1)
        if not ok.all():
            self.skipped += int((~ok).sum())
            self._skips_logged += 1
            if self._skips_logged <= 20 or self._skips_logged % 1000 == 0:   # a lost root can last a while live
                self.log.warning("%s seq %d: %d frame(s) without a root position skipped (first at %.3f s)", topic,
                                 msg.seq, int((~ok).sum()), float(msg.stamps[np.flatnonzero(~ok)[0]]))
        stamps = np.asarray(msg.stamps, np.float64)[ok]
        pose = vmc_pose(root[ok], np.asarray(msg.rotations, np.float64)[ok], self._body(msg, topic))
        for i, t in enumerate(stamps):
            self.pace(float(t), self.p["speed"], self.t0)
            if self.stopping:
                return
            try:
                self.client.send(osc_bundle(frame_messages(pose, i, float(t))))
                self.sent += 1
                self.live.observe([t])
            except OSError as e:   # the network's, not the pose's: counted, never fatal
                self.send_errors += 1
                if self.send_errors <= 5 or self.send_errors % 1000 == 0:
                    self.log.warning("send error #%d to %s:%d (%s seq %d, %.3f s): %s", self.send_errors,
                                     self.p["host"], self.p["port"], topic, msg.seq, t, e)

    def on_end(self) -> None:
        self.log.info("vmc: %d frame(s) sent to %s:%d, %d skipped, %d send error(s)", self.sent, self.p["host"],
                      self.p["port"], self.skipped, self.send_errors)
        live = self.live.summary()
        if live is not None:
            self.log.info("live: %s", json.dumps(live))


if __name__ == "__main__":
    raise SystemExit(main(VmcSender))
