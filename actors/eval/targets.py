"""What `oda eval` can fly: baseline names, weights files and run folders → policies.

- `random`, `apf` — the baselines (a uniform random policy; the env engineer's reactive
  artificial-potential-field policy from `actors.sim.baselines`, working from depth alone);
- a `.safetensors` file — a Q-network, its net config in the file's metadata or beside it
  (`runs/<run>/best.safetensors`, the best training window, is labelled `<run> best`);
- a run folder `runs/<run>/` — its newest checkpoint's online net; a checkpoint folder
  `runs/<run>/checkpoints/ckpt-N/` — that checkpoint (see `find_run_weights`).
"""

from __future__ import annotations

from pathlib import Path

from actors.policies import BASELINES, Policy, PolicyError, load_qnet_policy

BEST_WEIGHTS = "best.safetensors"  # learner/best.py's file in a run folder


def _checkpoint_model(checkpoints: Path) -> Path | None:
    """`model.safetensors` of the newest complete checkpoint: the one `latest` names, else
    the highest `ckpt-*` (the learner's layout, learner/checkpoint.py; read here without
    importing the learner)."""
    marker = checkpoints / "latest"
    if marker.is_file():
        model = checkpoints / marker.read_text().strip() / "model.safetensors"
        if model.is_file():
            return model
    done = sorted(p for p in checkpoints.glob("ckpt-*") if (p / "model.safetensors").is_file())
    return done[-1] / "model.safetensors" if done else None


def find_run_weights(folder: Path) -> Path:
    """The online-net weights a folder stands for: a run folder's newest checkpoint, a
    checkpoint folder's model, or a `weights.safetensors` / `latest.safetensors` in it."""
    if (folder / "checkpoints").is_dir():
        model = _checkpoint_model(folder / "checkpoints")
        if model is not None:
            return model
    for name in ("model.safetensors", "weights.safetensors", "latest.safetensors"):
        if (folder / name).is_file():
            return folder / name
    raise PolicyError(
        f"{folder} holds no Q-network weights (no checkpoints/ckpt-*/model.safetensors, "
        "model.safetensors or weights.safetensors)"
    )


def _folder_label(folder: Path, weights: Path) -> str:
    """`<run> (<algo>, step N)` from the weights' metadata, as far as it tells."""
    run = folder.parent.parent.name if folder.name.startswith("ckpt-") else folder.name
    return _labelled(run, weights)


def _labelled(name: str, weights: Path) -> str:
    from common.weights import read_metadata

    try:
        meta = read_metadata(weights.read_bytes())
    except (OSError, ValueError):
        meta = {}
    details = [meta["algo"]] if meta.get("algo") else []
    if meta.get("step", "0") != "0":  # 0: trained offline, no env step taken
        details.append(f"step {meta['step']}")
    return f"{name} ({', '.join(details)})" if details else name


def baseline_policy(name: str) -> Policy:
    from actors.sim.baselines import make_policy

    try:
        return make_policy(name)
    except ValueError as exc:
        raise PolicyError(str(exc)) from None


def resolve_target(target: str) -> Policy:
    """One command-line target → a policy (the error names the bad target)."""
    if target in BASELINES:
        return baseline_policy(target)
    path = Path(target)
    if path.is_dir():
        weights = find_run_weights(path)
        return load_qnet_policy(weights, name=_folder_label(path, weights))
    if path.is_file() and path.name == BEST_WEIGHTS:  # the learner's best training window
        return load_qnet_policy(path, name=_labelled(f"{path.parent.name} best", path))
    if path.is_file():  # named by its file (or its checkpoint's run), not its algo alone
        in_ckpt = path.parent.name.startswith("ckpt-")
        name = _folder_label(path.parent, path) if in_ckpt else _labelled(path.stem, path)
        return load_qnet_policy(path, name=name)
    raise PolicyError(
        f"{target!r} is neither a baseline ({', '.join(BASELINES)}), a weights file nor a run folder"
    )


def resolve_targets(targets: list[str], with_baselines: bool = True) -> list[Policy]:
    """The policies of one table: the targets, then the baselines not already named."""
    policies = [resolve_target(t) for t in targets]
    if with_baselines:
        named = set(targets)
        policies += [baseline_policy(b) for b in BASELINES if b not in named]
    names = [p.name for p in policies]
    for i, p in enumerate(policies):  # two runs of the same name: keep rows apart
        if names.count(p.name) > 1:
            p.name = f"{p.name} #{i + 1}"
    return policies


def run_folders(target: str) -> list[Path]:
    """Where a target's run records itself (learner_config.json, up.json): a run folder
    itself; a checkpoint folder's run; a weights file's folder (best.safetensors) and, for
    a checkpoint's model.safetensors, its run. Nothing further up: a stray file there is
    no record of this target."""
    path = Path(target)
    if not path.exists():
        return []
    folder = path if path.is_dir() else path.parent
    return [folder, folder.parent.parent] if folder.name.startswith("ckpt-") else [folder]
