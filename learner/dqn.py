"""DQN, Double DQN, Dueling DQN and Double+Dueling from one code path (thesis algs. 4–6).

Variants are data: a target rule (eq. 4.6 `max`, or eq. 4.8 `double`) and a network
choice (the dueling head of eq. 4.10). Everything else is shared: replay, the loss, the
optimiser, the target sync.

Note on the thesis: alg. 6 (Dueling) writes the Double target in its line 14; here
`dueling` is the max target with the dueling net and `double-dueling` is alg. 6 as written.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import torch
import torch.nn.functional as F

from common.exploration import linear_epsilon
from common.qnet import QNetwork, build_qnet
from learner.replay import Batch


@dataclass(frozen=True)
class Variant:
    """One member of the DQN family."""

    target_rule: str  # "max": r + γ max_a' Q(s',a';θ⁻) (eq. 4.6); "double": eq. 4.8
    dueling: bool  # the Q = V + A − mean A head (eq. 4.10)


VARIANTS: dict[str, Variant] = {
    "dqn": Variant("max", dueling=False),  # alg. 4
    "double": Variant("double", dueling=False),  # alg. 5
    "dueling": Variant("max", dueling=True),
    "double-dueling": Variant("double", dueling=True),  # alg. 6 as written
}


@dataclass(frozen=True)
class DQNConfig:
    """The learner's hyper-parameters; defaults are thesis table 4.3 where it has them."""

    algo: str = "dqn"
    """Which variant: a key of VARIANTS (dqn, double, dueling, double-dueling)."""
    gamma: float = 0.99
    """Discount factor γ (table 4.3)."""
    lr: float = 1e-4
    """Adam learning rate (table 4.3)."""
    batch_size: int = 64
    """Transitions per gradient step (table 4.3)."""
    capacity: int = 60_000
    """Replay memory size in transitions (table 4.3)."""
    eps_start: float = 1.0
    """ε at step 0 (eq. 4.12)."""
    eps_end: float = 0.1
    """Final ε, the "greedy policy termination parameter" (table 4.3)."""
    eps_decay_steps: int = 10_000
    """Training (env) steps over which ε falls linearly from eps_start to eps_end (eq. 4.12)."""
    target_sync_every: int = 1_000
    """Gradient updates between hard copies θ⁻ ← θ (thesis: "every t steps", no number)."""
    min_fill: int = 2_000
    """Transitions in replay before the first update (uniform-ish data first)."""
    replay_ratio: float = 8.0
    """Sampled transitions per inserted transition: updates = inserts · ratio / batch.
    Fixing it makes a run behave alike with 1 or 50 actors. The thesis's one batch per
    env step is 64."""
    loss: str = "huber"
    """"huber" (smooth L1, δ = 1) or "mse" (the thesis's squared error, eq. 4.5)."""
    grad_clip_norm: float = 10.0
    """Max global gradient norm (0: no clipping)."""
    weights_every: int = 50
    """Gradient updates between weight broadcasts to actors."""
    seed: int = 0
    """Seed of network init, replay sampling and torch RNG."""

    def __post_init__(self) -> None:
        if self.algo not in VARIANTS:
            raise ValueError(f"unknown algo {self.algo!r}: one of {', '.join(VARIANTS)}")
        if self.loss not in ("huber", "mse"):
            raise ValueError(f"unknown loss {self.loss!r}: huber or mse")
        if self.replay_ratio <= 0 or self.batch_size < 1 or self.target_sync_every < 1:
            raise ValueError("replay_ratio, batch_size and target_sync_every must be positive")

    @property
    def variant(self) -> Variant:
        return VARIANTS[self.algo]

    def to_json(self) -> dict[str, Any]:
        return asdict(self)


def td_target(
    rewards: torch.Tensor,  # [B]
    terminated: torch.Tensor,  # [B] bool: no bootstrap; truncation still bootstraps
    q_next_target: torch.Tensor,  # [B, A] Q(s', ·; θ⁻)
    gamma: float,
    rule: str = "max",
    q_next_online: torch.Tensor | None = None,  # [B, A] Q(s', ·; θ), for "double"
) -> torch.Tensor:
    """y = r + γ (1 − terminal) · Q(s', a*; θ⁻), with a* = argmax Q(s', ·; θ⁻) for `max`
    (eq. 4.6) or argmax Q(s', ·; θ) for `double` (eq. 4.7–4.8). Returns [B]."""
    if rule == "max":
        next_value = q_next_target.max(dim=1).values  # [B]
    elif rule == "double":
        if q_next_online is None:
            raise ValueError("the double rule needs q_next_online")
        best = q_next_online.argmax(dim=1, keepdim=True)  # [B, 1]
        next_value = q_next_target.gather(1, best).squeeze(1)  # [B]
    else:
        raise ValueError(f"unknown target rule {rule!r}")
    return rewards + gamma * (~terminated).float() * next_value


