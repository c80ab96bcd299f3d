"""The one codec of the project: messages <-> wire frames, and messages <-> JSON (for MCAP).

Wire form (a ZeroMQ multipart message):
    [topic + b"\\0", header, one raw buffer per array field in schema order]      (magic MCB1)
    [topic + b"\\0", header, every array's raw bytes at 8-byte aligned offsets]   (magic MCP1)
The second, packed form is used when the arrays hold at most 64 KiB together: one frame instead
of one per array halves the per-message socket work of small messages. The header is a 20-byte
prefix (magic, seq as int64, stamp as float64, little-endian) followed by JSON: the type name,
schema fingerprint, the scalar fields and each array's dtype and shape. seq and stamp change with
every message and sit in the binary prefix, so the JSON part is usually the same from one message
to the next: both sides cache it (encode by the values it was built from, decode by its exact
bytes, after full validation), which keeps framing and validation cheap for small messages. Big
arrays travel as their own buffers, so an image is never copied into a bigger blob; on receipt
arrays are read-only `np.ndarray` views of the received frames.

`decode` trusts nothing: magic, type, fingerprint, seq, every dtype, shape, named dimension,
buffer size and bool content are checked, and any mismatch raises `MessageError` naming topic,
seq and field. Anything a hostile or broken sender can put in a frame ends as a `MessageError`.

JSON form (MCAP recordings of non-image types): one object with seq, stamp and every field;
arrays as nested lists, NaN as null, +-inf as the strings "Infinity" / "-Infinity" (JSON has no
such numbers; this keeps a recording exact). `json_schema` gives the JSON Schema registered beside
it. Images are recorded in the wire form packed into one blob (`pack_frames`).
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
MAX_SEQ = (1 << 63) - 1
MAGIC = b"MCB1"         # one frame per array
MAGIC_PACKED = b"MCP1"  # all arrays in one frame, each at an 8-byte aligned offset (small messages)
PACK_LIMIT = 1 << 16    # arrays are packed when they hold at most this many bytes together
_PREFIX = struct.Struct("<4sqd")
_PREFIX_LEN = _PREFIX.size
_CACHE_LIMIT = 512
_ENC = json.JSONEncoder(separators=(",", ":"), allow_nan=True)
_DEC = json.JSONDecoder()
_TOPICS: dict = {}


def topic_frame(topic: str) -> bytes:
    """The subscription prefix of a topic; the NUL keeps 'a/b' from matching 'a/bc'."""
    tf = _TOPICS.get(topic)
    if tf is None:
        tf = topic.encode() + b"\0"
        if len(_TOPICS) < 4096:
            _TOPICS[topic] = tf
    return tf


class _Plan:
    """Per message type: its fields digested once (dtype objects, fixed and named dimensions)."""

    def __init__(self, cls: type[Message]):
        self.cls = cls
        self.fp = cls.fingerprint()
        self.arrays = tuple((f, f.name, f.dtype, np.dtype(f.dtype), tuple(f.shape)) for f in cls.array_fields())
        self.bools = tuple(i for i, a in enumerate(self.arrays) if a[3] == np.bool_)
        self.scalars = cls.scalar_fields()
        self.lists = tuple(f.name for f in self.scalars if f.kind == "strs")
        self.names = tuple(a[1] for a in self.arrays)
        own = {"float": float, "int": int, "str": str, "bool": bool, "strs": None}
        self.key_classes = tuple((f.name, own[f.kind]) for f in self.scalars)
        self.n_frames = 2 + len(self.arrays)
        self.enc_cache: dict = {}   # (shapes, scalar values) -> header JSON bytes
        self.dec_cache: dict = {}   # header JSON bytes -> (scalar values, shapes, byte sizes)


_PLANS: dict = {}


def _plan(cls) -> _Plan:
    p = _PLANS.get(cls)
    if p is None:
        p = _PLANS[cls] = _Plan(cls)
    return p


def _native(v):
    """numpy scalars (np.float32(1), np.int64(2), np.bool_) as the Python values JSON knows."""
    return v.item() if isinstance(v, np.generic) else v


def _key(v):
    """The cache key of a value that is not of its field's own class (see encode)."""
    c = v.__class__
    if isinstance(v, (float, np.floating)):
        return (float, repr(float(v)))
    if c is list or c is tuple:
        return (list, tuple(v))
    return (c, v)


