"""The wire format (DESIGN.md "Wire format", TEAM.md "Shared contracts"): the messages.

Every message is a frozen dataclass with `to_wire()` and `from_wire()`; `encode(msg)` gives
bytes and `decode(payload, Kind, ...)` validates everything on the way in, raising
`WireError(reason)` (common/wire_codec.py). Arrays travel as `{dtype, shape, data}` with raw
little-endian bytes, or as PNG / JPEG images where a message allows it (experience frames:
PNG; depth requests: JPEG or PNG); nothing is ever unpickled.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import ClassVar

import numpy as np

from common.depth_codec import dequantize, quantize
from common.image_codec import JPEG, PNG
from common.task import FRAME_SHAPE
from common.wire_codec import (
    DTYPES,
    MAX_MESSAGE_BYTES,
    MAX_RECORDS,
    REASONS,
    VERSION,
    WireError,
    bool_field,
    bytes_field,
    decode,
    decode_map,
    encode,
    field_of,
    float_field,
    int_field,
    pack_array,
    str_field,
    unpack_array,
)

__all__ = [
    "DEPTH_ERRORS",
    "DEPTH_FRAME_SHAPE",
    "DEPTH_REPLY_DTYPES",
    "DTYPES",
    "MAX_MESSAGE_BYTES",
    "MAX_RECORDS",
    "REASONS",
    "VERSION",
    "Ack",
    "DepthError",
    "DepthReply",
    "DepthRequest",
    "Episode",
    "ExpChunk",
    "Weights",
    "WireError",
    "decode",
    "decode_map",
    "encode",
    "pack_array",
    "unpack_array",
]


@dataclass(frozen=True, eq=False)
class ExpChunk:
    """N consecutive observation records of one actor (TEAM.md "Experience chunk").

    Record i is an observation; `first[i]` marks a reset observation (no transition into
    it); otherwise record i is s' of (previous record, actions[i], rewards[i],
    terminated[i], truncated[i]). The previous record of record 0 is the last record of
    this actor's chunk `seq - 1` of the same `incarnation` (a number the actor draws once
    per start: a restarted actor under the same name is a new stream, its seq from 0).
    `demo` marks a chunk of demonstrations (DQfD): the learner keeps them apart.
    `expert` (optional) labels student records for DAgger: `expert[i]` is the action a
    teacher would have taken in the state where the student took `actions[i]`; −1 where
    no label was asked for.
    `frame_codec` "png" sends uint8 frames as lossless PNG images (the wire's `frames` map
    says `codec: png`); a decoded chunk holds the same uint8 frames either way.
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
    incarnation: int = 0  # uint64, drawn per actor start (required on the wire)
    demo: bool = False  # a demonstration (a teacher flew it); absent on the wire: False
    frame_codec: str | None = None  # "png": frames travel as PNG images; None: raw bytes
    expert: np.ndarray | None = None  # [N] int64 DAgger labels, −1 none; absent: no labels

    def __len__(self) -> int:
        return int(self.first.shape[0])

    def to_wire(self) -> dict:
        arrays = ("vecs", "first", "actions", "rewards", "terminated", "truncated")
        return {
            "frames": pack_array(self.frames, self.frame_codec, stack=True)
            if self.frame_codec
            else pack_array(self.frames),
            "actor": self.actor,
            "seq": int(self.seq),
            "policy_version": int(self.policy_version),
            "incarnation": int(self.incarnation),
            **({"demo": True} if self.demo else {}),
            **({} if self.expert is None else {"expert": pack_array(self.expert)}),
            **{a: pack_array(getattr(self, a)) for a in arrays},
        }

    def check_fits(
        self, frame_shape: tuple[int, ...], frame_dtype: str, vec_dim: int, n_actions: int
    ) -> None:
        """WireError unless these records fit a run with this observation and action count
        (a well-formed chunk may still belong to another env)."""
        if self.frames.shape[1:] != tuple(frame_shape) or self.frames.dtype.name != frame_dtype:
            raise WireError(
                "bad_shape",
                f"frames {self.frames.dtype.name}{list(self.frames.shape[1:])}, "
                f"the run expects {frame_dtype}{list(frame_shape)}",
            )
        if self.vecs.shape[1] != vec_dim:
            raise WireError(
                "bad_shape", f"vecs width {self.vecs.shape[1]}, the run expects {vec_dim}"
            )
        acts = self.actions[~self.first]
        if len(acts) and (acts.min() < 0 or acts.max() >= n_actions):
            raise WireError("bad_value", f"action outside 0..{n_actions - 1}")
        labels = self.expert
        if labels is not None and len(labels) and (labels.min() < -1 or labels.max() >= n_actions):
            raise WireError("bad_value", f"expert label outside -1..{n_actions - 1}")

    @classmethod
    def from_wire(cls, d: dict) -> ExpChunk:
        first = unpack_array(field_of(d, "first"), "first", ("bool",), ndim=1)
        n = first.shape[0]
        if not 1 <= n <= MAX_RECORDS:
            raise WireError("bad_shape", f"{n} records (1..{MAX_RECORDS})")
        # PNG only: lossless, so the replay buffer holds exactly the actor's frames
        frames = unpack_array(field_of(d, "frames"), "frames", ("uint8", "float32"), codecs=(PNG,))
        if frames.ndim < 2 or frames.shape[0] != n:
            raise WireError("bad_shape", f"frames {list(frames.shape)} for {n} records")
        vecs = unpack_array(field_of(d, "vecs"), "vecs", ("float32",), shape=(n, None))
        return cls(
            actor=str_field(d, "actor"),
            seq=int_field(d, "seq"),
            policy_version=int_field(d, "policy_version"),
            frames=frames,
            vecs=vecs,
            first=first,
            actions=unpack_array(field_of(d, "actions"), "actions", ("int64",), shape=(n,)),
            rewards=unpack_array(field_of(d, "rewards"), "rewards", ("float32",), shape=(n,)),
            terminated=unpack_array(field_of(d, "terminated"), "terminated", ("bool",), shape=(n,)),
            truncated=unpack_array(field_of(d, "truncated"), "truncated", ("bool",), shape=(n,)),
            # optional (v1 senders before it: 0); msgpack ints end at uint64
            incarnation=int_field(d, "incarnation"),
            demo=bool_field(d, "demo") if "demo" in d else False,  # optional: absent = False
            frame_codec=d["frames"].get("codec"),
            expert=unpack_array(d["expert"], "expert", ("int64",), shape=(n,))
            if "expert" in d  # optional: absent = no labels
            else None,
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
    demo: bool = False  # a teacher's flight (a demonstration); absent on the wire: False

    def to_wire(self) -> dict:
        skip = ("return_", "demo")
        d = {f.name: getattr(self, f.name) for f in fields(self) if f.name not in skip}
        return {**d, "return": float(self.return_), **({"demo": True} if self.demo else {})}

    @classmethod
    def from_wire(cls, d: dict) -> Episode:
        return cls(
            actor=str_field(d, "actor"),
            episode=int_field(d, "episode"),
            return_=float_field(d, "return"),
            length=int_field(d, "length"),
            event=str_field(d, "event", 32),
            success=bool_field(d, "success"),
            policy_version=int_field(d, "policy_version"),
            epsilon=float_field(d, "epsilon"),
            scene=str_field(d, "scene", 64),
            env_steps=int_field(d, "env_steps"),
            demo=bool_field(d, "demo") if "demo" in d else False,
        )

    def as_json(self) -> dict:
        """The summary as the episode log's JSON line: the wire map, `v` and `kind` included."""
        return {"v": VERSION, "kind": self.KIND, **self.to_wire()}


@dataclass(frozen=True)
class Weights:
    """Q-network weights: safetensors bytes of the online net plus what rebuilds it."""

    KIND: ClassVar[str] = "weights"
    version: int
    algo: str
    net: dict = field(default_factory=dict)  # the net config (common/qnet.py)
    step: int = 0  # the learner's global training step (drives the ε schedule)
    data: bytes = b""
    epoch: int = 0  # the sending learner's start (ms); with `sig` only (common/signing.py)
    sig: bytes = b""  # Ed25519 signature of common/signing.py's signed bytes; b"": unsigned

    def to_wire(self) -> dict:
        return {
            "version": int(self.version),
            "algo": self.algo,
            "net": self.net,
            "step": int(self.step),
            "data": self.data,
            **({"epoch": int(self.epoch), "sig": self.sig} if self.sig else {}),
        }

    @classmethod
    def from_wire(cls, d: dict) -> Weights:
        net = field_of(d, "net")
        if not isinstance(net, dict) or not all(isinstance(k, str) for k in net):
            raise WireError("bad_field", "net is not a map with string keys")
        return cls(
            version=int_field(d, "version"),
            algo=str_field(d, "algo", 64),
            net=net,
            step=int_field(d, "step"),
            data=bytes_field(d, "data"),
            epoch=int_field(d, "epoch") if "epoch" in d else 0,
            sig=bytes_field(d, "sig") if "sig" in d else b"",
        )


@dataclass(frozen=True)
class Ack:
    """Credit-window acknowledgement: the learner has *received* every chunk ≤ `seq` of the
    actor's current stream (received, not yet trained on: issue 18 — an ack that waited for
    training made a slow learner look like a lossy network).

    `credit` is how many chunks beyond `seq` the actor may have in flight: the learner's staging room for it. 0 tells
    the actor to hold its chunks (and, its backlog at a bound, to pace its env loop); None
    (absent on the wire) means no limit but the actor's own window: the fixed delivery
    that bench/bench_up.py keeps for comparison.
    """

    KIND: ClassVar[str] = "ack"
    MAX_CREDIT: ClassVar[int] = 1 << 16
    actor: str
    seq: int
    credit: int | None = None

    def to_wire(self) -> dict:
        d = {"actor": self.actor, "seq": int(self.seq)}
        if self.credit is not None:
            d["credit"] = int(self.credit)
        return d

    @classmethod
    def from_wire(cls, d: dict) -> Ack:
        credit = int_field(d, "credit") if d.get("credit") is not None else None
        if credit is not None and credit > cls.MAX_CREDIT:
            raise WireError("bad_value", f"credit={credit} > {cls.MAX_CREDIT}")
        return cls(actor=str_field(d, "actor"), seq=int_field(d, "seq"), credit=credit)


DEPTH_FRAME_SHAPE = FRAME_SHAPE  # a camera frame (common/task.py)


DEPTH_REPLY_DTYPES = ("float32", "float16", "uint8")  # metres, metres, depth_codec's code


@dataclass(frozen=True, eq=False)
class DepthRequest:
    """One RGB frame to the depth service, raw or as a JPEG / PNG image (`codec`), and the
    form the client wants the depth back in (`reply_dtype`, one of DEPTH_REPLY_DTYPES)."""

    KIND: ClassVar[str] = "depth_request"
    frame: np.ndarray  # [120, 160, 3] uint8 RGB (decoded, on the receiving side)
    codec: str | None = None  # None: raw bytes; "jpeg" or "png"
    quality: int = 90  # JPEG's quality, 1..100 (the sender's choice; not on the wire)
    reply_dtype: str = "float32"  # optional on the wire: absent = float32 (old clients)

    def to_wire(self) -> dict:
        d: dict = {"frame": pack_array(self.frame, self.codec, self.quality)}
        if self.reply_dtype != "float32":
            d["reply_dtype"] = self.reply_dtype
        return d

    @classmethod
    def from_wire(cls, d: dict) -> DepthRequest:
        shape = (*DEPTH_FRAME_SHAPE, 3)
        obj = field_of(d, "frame")
        frame = unpack_array(obj, "frame", ("uint8",), shape=shape, codecs=(JPEG, PNG))
        reply_dtype = str_field(d, "reply_dtype", 16) if "reply_dtype" in d else "float32"
        if reply_dtype not in DEPTH_REPLY_DTYPES:
            raise WireError("bad_value", f"reply_dtype={reply_dtype!r}: {DEPTH_REPLY_DTYPES}")
        return cls(frame=frame, codec=obj.get("codec"), reply_dtype=reply_dtype)


@dataclass(frozen=True, eq=False)
class DepthReply:
    """The depth of one request's frame: float32 or float16 metres, or the uint8 inverse
    depth code (common/depth_codec.py) that actors store, as the request asked."""

    KIND: ClassVar[str] = "depth_reply"
    depth: np.ndarray  # [120, 160] float32 / float16 metres, or uint8 code
    model_version: str
    queue_ms: float
    infer_ms: float

    @classmethod
    def of(cls, depth_m: np.ndarray, reply_dtype: str, model_version: str, queue_ms, infer_ms):
        """A reply carrying float32 metres `depth_m` in the form `reply_dtype`."""
        if reply_dtype == "uint8":
            depth = quantize(depth_m)
        else:
            depth = np.asarray(depth_m, dtype=reply_dtype)
        return cls(depth, model_version, queue_ms, infer_ms)

    def metres(self) -> np.ndarray:
        """The depth as float32 metres (a uint8 code through `dequantize`)."""
        if self.depth.dtype == np.uint8:
            return dequantize(self.depth)
        return np.asarray(self.depth, dtype=np.float32)

    def code(self) -> np.ndarray:
        """The depth as the actors' uint8 code (metres through `quantize`)."""
        return self.depth if self.depth.dtype == np.uint8 else quantize(self.depth)

    def to_wire(self) -> dict:
        depth = np.asarray(self.depth)
        if depth.dtype.name not in DEPTH_REPLY_DTYPES:
            depth = depth.astype(np.float32)
        return {
            "depth": pack_array(depth),
            "model_version": self.model_version,
            "queue_ms": float(self.queue_ms),
            "infer_ms": float(self.infer_ms),
        }

    @classmethod
    def from_wire(cls, d: dict) -> DepthReply:
        return cls(
            depth=unpack_array(
                field_of(d, "depth"), "depth", DEPTH_REPLY_DTYPES, shape=DEPTH_FRAME_SHAPE
            ),
            model_version=str_field(d, "model_version"),
            queue_ms=float_field(d, "queue_ms"),
            infer_ms=float_field(d, "infer_ms"),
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
        err = str_field(d, "error", 32)
        if err not in DEPTH_ERRORS:
            raise WireError("bad_value", f"error={err!r}")
        return cls(error=err, detail=str_field(d, "detail", 1024))
