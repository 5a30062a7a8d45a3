"""What an actor saw, written down as it goes, so that a replay buffer can be checked against it.

With `ODA_AUDIT_DIR` set in an actor's environment (the soak and chaos benches set it; a
child inherits it, as `ODA_DELIVERY`), every chunk the actor builds is logged before it is
sent: one JSON line per chunk in `<dir>/<stream>-<incarnation hex>.jsonl`, with, per
record, the CRC-32 of its frame and of its vector, and its first flag, action, reward and
terminal flag. A chunk lost on the way is still in the log (the actor saw it); a killed
actor loses at most the line it was writing, and a partial last line is skipped when
read. Reading the logs back gives every window of `stack + 1` consecutive records an
actor flew (`windows`), which is what each transition in the replay must equal
(bench/stack_audit.py).
"""

from __future__ import annotations

import json
import os
import zlib
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from common.wire import ExpChunk

AUDIT_ENV = "ODA_AUDIT_DIR"

Window = (
    tuple  # (frame CRCs oldest → newest, vec CRC of s, vec CRC of s', action, reward, terminated)
)


def crc(a: np.ndarray) -> int:
    return zlib.crc32(np.ascontiguousarray(a).tobytes())


class AuditLog:
    """One stream's log: `write(chunk)` appends the chunk's records and flushes."""

    def __init__(self, directory: str | Path, stream: str, incarnation: int) -> None:
        Path(directory).mkdir(parents=True, exist_ok=True)
        self.path = Path(directory) / f"{stream}-{incarnation:016x}.jsonl"
        self._file = self.path.open("a", encoding="utf-8")

    @classmethod
    def from_env(cls, stream: str, incarnation: int) -> AuditLog | None:
        directory = os.environ.get(AUDIT_ENV)
        return cls(directory, stream, incarnation) if directory else None

    def write(self, chunk: ExpChunk) -> None:
        line = {
            "stream": chunk.actor,
            "incarnation": int(chunk.incarnation),
            "seq": int(chunk.seq),
            "frame_crc": [crc(f) for f in chunk.frames],
            "vec_crc": [crc(v) for v in chunk.vecs],
            "first": chunk.first.tolist(),
            "action": chunk.actions.tolist(),
            "reward": [float(r) for r in chunk.rewards],  # float32 → double: exact
            "terminated": chunk.terminated.tolist(),
        }
        self._file.write(json.dumps(line) + "\n")
        self._file.flush()

    def close(self) -> None:
        self._file.close()


def read_chunks(path: Path) -> list[dict]:
    """A log's chunks in seq order; a torn last line (a killed actor) is skipped."""
    chunks = []
    for line in path.read_text(encoding="utf-8").splitlines():
        try:
            chunks.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return sorted(chunks, key=lambda c: c["seq"])


def records(chunks: list[dict]) -> Iterator[tuple]:
    """The stream's records in order: (frame CRC, vec CRC, first, action, reward, terminated)."""
    for c in chunks:
        yield from zip(
            c["frame_crc"], c["vec_crc"], c["first"], c["action"], c["reward"], c["terminated"],
            strict=True,
        )  # fmt: skip


def windows(directory: str | Path, stack: int) -> set[Window]:
    """Every transition the logged actors flew, as the replay stores it: the frames of s
    and s′ (stack + 1 records, oldest first; before an episode's first record its frame is
    repeated, as the env's reset stack and the replay's chain are), the vectors of s and s′,
    and the action, reward and terminal flag of the step."""
    found: set[Window] = set()
    for path in sorted(Path(directory).glob("*.jsonl")):
        episode: list[int] = []  # frame CRCs of the episode so far
        prev_vec = None
        for frame, vec, first, action, reward, terminated in records(read_chunks(path)):
            if first:
                episode, prev_vec = [frame], vec
                continue
            if not episode:  # the log starts mid-episode (it cannot: chunks start at seq 0)
                prev_vec = vec
                continue
            episode.append(frame)
            back = episode[-(stack + 1) :]
            padded = [episode[0]] * (stack + 1 - len(back)) + back
            found.add((tuple(padded), prev_vec, vec, int(action), float(reward), bool(terminated)))
            prev_vec = vec
    return found