def _check_scalar(f: ScalarField, v, topic, seq):
    kind = f.kind
    if kind == "float":
        if v is None:
            return float("nan")
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise MessageError(f"expected a number, got {type(v).__name__}", topic, seq, f.name)
        try:
            return float(v)
        except OverflowError:
            raise MessageError("number too large for a float", topic, seq, f.name) from None
    if kind == "int":
        if isinstance(v, bool) or not isinstance(v, int):
            raise MessageError(f"expected an integer, got {type(v).__name__}", topic, seq, f.name)
        if not -MAX_SEQ - 1 <= v <= MAX_SEQ:
            raise MessageError("integer does not fit in 64 bits", topic, seq, f.name)
        return v
    if kind == "bool":
        if not isinstance(v, bool):
            raise MessageError(f"expected true/false, got {type(v).__name__}", topic, seq, f.name)
        return v
    if kind == "str":
        if not isinstance(v, str):
            raise MessageError(f"expected a string, got {type(v).__name__}", topic, seq, f.name)
        return v
    if not isinstance(v, (list, tuple)) or not all(isinstance(s, str) for s in v):
        raise MessageError("expected a list of strings", topic, seq, f.name)
    return list(v)


def _check_shape(f: ArrayField, shape, dims: dict, topic, seq):
    pattern = f.shape
    if len(shape) != len(pattern):
        raise MessageError(f"expected {len(pattern)} dimensions {list(pattern)}, got shape {list(shape)}",
                           topic, seq, f.name)
    for want, got in zip(pattern, shape):
        if type(got) is not int or got < 0:
            raise MessageError(f"bad dimension {str(got)[:20]} in shape", topic, seq, f.name)
        if type(want) is int:
            if got != want:
                raise MessageError(f"expected shape {list(pattern)}, got {list(shape)}", topic, seq, f.name)
        elif dims.setdefault(want, got) != got:
            raise MessageError(f"dimension {want} is {got} here but {dims[want]} in another field", topic, seq, f.name)


def _as_field_array(f: ArrayField, value, topic, seq, dt=None) -> np.ndarray:
    dt = dt if dt is not None else np.dtype(f.dtype)
    if type(value) is np.ndarray and value.dtype == dt and value.flags.c_contiguous:
        return value
    try:
        a = np.asarray(value)
    except (ValueError, TypeError) as e:
        raise MessageError(f"not an array ({e})", topic, seq, f.name) from None
    if a.dtype != dt:
        if not np.can_cast(a.dtype, dt, "same_kind"):
            raise MessageError(f"dtype {a.dtype} cannot become {f.dtype}", topic, seq, f.name)
        a = a.astype(dt)
    return np.ascontiguousarray(a)


# ---- wire form --------------------------------------------------------------------------------

def _bound(cache: dict) -> None:
    if len(cache) >= _CACHE_LIMIT:
        cache.clear()


