"""The wire format (DESIGN.md "Wire format", TEAM.md "Shared contracts"): msgpack maps.

Every message is a frozen dataclass with `to_wire()` and `from_wire()`; `encode(msg)` gives
bytes, `decode(payload, Kind)` validates everything on the way in (size, msgpack, `v`,
`kind`, field types, array dtype/shape/size, finite numbers) and raises `WireError(reason)`
with a short, stable reason that receivers count in their `rejected` metrics. Arrays travel
as `{dtype, shape, data}` with raw little-endian bytes. Nothing is ever unpickled: msgpack
only builds maps, lists, strings, bytes and numbers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, ClassVar, TypeVar

import msgpack
import numpy as np

VERSION = 1
MAX_MESSAGE_BYTES = 64 * 1024 * 1024  # weights of a big net still fit; a chunk is ~0.1-1 MB
MAX_RECORDS = 4096  # records in one experience chunk
MAX_ARRAY_DIMS = 4

# The dtypes that may travel, by their wire name → little-endian numpy dtype.
DTYPES: dict[str, np.dtype] = {
    "uint8": np.dtype("u1"),
    "bool": np.dtype("?"),
    "int64": np.dtype("<i8"),
    "float32": np.dtype("<f4"),
}

# The stable reasons (the keys of every `rejected` counter).
REASONS = (
    "too_large",
    "not_msgpack",
    "not_a_map",
    "bad_version",
    "bad_kind",
    "missing_field",
    "bad_field",
    "bad_dtype",
    "bad_shape",
    "bad_size",
    "non_finite",
    "bad_value",
)


class WireError(ValueError):
    """A message that failed validation; `reason` is one of REASONS."""

    def __init__(self, reason: str, detail: str = "") -> None:
        assert reason in REASONS, reason
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason = reason
        self.detail = detail


# ---------------------------------------------------------------- arrays


def pack_array(a: np.ndarray) -> dict[str, Any]:
    """numpy array → `{dtype, shape, data}` with raw little-endian bytes."""
    arr = np.asarray(a)
    name = arr.dtype.name  # "float32" also for a big-endian float32
    if name not in DTYPES:
        raise ValueError(f"dtype {arr.dtype} cannot travel; one of {list(DTYPES)}")
    arr = np.ascontiguousarray(arr, dtype=DTYPES[name])
    return {"dtype": name, "shape": list(arr.shape), "data": arr.tobytes()}


def unpack_array(
    obj: Any,
    name: str,
    dtypes: tuple[str, ...],
    ndim: int | None = None,
    shape: tuple[int | None, ...] | None = None,
) -> np.ndarray:
    """`{dtype, shape, data}` → read-only numpy array, validated (None in `shape`: any)."""
    if not isinstance(obj, dict):
        raise WireError("bad_field", f"{name} is not an array map")
    dt, shp, data = obj.get("dtype"), obj.get("shape"), obj.get("data")
    if dt not in dtypes:
        raise WireError("bad_dtype", f"{name}: {dt!r}, expected one of {dtypes}")
    if (
        not isinstance(shp, list)
        or len(shp) > MAX_ARRAY_DIMS
        or not all(_is_int(s) and 0 <= s <= MAX_MESSAGE_BYTES for s in shp)
    ):
        raise WireError("bad_shape", f"{name}: {shp!r}")
    if ndim is not None and len(shp) != ndim:
        raise WireError("bad_shape", f"{name}: {len(shp)} dims, expected {ndim}")
    if shape is not None and (
        len(shp) != len(shape)
        or any(w is not None and w != s for s, w in zip(shp, shape, strict=False))
    ):
        raise WireError("bad_shape", f"{name}: {shp}, expected {list(shape)}")
    if not isinstance(data, bytes):
        raise WireError("bad_field", f"{name}.data is not bytes")
    dtype = DTYPES[dt]
    if math.prod(shp) * dtype.itemsize != len(data):
        raise WireError("bad_size", f"{name}: {len(data)} bytes for shape {shp} {dt}")
    arr = np.frombuffer(data, dtype=dtype).reshape(shp)
    if dtype.kind == "f" and not np.isfinite(arr).all():
        raise WireError("non_finite", name)
    return arr


# ---------------------------------------------------------------- fields


def _is_int(x: Any) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


def _field(d: dict, name: str) -> Any:
    if name not in d:
        raise WireError("missing_field", name)
    return d[name]


def _int(d: dict, name: str, lo: int = 0) -> int:
    x = _field(d, name)
    if not _is_int(x):
        raise WireError("bad_field", f"{name} is not an integer")
    if x < lo:
        raise WireError("bad_value", f"{name}={x} < {lo}")
    return x


def _float(d: dict, name: str) -> float:
    x = _field(d, name)
    if not isinstance(x, (int, float)) or isinstance(x, bool):
        raise WireError("bad_field", f"{name} is not a number")
    if not math.isfinite(x):
        raise WireError("non_finite", name)
    return float(x)


def _str(d: dict, name: str, max_len: int = 256) -> str:
    x = _field(d, name)
    if not isinstance(x, str) or len(x) > max_len:
        raise WireError("bad_field", f"{name} is not a short string")
    return x


def _bool(d: dict, name: str) -> bool:
    x = _field(d, name)
    if not isinstance(x, bool):
        raise WireError("bad_field", f"{name} is not a bool")
    return x


def _bytes(d: dict, name: str) -> bytes:
    x = _field(d, name)
    if not isinstance(x, bytes):
        raise WireError("bad_field", f"{name} is not bytes")
    return x


# ---------------------------------------------------------------- codec

M = TypeVar("M")


def encode(msg: Any) -> bytes:
    """A message dataclass → msgpack bytes (with `v` and `kind`)."""
    body = {"v": VERSION, "kind": msg.KIND, **msg.to_wire()}
    return msgpack.packb(body, use_bin_type=True)


def decode_map(payload: bytes | bytearray | memoryview) -> dict:
    """Bytes → the validated top-level map (size, msgpack, map, `v`); kind left to the caller."""
    raw = bytes(payload)
    if len(raw) > MAX_MESSAGE_BYTES:
        raise WireError("too_large", f"{len(raw)} bytes")
    try:
        d = msgpack.unpackb(raw, raw=False, strict_map_key=True, use_list=True)
    except Exception as exc:  # msgpack raises several types for garbage / truncation
        raise WireError("not_msgpack", type(exc).__name__) from None
    if not isinstance(d, dict):
        raise WireError("not_a_map", type(d).__name__)
    if d.get("v") != VERSION or isinstance(d.get("v"), bool):
        raise WireError("bad_version", repr(d.get("v"))[:40])
    return d


def decode(payload: bytes | bytearray | memoryview, *kinds: type[M]) -> M:
    """Bytes → one of the message classes `kinds`, fully validated, or WireError."""
    d = decode_map(payload)
    by_kind = {k.KIND: k for k in kinds}
    cls = by_kind.get(d.get("kind"))  # type: ignore[arg-type]
    if cls is None:
        raise WireError("bad_kind", f"{str(d.get('kind'))[:40]!r}, expected {list(by_kind)}")
    return cls.from_wire(d)


# ---------------------------------------------------------------- messages


@dataclass(frozen=True, eq=False)
class ExpChunk:
    """N consecutive observation records of one actor (TEAM.md "Experience chunk").

    Record i is an observation; `first[i]` marks a reset observation (no transition into
    it); otherwise record i is s' of (previous record, actions[i], rewards[i],
    terminated[i], truncated[i]). The previous record of record 0 is the last record of
    this actor's chunk `seq - 1`.
    """

    KIND: ClassVar[str] = "exp"
    actor: str
    seq: int
    policy_version: int
    frames: np.ndarray  # [N, *frame_shape] uint8 (depth / image) or float32 (vector obs)
    vecs: np.ndarray  # [N, vec_dim] float32, may be [N, 0]
    first: np.ndarray  # [N] bool
    actions: np.ndarray  # [N] int64
    rewards: np.ndarray  # [N] float32
    terminated: np.ndarray  # [N] bool
    truncated: np.ndarray  # [N] bool

    def __len__(self) -> int:
        return int(self.first.shape[0])

    def to_wire(self) -> dict:
        arrays = ("frames", "vecs", "first", "actions", "rewards", "terminated", "truncated")
        return {
            "actor": self.actor,
            "seq": int(self.seq),
            "policy_version": int(self.policy_version),
            **{a: pack_array(getattr(self, a)) for a in arrays},
        }

    @classmethod
    def from_wire(cls, d: dict) -> ExpChunk:
        first = unpack_array(_field(d, "first"), "first", ("bool",), ndim=1)
        n = first.shape[0]
        if not 1 <= n <= MAX_RECORDS:
            raise WireError("bad_shape", f"{n} records (1..{MAX_RECORDS})")
        frames = unpack_array(_field(d, "frames"), "frames", ("uint8", "float32"))
        if frames.ndim < 2 or frames.shape[0] != n:
            raise WireError("bad_shape", f"frames {list(frames.shape)} for {n} records")
        vecs = unpack_array(_field(d, "vecs"), "vecs", ("float32",), shape=(n, None))
        return cls(
            actor=_str(d, "actor"),
            seq=_int(d, "seq"),
            policy_version=_int(d, "policy_version"),
            frames=frames,
            vecs=vecs,
            first=first,
            actions=unpack_array(_field(d, "actions"), "actions", ("int64",), shape=(n,)),
            rewards=unpack_array(_field(d, "rewards"), "rewards", ("float32",), shape=(n,)),
            terminated=unpack_array(_field(d, "terminated"), "terminated", ("bool",), shape=(n,)),
            truncated=unpack_array(_field(d, "truncated"), "truncated", ("bool",), shape=(n,)),
        )


@dataclass(frozen=True)
class Episode:
    """A finished-episode summary (TEAM.md "Episode summary")."""

    KIND: ClassVar[str] = "episode"
    actor: str
    episode: int
    return_: float
    length: int
    event: str
    success: bool
    policy_version: int
    epsilon: float
    scene: str
    env_steps: int

    def to_wire(self) -> dict:
        d = {k: getattr(self, k) for k in self.__dataclass_fields__ if k != "return_"}
        return {**d, "return": float(self.return_)}

    @classmethod
    def from_wire(cls, d: dict) -> Episode:
        return cls(
            actor=_str(d, "actor"),
            episode=_int(d, "episode"),
            return_=_float(d, "return"),
            length=_int(d, "length"),
            event=_str(d, "event", 32),
            success=_bool(d, "success"),
            policy_version=_int(d, "policy_version"),
            epsilon=_float(d, "epsilon"),
            scene=_str(d, "scene", 64),
            env_steps=_int(d, "env_steps"),
        )

    def as_json(self) -> dict:
        """The summary as the episode log's JSON line (field names as on the wire)."""
        return self.to_wire()


