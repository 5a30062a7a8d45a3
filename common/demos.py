"""Recorded demonstrations: a file of a teacher's flights for the learner to start from.

DQfD (Hester et al. 2018) pre-trains on demonstrations before it meets the environment.
A teacher actor feeds the learner's demonstration partition while training runs; a
demonstration file lets a run start with tens of thousands of them at once
(`oda demos record`, then `oda learner --demos FILE --pretrain-updates K`).

The file is safetensors (no pickle: it may come from another machine), holding one stream
of observation records exactly as an actor's chunks carry them (common/wire.py
`ExpChunk`): record i is a reset observation (`first`) or s' of the transition
(previous record, actions[i], rewards[i], terminated[i], truncated[i]). Metadata
(str → str) says what flew it: format, env, teacher, scene, reward, seeds, flights and
their successes. A DAgger file (`oda demos record --flown-by`) also holds `expert`: the
flights are a student's, its actions the ones it flew, and `expert[i]` the planner's
action in record i's state (what the student should have done there). `read_demos` checks every array before anything reaches a replay
buffer; a bad file is a DemoFileError naming the file and what is wrong.
"""

from __future__ import annotations

import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from common import wire

FORMAT = "oda-demos/1"
DTYPES = {  # array → dtype; frames may be uint8 (images) or float32 (vector observations)
    "frames": None,
    "vecs": np.float32,
    "first": np.bool_,
    "actions": np.int64,
    "rewards": np.float32,
    "terminated": np.bool_,
    "truncated": np.bool_,
}
FRAME_DTYPES = (np.uint8, np.float32)
OPTIONAL = {"expert": np.int64}  # DAgger files: the planner's label of each record, −1: none


class DemoFileError(ValueError):
    """A demonstration file that cannot be used; the message names the file and why."""


@dataclass(frozen=True)
class Demos:
    """One file's records (arrays as in `DTYPES`, all of length N) and its metadata."""

    arrays: dict[str, np.ndarray]
    meta: dict[str, str] = field(default_factory=dict)
    name: str = "demos"

    def __len__(self) -> int:
        return int(self.arrays["first"].shape[0])

    @property
    def transitions(self) -> int:
        return int((~self.arrays["first"]).sum())

    def check_for(self, frame_shape, frame_dtype: str, vec_dim: int, n_actions: int) -> None:
        """DemoFileError unless these records fit a run with this observation and actions:
        the learner's own check of a chunk (`ExpChunk.check_fits`), on the whole file."""
        (whole,) = self.chunks(actor=self.name, chunk_steps=len(self))
        try:
            whole.check_fits(frame_shape, frame_dtype, vec_dim, n_actions)
        except wire.WireError as exc:
            raise DemoFileError(f"{self.name}: {exc.detail}") from None

    def chunks(self, actor: str, chunk_steps: int = 1024) -> Iterator[wire.ExpChunk]:
        """The records as consecutive demonstration chunks of one stream named `actor`
        (seq 0, 1, ...), as a teacher actor would have sent them."""
        n, a = len(self), self.arrays
        incarnation = zlib.crc32(actor.encode())
        for seq, lo in enumerate(range(0, n, chunk_steps)):
            hi = min(lo + chunk_steps, n)
            yield wire.ExpChunk(
                actor=actor,
                seq=seq,
                policy_version=0,
                frames=a["frames"][lo:hi],
                vecs=a["vecs"][lo:hi],
                first=a["first"][lo:hi],
                actions=a["actions"][lo:hi],
                rewards=a["rewards"][lo:hi],
                terminated=a["terminated"][lo:hi],
                truncated=a["truncated"][lo:hi],
                incarnation=incarnation,
                demo=True,
                expert=a["expert"][lo:hi] if "expert" in a else None,
            )


def write_demos(path: str | Path, arrays: dict[str, np.ndarray], meta: dict[str, str]) -> Path:
    """Check the records and write them to `path` (atomically: a temp file, then rename)."""
    from safetensors.numpy import save_file

    path = Path(path)
    arrays = {k: np.ascontiguousarray(v) for k, v in arrays.items()}
    _check_arrays(arrays, str(path))
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    save_file(
        arrays,
        str(tmp),
        metadata={"format": FORMAT, **{k: str(v) for k, v in meta.items()}},
    )
    tmp.replace(path)
    return path


def read_meta(path: str | Path) -> dict[str, str]:
    """A demonstration file's metadata alone, without loading its records (DemoFileError
    if it is not one)."""
    from safetensors import safe_open

    label = str(path)
    try:
        with safe_open(label, framework="numpy") as f:
            meta = dict(f.metadata() or {})
    except Exception as exc:  # safetensors raises its own types for a malformed file
        raise DemoFileError(f"{label!r} is not a safetensors file: {exc}") from None
    return _checked_format(meta, label)


def read_demos(path: str | Path) -> Demos:
    """The checked records of a demonstration file (DemoFileError on any problem)."""
    from safetensors import safe_open

    path = Path(path)
    label = str(path)
    if not path.is_file():
        raise DemoFileError(f"demonstration file {label!r} does not exist")
    try:
        with safe_open(label, framework="numpy") as f:  # opened once: header and records
            meta = dict(f.metadata() or {})
            arrays = {k: f.get_tensor(k) for k in f.keys()}  # noqa: SIM118 (not a dict)
    except Exception as exc:  # safetensors raises its own types for a malformed file
        raise DemoFileError(f"{label!r} is not a safetensors file: {exc}") from None
    _checked_format(meta, label)
    _check_arrays(arrays, label)
    return Demos(arrays, meta, name=path.stem)


def _checked_format(meta: dict[str, str], label: str) -> dict[str, str]:
    if meta.get("format") != FORMAT:
        raise DemoFileError(
            f"{label!r}: format {meta.get('format')!r}, expected {FORMAT!r} "
            "(write one with `oda demos record`)"
        )
    return meta


def _check_arrays(arrays: dict[str, np.ndarray], label: str) -> None:
    missing = sorted(set(DTYPES) - set(arrays))
    extra = sorted(set(arrays) - set(DTYPES) - set(OPTIONAL))
    if missing or extra:
        raise DemoFileError(f"{label!r}: missing arrays {missing}, unknown arrays {extra}")
    n = arrays["first"].shape[0] if arrays["first"].ndim == 1 else -1
    if n < 1:
        raise DemoFileError(f"{label!r}: 'first' must be a non-empty 1-D array")
    for name, dtype in (DTYPES | {k: v for k, v in OPTIONAL.items() if k in arrays}).items():
        a = arrays[name]
        if a.shape[:1] != (n,):
            raise DemoFileError(f"{label!r}: {name!r} has {a.shape[:1]} records, 'first' {n}")
        if dtype is None:
            if a.dtype not in FRAME_DTYPES or a.ndim < 2:
                raise DemoFileError(f"{label!r}: 'frames' must be uint8 or float32 [N, ...]")
        elif a.dtype != dtype:
            raise DemoFileError(f"{label!r}: {name!r} is {a.dtype}, expected {np.dtype(dtype)}")
    if arrays["vecs"].ndim != 2:
        raise DemoFileError(f"{label!r}: 'vecs' must be [N, D]")
    if not arrays["first"][0]:
        raise DemoFileError(f"{label!r}: the first record must be a reset observation")
    if not np.isfinite(arrays["rewards"]).all() or not np.isfinite(arrays["vecs"]).all():
        raise DemoFileError(f"{label!r}: non-finite rewards or vectors")