def encode(msg: Message, topic: str) -> list:
    """Message -> multipart frames. Checks the message against its schema first.

    Array frames are the message's own (C-contiguous) arrays, not copies: do not modify an
    array after handing it to `encode`/`publish`, a large one may still be on its way out.
    """
    plan = _plan(type(msg))
    seq = msg.seq
    if type(seq) is not int or not 0 <= seq <= MAX_SEQ:
        raise MessageError(f"seq must be a non-negative 64-bit integer, got {seq!r}", topic, seq, "seq")
    arrays = []
    for f, name, _, dt, _ in plan.arrays:
        v = getattr(msg, name)
        # The common case (an ndarray of the field's dtype) costs two checks; contiguity matters
        # only for arrays sent as their own frames and is ensured below for those.
        arrays.append(v if v.__class__ is np.ndarray and (v.dtype is dt or v.dtype == dt)
                      else _as_field_array(f, v, topic, seq, dt))
    # The header cache key: array shapes and scalar values, each value tagged where JSON would
    # tell apart what == does not (nan, -0.0, 1 vs 1.0 vs True): a value of the field's own
    # class stands for itself (a float by its repr), any other by (class, value).
    skey = []
    for name, own in plan.key_classes:
        v = getattr(msg, name)
        c = v.__class__
        skey.append((repr(v) if c is float else v) if c is own else _key(v))
    try:
        key = (tuple([a.shape for a in arrays]), tuple(skey))
        entry = plan.enc_cache.get(key)
    except TypeError:  # an unhashable value (the check below will name it): no caching
        key, entry = None, None
    if entry is None:
        dims: dict = {}
        shapes = []
        for (f, _, dtname, _, _), a in zip(plan.arrays, arrays):
            _check_shape(f, a.shape, dims, topic, seq)
            shapes.append([dtname, list(a.shape)])
        scalars = {f.name: _check_scalar(f, _native(getattr(msg, f.name)), topic, seq) for f in plan.scalars}
        body = _ENC.encode({"t": msg.TYPE, "fp": plan.fp, "s": scalars, "a": shapes}).encode()
        sizes = [a.nbytes for a in arrays]
        packed = len(arrays) > 1 and sum(sizes) + 8 * len(sizes) <= PACK_LIMIT
        entry = (body, packed, tuple(b"\0" * (-n % 8) for n in sizes))
        if key is not None:
            _bound(plan.enc_cache)
            plan.enc_cache[key] = entry
    body, packed, pads = entry
    stamp = msg.stamp
    if type(stamp) is not float:
        try:
            stamp = float(stamp)
        except (TypeError, ValueError, OverflowError):
            raise MessageError(f"stamp must be a number, got {stamp!r}", topic, seq, "stamp") from None
    if packed:
        parts = []
        for a, pad in zip(arrays, pads):
            parts.append(a.tobytes())
            if pad:
                parts.append(pad)
        return [topic_frame(topic), _PREFIX.pack(MAGIC_PACKED, seq, stamp) + body, b"".join(parts)]
    return [topic_frame(topic), _PREFIX.pack(MAGIC, seq, stamp) + body] + [
        a if a.flags.c_contiguous else np.ascontiguousarray(a) for a in arrays]


def _parse_header(body: bytes, topic, seq) -> dict:
    try:
        header = _DEC.decode(body.decode())
    except (ValueError, UnicodeDecodeError, RecursionError) as e:
        raise MessageError(f"header is not JSON ({str(e)[:80]})", topic, seq, "header") from None
    if not isinstance(header, dict):
        raise MessageError("header is not a JSON object", topic, seq, "header")
    return header


def _header_body(plan: _Plan, body: bytes, topic, seq):
    """Validated (scalar values, shapes, byte sizes, packed offsets, packed size) of a header's JSON part."""
    header = _parse_header(body, topic, seq)
    if header.get("t") != plan.cls.TYPE:  # e.g. {"t":"A",...,"t":"B"}
        raise MessageError(f"header names type {str(header.get('t'))[:40]!r} after {plan.cls.TYPE}",
                           topic, seq, "type")
    if header.get("fp") != plan.fp:
        cls = plan.cls
        raise MessageError(f"schema fingerprint {str(header.get('fp'))[:20]!r} is not {plan.fp} "
                           f"({cls.TYPE} v{cls.VERSION})", topic, seq, "fingerprint")
    scal, table = header.get("s"), header.get("a")
    if not isinstance(scal, dict) or not isinstance(table, list):
        raise MessageError("header lacks its scalar or array table", topic, seq, "header")
    if len(table) != len(plan.arrays):
        raise MessageError(f"header lists {len(table)} arrays, {plan.cls.TYPE} has {len(plan.arrays)}",
                           topic, seq, "arrays")
    values = {}
    for f in plan.scalars:
        if f.name not in scal:
            raise MessageError("missing scalar field", topic, seq, f.name)
        values[f.name] = _check_scalar(f, scal[f.name], topic, seq)
    dims: dict = {}
    shapes, sizes = [], []
    for (f, _, dtname, dt, _), spec in zip(plan.arrays, table):
        if not (isinstance(spec, list) and len(spec) == 2 and isinstance(spec[1], list)):
            raise MessageError(f"bad array spec {str(spec)[:60]}", topic, seq, f.name)
        if spec[0] != dtname:
            raise MessageError(f"dtype {str(spec[0])[:20]} is not {dtname}", topic, seq, f.name)
        _check_shape(f, spec[1], dims, topic, seq)
        shape = tuple(spec[1])
        shapes.append(shape)
        sizes.append(math.prod(shape) * dt.itemsize)
    offsets, pos = [], 0
    for n in sizes:
        offsets.append(pos)
        pos += n + (-n % 8)
    # The packed layout as one structured dtype: a single view of the frame yields every array
    # (field access), cheaper than one np.ndarray per array.
    record = np.dtype({"names": [a[1] for a in plan.arrays], "formats": [(a[3], sh) for a, sh in zip(plan.arrays, shapes)],
                       "offsets": offsets, "itemsize": pos}) if len(plan.arrays) > 1 else None
    return values, tuple(shapes), tuple(sizes), tuple(offsets), pos, record