@dataclass(frozen=True)
class Weights:
    """Q-network weights: safetensors bytes of the online net plus what rebuilds it."""

    KIND: ClassVar[str] = "weights"
    version: int
    algo: str
    net: dict = field(default_factory=dict)  # the net config (common/qnet.py)
    step: int = 0  # the learner's global training step (drives the ε schedule)
    data: bytes = b""

    def to_wire(self) -> dict:
        return {
            "version": int(self.version),
            "algo": self.algo,
            "net": self.net,
            "step": int(self.step),
            "data": self.data,
        }

    @classmethod
    def from_wire(cls, d: dict) -> Weights:
        net = _field(d, "net")
        if not isinstance(net, dict) or not all(isinstance(k, str) for k in net):
            raise WireError("bad_field", "net is not a map with string keys")
        return cls(
            version=_int(d, "version"),
            algo=_str(d, "algo", 64),
            net=net,
            step=_int(d, "step"),
            data=_bytes(d, "data"),
        )


@dataclass(frozen=True)
class Ack:
    """Credit-window acknowledgement: the learner has taken every chunk ≤ `seq` it got."""

    KIND: ClassVar[str] = "ack"
    actor: str
    seq: int

    def to_wire(self) -> dict:
        return {"actor": self.actor, "seq": int(self.seq)}

    @classmethod
    def from_wire(cls, d: dict) -> Ack:
        return cls(actor=_str(d, "actor"), seq=_int(d, "seq"))


