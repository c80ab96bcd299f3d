"""The codec: wire and JSON round trips of every message type, and rejection of bad frames."""
from __future__ import annotations

import json
import math
import struct

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from msgs import (MESSAGE_TYPES, EffectorFrame, EndOfStream, JointFrame, MessageError, StereoFrame, decode, encode,
                  from_json, json_schema, pack_frames, to_json, unpack_frames)
from msgs.codec import MAGIC, MAGIC_PACKED, MAX_SEQ
from msgs.schema import ArrayField

TOPIC = "node/out"
FAST = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@st.composite
def messages(draw, cls=None):
    """Any valid message of `cls` (default: any type): arrays of every value their dtype holds
    (NaN, +-inf, -0.0 included), named dimensions consistent, scalars of their kind."""
    cls = cls or draw(st.sampled_from(sorted(MESSAGE_TYPES.values(), key=lambda c: c.TYPE)))
    dims = {"N": draw(st.integers(0, 5)), "H": draw(st.integers(1, 6)), "W": draw(st.integers(0, 6)),
            "K": draw(st.integers(0, 4)), "J": draw(st.integers(0, 4)), "P": draw(st.integers(0, 3)),
            "V": draw(st.integers(0, 4))}
    fields = {}
    for f in cls.FIELDS:
        if isinstance(f, ArrayField):
            shape = tuple(d if isinstance(d, int) else dims[d] for d in f.shape)
            fields[f.name] = draw(arrays(np.dtype(f.dtype), shape))
        elif f.kind == "float":
            fields[f.name] = draw(st.floats(allow_nan=True, allow_infinity=True))
        elif f.kind == "int":
            fields[f.name] = draw(st.integers(-(1 << 63), MAX_SEQ))
        elif f.kind == "bool":
            fields[f.name] = draw(st.booleans())
        elif f.kind == "str":
            fields[f.name] = draw(st.text(max_size=20))
        else:
            fields[f.name] = draw(st.lists(st.text(max_size=8), max_size=4))
    seq = draw(st.integers(0, MAX_SEQ))
    stamp = draw(st.floats(allow_nan=True, allow_infinity=True))
    return cls(seq=seq, stamp=stamp, **fields)


def _same_sign_zeros(a: np.ndarray, b: np.ndarray) -> bool:
    if a.dtype.kind != "f":
        return True
    z = (a == 0) & (b == 0)
    return bool((np.signbit(a[z]) == np.signbit(b[z])).all())


def _check_same(m, back):
    assert type(back) is type(m)
    assert back == m, f"{m!r} != {back!r}"
    for f in m.array_fields():
        a, b = np.asarray(getattr(m, f.name)), getattr(back, f.name)
        assert b.dtype == np.dtype(f.dtype) and b.shape == a.shape
        assert _same_sign_zeros(a, b)


@FAST
@given(messages())
def test_wire_round_trip_of_every_type(m):
    frames = encode(m, TOPIC)
    back = decode(frames, type(m), TOPIC)
    _check_same(m, back)
    for f in back.array_fields():  # views of the frames: read-only, never a way to alter them
        assert not getattr(back, f.name).flags.writeable


@FAST
@given(messages())
def test_wire_round_trip_through_bytes_and_packing(m):
    """What goes over a socket (each frame as bytes) and what an MCAP image record holds."""
    frames = [bytes(memoryview(f)) for f in encode(m, TOPIC)]
    _check_same(m, decode(frames, None, TOPIC))
    _check_same(m, decode(unpack_frames(pack_frames(frames)), type(m), TOPIC))


@FAST
@given(messages())
def test_json_round_trip_of_every_type(m):
    data = to_json(m)
    json.loads(data, parse_constant=lambda c: pytest.fail(f"non-standard JSON constant {c}"))
    back = from_json(type(m), data, TOPIC)
    _check_same(m, back)


@settings(max_examples=30, deadline=None)
@given(messages())
def test_json_form_matches_its_registered_schema(m):
    jsonschema = pytest.importorskip("jsonschema")
    jsonschema.validate(json.loads(to_json(m)), json_schema(type(m)))


def test_every_type_is_covered_and_fingerprints_differ():
    fps = {cls.fingerprint() for cls in MESSAGE_TYPES.values()}
    assert len(fps) == len(MESSAGE_TYPES) == 11


def _effectors(n=1, scale=float("nan"), source="s"):
    rng = np.random.default_rng(n)
    return EffectorFrame(seq=3, stamp=0.5, stamps=np.arange(n, dtype=float), positions=rng.normal(size=(n, 5, 3)),
                         valid=np.ones((n, 5), bool), confidence=np.ones((n, 5), np.float32),
                         flags=np.zeros((n, 5), np.uint8), scale=scale, source=source)