def td_loss(q_taken: torch.Tensor, target: torch.Tensor, kind: str) -> torch.Tensor:
    """Mean Huber (δ = 1) or squared TD error (eq. 4.5) over the batch."""
    if kind == "mse":
        return F.mse_loss(q_taken, target)
    return F.smooth_l1_loss(q_taken, target)


def batch_to_tensors(batch: Batch, device: torch.device | str = "cpu") -> dict[str, torch.Tensor]:
    """numpy Batch → tensors on `device` (frames stay uint8, 4× less to copy; the net
    scales them)."""
    tensors = {
        "obs": torch.from_numpy(batch.obs),
        "obs_vec": torch.from_numpy(batch.obs_vec),
        "actions": torch.from_numpy(batch.actions),
        "rewards": torch.from_numpy(batch.rewards),
        "next_obs": torch.from_numpy(batch.next_obs),
        "next_vec": torch.from_numpy(batch.next_vec),
        "terminated": torch.from_numpy(batch.terminated),
    }
    if str(device) == "cpu":
        return tensors
    return {k: v.to(device, non_blocking=True) for k, v in tensors.items()}


def resolve_device(name: str) -> torch.device:
    """ "auto": CUDA when available, else CPU; or an explicit torch device name."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        return torch.device(name)
    except RuntimeError as exc:
        raise ValueError(f"bad device {name!r}: {exc}") from None


@dataclass(frozen=True)
class UpdateStats:
    loss: float
    mean_q: float


class DQNAgent:
    """Online net θ, target net θ⁻, optimiser, counters. `update(batch)` is one step of
    lines 13–16 of algs. 4–6."""

    def __init__(self, config: DQNConfig, net_config: dict[str, Any], device: str = "cpu") -> None:
        torch.manual_seed(config.seed)
        self.config = config
        self.device = resolve_device(device)
        self.net_config = {**net_config, "dueling": config.variant.dueling}
        self.online: QNetwork = build_qnet(self.net_config).to(self.device)
        self.target: QNetwork = build_qnet(self.net_config).to(self.device)
        self.target.load_state_dict(self.online.state_dict())
        self.target.requires_grad_(False)
        self.optimizer = torch.optim.Adam(self.online.parameters(), lr=config.lr)
        self.updates = 0

    def update(self, batch: Batch) -> UpdateStats:
        cfg, t = self.config, batch_to_tensors(batch, self.device)
        q = self.online(t["obs"], t["obs_vec"])  # [B, A]
        q_taken = q.gather(1, t["actions"].unsqueeze(1)).squeeze(1)  # [B]
        with torch.no_grad():
            q_next_t = self.target(t["next_obs"], t["next_vec"])  # [B, A]
            q_next_o = None
            if cfg.variant.target_rule == "double":
                q_next_o = self.online(t["next_obs"], t["next_vec"])  # [B, A]
            y = td_target(
                t["rewards"],
                t["terminated"],
                q_next_t,
                cfg.gamma,
                cfg.variant.target_rule,
                q_next_o,
            )
        loss = td_loss(q_taken, y, cfg.loss)
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        if cfg.grad_clip_norm > 0:
            torch.nn.utils.clip_grad_norm_(self.online.parameters(), cfg.grad_clip_norm)
        self.optimizer.step()
        self.updates += 1
        if self.updates % cfg.target_sync_every == 0:
            self.sync_target()
        return UpdateStats(loss=float(loss.detach()), mean_q=float(q_taken.detach().mean()))

    def sync_target(self) -> None:
        """θ⁻ ← θ (algs. 4–6 line 16)."""
        self.target.load_state_dict(self.online.state_dict())

    def epsilon(self, env_steps: int) -> float:
        """The exploration rate the actors use at this global step (eq. 4.12)."""
        c = self.config
        return linear_epsilon(env_steps, c.eps_start, c.eps_end, c.eps_decay_steps)


def updates_due(inserted: int, updates_done: int, config: DQNConfig) -> int:
    """How many updates the replay ratio allows now: ⌊(inserted − min_fill) · ratio / batch⌋
    − done. Counting from min_fill avoids a burst of catch-up updates when learning starts."""
    if inserted < config.min_fill:
        return 0
    allowed = int((inserted - config.min_fill) * config.replay_ratio // config.batch_size)
    return max(0, allowed - updates_done)
