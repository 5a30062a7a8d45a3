"""Learner checkpoints: weights, target, optimiser, counters, ε schedule, RNG state and the
replay buffer itself, written atomically and off the hot path.

Layout of `runs/<run>/checkpoints/`:

    ckpt-000012000/           one checkpoint (the number: gradient updates)
      model.safetensors       online net θ (metadata: net config, algo, step, version)
      target.safetensors      target net θ⁻
      optimizer.safetensors   Adam moments; the param groups are in state.json
      rng.safetensors         torch RNG state
      state.json              counters, DQN config (ε schedule included), net config,
                              replay meta (incl. numpy RNG), optimiser param groups
      replay/<array>.npy      the replay buffer's arrays (np.save, loaded without pickle);
                              with the recipe also priorities.npy (the sum tree's leaves)
                              and demo.<array>.npy (the demonstration partition: hard
                              links to the last checkpoint's files while it is unchanged)
      manifest.json           size and SHA-256 of every file above, written last
    latest                    the name of the newest complete checkpoint

A checkpoint is written into `.tmp-<name>/` and renamed when complete, then `latest` is
replaced (tmp + rename), so a crash never leaves a half checkpoint that `--resume` picks.
And it proves itself (learner/manifest.py): `--resume` takes the newest checkpoint whose
files all match its manifest and that loads, so one torn or corrupted later (a bad disk,
a copy cut short) is named in one line and the one before it is used.
The learner thread only takes a cheap snapshot (weights bytes, optimiser tensors cloned,
replay meta); a background thread writes, reading the replay arrays live. Slots the ring
overwrites while it writes are excluded on load (`ReplayBuffer.settle_meta`).
"""

from __future__ import annotations

import json
import os
import shutil
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors.torch import load as st_load
from safetensors.torch import save as st_save

from common.weights import bytes_to_state_dict, net_to_bytes
from learner import manifest
from learner.dqn import DQNAgent
from learner.replay import ARRAY_NAMES, DEMO_PREFIX, PRIORITIES, ReplayBuffer

LATEST = "latest"


@dataclass(frozen=True)
class Snapshot:
    """Everything but the replay arrays, taken on the learner thread (cheap)."""

    name: str
    state: dict[str, Any]  # JSON-able: counters, configs, replay meta, optimiser groups
    model: bytes
    target: bytes
    optimizer: bytes
    rng: bytes


def weights_metadata(agent: DQNAgent, counters: dict[str, Any]) -> dict[str, str]:
    """What a weights file says of itself, so `oda eval` can load it alone."""
    meta = {"net": json.dumps(agent.net_config.to_json()), "algo": agent.config.algo}
    meta.update({k: str(v) for k, v in counters.items()})
    return meta


def take_snapshot(
    agent: DQNAgent, counters: dict[str, Any], replay: ReplayBuffer | None
) -> Snapshot:
    """Copy what changes under training now; the replay arrays are read later, live."""
    sd = agent.optimizer.state_dict()
    tensors = {
        f"{i}.{k}": v.detach().clone() for i, st in sd["state"].items() for k, v in st.items()
    }
    meta = weights_metadata(agent, {k: counters.get(k, 0) for k in ("step", "version", "updates")})
    state = {
        "created": time.time(),
        "counters": dict(counters),
        "dqn_config": agent.config.to_json(),
        "net_config": agent.net_config.to_json(),
        "optimizer_groups": sd["param_groups"],
        "replay": replay.state_meta() if replay is not None else None,
    }
    return Snapshot(
        name=f"ckpt-{agent.updates:09d}",
        state=state,
        model=net_to_bytes(agent.online, meta),
        target=net_to_bytes(agent.target),
        optimizer=st_save(tensors),
        rng=st_save({"torch": torch.get_rng_state()}),
    )