def peek_stamp(frames: Sequence) -> float | None:
    """A message's stamp from its header's binary prefix, without decoding it (None: not a message
    of this codec): how far behind the newest waiting message a node is (bus.node, max_lag_s)."""
    if len(frames) < 2:
        return None
    hb = memoryview(frames[1])
    if len(hb) < _PREFIX_LEN:
        return None
    magic, _, stamp = _PREFIX.unpack_from(hb)
    return float(stamp) if magic in (MAGIC, MAGIC_PACKED) else None


def decode(frames: Sequence, expected: type[Message] | None = None, topic: str | None = None) -> Message:
    """Multipart frames -> Message; raises MessageError naming topic, seq and field."""
    n = len(frames)
    if n < 2:
        raise MessageError(f"expected at least 2 frames, got {n}", topic or "?")
    raw_topic = bytes(memoryview(frames[0]))
    if topic is None:
        topic = raw_topic.rstrip(b"\0").decode("utf-8", "replace")[:200]
    elif raw_topic != topic_frame(topic):
        raise MessageError(f"frame 0 names topic {raw_topic[:80]!r}", topic)
    hb = bytes(memoryview(frames[1]))
    if len(hb) > MAX_HEADER_BYTES:
        raise MessageError(f"header of {len(hb)} bytes is too large", topic)
    magic = hb[:4]
    if len(hb) < _PREFIX_LEN or (magic != MAGIC and magic != MAGIC_PACKED):
        raise MessageError("header does not start with the codec's magic bytes (not a message of this "
                           "codec, or another version of it)", topic, "?", "header")
    _, seq, stamp = _PREFIX.unpack_from(hb)
    if seq < 0:
        raise MessageError(f"seq must be a non-negative integer, got {seq}", topic, "?", "seq")
    # The type name sits at the start of the JSON part ({"t":"Name",...}); find the plan from it
    # cheaply, then check the whole header (from the cache when these exact bytes were seen).
    body = hb[_PREFIX_LEN:]
    cls = None
    if body[:6] == b'{"t":"':
        end = body.find(b'"', 6)
        cls = MESSAGE_TYPES.get(body[6:end].decode("utf-8", "replace")) if end > 0 else None
    if cls is None:
        header = _parse_header(body, topic, seq)
        tname = header.get("t")
        cls = MESSAGE_TYPES.get(tname) if isinstance(tname, str) else None
        if cls is None:
            raise MessageError(f"unknown message type {str(tname)[:40]!r}", topic, seq, "type")
    if expected is not None and cls is not expected and cls is not EndOfStream:
        raise MessageError(f"expected {expected.TYPE}, got {cls.TYPE}", topic, seq, "type")
    plan = _plan(cls)
    digest = plan.dec_cache.get(body)
    if digest is None:
        digest = _header_body(plan, body, topic, seq)
        _bound(plan.dec_cache)
        plan.dec_cache[body] = digest
    values, shapes, sizes, offsets, total, record = digest
    msg = cls.__new__(cls)
    d = msg.__dict__
    d.update(values)
    d["seq"] = seq
    d["stamp"] = stamp
    if magic == MAGIC_PACKED:
        if n != 3 or len(plan.arrays) < 2:
            raise MessageError(f"a packed {cls.TYPE} has 3 frames, got {n}", topic, seq, "arrays")
        # Small by definition: one copy into bytes makes every view read-only at no further cost.
        buf = bytes(memoryview(frames[2]))
        if len(buf) != total:
            raise MessageError(f"packed arrays hold {len(buf)} bytes, the shapes need {total}", topic, seq, "arrays")
        rec = np.ndarray((), record, buffer=buf)
        for name in plan.names:
            d[name] = rec[name]
        for k in plan.bools:
            if bytes(buf[offsets[k]:offsets[k] + sizes[k]]).translate(None, b"\0\1"):
                raise MessageError("bool array holds values other than 0 and 1", topic, seq, plan.arrays[k][1])
    else:
        if n != plan.n_frames:
            raise MessageError(f"expected {plan.n_frames - 2} array buffers, got {n - 2}", topic, seq, "arrays")
        i = 2
        for (f, name, _, dt, _), shape, size in zip(plan.arrays, shapes, sizes):
            buf = memoryview(frames[i])
            i += 1
            if buf.nbytes != size:
                raise MessageError(f"buffer holds {buf.nbytes} bytes, shape {list(shape)} needs {size}",
                                   topic, seq, name)
            a = np.ndarray(shape, dt, buffer=buf)
            a.flags.writeable = False
            d[name] = a
        for k in plan.bools:
            if bytes(memoryview(frames[2 + k])).translate(None, b"\0\1"):
                raise MessageError("bool array holds values other than 0 and 1", topic, seq, plan.arrays[k][1])
    for name in plan.lists:  # lists are mutable: each message gets its own
        d[name] = list(d[name])
    return msg