DEPTH_FRAME_SHAPE = (120, 160)


@dataclass(frozen=True, eq=False)
class DepthRequest:
    KIND: ClassVar[str] = "depth_request"
    frame: np.ndarray  # [120, 160, 3] uint8 RGB

    def to_wire(self) -> dict:
        return {"frame": pack_array(self.frame)}

    @classmethod
    def from_wire(cls, d: dict) -> DepthRequest:
        shape = (*DEPTH_FRAME_SHAPE, 3)
        return cls(frame=unpack_array(_field(d, "frame"), "frame", ("uint8",), shape=shape))


@dataclass(frozen=True, eq=False)
class DepthReply:
    KIND: ClassVar[str] = "depth_reply"
    depth: np.ndarray  # [120, 160] float32 metres
    model_version: str
    queue_ms: float
    infer_ms: float

    def to_wire(self) -> dict:
        return {
            "depth": pack_array(np.asarray(self.depth, dtype=np.float32)),
            "model_version": self.model_version,
            "queue_ms": float(self.queue_ms),
            "infer_ms": float(self.infer_ms),
        }

    @classmethod
    def from_wire(cls, d: dict) -> DepthReply:
        return cls(
            depth=unpack_array(_field(d, "depth"), "depth", ("float32",), shape=DEPTH_FRAME_SHAPE),
            model_version=_str(d, "model_version"),
            queue_ms=_float(d, "queue_ms"),
            infer_ms=_float(d, "infer_ms"),
        )


DEPTH_ERRORS = ("overloaded", "bad_request", "internal")


@dataclass(frozen=True)
class DepthError:
    KIND: ClassVar[str] = "error"
    error: str  # one of DEPTH_ERRORS
    detail: str = ""

    def to_wire(self) -> dict:
        return {"error": self.error, "detail": self.detail[:1024]}

    @classmethod
    def from_wire(cls, d: dict) -> DepthError:
        err = _str(d, "error", 32)
        if err not in DEPTH_ERRORS:
            raise WireError("bad_value", f"error={err!r}")
        return cls(error=err, detail=_str(d, "detail", 1024))