def test_small_messages_are_packed_and_images_are_not():
    small = encode(_effectors(), TOPIC)
    assert len(small) == 3 and small[1][:4] == MAGIC_PACKED
    back = decode(small, EffectorFrame, TOPIC)
    assert all(getattr(back, f.name).flags.aligned for f in back.array_fields())
    img = np.zeros((480, 640, 3), np.uint8)
    big = encode(StereoFrame(left=img, right=img), TOPIC)
    assert len(big) == 4 and big[1][:4] == MAGIC
    assert big[2] is img  # sent from the array's own memory, no copy


def test_header_cache_keeps_apart_what_json_keeps_apart():
    for scale in (0.0, -0.0, float("nan"), 1.0, float("inf")):
        back = decode(encode(_effectors(scale=scale), TOPIC), EffectorFrame, TOPIC)
        assert back.scale == scale or (math.isnan(scale) and math.isnan(back.scale))
        assert math.copysign(1, back.scale) == math.copysign(1, scale)
    # ints stay ints and bools stay bools in an int field
    with pytest.raises(MessageError, match="frame_index"):
        encode(StereoFrame(left=np.zeros((1, 1, 3), np.uint8), right=np.zeros((1, 1, 3), np.uint8),
                           frame_index=True), TOPIC)


def test_decoded_string_lists_are_each_their_own():
    m = JointFrame(names=["a", "b"], stamps=np.zeros(1), values=np.zeros((1, 15)), valid=np.ones((1, 15), bool),
                   flags=np.zeros((1, 15), np.uint8))
    frames = encode(m, TOPIC)
    one, two = decode(frames, JointFrame, TOPIC), decode(frames, JointFrame, TOPIC)
    one.names.append("c")
    assert two.names == ["a", "b"]


def test_numpy_scalars_are_accepted_for_scalar_fields():
    m = StereoFrame(left=np.zeros((1, 1, 3), np.uint8), right=np.zeros((1, 1, 3), np.uint8),
                    frame_index=np.int64(7), seq=0, stamp=np.float64(1.5))
    back = decode(encode(m, TOPIC), StereoFrame, TOPIC)
    assert back.frame_index == 7 and type(back.frame_index) is int and back.stamp == 1.5


# ---- what decode rejects, and how it says so ---------------------------------------------------

def _good():
    return [bytes(memoryview(f)) for f in encode(_effectors(2), TOPIC)]


def _unpacked(m=None):
    """The one-buffer-per-array form of a message (as big messages travel)."""
    m = m or _effectors(2)
    frames = encode(m, TOPIC)
    body = frames[1][20:]
    arrays_ = [np.ascontiguousarray(getattr(m, f.name)).tobytes() for f in m.array_fields()]
    return [frames[0], MAGIC + frames[1][4:20] + body] + arrays_


def _with_header(frames, edit):
    prefix, header = frames[1][:20], json.loads(frames[1][20:])
    edit(header)
    return [frames[0], prefix + json.dumps(header).encode()] + frames[2:]


@pytest.mark.parametrize("case, field", [
    ("wrong dtype", "positions"), ("wrong shape", "positions"), ("inconsistent N", "valid"),
    ("truncated buffer", "stamps"), ("wrong fingerprint", "fingerprint"), ("wrong type", "type"),
    ("unknown type", "type"), ("missing scalar", "scale"), ("text for a number", "scale"),
    ("bad magic", "header"), ("not JSON", "header"), ("deep JSON", "header"), ("bool not 0/1", "valid"),
    ("huge number", "scale"), ("missing frames", "arrays"), ("extra frames", "arrays"),
    ("negative dimension", "stamps"), ("type named twice", "type"),
])
def test_decode_rejects_bad_frames_naming_the_field(case, field):
    u = _unpacked()
    bad = {
        "wrong dtype": lambda: _with_header(u, lambda h: h["a"][1].__setitem__(0, "float32")),
        "wrong shape": lambda: _with_header(u, lambda h: h["a"][1].__setitem__(1, [2, 5, 4])),
        "inconsistent N": lambda: _with_header(u, lambda h: h["a"][2].__setitem__(1, [3, 5])),
        "truncated buffer": lambda: u[:2] + [u[2][:-1]] + u[3:],
        "wrong fingerprint": lambda: _with_header(u, lambda h: h.__setitem__("fp", "0" * 16)),
        "wrong type": lambda: encode(EndOfStream(), TOPIC)[:1] + [
            encode(JointFrame(stamps=np.zeros(0), values=np.zeros((0, 15)), valid=np.zeros((0, 15), bool),
                              flags=np.zeros((0, 15), np.uint8)), TOPIC)[1]] + encode(
            JointFrame(stamps=np.zeros(0), values=np.zeros((0, 15)), valid=np.zeros((0, 15), bool),
                       flags=np.zeros((0, 15), np.uint8)), TOPIC)[2:],
        "unknown type": lambda: _with_header(u, lambda h: h.__setitem__("t", "Nope")),
        "missing scalar": lambda: _with_header(u, lambda h: h["s"].pop("scale")),
        "text for a number": lambda: _with_header(u, lambda h: h["s"].__setitem__("scale", "1.0")),
        "bad magic": lambda: [u[0], b"XXXX" + u[1][4:]] + u[2:],
        "not JSON": lambda: [u[0], u[1][:20] + b"{not json"] + u[2:],
        "deep JSON": lambda: [u[0], u[1][:20] + b"[" * 30000 + b"]" * 30000] + u[2:],
        "bool not 0/1": lambda: u[:4] + [b"\x02" * 10] + u[5:],
        "huge number": lambda: [u[0], u[1][:20] + u[1][20:].replace(b'"scale":NaN', b'"scale":1' + b"0" * 400)] + u[2:],
        "missing frames": lambda: u[:-1],
        "extra frames": lambda: u + [b""],
        "negative dimension": lambda: _with_header(u, lambda h: h["a"][0].__setitem__(1, [-2])),
        "type named twice": lambda: [u[0], u[1][:20] + u[1][20:-1] + b',"t":"JointFrame"}'] + u[2:],
    }[case]()
    with pytest.raises(MessageError) as e:
        decode(bad, EffectorFrame, TOPIC)
    assert e.value.field == field, str(e.value)
    assert f"topic {TOPIC}" in str(e.value)


