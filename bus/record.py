"""Recording topics to MCAP and reading them back (the `mcap` package).

One channel per topic with its schema registered; the MCAP `sequence` is the message's `seq`,
`log_time` the time it was received (ns, for replay timing), `publish_time` its stamp (ns).
Non-image messages are JSON with a JSON Schema (Foxglove and any MCAP reader show them); an
image message (`StereoFrame`, `CameraFrame`: BINARY_TYPES) is stored as its wire frames packed into
one blob (message encoding `x-mocap-frames`, schema encoding `x-mocap-schema` = the canonical
schema text), so images are stored losslessly without a base64 blow-up. End-of-stream markers are recorded too (as JSON) so a
replay ends exactly where the run did.
"""
from __future__ import annotations

import json
import time
from dataclasses import dataclass
from typing import Iterator

from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from msgs import (MESSAGE_TYPES, EndOfStream, Message, MessageError, decode, encode, from_json,
                  json_schema, pack_frames, to_json, unpack_frames)

from .node import Node

# Image messages (an array field of shape (H, W, ...)) go in as their wire frames: JSON would spell
# out every pixel.
BINARY_TYPES = {name for name, cls in MESSAGE_TYPES.items()
                if any(tuple(f.shape[:2]) == ("H", "W") for f in cls.array_fields())}


class McapLog:
    """An MCAP file being written: a channel per topic, messages in arrival order."""

    def __init__(self, path: str):
        self._f = open(path, "wb")
        self._w = Writer(self._f, compression=CompressionType.ZSTD, chunk_size=1 << 20)
        self._w.start(profile="", library="mocap-bus")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self.count = 0

    def _channel(self, topic: str, cls: type[Message]) -> int:
        key = f"{topic}|{cls.TYPE}"
        if key not in self._channels:
            if cls.TYPE not in self._schemas:
                if cls.TYPE in BINARY_TYPES:
                    sid = self._w.register_schema(cls.TYPE, "x-mocap-schema", cls.canonical_schema().encode())
                else:
                    sid = self._w.register_schema(cls.TYPE, "jsonschema", json.dumps(json_schema(cls)).encode())
                self._schemas[cls.TYPE] = sid
            enc = "x-mocap-frames" if cls.TYPE in BINARY_TYPES else "json"
            self._channels[key] = self._w.register_channel(topic, enc, self._schemas[cls.TYPE],
                                                           metadata={"fingerprint": cls.fingerprint()})
        return self._channels[key]

    def write(self, topic: str, msg: Message, log_time_ns: int | None = None) -> None:
        cid = self._channel(topic, type(msg))
        data = pack_frames(encode(msg, topic)) if msg.TYPE in BINARY_TYPES else to_json(msg)
        stamp_ns = int(msg.stamp * 1e9) if msg.stamp == msg.stamp and msg.stamp >= 0 else 0
        # MCAP's sequence is 32 bits; the message's full seq is in its data either way.
        self._w.add_message(cid, log_time=log_time_ns or time.time_ns(), data=data,
                            publish_time=stamp_ns, sequence=msg.seq & 0xFFFFFFFF)
        self.count += 1

    def close(self) -> None:
        if self._f.closed:
            return
        self._w.finish()
        self._f.close()


@dataclass
class LoggedMessage:
    topic: str
    log_time_ns: int
    msg: Message


def read_log(path: str, topics: set[str] | None = None) -> Iterator[LoggedMessage]:
    """Messages of an MCAP log in log-time order; a message that does not decode raises MessageError."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        for schema, channel, message in reader.iter_messages(topics=sorted(topics) if topics else None,
                                                             log_time_order=True):
            yield LoggedMessage(channel.topic, message.log_time, decode_logged(schema, channel, message))


def decode_logged(schema, channel, message) -> Message:
    name = schema.name if schema is not None else "?"
    cls = MESSAGE_TYPES.get(name)
    where = f"{channel.topic} sequence {message.sequence}"
    if cls is None:
        raise MessageError(f"unknown schema {name!r}", where)
    if channel.message_encoding == "x-mocap-frames":
        return decode(unpack_frames(message.data, where), cls, channel.topic)
    if channel.message_encoding == "json":
        return from_json(cls, message.data, where)
    raise MessageError(f"unknown message encoding {channel.message_encoding!r}", where)


def log_summary(path: str) -> dict:
    """Per topic: type, count, first/last log time, gaps in seq; and the log's duration."""
    topics: dict[str, dict] = {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            t = topics.setdefault(channel.topic, {"type": schema.name if schema else "?", "count": 0, "eos": 0,
                                                  "first_ns": message.log_time, "last_ns": message.log_time,
                                                  "last_seq": -1, "gaps": 0, "missing": 0})
            is_eos = schema is not None and schema.name == EndOfStream.TYPE
            t["eos"] += is_eos
            t["count"] += not is_eos
            t["first_ns"] = min(t["first_ns"], message.log_time)
            t["last_ns"] = max(t["last_ns"], message.log_time)
            if message.sequence > t["last_seq"] + 1:
                t["gaps"] += 1
                t["missing"] += message.sequence - t["last_seq"] - 1
            t["last_seq"] = max(t["last_seq"], message.sequence)
    if topics:
        start = min(t["first_ns"] for t in topics.values())
        end = max(t["last_ns"] for t in topics.values())
    else:
        start = end = 0
    for t in topics.values():
        span = (t["last_ns"] - t["first_ns"]) / 1e9
        t["rate_hz"] = (t["count"] - 1) / span if span > 0 and t["count"] > 1 else 0.0
    return {"topics": topics, "duration_s": (end - start) / 1e9}


class Recorder(Node):
    """Writes every input to an MCAP file (the supervisor adds it for `--record`)."""

    type_name = "recorder"

    @classmethod
    def input_types(cls, spec=None) -> dict:
        types = (spec or {}).get("record_types", {}) if isinstance(spec, dict) else {}
        return {name: (MESSAGE_TYPES[t], True) for name, t in types.items()}

    @classmethod
    def output_types(cls, spec=None) -> dict:
        return {}

    def setup(self) -> None:
        self._log = McapLog(self.spec["record_path"])
        self._names = {name: ispec["topic"] for name, ispec in self.spec["inputs"].items()}

    def on_message(self, input_name: str, msg: Message) -> None:
        self._log.write(self._names[input_name], msg)

    def on_input_end(self, input_name: str) -> None:
        sub = self._subs[input_name]
        self._log.write(self._names[input_name], EndOfStream(seq=sub.stats.last_seq + 1, last_seq=sub.stats.last_seq))

    def on_end(self) -> None:
        self._log.close()
        self.log.info("recorded %d messages to %s", self._log.count, self.spec["record_path"])