def write_checkpoint(
    root: Path, snap: Snapshot, replay: ReplayBuffer | None, keep: int = 2
) -> Path:
    """Write `snap` (+ the live replay arrays) under `root` atomically; keep the newest `keep`."""
    root.mkdir(parents=True, exist_ok=True)
    tmp, final = root / f".tmp-{snap.name}", root / snap.name
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    for fname, data in (
        ("model", snap.model),
        ("target", snap.target),
        ("optimizer", snap.optimizer),
        ("rng", snap.rng),
    ):
        (tmp / f"{fname}.safetensors").write_bytes(data)
    state = dict(snap.state)
    known: dict[str, dict] = {}  # manifest entries of files linked from the last checkpoint
    if replay is not None and state["replay"] is not None:
        (tmp / "replay").mkdir()
        same = _unchanged_demo_files(root, state["replay"])
        for name, arr in replay.state_arrays().items():
            rel = f"replay/{name}.npy"
            if rel in same and _link(root / same[rel][0] / rel, tmp / rel):
                known[rel] = same[rel][1]
            else:
                np.save(tmp / rel, arr, allow_pickle=False)
        demo_total = replay.demos.total if replay.demos is not None else None
        state["replay"] = ReplayBuffer.settle_meta(state["replay"], replay.total, demo_total)
    (tmp / "state.json").write_text(json.dumps(state, indent=1))
    manifest.write_manifest(tmp, known)  # last: it vouches for everything above
    shutil.rmtree(final, ignore_errors=True)
    os.rename(tmp, final)
    _replace_text(root / LATEST, snap.name)
    _prune(root, keep)
    return final


def _unchanged_demo_files(root: Path, meta: dict[str, Any]) -> dict[str, tuple[str, dict]]:
    """The demonstration partition's array files of the last checkpoint, when the partition
    has not changed since it was written (same count, floor and stream of ids; e.g. a run
    on `--demos` files alone): relative path → (its checkpoint, its manifest entry). Their
    priorities change under training, so they are always written again. A 95,000-record
    partition is 1.8 GB that need not be written and hashed at every checkpoint."""
    demo = meta.get("demo")
    prev = latest_checkpoint(root)
    if demo is None or prev is None:
        return {}
    try:
        prev_demo = json.loads((prev / "state.json").read_text())["replay"]["demo"]
        listed = json.loads((prev / manifest.MANIFEST).read_text())["files"]
    except (OSError, ValueError, KeyError, TypeError):
        return {}
    keys = ("total", "floor", "transitions_added")
    if not prev_demo or any(prev_demo.get(k) != demo.get(k) for k in keys):
        return {}
    return {
        rel: (prev.name, entry)
        for rel, entry in listed.items()
        if rel.startswith(f"replay/{DEMO_PREFIX}")
        and rel != f"replay/{DEMO_PREFIX}{PRIORITIES}.npy"
    }


def _link(src: Path, dst: Path) -> bool:
    """A hard link (no bytes copied); False where the file system refuses one."""
    try:
        os.link(src, dst)
        return True
    except OSError:
        return False


