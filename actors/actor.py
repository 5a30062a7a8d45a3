"""One actor process: its envs, a local Q-network copy, ε-greedy, experience out.

The loop (Acme's actor shape: select_action / observe_first / observe / update):
each step it adopts new weights if some arrived (never waiting), picks an ε-greedy
action, steps the env, records the new observation into the chunk builder, hands full
chunks to the credit-window sender and pumps it, and publishes a summary per finished
episode. While the learner is away it keeps acting, its backlog bounded; Zenoh re-dials
the learner by itself. Metrics queryable + liveliness token for `oda metrics`.

With `envs` N > 1 the process steps N envs in lock step (a vector step): the N new
observations go to the depth source together (`frames`: one round of N concurrent
depth-service queries, which the service's batcher groups), ε is drawn per env and the
greedy envs share one batched Q-network forward (`WeightsClient.greedy_actions`). Each env
is its own experience stream (actors/env_slot.py). N = 1 is the single-env actor exactly.
"""

from __future__ import annotations

import os
import secrets
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import zenoh

from actors.audit import AuditLog
from actors.depth_source import DepthSource, SourceStopped, make_depth_source
from actors.env_slot import EnvSlot, senders_snapshot, stream_name
from actors.experience import ADAPTIVE, ChunkBuilder, CreditSender
from actors.exploration import Exploration
from actors.map_memory import MapMemory, with_memory
from actors.teacher import TrainingShieldConfig, penalised
from actors.weights_client import WeightsClient
from common import metric_names as M
from common import wire
from common.image_codec import DEFAULT_JPEG_QUALITY
from common.metrics import serve_metrics
from common.signing import verifier_from
from common.task import ENV_ID, STACK

SUCCESS_EVENT = "goal"


@dataclass(frozen=True)
class ActorConfig:
    """Everything one actor process needs (the CLI fills it)."""

    run: str = "default"
    name: str = ""
    """Actor id in keys; default a<index>-<4 hex>: unique per process (PROTOCOL.md)."""
    index: int = 0
    count: int = 1
    env_id: str = ENV_ID
    scene: str = "train"
    depth: str = "gt"
    """gt (the simulator's depth) or svc (the depth service)."""
    depth_outage_s: float = 60.0
    """svc: how long the depth service may stay silent before the actor gives up."""
    depth_jpeg_quality: int = DEFAULT_JPEG_QUALITY
    """svc: camera frames go to the depth service as JPEG of this quality (0: raw RGB)."""
    exploration: Exploration = field(default_factory=Exploration)
    exp_png: bool = True
    """Depth frames of experience chunks as PNG (lossless, ~0.2 of the bytes; ~0.2 ms a
    frame to encode here and to decode at the learner): off for a learner CPU-bound on ingest."""
    chunk_steps: int = 8
    """Records per experience chunk (8 depth frames ≈ 154 KB)."""
    window: int = 8
    """At most this many chunks in flight without an ack."""
    backlog: int = 256
    """Chunks kept while the learner is away (oldest dropped beyond, counted)."""
    ack_timeout_s: float = 2.0
    """The resend timer's start (adaptive: RTO starts at half of it, then follows the ack
    round trip; fixed: the timeout itself)."""
    delivery: str = field(default_factory=lambda: os.environ.get("ODA_DELIVERY", ADAPTIVE))
    """adaptive (issue 18) or fixed (the delivery before it, for side-by-side benchmarks;
    bench/bench_up.py sets ODA_DELIVERY=fixed in the children's environment)."""
    pace_backlog: int = 16
    """Adaptive: with this many chunks waiting and no credit, the env loop waits."""
    pace_timeout_s: float = 1.0
    """Longest single pacing wait (the loop then steps once and may wait again)."""
    seed: int | None = None
    max_env_steps: int | None = None
    """Stop after this many env steps (tests, benches); None: run until stopped."""
    max_episodes: int | None = None
    drain_s: float = 2.0
    """On stop, how long to wait for the backlog to be acked."""
    teacher: str = "none"
    """none, guide or planner (actors/teacher.py): a teacher actor flies its teacher, and
    every chunk it sends is a demonstration (ExpChunk.demo)."""
    teacher_base: str = "apf"
    """guide: the policy under the guide, apf or qnet (the current weights; APF until they
    arrive). APF by default: over a young Q-network the guide timed out 92 % of its
    training flights (docs/LEARNER.md), over APF it flew 29 of 30."""
    teacher_epsilon: float = 0.0
    """A teacher actor's ε: a random action instead of the teacher's, this often."""
    train_shield: bool = False
    """Fly inside the depth shield, annealed off over training (actors/teacher.py)."""
    shield: TrainingShieldConfig = field(default_factory=TrainingShieldConfig)
    envs: int = 1
    """Envs this process steps together (one batched depth request and Q-network forward
    per vector step); each is its own experience stream `<name>.<i>` (1: `<name>`, as
    before). max_env_steps and max_episodes count all of them together."""
    memory: int = 0
    """Map-memory sectors appended to the goal (actors/map_memory.py: memory for traps);
    the learner must have the same `--memory`. 0: none. UavNav only."""
    dagger_every: int = 0
    """DAgger (Ross et al. 2011): every K-th step of each student episode is labelled
    with the action the privileged planner teacher would take in that state (training
    seeds only; the student still flies its own action). 0: off. UavNav only."""
    reward: str = "thesis"
    """The reward: "thesis" (table 4.2) or "route", its progress on the true layout's route
    length (actors/route_reward.py; privileged: training seeds only). UavNav only."""
    weights_key: str | None = None
    """The run's Ed25519 public key (PEM): only weights it signed are loaded (None: any)."""

    def actor_name(self) -> str:
        prefix = "a" if self.teacher == "none" else "t"  # a teacher: t<index>-<4 hex>
        return self.name or f"{prefix}{self.index}-{secrets.token_hex(2)}"


