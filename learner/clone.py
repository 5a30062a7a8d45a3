"""Behaviour cloning: the Q-network trained offline on demonstration files to pick the
demonstrator's action (docs/LEARNER.md "Cloning and DAgger").

The thesis network's outputs are read as logits of the action and trained by
cross-entropy on the records of `oda demos record` files: the planner's own action, or, in
a DAgger file (`--flown-by`), the planner's label of the state the student flew into
(Ross et al. 2011). The state of a transition is the four records before it within its
flight (the first frame repeated at a flight's start), as the actors' frame stack builds
it. The last `val_flights` flights of the last file are held out for the action accuracy
printed each epoch. The result is a greedy policy any actor or `oda eval` flies.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from common.demos import read_demos
from common.net_config import NetConfig, uav_net_config, with_map_memory
from common.qnet import build_qnet
from common.task import STACK
from common.weights import net_to_bytes

ALGOS = ("dqn", "dueling")  # the two network heads; the TD target plays no part here


class CloneError(ValueError):
    """Demonstration files that cannot be cloned together."""


@dataclass(frozen=True)
class CloneConfig:
    epochs: int = 12
    lr: float = 3e-4
    batch: int = 64
    algo: str = "dqn"
    val_flights: int = 50
    seed: int = 0


@dataclass
class CloneResult:
    net: torch.nn.Module
    net_config: NetConfig
    records: int
    transitions: int
    cpu_s: float = 0.0
    epochs: list[dict] = field(default_factory=list)

    def save(self, path: Path, algo: str, sources: list[str]) -> None:
        """The weights as safetensors (the net config in the header, as the learner writes
        them), and beside them `<path>.json`: the files, records, CPU and epochs."""
        meta = {"net": json.dumps(self.net_config.to_json()), "algo": algo}
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(net_to_bytes(self.net, meta))
        doc = {"demos": sources, "records": self.records, "transitions": self.transitions,
               "train_cpu_s": round(self.cpu_s, 1), "epochs": self.epochs}  # fmt: skip
        path.with_suffix(".json").write_text(json.dumps(doc, indent=1))


class _Records:
    """The files' records side by side: frames, vectors, labels and each transition's stack."""

    def __init__(self, paths: list[Path]) -> None:
        files = [read_demos(p) for p in paths]
        memories = {int(d.meta.get("memory", 0)) for d in files}
        if len(memories) != 1:
            raise CloneError(f"the files were recorded with different --memory: {sorted(memories)}")
        self.memory = memories.pop()
        self.frames = np.concatenate([d.arrays["frames"] for d in files])  # [N, H, W] uint8
        self.vecs = np.concatenate([d.arrays["vecs"] for d in files])
        first = np.concatenate([d.arrays["first"] for d in files])
        # the label: the demonstrator's action, or a DAgger file's planner label
        self.labels = np.concatenate([d.arrays.get("expert", d.arrays["actions"]) for d in files])
        self.flight = np.cumsum(first) - 1  # the flight each record belongs to
        self.idx = np.flatnonzero(~first)  # transitions: every record but a flight's first
        starts = np.flatnonzero(first)[self.flight]
        back = range(STACK, 0, -1)
        self.stacks = np.stack([np.maximum(self.idx - k, starts[self.idx]) for k in back], 1)
        self.records = len(first)

    def batch(self, rows: np.ndarray) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        s = self.stacks[rows]
        return (torch.from_numpy(self.frames[s]), torch.from_numpy(self.vecs[s[:, -1]]),
                torch.from_numpy(self.labels[self.idx[rows]]))  # fmt: skip


def clone(
    paths: list[Path],
    config: CloneConfig = CloneConfig(),
    on_epoch: Callable[[dict], None] | None = None,
) -> CloneResult:
    """Clone the demonstrations of `paths` into a fresh Q-network (one process thread count:
    the caller's)."""
    if config.algo not in ALGOS:
        raise CloneError(f"algo {config.algo!r}: one of {', '.join(ALGOS)}")
    data = _Records(paths)
    held_out = data.flight[data.idx] >= data.flight.max() + 1 - config.val_flights
    train_rows, val_rows = np.flatnonzero(~held_out), np.flatnonzero(held_out)
    if len(train_rows) < config.batch:
        raise CloneError(f"{len(train_rows)} transitions outside the {config.val_flights} held-out flights: fewer than a batch of {config.batch}")  # fmt: skip
    torch.manual_seed(config.seed)
    net_config = with_map_memory(uav_net_config(dueling=config.algo == "dueling"), data.memory)
    net = build_qnet(net_config)
    opt = torch.optim.Adam(net.parameters(), lr=config.lr)
    rng = np.random.default_rng(config.seed)
    result = CloneResult(net, net_config, data.records, len(data.idx))
    t0 = time.process_time()
    for epoch in range(config.epochs):
        net.train()
        losses = []
        order = rng.permutation(train_rows)
        for k in range(0, len(order) - config.batch + 1, config.batch):
            frames, vecs, labels = data.batch(np.sort(order[k : k + config.batch]))
            loss = torch.nn.functional.cross_entropy(net(frames, vecs), labels)
            opt.zero_grad()
            loss.backward()
            opt.step()
            losses.append(loss.item())
        row = {"epoch": epoch, "loss": float(np.mean(losses)), "val_accuracy": _accuracy(net, data, val_rows)}  # fmt: skip
        result.epochs.append(row)
        if on_epoch is not None:
            on_epoch(row)
    result.cpu_s = time.process_time() - t0
    net.eval()
    return result


def _accuracy(net: torch.nn.Module, data: _Records, rows: np.ndarray) -> float | None:
    """Share of the held-out transitions whose greedy action is the label."""
    if not len(rows):
        return None
    net.eval()
    hits = 0
    with torch.no_grad():
        for k in range(0, len(rows), 256):
            frames, vecs, labels = data.batch(rows[k : k + 256])
            hits += int((net(frames, vecs).argmax(1) == labels).sum())
    return hits / len(rows)