# ---- JSON form (MCAP) ----------------------------------------------------------------------

_INF = {"Infinity": math.inf, "-Infinity": -math.inf}


def _json_float(v: float):
    if v != v:
        return None
    if v in (math.inf, -math.inf):
        return "Infinity" if v > 0 else "-Infinity"
    return v


def _array_to_json(a: np.ndarray):
    if a.dtype.kind == "f" and not np.isfinite(a).all():
        obj = a.astype(object)
        obj[np.isnan(a)] = None
        obj[a == np.inf] = "Infinity"
        obj[a == -np.inf] = "-Infinity"
        return obj.tolist()
    return a.tolist()


# JSON key of the named dimensions of a message whose empty arrays would lose them (nested lists
# cannot say how long an inner axis of an empty array is).
DIMS_KEY = "_dims"


def to_json(msg: Message) -> bytes:
    out = {"seq": msg.seq, "stamp": _json_float(float(msg.stamp))}
    arrays = []
    for f in msg.FIELDS:
        v = getattr(msg, f.name)
        if isinstance(f, ArrayField):
            a = _as_field_array(f, v, "json", msg.seq)
            arrays.append((f, a))
            out[f.name] = _array_to_json(a)
        elif f.kind == "float":
            out[f.name] = None if v is None else _json_float(float(v))
        else:
            out[f.name] = _native(v)
    if any(a.size == 0 and a.ndim > 1 for _, a in arrays):     # rare: only then are the dims written
        dims: dict = {}
        for f, a in arrays:
            for want, got in zip(f.shape, a.shape):
                if isinstance(want, str):
                    dims.setdefault(want, int(got))
        out[DIMS_KEY] = dims
    return json.dumps(out, separators=(",", ":"), allow_nan=False).encode()


def _float_from_json(v, topic, seq, name):
    if v is None:
        return math.nan
    if isinstance(v, str) and v in _INF:
        return _INF[v]
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise MessageError(f"expected a number, got {type(v).__name__}", topic, seq, name)
    try:
        return float(v)
    except OverflowError:
        raise MessageError("number too large for a float", topic, seq, name) from None


def _float_array_from_json(v, dt):
    a = np.array(v, dtype=object)
    if a.dtype != object or a.size == 0:
        return a.astype(dt)
    flat = a.reshape(-1)
    out = np.empty(flat.shape, dtype=dt)
    for k, x in enumerate(flat):
        if x is None:
            out[k] = np.nan
        elif isinstance(x, str):
            out[k] = _INF[x]  # KeyError for any other string
        elif isinstance(x, bool) or not isinstance(x, (int, float)):
            raise TypeError(f"{type(x).__name__} in a number array")
        else:
            out[k] = x
    return out.reshape(a.shape)