class ActorSetupError(RuntimeError):
    """The actor cannot start (an unknown env or scene); the message names the value."""


def make_env(env_id: str, scene: str, obs_mode: str | None, reward: str = "thesis") -> Any:
    """The actor's env: oda/UavNav-v0 with its scene, obs mode and reward, or any
    Gymnasium id (its own reward)."""
    import gymnasium as gym

    try:
        if env_id.startswith("oda/"):
            import actors.sim  # noqa: F401  (registers oda/UavNav-v0)

            kwargs = {"scene": scene} | ({"obs_mode": obs_mode} if obs_mode else {})
            env = gym.make(env_id, **kwargs)
        else:
            env = gym.make(env_id)
    except Exception as exc:  # gymnasium and the scenes raise several error types
        raise ActorSetupError(f"cannot make env {env_id!r} (scene {scene!r}): {exc}") from None
    if not hasattr(env.action_space, "n"):
        env.close()
        raise ActorSetupError(f"env {env_id!r} has no Discrete action space: {env.action_space}")
    if reward == "route":
        from actors.route_reward import RouteProgressReward

        env = RouteProgressReward(env)
    return env


def check_reward(cfg: ActorConfig) -> None:
    """--reward: one of REWARDS; route reads the true layout, so oda/UavNav-v0 and training
    seeds only. ActorSetupError naming what is wrong."""
    from actors.route_reward import REWARDS

    if cfg.reward not in REWARDS:
        raise ActorSetupError(f"reward must be one of {', '.join(REWARDS)}, got {cfg.reward!r}")
    if cfg.reward == "thesis":
        return
    if not cfg.env_id.startswith("oda/"):
        raise ActorSetupError(f"--reward {cfg.reward} reads the layout's routes: it needs oda/UavNav-v0, not {cfg.env_id!r}")  # fmt: skip
    _check_training_seed(cfg.seed)


