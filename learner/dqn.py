"""DQN, Double DQN, Dueling DQN and Double+Dueling from one code path (thesis algs. 4–6).

Variants are data: a target rule (eq. 4.6 `max`, or eq. 4.8 `double`) and a network
choice (the dueling head of eq. 4.10). Everything else is shared: replay, the loss, the
optimiser, the target sync.

The recipe (docs/LEARNER.md "Recipe") adds switches, all off by default (then an update
is exactly the thesis's): n-step returns and prioritized replay (computed by the replay
buffer; the batch carries γ^m and importance weights), DrQ random shifts of s and s′,
DQfD's large-margin loss on demonstration samples, and a smaller network input.

Note on the thesis: alg. 6 (Dueling) writes the Double target in its line 14; here
`dueling` is the max target with the dueling net and `double-dueling` is alg. 6 as written.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from common.net_config import FRAME_SCALES, NET_INPUTS, NetConfig, small_input, with_map_memory
from common.qnet import QNetwork, build_qnet
from common.task import REPLAY_CAPACITY
from learner.augment import random_shift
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


RETIRED_FIELDS = ("eps_start", "eps_end", "eps_decay_steps")  # ε: the actors' (Exploration)


PRETRAIN_LOSSES = ("dqfd", "bc")
DEMO_LOSSES = ("margin", "ce")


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
    capacity: int = REPLAY_CAPACITY
    """Replay memory size in transitions (table 4.3)."""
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
    n_step: int = 1
    """Steps n of the n-step return G = Σ_{k<n} γ^k r_{t+k} + γ^n Q(s_{t+n}, a*) (1: the
    thesis's one-step target; Rainbow uses 3). Shortened at a terminal, a truncation or a
    broken chain; the batch carries the γ^m actually applied."""
    prioritized: bool = False
    """Proportional prioritized replay (Schaul et al. 2016): P(i) ∝ (|δ_i| + ε)^α,
    importance-weighted loss. False: uniform sampling."""
    per_alpha: float = 0.6
    """Priority exponent α of P(i) = p_i^α / Σ p^α (Schaul et al.: 0.6)."""
    per_beta0: float = 0.4
    """Importance-weight exponent β at the first update (Schaul et al.: 0.4) …"""
    per_beta_updates: int = 100_000
    """… annealed linearly to 1 over this many gradient updates."""
    per_eps: float = 1e-6
    """ε of p_i = |δ_i| + ε: no transition's priority falls to zero."""
    augment: bool = False
    """DrQ random shift (Kostrikov et al. 2020) of the frame stacks s and s′ at update time."""
    augment_pad: int = 4
    """Pixels of edge-replicated padding of the random shift (shifts of ±pad; DrQ: 4)."""
    demo_capacity: int = 0
    """Transitions of the demonstration partition (chunks with `demo`), never evicted by
    online data (0: no partition; demonstration chunks are then ordinary experience)."""
    demo_fraction: float = 0.25
    """Share of every batch drawn from the demonstration partition (when it has any)."""
    demo_margin: float = 0.8
    """Margin l(a_E, a) for a ≠ a_E of DQfD's large-margin loss (Hester et al. 2018: 0.8)."""
    demo_weight: float = 1.0
    """λ_E: weight of the demonstration loss J_E, on labelled samples only (DQfD: 1)."""
    demo_loss: str = "margin"
    """The form of J_E added to the TD loss: "margin" — DQfD's large-margin loss (Hester
    et al. 2018); "ce" — the cloning cross-entropy of softmax Q(s, ·) against a_E, the
    loss that made the clones here fly (learner/clone.py), beside the TD loss."""
    pretrain_updates: int = 0
    """Pre-training: updates on demonstration batches alone before any online data is
    learned from; needs recorded demonstrations (`--demos`). They do not count against
    the replay ratio of the online phase."""
    pretrain_loss: str = "dqfd"
    """What pre-training minimises: "dqfd" — the n-step TD loss plus the margin loss J_E,
    DQfD's pre-training phase (Hester et al. 2018); "bc" — behaviour cloning, the
    cross-entropy of softmax Q(s, ·) against the demonstrator's action (no TD)."""
    net_input: str = "thesis"
    """"thesis": the 120×160 network of fig. 4.10 (reference); "small": frames averaged
    2×2 to 60×80 inside the net, with a matching conv stack (common/qnet.py SMALL_CONV)."""
    memory: int = 0
    """Map-memory sectors appended to the goal in the net's vector (actors/map_memory.py:
    memory for traps); the actors must fly with the same `--memory`. 0: none."""
    frame_scale: str = "linear"
    """How the net scales uint8 frames: "linear" (÷255, the reference) or "log" (ln(1 + q)
    / ln 256: the far range of the inverse-depth codes spread out; common/net_config.py)."""
    compile: bool = False
    """`torch.compile` the forward passes of θ and θ⁻ used by updates (inductor on the
    CPU; the first update compiles for 2–50 s). The modules themselves, and so the
    weights, checkpoints and actors, stay the plain eager nets."""

    def __post_init__(self) -> None:
        if self.algo not in VARIANTS:
            raise ValueError(f"unknown algo {self.algo!r}: one of {', '.join(VARIANTS)}")
        if self.loss not in ("huber", "mse"):
            raise ValueError(f"unknown loss {self.loss!r}: huber or mse")
        if self.replay_ratio <= 0 or self.batch_size < 1 or self.target_sync_every < 1:
            raise ValueError("replay_ratio, batch_size and target_sync_every must be positive")
        if self.n_step < 1:
            raise ValueError("n_step must be ≥ 1")
        if not (0 <= self.per_alpha <= 1 and 0 <= self.per_beta0 <= 1):
            raise ValueError("per_alpha and per_beta0 must lie in [0, 1]")
        if self.per_beta_updates < 1 or self.per_eps <= 0:
            raise ValueError("per_beta_updates and per_eps must be positive")
        if self.augment_pad < 0:
            raise ValueError("augment_pad must be ≥ 0")
        if self.demo_capacity < 0 or not 0 <= self.demo_fraction < 1:
            raise ValueError("demo_capacity must be ≥ 0 and demo_fraction in [0, 1)")
        if self.demo_margin < 0 or self.demo_weight < 0:
            raise ValueError("demo_margin and demo_weight must be ≥ 0")
        if self.pretrain_updates < 0:
            raise ValueError("pretrain_updates must be ≥ 0")
        if self.demo_loss not in DEMO_LOSSES:
            raise ValueError(f"unknown demo_loss {self.demo_loss!r}: {' or '.join(DEMO_LOSSES)}")
        if self.pretrain_loss not in PRETRAIN_LOSSES:
            raise ValueError(
                f"unknown pretrain_loss {self.pretrain_loss!r}: {' or '.join(PRETRAIN_LOSSES)}"
            )
        if self.net_input not in NET_INPUTS:
            raise ValueError(f"unknown net_input {self.net_input!r}: {' or '.join(NET_INPUTS)}")
        if self.memory < 0:
            raise ValueError("memory (map-memory sectors) must be ≥ 0")
        if self.frame_scale not in FRAME_SCALES:
            raise ValueError(
                f"unknown frame_scale {self.frame_scale!r}: {' or '.join(FRAME_SCALES)}"
            )

    @property
    def variant(self) -> Variant:
        return VARIANTS[self.algo]

    @classmethod
    def from_saved(cls, saved: dict[str, Any]) -> DQNConfig:
        """The config a checkpoint recorded. Runs saved while the learner still kept the ε
        schedule (now the actors' alone, actors/exploration.py) carry its three fields:
        they are set aside, named in RETIRED_FIELDS."""
        return cls(**{k: v for k, v in saved.items() if k not in RETIRED_FIELDS})

    def to_json(self) -> dict[str, Any]:
        return asdict(self)

    def replay_options(self) -> dict[str, Any]:
        """The ReplayBuffer arguments of the recipe (n-step, priorities, demonstrations)."""
        return {
            "n_step": self.n_step,
            "gamma": self.gamma,
            "prioritized": self.prioritized,
            "alpha": self.per_alpha,
            "beta0": self.per_beta0,
            "beta_updates": self.per_beta_updates,
            "priority_eps": self.per_eps,
            "demo_capacity": self.demo_capacity,
            "demo_fraction": self.demo_fraction,
        }


def td_target(
    rewards: torch.Tensor,  # [B]
    terminated: torch.Tensor,  # [B] bool: no bootstrap; truncation still bootstraps
    q_next_target: torch.Tensor,  # [B, A] Q(s', ·; θ⁻)
    gamma: float | torch.Tensor,  # γ, or [B] the discount γ^m of an m-step return
    rule: str = "max",
    q_next_online: torch.Tensor | None = None,  # [B, A] Q(s', ·; θ), for "double"
) -> torch.Tensor:
    """y = r + γ (1 − terminal) · Q(s', a*; θ⁻), with a* = argmax Q(s', ·; θ⁻) for `max`
    (eq. 4.6) or argmax Q(s', ·; θ) for `double` (eq. 4.7–4.8). Returns [B]. For n-step
    returns r is Σ_{k<m} γ^k r_{t+k}, s' is s_{t+m} and γ is the per-sample γ^m."""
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


def td_loss(
    q_taken: torch.Tensor,  # [B]
    target: torch.Tensor,  # [B]
    kind: str,
    weights: torch.Tensor | None = None,  # [B] importance weights (prioritized replay)
) -> torch.Tensor:
    """Mean Huber (δ = 1) or squared TD error (eq. 4.5) over the batch; with `weights`,
    the mean of w_i · loss_i (Schaul et al. 2016 alg. 1: the update scaled by w_i)."""
    if weights is None:
        if kind == "mse":
            return F.mse_loss(q_taken, target)
        return F.smooth_l1_loss(q_taken, target)
    per_sample = F.mse_loss if kind == "mse" else F.smooth_l1_loss
    return (weights * per_sample(q_taken, target, reduction="none")).mean()


def large_margin_loss(
    q: torch.Tensor,  # [B, A] Q(s, ·; θ)
    actions: torch.Tensor,  # [B] a_E, the demonstrator's action (or a DAgger label)
    is_demo: torch.Tensor,  # [B] bool: the samples that have an a_E
    margin: float = 0.8,
) -> torch.Tensor:
    """J_E = max_a [Q(s, a) + l(a_E, a)] − Q(s, a_E), l = margin for a ≠ a_E and 0 for a_E
    (DQfD, Hester et al. 2018, sec. 3), averaged over the labelled samples (0 if none).
    A DAgger label is the teacher's action in a state the student visited (Ross et al.
    2011), which may differ from the action the student took there."""
    taken = actions.unsqueeze(1)  # [B, 1]
    loss_margin = torch.full_like(q, margin).scatter_(1, taken, 0.0)  # [B, A] l(a_E, a)
    j = (q + loss_margin).max(dim=1).values - q.gather(1, taken).squeeze(1)  # [B]
    d = is_demo.float()  # [B]
    return (j * d).sum() / d.sum().clamp(min=1.0)


def imitation_loss(
    q: torch.Tensor,  # [B, A] Q(s, ·; θ), read as logits
    actions: torch.Tensor,  # [B] a_E
    labelled: torch.Tensor,  # [B] bool: the samples that have an a_E
) -> torch.Tensor:
    """Behaviour cloning: −log softmax(Q(s, ·))[a_E], averaged over the labelled samples
    (0 if none). The target net plays no part: nothing is bootstrapped."""
    nll = torch.nn.functional.cross_entropy(q, actions, reduction="none")  # [B]
    d = labelled.float()
    return (nll * d).sum() / d.sum().clamp(min=1.0)


OPTIONAL_BATCH = ("discount", "weights", "is_demo", "expert")  # Batch fields that may be None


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
    for name in OPTIONAL_BATCH:  # the recipe's, when the batch has them
        if getattr(batch, name) is not None:
            tensors[name] = torch.from_numpy(getattr(batch, name))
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
    td_abs: np.ndarray | None = None  # [B] |y − Q(s, a)|: the new priorities' |δ|


class DQNAgent:
    """Online net θ, target net θ⁻, optimiser, counters. `update(batch)` is one step of
    lines 13–16 of algs. 4–6."""

    def __init__(self, config: DQNConfig, net_config: NetConfig, device: str = "cpu") -> None:
        torch.manual_seed(config.seed)
        self.config = config
        self.device = resolve_device(device)
        self.net_config = replace(
            net_config, dueling=config.variant.dueling, frame_scale=config.frame_scale
        )
        if config.net_input == "small":
            self.net_config = small_input(self.net_config)
        if config.memory and not self.net_config.memory:  # a resumed config has it already
            self.net_config = with_map_memory(self.net_config, config.memory)
        self.online: QNetwork = build_qnet(self.net_config).to(self.device)
        self.target: QNetwork = build_qnet(self.net_config).to(self.device)
        self.target.load_state_dict(self.online.state_dict())
        self.target.requires_grad_(False)
        self.optimizer = torch.optim.Adam(self.online.parameters(), lr=config.lr)
        self.updates = 0
        # what updates call: the same modules (parameters shared), compiled when asked
        self._q = torch.compile(self.online) if config.compile else self.online
        self._q_target = torch.compile(self.target) if config.compile else self.target

    def update(self, batch: Batch) -> UpdateStats:
        cfg, t = self.config, batch_to_tensors(batch, self.device)
        if cfg.augment:  # DrQ: s and s' shifted independently
            t["obs"] = random_shift(t["obs"], cfg.augment_pad)
            t["next_obs"] = random_shift(t["next_obs"], cfg.augment_pad)
        q = self._q(t["obs"], t["obs_vec"])  # [B, A]
        q_taken = q.gather(1, t["actions"].unsqueeze(1)).squeeze(1)  # [B]
        with torch.no_grad():
            q_next_t = self._q_target(t["next_obs"], t["next_vec"])  # [B, A]
            q_next_o = None
            if cfg.variant.target_rule == "double":
                q_next_o = self._q(t["next_obs"], t["next_vec"])  # [B, A]
            y = td_target(
                t["rewards"],
                t["terminated"],
                q_next_t,
                t["discount"] if cfg.n_step > 1 and "discount" in t else cfg.gamma,
                cfg.variant.target_rule,
                q_next_o,
            )
        loss = td_loss(q_taken, y, cfg.loss, t.get("weights") if cfg.prioritized else None)
        labelled = t["expert"] >= 0 if "expert" in t else None  # demonstrations, DAgger
        if cfg.demo_weight > 0 and labelled is not None and bool(labelled.any()):
            a_e = t["expert"].clamp(min=0)
            if cfg.demo_loss == "ce":
                j_e = imitation_loss(q, a_e, labelled)
            else:
                j_e = large_margin_loss(q, a_e, labelled, cfg.demo_margin)
            loss = loss + cfg.demo_weight * j_e
        self._step(loss)
        return UpdateStats(
            loss=float(loss.detach()),
            mean_q=float(q_taken.detach().mean()),
            td_abs=(y - q_taken.detach()).abs().cpu().numpy(),
        )

    def imitate(self, batch: Batch) -> UpdateStats:
        """One behaviour-cloning step on the labelled samples of `batch` (`imitation_loss`);
        priorities are left as they were (`td_abs` None)."""
        cfg, t = self.config, batch_to_tensors(batch, self.device)
        if "expert" not in t:
            raise ValueError("imitation needs labelled samples (demonstrations)")
        if cfg.augment:
            t["obs"] = random_shift(t["obs"], cfg.augment_pad)
        q = self._q(t["obs"], t["obs_vec"])
        labelled = t["expert"] >= 0
        loss = imitation_loss(q, t["expert"].clamp(min=0), labelled)
        self._step(loss)
        taken = q.detach().gather(1, t["actions"].unsqueeze(1))
        return UpdateStats(loss=float(loss.detach()), mean_q=float(taken.mean()))

    def _step(self, loss: torch.Tensor) -> None:
        """Backward, clip, Adam step; θ⁻ ← θ every target_sync_every updates."""
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        if self.config.grad_clip_norm > 0:
            torch.nn.utils.clip_grad_norm_(self.online.parameters(), self.config.grad_clip_norm)
        self.optimizer.step()
        self.updates += 1
        if self.updates % self.config.target_sync_every == 0:
            self.sync_target()

    def sync_target(self) -> None:
        """θ⁻ ← θ (algs. 4–6 line 16)."""
        self.target.load_state_dict(self.online.state_dict())


def updates_due(inserted: int, updates_done: int, config: DQNConfig) -> int:
    """How many updates the replay ratio allows now: ⌊(inserted − min_fill) · ratio / batch⌋
    − done (online updates: pre-training's are not counted). Counting from min_fill avoids
    a burst of catch-up updates when learning starts."""
    if inserted < config.min_fill:
        return 0
    allowed = int((inserted - config.min_fill) * config.replay_ratio // config.batch_size)
    return max(0, allowed - updates_done)