def from_json(cls: type[Message], data: bytes, topic: str = "?") -> Message:
    try:
        d = json.loads(data)
    except (ValueError, UnicodeDecodeError, RecursionError) as e:
        raise MessageError(f"not JSON ({str(e)[:80]})", topic) from None
    if not isinstance(d, dict):
        raise MessageError("not a JSON object", topic)
    seq = d.get("seq")
    if isinstance(seq, bool) or not isinstance(seq, int) or not 0 <= seq <= MAX_SEQ:
        raise MessageError(f"seq must be a non-negative integer, got {str(seq)[:20]}", topic, "?", "seq")
    stamp = _float_from_json(d.get("stamp", 0.0), topic, seq, "stamp")
    values = {}
    for f in cls.FIELDS:
        if f.name not in d:
            raise MessageError("missing field", topic, seq, f.name)
        v = d[f.name]
        if isinstance(f, ArrayField):
            try:
                dt = np.dtype(f.dtype)
                if dt.kind == "f":
                    a = _float_array_from_json(v, dt)
                else:
                    if dt.kind == "b" and not _all_bools(v):
                        raise TypeError("expected true/false values")
                    a = np.array(v, dtype=dt)
            except (ValueError, TypeError, KeyError, OverflowError, RecursionError) as e:
                raise MessageError(f"not an array of {f.dtype} ({str(e)[:80]})", topic, seq, f.name) from None
            values[f.name] = a
        elif f.kind == "float":
            values[f.name] = _float_from_json(v, topic, seq, f.name)
        else:
            values[f.name] = _check_scalar(f, v, topic, seq)
    msg = cls(seq=seq, stamp=stamp, **values)
    dims: dict = {}
    known = d.get(DIMS_KEY, {})
    if not isinstance(known, dict) or not all(isinstance(k, str) and type(v) is int and 0 <= v <= 1 << 31
                                              for k, v in known.items()):
        raise MessageError("must map dimension names to sizes", topic, seq, DIMS_KEY)
    for f in cls.array_fields():
        a = getattr(msg, f.name)
        if a.size == 0 and a.ndim != len(f.shape):
            # Nested lists lose the dimensions after the first empty one: the fixed ones are known,
            # a named one is taken from DIMS_KEY or another field where it survived (else it is empty).
            fill = list(a.shape[:len(f.shape)])
            for want in f.shape[len(fill):]:
                fill.append(want if isinstance(want, int) else dims.get(want, known.get(want, 0)))
            a = a.reshape(fill)
            setattr(msg, f.name, a)
        _check_shape(f, a.shape, dims, topic, seq)
    return msg


def _all_bools(v) -> bool:
    stack = [v]
    while stack:
        x = stack.pop()
        if isinstance(x, list):
            stack.extend(x)
        elif not isinstance(x, bool):
            return False
    return True


def json_schema(cls: type[Message]) -> dict:
    number = {"anyOf": [{"type": "number"}, {"type": "null"}, {"enum": ["Infinity", "-Infinity"]}]}
    props = {"seq": {"type": "integer"}, "stamp": number}
    for f in cls.FIELDS:
        if isinstance(f, ArrayField):
            kind = np.dtype(f.dtype).kind
            leaf = dict(number) if kind == "f" else {"type": _JSON_DTYPES[kind]}
            for dim in reversed(f.shape):
                leaf = {"type": "array", "items": leaf, **({"minItems": dim, "maxItems": dim} if isinstance(dim, int) else {})}
            props[f.name] = {**leaf, "description": f"{f.dtype} {list(f.shape)} {f.doc}".strip()}
        elif f.kind == "strs":
            props[f.name] = {"type": "array", "items": {"type": "string"}}
        elif f.kind == "float":
            props[f.name] = dict(number)
        else:
            props[f.name] = {"type": _JSON_SCALARS[f.kind]}
    required = list(props)
    props[DIMS_KEY] = {"type": "object", "additionalProperties": {"type": "integer", "minimum": 0},
                       "description": "sizes of the named dimensions; written only when an empty array would lose one"}
    return {"title": cls.TYPE, "description": f"{cls.TYPE} v{cls.VERSION} fingerprint {cls.fingerprint()}",
            "type": "object", "properties": props, "required": required}


# ---- packing wire frames into one blob (image recordings) ----------------------------------

def pack_frames(frames: Iterable) -> bytes:
    parts = [bytes(memoryview(f)) for f in frames]
    return struct.pack("<I", len(parts)) + b"".join(struct.pack("<Q", len(p)) + p for p in parts)


def unpack_frames(blob: bytes, topic: str = "?") -> list:
    mv = memoryview(blob)
    try:
        (n,), pos = struct.unpack_from("<I", mv, 0), 4
        if n > 1024:
            raise struct.error(f"{n} frames")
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