def check_dagger(cfg: ActorConfig) -> None:
    """--dagger-every: ≥ 0, students on oda/UavNav-v0, training seeds (the planner is
    privileged); ActorSetupError naming what is wrong."""
    if cfg.dagger_every < 0:
        raise ActorSetupError(f"dagger_every must be ≥ 0 steps, got {cfg.dagger_every}")
    if not cfg.dagger_every:
        return
    if not cfg.env_id.startswith("oda/"):
        raise ActorSetupError(f"--dagger-every labels with the layout's planner: it needs oda/UavNav-v0, not {cfg.env_id!r}")  # fmt: skip
    if cfg.teacher != "none":
        raise ActorSetupError("a teacher actor's chunks are demonstrations already: drop --dagger-every")  # fmt: skip
    _check_training_seed(cfg.seed)


def _check_training_seed(seed: int | None) -> None:
    from actors.teacher import PrivilegedError, check_training_seed

    try:
        check_training_seed(seed)
    except PrivilegedError as exc:
        raise ActorSetupError(str(exc)) from None


class Actor:
    """The actor loop; `run()` returns when stopped or a budget is reached."""

    def __init__(
        self,
        cfg: ActorConfig,
        session: zenoh.Session,
        stop: threading.Event | None = None,
        sender: CreditSender | None = None,
    ) -> None:
        if cfg.envs < 1:
            raise ActorSetupError(f"envs must be ≥ 1, got {cfg.envs}")
        if cfg.memory < 0:
            raise ActorSetupError(f"memory must be ≥ 0 sectors, got {cfg.memory}")
        if cfg.memory and not cfg.env_id.startswith("oda/"):
            raise ActorSetupError(f"--memory maps depth frames: it needs oda/UavNav-v0, not {cfg.env_id!r}")  # fmt: skip
        if cfg.envs > 1 and (cfg.teacher != "none" or cfg.train_shield or sender is not None):
            raise ActorSetupError("--envs > 1 is for students: drop --teacher / --train-shield")
        check_reward(cfg)
        check_dagger(cfg)
        self.cfg, self.session = cfg, session
        self.name = cfg.actor_name()
        self.stop = stop or threading.Event()
        oda_env = cfg.env_id.startswith("oda/")
        self.source: DepthSource = make_depth_source(
            cfg.depth, oda_env=oda_env, session=session, run=cfg.run, actor=self.name,
            outage_s=cfg.depth_outage_s, stop=self.stop, jpeg_quality=cfg.depth_jpeg_quality,
        )  # fmt: skip
        self.slots: list[EnvSlot] = []
        try:
            for i in range(cfg.envs):
                self.slots.append(self._open_slot(i, sender))
        except ActorSetupError:
            self._close_slots()
            self.source.close()
            raise
        self.env, self.sender = self.slots[0].env, self.slots[0].sender  # env 0 (the only one)
        self.n_actions = int(self.env.action_space.n)
        self.rng = np.random.default_rng(cfg.seed)
        try:
            self.teacher, self.train_shield = self._make_layers(cfg, oda_env)
        except ActorSetupError:
            self._close_slots()
            self.source.close()
            raise
        self.paced_s = 0.0  # env-loop time spent waiting for credit (issue 18, part 2)
        self.dagger_labels = self.dagger_agree = 0  # DAgger labels, and flown == label
        self.weights: WeightsClient | None = None  # made at the first reset (needs shapes)
        self.env_steps = self.episodes = 0
        self.recent = deque(maxlen=100)  # (return, success) of the last 100 episodes
        self.epsilon = 1.0
        self._rate = (time.monotonic(), 0, 0.0)  # (t0, steps at t0, steps/s)

    def _open_slot(self, i: int, sender: CreditSender | None) -> EnvSlot:
        cfg = self.cfg
        name = stream_name(self.name, i, cfg.envs)
        env = make_env(cfg.env_id, cfg.scene, self.source.obs_mode, cfg.reward)
        builder = ChunkBuilder(
            name, cfg.chunk_steps, demo=cfg.teacher != "none", png=cfg.exp_png,
            labels=cfg.dagger_every > 0,
        )  # fmt: skip
        sender = sender or CreditSender(
            self.session, cfg.run, name, cfg.window, cfg.backlog, cfg.ack_timeout_s,
            delivery=cfg.delivery, pace_backlog=cfg.pace_backlog,
        )  # fmt: skip
        slot = EnvSlot.open(self.session, cfg.run, i, name, env, builder, sender)
        builder.audit = AuditLog.from_env(name, builder.incarnation)  # ODA_AUDIT_DIR (benches)
        slot.memory = MapMemory(cfg.memory) if cfg.memory else None
        if cfg.dagger_every:
            from actors.teacher import PlannerTeacher

            slot.labeller = PlannerTeacher(env)
        return slot

    @property
    def builder(self) -> ChunkBuilder:
        return self.slots[0].builder

    @property
    def stack(self):
        return self.slots[0].stack

    def _make_layers(self, cfg: ActorConfig, oda_env: bool):
        """(the teacher, the training shield): None each unless asked for."""
        if cfg.teacher == "none" and not cfg.train_shield:
            return None, None
        from actors.teacher import (
            LiveQNetPolicy,
            PrivilegedError,
            TrainingShield,
            check_training_seed,
            make_teacher,
        )

        if not oda_env:
            raise ActorSetupError(f"--teacher and --train-shield need oda/UavNav-v0, not {cfg.env_id!r}")  # fmt: skip
        if cfg.teacher != "none" and cfg.train_shield:
            raise ActorSetupError("a teacher actor flies its teacher: drop --train-shield")
        net_of = lambda: None if self.weights is None else self.weights.net  # noqa: E731
        if cfg.train_shield:
            return None, TrainingShield(cfg.shield, LiveQNetPolicy(net_of).q_values, self.rng)
        try:
            if cfg.teacher == "planner":
                check_training_seed(cfg.seed)
            return make_teacher(cfg.teacher, self.env, net_of, cfg.teacher_base), None
        except (ValueError, PrivilegedError) as exc:
            raise ActorSetupError(str(exc)) from None

    # ------------------------------------------------------------ one vector step

    def _observe_first(self, slots: list[EnvSlot]) -> None:
        """Reset `slots`' envs; their reset frames come from the source together."""
        seeds = [s.episode_seed(self.cfg.seed, self.cfg.envs) for s in slots]
        resets = [s.env.reset(seed=seed) for s, seed in zip(slots, seeds, strict=True)]
        for slot in slots:
            if slot.memory is not None:
                slot.memory.reset()
        frames = [
            (frame, with_memory(vec, slot.memory, frame))
            for slot, (frame, vec) in zip(slots, self.source.frames(resets), strict=True)
        ]
        if self.weights is None:
            frame, vec = frames[0]
            # UavNav: 4 stacked frames (DESIGN.md); others: 1, until weights say otherwise.
            stack = STACK if self.cfg.env_id.startswith("oda/") else 1
            self.weights = WeightsClient(
                self.session, self.cfg.run, frame.shape, vec.shape[0], self.n_actions, stack=stack,
                verifier=verifier_from(Path(k), self.cfg.run) if (k := self.cfg.weights_key) else None,
            )  # fmt: skip
        self.weights.poll()  # the start-up query's answer: act with it from the first step
        for slot, seed, (frame, vec) in zip(slots, seeds, frames, strict=True):
            slot.builder.add(frame, vec, True, self.weights.version)
            slot.restack(self.weights.stack, frame)
            slot.vec, slot.ret, slot.length, slot.needs_reset = vec, 0.0, 0, False
            if self.teacher is not None:
                self.teacher.reset(seed)
            if slot.labeller is not None:
                slot.labeller.reset(seed)  # refuses a validation seed (privileged)
            if self.train_shield is not None:
                self.train_shield.start_episode(self.weights.step)

    def _select_actions(self) -> list[tuple[int, bool]]:
        """Per env: (the action to fly, whether the training shield vetoed the student's
        proposal). ε is drawn per env; the greedy envs share one batched forward."""
        w = self.weights
        if self.teacher is not None:  # asked every step: the guide's map follows the flight
            slot = self.slots[0]
            self.epsilon = self.cfg.teacher_epsilon
            action = self.teacher.act(slot.observation())
            if self.rng.random() < self.epsilon:
                action = int(self.rng.integers(self.n_actions))
            return [(action, False)]
        self.epsilon = 1.0 if w.net is None else self.cfg.exploration.epsilon(w.step)
        actions: list[int | None] = []
        for _ in self.slots:
            explore = w.net is None or self.rng.random() < self.epsilon
            actions.append(int(self.rng.integers(self.n_actions)) if explore else None)
        greedy = [i for i, a in enumerate(actions) if a is None]
        if greedy:
            frames = np.stack([self.slots[i].stack.stack() for i in greedy])  # [G, stack, ...]
            vecs = np.stack([self.slots[i].vec for i in greedy])  # [G, vec_dim]
            for i, a in zip(greedy, w.greedy_actions(frames, vecs), strict=True):
                actions[i] = int(a)
        if self.train_shield is not None:  # one env (checked at start)
            slot = self.slots[0]
            return [self.train_shield.filter(slot.observation(), actions[0])]
        return [(int(a), False) for a in actions]

    def _vector_step(self) -> None:
        """Reset the envs whose episode ended, then step every env once."""
        ended = [s for s in self.slots if s.needs_reset]
        if ended:
            self._observe_first(ended)
        if self.weights.poll():
            for slot in self.slots:
                if slot.stack.k != self.weights.stack:  # a net with another stack depth
                    slot.restack(self.weights.stack, slot.stack.stack()[-1])
        chosen = self._select_actions()
        labels = [self._label(s, a) for s, (a, _) in zip(self.slots, chosen, strict=True)]
        steps = [s.env.step(a) for s, (a, _) in zip(self.slots, chosen, strict=True)]
        frames = self.source.frames([(obs, info) for obs, _, _, _, info in steps])
        for slot, (action, vetoed), label, step, (frame, vec) in zip(
            self.slots, chosen, labels, steps, frames, strict=True
        ):
            _, reward, terminated, truncated, info = step
            vec = with_memory(vec, slot.memory, frame)
            slot.vec = vec
            slot.stack.push(frame)
            stored = penalised(reward, vetoed, self.cfg.shield.veto_penalty)  # (s, a′, r − p, s′)
            slot.builder.add(
                frame, vec, False, self.weights.version, action, stored, terminated, truncated,
                label,
            )  # fmt: skip
            slot.ret, slot.length = slot.ret + float(reward), slot.length + 1
            self.env_steps += 1
            slot.submit_full_chunk()
            if terminated or truncated:
                event = info.get("event") or ("timeout" if truncated else "terminated")
                self._publish_episode(slot, str(event))
                slot.needs_reset = True
        self._pace()

    def _label(self, slot: EnvSlot, action: int) -> int:
        """DAgger: the planner's action in the state the slot is in, on every
        `dagger_every`-th step of its episode; −1 otherwise (and without --dagger-every)."""
        if slot.labeller is None or slot.length % self.cfg.dagger_every:
            return -1
        label = int(slot.labeller.act(slot.observation()))
        self.dagger_labels += 1
        self.dagger_agree += int(label == action)
        return label

    def _pace(self) -> None:
        for slot in self.slots:
            if slot.sender.needs_pacing():  # the learner is behind: wait rather than drop
                self.paced_s += slot.sender.wait_for_room(self.cfg.pace_timeout_s, self.stop)
        t0, s0, _ = self._rate
        now = time.monotonic()
        if now - t0 >= 1.0:
            self._rate = (now, self.env_steps, (self.env_steps - s0) / (now - t0))

    def _publish_episode(self, slot: EnvSlot, event: str) -> None:
        success = event == SUCCESS_EVENT
        self.recent.append((slot.ret, success))
        msg = wire.Episode(
            actor=slot.name,
            episode=slot.episodes,
            return_=slot.ret,
            length=slot.length,
            event=event,
            success=success,
            policy_version=self.weights.version,
            epsilon=float(self.epsilon),
            scene=self.cfg.scene if self.cfg.env_id.startswith("oda/") else self.cfg.env_id,
            env_steps=self.env_steps,
            demo=self.teacher is not None,
        )
        slot.episodes += 1
        self.episodes += 1
        slot.episodes_pub.put(wire.encode(msg))

    def _budget_spent(self) -> bool:
        c = self.cfg
        return (c.max_env_steps is not None and self.env_steps >= c.max_env_steps) or (
            c.max_episodes is not None and self.episodes >= c.max_episodes
        )

    # ------------------------------------------------------------ the process

    def snapshot(self) -> dict:
        recent = list(self.recent)
        snap = {
            M.ENV_STEPS: self.env_steps,
            M.ENV_STEPS_PER_S: round(self._rate[2], 2),
            M.EPISODES: self.episodes,
            M.SUCCESS_RATE: (sum(s for _, s in recent) / len(recent)) if recent else None,
            M.EPISODIC_RETURN: (sum(r for r, _ in recent) / len(recent)) if recent else None,
            M.EPSILON: round(self.epsilon, 4),
            M.ENV: self.cfg.env_id,
            M.DEPTH_SOURCE: self.source.name,
            M.PACED_S: round(self.paced_s, 3),
            **self._dagger_snapshot(),
            **self._layers_snapshot(),
            **senders_snapshot([s.sender for s in self.slots]),
            **self.source.snapshot(),
        }
        if self.weights is not None:
            snap |= self.weights.snapshot()
        return snap

    def _dagger_snapshot(self) -> dict:
        if not self.cfg.dagger_every:
            return {}
        agree = self.dagger_agree / self.dagger_labels if self.dagger_labels else None
        return {M.DAGGER_LABELS: self.dagger_labels, M.DAGGER_AGREEMENT: agree}

    def _layers_snapshot(self) -> dict:
        if self.teacher is not None:
            base = getattr(getattr(self.teacher, "policy", None), "policy", None)  # the guide's
            return {M.TEACHER: self.teacher.name} | ({M.TEACHER_BASE: base.name} if base else {})
        if self.train_shield is not None:
            return self.train_shield.snapshot()
        return {}

    def run(self) -> dict:
        """Act until stopped or the budget is spent; drain the backlogs; return the metrics."""
        try:
            with serve_metrics(self.session, self.cfg.run, "actor", self.name, self.snapshot):
                while not self.stop.is_set() and not self._budget_spent():
                    try:
                        self._vector_step()
                    except SourceStopped:  # stopped mid-step in a depth outage: drop that step
                        break
                for slot in self.slots:
                    last = slot.builder.take()
                    if last is not None:
                        slot.sender.submit(last)
                self._drain(self.cfg.drain_s)
                return self.snapshot()
        finally:
            self.close()

    def _drain(self, timeout_s: float) -> None:
        if len(self.slots) == 1:
            self.sender.drain(timeout_s)
            return
        deadline = time.monotonic() + timeout_s  # the streams drain side by side
        while (left := deadline - time.monotonic()) > 0 and (
            pending := [s.sender for s in self.slots if s.sender.pending]
        ):
            for sender in pending:
                sender.drain(min(0.02, left))

    def _close_slots(self) -> None:
        for slot in self.slots:
            slot.close()

    def close(self) -> None:
        self._close_slots()
        self.source.close()
        if self.weights is not None:
            self.weights.close()
