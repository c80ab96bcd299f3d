"""The one codec of the project: messages <-> wire frames, and messages <-> JSON (for MCAP).

Wire form (a ZeroMQ multipart message):
    [topic + b"\\0", header JSON, one raw buffer per array field in schema order]
The header holds the type name, schema fingerprint, seq, stamp, the scalar fields and each
array's dtype and shape. Arrays travel as their own buffers, so an image is never copied into a
bigger blob; on receipt they are `np.frombuffer` views (read-only).

`decode` trusts nothing: type, fingerprint, seq, every dtype, shape, named dimension and buffer
size are checked, and any mismatch raises `MessageError` naming topic, seq and field.

JSON form (MCAP recordings of non-image types): one object with seq, stamp and every field;
arrays as nested lists, NaN as null. `json_schema` gives the JSON Schema registered beside it.
Images are recorded in the wire form packed into one blob (`pack_frames`).
"""
from __future__ import annotations

import json
import math
import struct
from typing import Iterable, Sequence

import numpy as np

from .schema import ArrayField, Message, MessageError, ScalarField
from .types import MESSAGE_TYPES, EndOfStream

_JSON_SCALARS = {"float": "number", "int": "integer", "str": "string", "bool": "boolean"}
_JSON_DTYPES = {"f": "number", "i": "integer", "u": "integer", "b": "boolean"}
MAX_HEADER_BYTES = 1 << 16


def topic_frame(topic: str) -> bytes:
    """The subscription prefix of a topic; the NUL keeps 'a/b' from matching 'a/bc'."""
    return topic.encode() + b"\0"


def _check_scalar(f: ScalarField, v, topic, seq):
    if f.kind == "float":
        if v is None:
            return float("nan")
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise MessageError(f"expected a number, got {type(v).__name__}", topic, seq, f.name)
        return float(v)
    if f.kind == "int":
        if isinstance(v, bool) or not isinstance(v, int):
            raise MessageError(f"expected an integer, got {type(v).__name__}", topic, seq, f.name)
        return v
    if f.kind == "bool":
        if not isinstance(v, bool):
            raise MessageError(f"expected true/false, got {type(v).__name__}", topic, seq, f.name)
        return v
    if f.kind == "str":
        if not isinstance(v, str):
            raise MessageError(f"expected a string, got {type(v).__name__}", topic, seq, f.name)
        return v
    if not isinstance(v, (list, tuple)) or not all(isinstance(s, str) for s in v):
        raise MessageError("expected a list of strings", topic, seq, f.name)
    return list(v)


def _check_shape(f: ArrayField, shape: tuple, dims: dict, topic, seq):
    if len(shape) != len(f.shape):
        raise MessageError(f"expected {len(f.shape)} dimensions {list(f.shape)}, got shape {list(shape)}", topic, seq, f.name)
    for want, got in zip(f.shape, shape):
        if isinstance(want, int):
            if got != want:
                raise MessageError(f"expected shape {list(f.shape)}, got {list(shape)}", topic, seq, f.name)
        else:
            if dims.setdefault(want, got) != got:
                raise MessageError(f"dimension {want} is {got} here but {dims[want]} in another field", topic, seq, f.name)


def _as_field_array(f: ArrayField, value, topic, seq) -> np.ndarray:
    a = np.asarray(value)
    if a.dtype != f.dtype:
        if not np.can_cast(a.dtype, f.dtype, "same_kind"):
            raise MessageError(f"dtype {a.dtype} cannot become {f.dtype}", topic, seq, f.name)
        a = a.astype(f.dtype)
    return np.ascontiguousarray(a)


def encode(msg: Message, topic: str) -> list:
    """Message -> multipart frames. Checks the message against its schema first."""
    topic_seq = (topic, msg.seq)
    dims: dict = {}
    arrays, shapes, scalars = [], [], {}
    for f in msg.FIELDS:
        v = getattr(msg, f.name)
        if isinstance(f, ArrayField):
            a = _as_field_array(f, v, *topic_seq)
            _check_shape(f, a.shape, dims, *topic_seq)
            arrays.append(a)
            shapes.append([f.dtype, list(a.shape)])
        else:
            scalars[f.name] = _check_scalar(f, v, *topic_seq)
    header = {"t": msg.TYPE, "fp": msg.fingerprint(), "seq": msg.seq, "stamp": msg.stamp, "s": scalars, "a": shapes}
    return [topic_frame(topic), json.dumps(header, separators=(",", ":")).encode()] + [a.data for a in arrays]


