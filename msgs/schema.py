"""Message schemas: typed fields, the `Message` base class and the schema fingerprint.

A message type is a subclass of `Message` that lists its FIELDS. Array fields have a dtype and a
shape pattern whose entries are fixed sizes or dimension names ("N" = frames in a block, "H", "W"
image size); a name must take the same value in every field of one message. The fingerprint is a
hash of the canonical schema text (name, version, fields), so two processes that disagree on a
type find out at the first message, not by reading garbage.
"""
from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

SCALAR_KINDS = ("float", "int", "str", "bool", "strs")


@dataclass(frozen=True)
class ArrayField:
    name: str
    dtype: str
    shape: tuple  # ints (fixed) or str (named dimension)
    doc: str = ""
    # May be left out when building a message: then empty, its named dimensions as in the other
    # fields (N frames) or 0 (a field added to a type that older producers do not fill).
    optional: bool = False

    def canonical(self) -> list:
        return ["array", self.name, self.dtype, list(self.shape)]


@dataclass(frozen=True)
class ScalarField:
    name: str
    kind: str  # one of SCALAR_KINDS ("strs" = list of strings)
    default: Any = None
    doc: str = ""

    def __post_init__(self):
        if self.kind not in SCALAR_KINDS:
            raise ValueError(f"scalar field {self.name}: unknown kind {self.kind!r}")

    def canonical(self) -> list:
        return ["scalar", self.name, self.kind]


class MessageError(ValueError):
    """A message that does not match its schema; names the topic, seq and field."""

    def __init__(self, reason: str, topic: str = "?", seq: Any = "?", field: str = "-"):
        self.reason, self.topic, self.seq, self.field = reason, topic, seq, field
        super().__init__(f"topic {topic} seq {seq} field {field}: {reason}")


class Message:
    """Base of every message type: `seq`, `stamp` and the type's FIELDS as attributes."""

    TYPE: ClassVar[str] = "Message"
    VERSION: ClassVar[int] = 1
    FIELDS: ClassVar[tuple] = ()
    _fingerprint: ClassVar[str | None] = None

    def __init__(self, seq: int = 0, stamp: float = 0.0, **fields):
        self.seq = int(seq)
        self.stamp = float(stamp)
        names = {f.name for f in self.FIELDS}
        unknown = set(fields) - names
        if unknown:
            raise MessageError(f"unknown field(s) {sorted(unknown)} for {self.TYPE}")
        empty = []
        for f in self.FIELDS:
            if f.name in fields:
                setattr(self, f.name, fields[f.name])
            elif isinstance(f, ScalarField):
                setattr(self, f.name, list(f.default) if f.kind == "strs" and f.default else f.default)
            elif f.optional:
                empty.append(f)
            else:
                raise MessageError(f"missing array field for {self.TYPE}", field=f.name)
        if empty:
            dims = {}
            for f in self.array_fields():
                if f.name in fields:
                    for d, n in zip(f.shape, np.shape(fields[f.name])):
                        if isinstance(d, str):
                            dims.setdefault(d, n)
            for f in empty:
                setattr(self, f.name, np.zeros([dims.get(d, 0) if isinstance(d, str) else d for d in f.shape], f.dtype))

    @classmethod
    def canonical_schema(cls) -> str:
        return json.dumps([cls.TYPE, cls.VERSION, [f.canonical() for f in cls.FIELDS]], separators=(",", ":"))

    @classmethod
    def fingerprint(cls) -> str:
        fp = cls.__dict__.get("_fingerprint")
        if fp is None:
            fp = hashlib.sha256(cls.canonical_schema().encode()).hexdigest()[:16]
            cls._fingerprint = fp
        return fp

    @classmethod
    def array_fields(cls) -> tuple:
        return tuple(f for f in cls.FIELDS if isinstance(f, ArrayField))

    @classmethod
    def scalar_fields(cls) -> tuple:
        return tuple(f for f in cls.FIELDS if isinstance(f, ScalarField))

    def frames(self) -> int:
        """Frames carried (the length of the 'N' dimension), 1 for single-frame types."""
        cls = type(self)
        name = cls.__dict__.get("_n_field", False)
        if name is False:
            name = next((f.name for f in cls.array_fields() if f.shape and f.shape[0] == "N"), None)
            cls._n_field = name
        if name is None:
            return 1
        v = getattr(self, name)
        return v.shape[0] if type(v) is np.ndarray else int(np.shape(v)[0])

    def __repr__(self) -> str:
        parts = [f"seq={self.seq}", f"stamp={self.stamp:.6f}"]
        for f in self.FIELDS:
            v = getattr(self, f.name)
            if isinstance(f, ArrayField):
                a = np.asarray(v)
                parts.append(f"{f.name}=<{a.dtype}{list(a.shape)}>")
            else:
                parts.append(f"{f.name}={v!r}")
        return f"{self.TYPE}({', '.join(parts)})"

    def __eq__(self, other) -> bool:
        if type(self) is not type(other) or self.seq != other.seq:
            return False
        if not (self.stamp == other.stamp or (np.isnan(self.stamp) and np.isnan(other.stamp))):
            return False
        for f in self.FIELDS:
            a, b = getattr(self, f.name), getattr(other, f.name)
            if isinstance(f, ArrayField):
                if not np.array_equal(np.asarray(a), np.asarray(b), equal_nan=np.asarray(a).dtype.kind == "f"):
                    return False
            elif f.kind == "float":
                if not (a == b or (a is not None and b is not None and np.isnan(a) and np.isnan(b))):
                    return False
            elif a != b:
                return False
        return True

    __hash__ = None