def _replace_text(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def _prune(root: Path, keep: int) -> None:
    done = sorted(p for p in root.glob("ckpt-*") if p.is_dir())
    for old in done[:-keep] if keep > 0 else []:
        shutil.rmtree(old, ignore_errors=True)


def latest_checkpoint(root: Path) -> Path | None:
    """The newest complete checkpoint under `root` (by `latest`, else the highest name)."""
    marker = root / LATEST
    if marker.is_file():
        path = root / marker.read_text().strip()
        if (path / "state.json").is_file():
            return path
    done = sorted(p for p in root.glob("ckpt-*") if (p / "state.json").is_file())
    return done[-1] if done else None


def newest_first(root: Path) -> list[Path]:
    """The complete checkpoints under `root`, `latest`'s first, then by name, newest first."""
    done = sorted((p for p in root.glob("ckpt-*") if p.is_dir()), reverse=True)
    marker = root / LATEST
    named = root / marker.read_text().strip() if marker.is_file() else None
    return sorted(done, key=lambda p: p != named)  # stable: the rest keep their order


def load_sound_checkpoint(
    root: Path, with_replay: bool = True
) -> tuple[Loaded | None, list[tuple[Path, str]]]:
    """The newest checkpoint that matches its manifest and loads, and the newer ones passed
    over with why. (One written before manifests existed is loaded unverified.)"""
    skipped: list[tuple[Path, str]] = []
    for path in newest_first(root):
        has_manifest = (path / manifest.MANIFEST).is_file()
        problem = manifest.check(path) if has_manifest else None
        if problem is None:
            try:
                return load_checkpoint(path, with_replay), skipped
            except (OSError, ValueError, KeyError, TypeError) as exc:
                problem = f"does not load ({type(exc).__name__}: {exc})"
        skipped.append((path, problem))
    return None, skipped


@dataclass
class Loaded:
    """A checkpoint read back: state.json, tensors, and the rebuilt replay buffer."""

    path: Path
    state: dict[str, Any]
    model: dict[str, torch.Tensor]
    target: dict[str, torch.Tensor]
    optimizer: dict[str, torch.Tensor]
    torch_rng: torch.Tensor
    replay: ReplayBuffer | None = field(default=None)


def load_checkpoint(path: Path, with_replay: bool = True) -> Loaded:
    """Read a checkpoint directory (safetensors, JSON and .npy only; nothing unpickled)."""
    state = json.loads((path / "state.json").read_text())
    replay = None
    if with_replay and state.get("replay") is not None:
        # memory-mapped: copied straight into the new buffer, never held twice
        arrays = {
            f.name[: -len(".npy")]: np.load(f, mmap_mode="r", allow_pickle=False)
            for f in (path / "replay").glob("*.npy")
        }
        missing = [n for n in ARRAY_NAMES if n not in arrays]
        if missing:
            raise FileNotFoundError(f"{path}/replay lacks {', '.join(missing)}")
        replay = ReplayBuffer.from_state(state["replay"], arrays)
    return Loaded(
        path=path,
        state=state,
        model=bytes_to_state_dict((path / "model.safetensors").read_bytes()),
        target=bytes_to_state_dict((path / "target.safetensors").read_bytes()),
        optimizer=st_load((path / "optimizer.safetensors").read_bytes()),
        torch_rng=st_load((path / "rng.safetensors").read_bytes())["torch"],
        replay=replay,
    )


def restore_agent(agent: DQNAgent, loaded: Loaded) -> None:
    """Load θ, θ⁻, Adam state, the update counter and the torch RNG into `agent`."""
    agent.online.load_state_dict(loaded.model)  # copies onto the agent's device
    agent.target.load_state_dict(loaded.target)
    per_param: dict[int, dict[str, torch.Tensor]] = {}
    for key, tensor in loaded.optimizer.items():
        idx, name = key.split(".", 1)
        per_param.setdefault(int(idx), {})[name] = tensor
    agent.optimizer.load_state_dict(
        {"state": per_param, "param_groups": loaded.state["optimizer_groups"]}
    )
    agent.updates = int(loaded.state["counters"].get("updates", 0))
    torch.set_rng_state(loaded.torch_rng)


class CheckpointWriter:
    """Writes checkpoints on one background thread; a request while busy is skipped."""

    def __init__(self, root: Path, keep: int = 2) -> None:
        self.root, self.keep = Path(root), keep
        self._thread: threading.Thread | None = None
        self.last_path: Path | None = None
        self.last_error: str | None = None
        self.last_seconds = 0.0
        self.written = 0

    @property
    def busy(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def submit(self, snap: Snapshot, replay: ReplayBuffer | None) -> bool:
        """Start writing `snap` in the background; False (nothing done) if still busy."""
        if self.busy:
            return False
        self._thread = threading.Thread(
            target=self._write, args=(snap, replay), name="checkpoint", daemon=True
        )
        self._thread.start()
        return True

    def _write(self, snap: Snapshot, replay: ReplayBuffer | None) -> None:
        t0 = time.perf_counter()
        try:
            self.last_path = write_checkpoint(self.root, snap, replay, self.keep)
            self.written += 1
            self.last_error = None
        except OSError as exc:  # a full disk must not kill the learner; it is reported
            self.last_error = f"{type(exc).__name__}: {exc}"
        self.last_seconds = time.perf_counter() - t0

    def wait(self, timeout: float | None = None) -> None:
        """Block until the write in progress (if any) is done."""
        if self._thread is not None:
            self._thread.join(timeout)