def _buffer(frame):
    return frame.buffer if hasattr(frame, "buffer") else frame


def decode(frames: Sequence, expected: type[Message] | None = None, topic: str | None = None) -> Message:
    """Multipart frames -> Message; raises MessageError naming topic, seq and field."""
    if len(frames) < 2:
        raise MessageError(f"expected at least 2 frames, got {len(frames)}", topic or "?")
    raw_topic = bytes(_buffer(frames[0]))
    if topic is None:
        topic = raw_topic.rstrip(b"\0").decode("utf-8", "replace")
    elif raw_topic != topic_frame(topic):
        raise MessageError(f"frame 0 names topic {raw_topic[:80]!r}", topic)
    hbytes = bytes(_buffer(frames[1]))
    if len(hbytes) > MAX_HEADER_BYTES:
        raise MessageError(f"header of {len(hbytes)} bytes is too large", topic)
    try:
        header = json.loads(hbytes)
    except (ValueError, UnicodeDecodeError) as e:
        raise MessageError(f"header is not JSON ({e})", topic, "?", "header") from None
    if not isinstance(header, dict):
        raise MessageError("header is not a JSON object", topic, "?", "header")
    seq = header.get("seq")
    if isinstance(seq, bool) or not isinstance(seq, int) or seq < 0:
        raise MessageError(f"seq must be a non-negative integer, got {seq!r}", topic, "?", "seq")
    tname = header.get("t")
    cls = MESSAGE_TYPES.get(tname) if isinstance(tname, str) else None
    if cls is None:
        raise MessageError(f"unknown message type {str(tname)[:40]!r}", topic, seq, "type")
    if expected is not None and cls is not expected and cls is not EndOfStream:
        raise MessageError(f"expected {expected.TYPE}, got {cls.TYPE}", topic, seq, "type")
    if header.get("fp") != cls.fingerprint():
        raise MessageError(f"schema fingerprint {str(header.get('fp'))[:20]!r} is not {cls.fingerprint()} "
                           f"({cls.TYPE} v{cls.VERSION})", topic, seq, "fingerprint")
    stamp = header.get("stamp")
    if isinstance(stamp, bool) or not isinstance(stamp, (int, float)):
        raise MessageError(f"stamp must be a number, got {stamp!r}", topic, seq, "stamp")
    scal = header.get("s")
    shapes = header.get("a")
    if not isinstance(scal, dict) or not isinstance(shapes, list):
        raise MessageError("header lacks its scalar or array table", topic, seq, "header")
    afields = cls.array_fields()
    if len(shapes) != len(afields) or len(frames) != 2 + len(afields):
        raise MessageError(f"expected {len(afields)} array buffers, got {len(frames) - 2} "
                           f"(header lists {len(shapes)})", topic, seq, "arrays")
    values = {}
    for f in cls.scalar_fields():
        if f.name not in scal:
            raise MessageError("missing scalar field", topic, seq, f.name)
        values[f.name] = _check_scalar(f, scal[f.name], topic, seq)
    dims: dict = {}
    for f, spec, frame in zip(afields, shapes, frames[2:]):
        if not (isinstance(spec, list) and len(spec) == 2 and isinstance(spec[1], list)
                and all(isinstance(n, int) and not isinstance(n, bool) and n >= 0 for n in spec[1])):
            raise MessageError(f"bad array spec {str(spec)[:60]}", topic, seq, f.name)
        if spec[0] != f.dtype:
            raise MessageError(f"dtype {str(spec[0])[:20]} is not {f.dtype}", topic, seq, f.name)
        shape = tuple(spec[1])
        _check_shape(f, shape, dims, topic, seq)
        buf = _buffer(frame)
        dt = np.dtype(f.dtype)
        want = math.prod(shape) * dt.itemsize
        if len(memoryview(buf).cast("B")) != want:
            raise MessageError(f"buffer holds {memoryview(buf).nbytes} bytes, shape {list(shape)} needs {want}",
                               topic, seq, f.name)
        a = np.frombuffer(buf, dtype=dt).reshape(shape)
        if dt == np.bool_ and a.size and a.view(np.uint8).max() > 1:
            raise MessageError("bool array holds values other than 0 and 1", topic, seq, f.name)
        values[f.name] = a
    return cls(seq=seq, stamp=float(stamp), **values)


