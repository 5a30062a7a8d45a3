"""What `oda eval` can fly: baseline names, weights files and run folders → policies.

- `random`, `apf` — the baselines (a uniform random policy; the env engineer's reactive
  artificial-potential-field policy from `actors.baselines`, working from depth alone);
- a `.safetensors` file — a Q-network, its net config in the file's metadata or beside it;
- a run folder `runs/<run>/` — its newest Q-network weights (see `find_run_weights`).
"""

from __future__ import annotations

import json
from pathlib import Path

from actors.policies import BASELINES, Policy, PolicyError, load_qnet_policy


def find_run_weights(run_dir: Path) -> Path:
    """The weights a run folder stands for: `weights.safetensors` or `latest.safetensors`
    at its top or in `checkpoints/`, else the newest `*.safetensors` anywhere inside."""
    for name in ("weights.safetensors", "latest.safetensors"):
        for folder in (run_dir, run_dir / "checkpoints"):
            if (folder / name).is_file():
                return folder / name
    found = sorted(run_dir.rglob("*.safetensors"), key=lambda p: p.stat().st_mtime)
    if not found:
        raise PolicyError(f"run folder {run_dir} holds no *.safetensors Q-network weights")
    return found[-1]


def _run_label(run_dir: Path, weights: Path) -> str:
    """`<run> (<algo>)` when the run's resolved config names its algorithm."""
    for config in (run_dir / "config.json", run_dir / "resolved_config.json"):
        if config.is_file():
            try:
                algo = json.loads(config.read_text()).get("algo")
            except (json.JSONDecodeError, AttributeError):
                algo = None
            if algo:
                return f"{run_dir.name} ({algo})"
    return run_dir.name


def baseline_policy(name: str) -> Policy:
    from actors.baselines import make_policy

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
        return load_qnet_policy(weights, name=_run_label(path, weights))
    if path.is_file():
        return load_qnet_policy(path)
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