def test_decode_rejects_bad_packed_frames():
    good = _good()
    with pytest.raises(MessageError, match="packed arrays hold"):
        decode(good[:2] + [good[2][:-3]], EffectorFrame, TOPIC)
    with pytest.raises(MessageError, match="frame 0 names topic"):
        decode([b"other/topic\0"] + good[1:], EffectorFrame, TOPIC)
    with pytest.raises(MessageError, match="at least 2 frames"):
        decode(good[:1], EffectorFrame, TOPIC)
    with pytest.raises(MessageError, match="seq"):
        decode([good[0], good[1][:4] + struct.pack("<q", -1) + good[1][12:]] + good[2:], EffectorFrame, TOPIC)


@settings(max_examples=300, deadline=None)
@given(st.lists(st.binary(max_size=300), min_size=0, max_size=8), st.integers(0, 3))
def test_random_bytes_only_ever_raise_message_error(frames, keep):
    """Random frames, or a valid message with random frames in place of some of its own."""
    if keep:
        frames = _good()[:keep] + frames
    try:
        decode([TOPIC.encode() + b"\0"] + frames if not keep else frames, EffectorFrame, TOPIC)
    except MessageError:
        pass


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 10_000), st.integers(0, 255), st.sampled_from([0, 1, 2]))
def test_flipped_bytes_only_ever_raise_message_error(pos, value, which):
    frames = _good() if which < 2 else _unpacked()
    k = 1 if which == 0 else 2
    b = bytearray(frames[k])
    b[pos % len(b)] = value
    frames[k] = bytes(b)
    try:
        decode(frames, EffectorFrame, TOPIC)
    except MessageError:
        pass


def test_encode_rejects_what_does_not_fit_its_schema():
    m = _effectors(2)
    m.valid = np.ones((3, 5), bool)
    with pytest.raises(MessageError, match="dimension N"):
        encode(m, TOPIC)
    m = _effectors(1)
    m.positions = np.zeros((1, 5, 3), dtype=complex)
    with pytest.raises(MessageError, match="positions"):
        encode(m, TOPIC)
    with pytest.raises(MessageError, match="missing array"):
        EffectorFrame(stamps=np.zeros(1))


def test_from_json_rejects_bad_records():
    good = json.loads(to_json(_effectors(1)))
    for edit, field in ((lambda d: d.pop("positions"), "positions"),
                        (lambda d: d.__setitem__("positions", [[["x", 1, 2]] * 5]), "positions"),
                        (lambda d: d.__setitem__("valid", [[1, 0, 1, 1, 1]]), "valid"),
                        (lambda d: d.__setitem__("seq", -1), "seq"),
                        (lambda d: d.__setitem__("stamps", [[1.0]]), "stamps")):
        d = json.loads(json.dumps(good))
        edit(d)
        with pytest.raises(MessageError) as e:
            from_json(EffectorFrame, json.dumps(d).encode(), "log")
        assert e.value.field == field
    with pytest.raises(MessageError):
        from_json(EffectorFrame, b"[" * 100000, "log")


def test_unpack_frames_rejects_truncated_blobs():
    blob = pack_frames(_good())
    with pytest.raises(MessageError, match="truncated"):
        unpack_frames(blob[:-1])
    with pytest.raises(MessageError, match="truncated"):
        unpack_frames(b"\x01")