# ---- JSON form (MCAP) ----------------------------------------------------------------------

def _nan_to_none(a: np.ndarray):
    if a.dtype.kind == "f" and not np.isfinite(a).all():
        obj = a.astype(object)
        obj[~np.isfinite(a)] = None
        return obj.tolist()
    return a.tolist()


def to_json(msg: Message) -> bytes:
    out = {"seq": msg.seq, "stamp": msg.stamp}
    for f in msg.FIELDS:
        v = getattr(msg, f.name)
        if isinstance(f, ArrayField):
            out[f.name] = _nan_to_none(_as_field_array(f, v, "json", msg.seq))
        elif f.kind == "float":
            out[f.name] = None if v is None or not math.isfinite(v) else float(v)
        else:
            out[f.name] = v
    return json.dumps(out, separators=(",", ":"), allow_nan=False).encode()


def from_json(cls: type[Message], data: bytes, topic: str = "?") -> Message:
    try:
        d = json.loads(data)
    except (ValueError, UnicodeDecodeError) as e:
        raise MessageError(f"not JSON ({e})", topic) from None
    if not isinstance(d, dict):
        raise MessageError("not a JSON object", topic)
    seq = d.get("seq", "?")
    values = {}
    for f in cls.FIELDS:
        if f.name not in d:
            raise MessageError("missing field", topic, seq, f.name)
        v = d[f.name]
        if isinstance(f, ArrayField):
            try:
                if np.dtype(f.dtype).kind == "f":
                    a = np.array(v, dtype=object)
                    a = np.where(a == None, np.nan, a).astype(f.dtype)  # noqa: E711 (elementwise)
                else:
                    a = np.array(v, dtype=f.dtype)
            except (ValueError, TypeError) as e:
                raise MessageError(f"not an array of {f.dtype} ({e})", topic, seq, f.name) from None
            values[f.name] = a
        else:
            values[f.name] = _check_scalar(f, v, topic, seq)
    msg = cls(seq=int(seq), stamp=float(d.get("stamp", 0.0)), **values)
    dims: dict = {}
    for f in cls.array_fields():
        a = getattr(msg, f.name)
        if a.size == 0 and a.ndim != len(f.shape):  # empty nested lists lose their trailing dims
            a = a.reshape(tuple(0 if isinstance(s, str) else s for s in f.shape))
            setattr(msg, f.name, a)
        _check_shape(f, a.shape, dims, topic, seq)
    return msg


def json_schema(cls: type[Message]) -> dict:
    props = {"seq": {"type": "integer"}, "stamp": {"type": "number"}}
    for f in cls.FIELDS:
        if isinstance(f, ArrayField):
            leaf = {"type": [_JSON_DTYPES[np.dtype(f.dtype).kind], "null"]}
            for dim in reversed(f.shape):
                leaf = {"type": "array", "items": leaf, **({"minItems": dim, "maxItems": dim} if isinstance(dim, int) else {})}
            props[f.name] = {**leaf, "description": f"{f.dtype} {list(f.shape)} {f.doc}".strip()}
        elif f.kind == "strs":
            props[f.name] = {"type": "array", "items": {"type": "string"}}
        else:
            props[f.name] = {"type": [_JSON_SCALARS[f.kind], "null"] if f.kind == "float" else _JSON_SCALARS[f.kind]}
    return {"title": cls.TYPE, "description": f"{cls.TYPE} v{cls.VERSION} fingerprint {cls.fingerprint()}",
            "type": "object", "properties": props, "required": list(props)}


# ---- packing wire frames into one blob (image recordings) ----------------------------------

def pack_frames(frames: Iterable) -> bytes:
    parts = [bytes(_buffer(f)) for f in frames]
    return struct.pack("<I", len(parts)) + b"".join(struct.pack("<Q", len(p)) + p for p in parts)


def unpack_frames(blob: bytes, topic: str = "?") -> list[bytes]:
    mv = memoryview(blob)
    try:
        (n,), pos = struct.unpack_from("<I", mv, 0), 4
        out = []
        for _ in range(n):
            (ln,) = struct.unpack_from("<Q", mv, pos)
            pos += 8
            if pos + ln > len(mv):
                raise struct.error("frame runs past the end")
            out.append(mv[pos:pos + ln])
            pos += ln
    except struct.error as e:
        raise MessageError(f"packed frames are truncated ({e})", topic) from None
    return out
