"""The wire codec under the messages of common/wire.py: msgpack, arrays, field checks.

`encode(msg)` gives msgpack bytes with `v` and `kind`; `decode(payload, Kind, ...)`
validates size, msgpack, `v` and `kind`, then the message class checks its fields with the
helpers here (types, array dtype/shape/size, finite numbers). Every failure is a
`WireError(reason)` with a short, stable reason that receivers count in their `rejected`
metrics. Arrays travel as `{dtype, shape, data}` with raw little-endian bytes, or, where a
receiver allows it, as `{dtype, shape, codec, data}` with uint8 images in PNG or JPEG
(common/image_codec.py): `data` is then one image of `shape`, or a list of `shape[0]`
images of `shape[1:]` (a stack of frames). Nothing is ever unpickled: msgpack only builds
maps, lists, strings, bytes and numbers.
"""

from __future__ import annotations

import math
from typing import Any, TypeVar

import msgpack
import numpy as np

from common import image_codec

VERSION = 1
MAX_MESSAGE_BYTES = 64 * 1024 * 1024  # weights of a big net still fit; a chunk is ~0.1-1 MB
MAX_RECORDS = 4096  # records in one experience chunk
MAX_ARRAY_DIMS = 4

# The dtypes that may travel, by their wire name → little-endian numpy dtype.
DTYPES: dict[str, np.dtype] = {
    "uint8": np.dtype("u1"),
    "bool": np.dtype("?"),
    "int64": np.dtype("<i8"),
    "float16": np.dtype("<f2"),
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
    "bad_codec",  # an image codec this field does not allow (JPEG in experience, say)
    "bad_image",  # image bytes that are not the declared shape, or do not decode
)


class WireError(ValueError):
    """A message that failed validation; `reason` is one of REASONS."""

    def __init__(self, reason: str, detail: str = "") -> None:
        assert reason in REASONS, reason
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason = reason
        self.detail = detail


# ---------------------------------------------------------------- arrays


def pack_array(
    a: np.ndarray, codec: str | None = None, quality: int = 90, stack: bool = False
) -> dict[str, Any]:
    """numpy array → `{dtype, shape, data}` with raw little-endian bytes; with `codec`
    (png, jpeg: uint8 only), `{dtype, shape, codec, data}`: one image ([H, W] or [H, W, 3]),
    or with `stack` a list of the images along axis 0. `quality`: JPEG's, 1..100."""
    arr = np.asarray(a)
    name = arr.dtype.name  # "float32" also for a big-endian float32
    if name not in DTYPES:
        raise ValueError(f"dtype {arr.dtype} cannot travel; one of {list(DTYPES)}")
    arr = np.ascontiguousarray(arr, dtype=DTYPES[name])
    if codec is None:
        return {"dtype": name, "shape": list(arr.shape), "data": arr.tobytes()}
    data: bytes | list[bytes] = (
        [image_codec.encode(img, codec, quality) for img in arr]
        if stack
        else image_codec.encode(arr, codec, quality)
    )
    return {"dtype": name, "shape": list(arr.shape), "codec": codec, "data": data}


def unpack_array(
    obj: Any,
    name: str,
    dtypes: tuple[str, ...],
    ndim: int | None = None,
    shape: tuple[int | None, ...] | None = None,
    codecs: tuple[str, ...] = (),
) -> np.ndarray:
    """`{dtype, shape, data}` → read-only numpy array, validated (None in `shape`: any);
    `codecs`: the image codecs this field accepts besides raw bytes (none by default)."""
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
    if "codec" in obj:
        return _unpack_images(obj["codec"], dt, shp, data, name, codecs)
    if not isinstance(data, bytes):
        raise WireError("bad_field", f"{name}.data is not bytes")
    dtype = DTYPES[dt]
    if math.prod(shp) * dtype.itemsize != len(data):
        raise WireError("bad_size", f"{name}: {len(data)} bytes for shape {shp} {dt}")
    arr = np.frombuffer(data, dtype=dtype).reshape(shp)
    if dtype.kind == "f" and not np.isfinite(arr).all():
        raise WireError("non_finite", name)
    return arr


def _unpack_images(codec: Any, dt: str, shp: list[int], data: Any, name: str, codecs) -> np.ndarray:
    """An image-coded array: the codec allowed here, then each image decoded to its shape."""
    if codec not in codecs:
        allowed = ", ".join(codecs) if codecs else "none"
        raise WireError("bad_codec", f"{name}: codec {str(codec)[:20]!r} (allowed: {allowed})")
    if dt != "uint8":
        raise WireError("bad_dtype", f"{name}: {codec} images are uint8, not {dt}")
    if math.prod(shp) > MAX_MESSAGE_BYTES:  # decoded, it must fit what raw bytes could carry
        raise WireError("bad_size", f"{name}: {shp} decodes to more than {MAX_MESSAGE_BYTES} B")
    try:
        if isinstance(data, bytes):
            return image_codec.decode(data, codec, tuple(shp))
        if not isinstance(data, list) or not shp or len(data) != shp[0]:
            raise WireError("bad_size", f"{name}: {codec} data is not {shp[:1]} images")
        if not all(isinstance(x, bytes) for x in data):
            raise WireError("bad_field", f"{name}: {codec} images are not bytes")
        out = np.empty(shp, np.uint8)
        for i, img in enumerate(data):
            out[i] = image_codec.decode(img, codec, tuple(shp[1:]))
        return out
    except image_codec.ImageError as exc:
        raise WireError("bad_image", f"{name}: {exc}") from None


# ---------------------------------------------------------------- fields


def _is_int(x: Any) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


def field_of(d: dict, name: str) -> Any:
    if name not in d:
        raise WireError("missing_field", name)
    return d[name]


def int_field(d: dict, name: str, lo: int = 0) -> int:
    x = field_of(d, name)
    if not _is_int(x):
        raise WireError("bad_field", f"{name} is not an integer")
    if x < lo:
        raise WireError("bad_value", f"{name}={x} < {lo}")
    return x


def float_field(d: dict, name: str) -> float:
    x = field_of(d, name)
    if not isinstance(x, (int, float)) or isinstance(x, bool):
        raise WireError("bad_field", f"{name} is not a number")
    if not math.isfinite(x):
        raise WireError("non_finite", name)
    return float(x)


def str_field(d: dict, name: str, max_len: int = 256) -> str:
    x = field_of(d, name)
    if not isinstance(x, str) or len(x) > max_len:
        raise WireError("bad_field", f"{name} is not a short string")
    return x


def bool_field(d: dict, name: str) -> bool:
    x = field_of(d, name)
    if not isinstance(x, bool):
        raise WireError("bad_field", f"{name} is not a bool")
    return x


def bytes_field(d: dict, name: str) -> bytes:
    x = field_of(d, name)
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
