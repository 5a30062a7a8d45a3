"""The learner process: ingest experience, train at the replay ratio, broadcast weights.

Wiring, in one place:

    Zenoh threads ── exp/*, episodes/* callbacks ──▶ Inbox (bounded; size check only)
    learner thread ─ drain Inbox → decode/validate → ReplayBuffer.add_chunk → acks
                   ─ updates_due(replay ratio) → DQNAgent.update → every N: broadcast
                   ─ every few s: metrics snapshot; every M s: checkpoint (background)
    Zenoh threads ── weights queryable (latest bytes), metrics queryable (frozen dict)

Only the learner thread touches the replay buffer, the agent and the stats; Zenoh's
threads only enqueue bytes or return already-built bytes.
"""

from __future__ import annotations

import json
import threading
import time
from contextlib import ExitStack
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any, TextIO

import zenoh

from common import keys, wire
from common import metric_names as M
from common.demos import DemoFileError
from common.metrics import serve_metrics
from common.net_config import NetConfig
from common.signing import SigningError, WeightsSigner, run_key, signer_from
from common.weights import net_to_bytes
from learner.acks import AckSender
from learner.best import RETURN, SUCCESS, BestKeeper, best_by_env
from learner.broadcast import WeightsBroadcaster
from learner.checkpoint import (
    CheckpointWriter,
    load_sound_checkpoint,
    restore_agent,
    take_snapshot,
    weights_metadata,
)
from learner.config import FIXED, LearnerConfig
from learner.demo_replay import load_demo_files, new_replay, read_demo_files
from learner.dqn import DQNAgent, DQNConfig, updates_due
from learner.envspec import net_config_for_env
from learner.ingest import (
    DUPLICATE,
    EPISODE,
    EXP,
    FULL,
    NEW,
    Inbox,
    Message,
    Staging,
    decode_chunk,
)
from learner.stats import LearnerStats
from learner.tensorboard import TB_DIR, TensorBoardLog


class LearnerError(RuntimeError):
    """A learner that cannot start (e.g. `--resume` of a run without checkpoints)."""


class Learner:
    """Use as a context manager around `run()`; see the module docstring."""

    def __init__(self, cfg: LearnerConfig, session: zenoh.Session) -> None:
        self.cfg, self.session = cfg, session
        self.run_dir = Path(cfg.runs_dir) / cfg.run
        self.ckpt_dir = self.run_dir / "checkpoints"
        self.resume_note: str | None = None  # a newer checkpoint was torn or corrupt
        loaded = self._load_resume() if cfg.resume else None
        counters: dict[str, Any] = loaded.state["counters"] if loaded else {}
        if loaded:  # the saved hyper-parameters win: a resumed run is the same run
            self.dqn_cfg = DQNConfig.from_saved(loaded.state["dqn_config"])
            net = NetConfig.from_json(loaded.state["net_config"])
        else:
            self.dqn_cfg = cfg.dqn
            net = net_config_for_env(cfg.env_id, cfg.dqn.variant.dueling, cfg.frame_stack)
        self.agent = DQNAgent(self.dqn_cfg, net, cfg.device)
        self.replay = (loaded.replay if loaded else None) or new_replay(
            self.dqn_cfg, self.agent.net_config
        )
        if cfg.prefault_replay and not loaded:  # a loaded buffer was written whole already
            self.replay.prefault()
        if loaded:
            restore_agent(self.agent, loaded)
        self.stats = LearnerStats(
            updates=self.agent.updates, inserted=int(counters.get("inserted", 0))
        )
        self.stats.episodes = int(counters.get("episodes", 0))
        self.pretrained = int(counters.get("pretrained", 0))  # pre-training updates done
        self.demo_file_records = 0 if loaded else self._load_demo_files()
        self._check_pretraining()
        self.version = int(counters.get("version", -1))
        self.resumed_from = str(loaded.path) if loaded else None
        self.inbox = Inbox(cfg.inbox_items, cfg.inbox_bytes)
        self.staging = Staging(cfg.staging_chunks, cfg.credit_per_actor)
        self._next_ack_refresh = 0.0
        self.writer = CheckpointWriter(self.ckpt_dir, cfg.keep_checkpoints)
        self.best = BestKeeper(self.run_dir, by=cfg.best_by or best_by_env(cfg.env_id))
        self._stack = ExitStack()
        self._can_sample = True
        self._episode_log: TextIO | None = None  # opened by __enter__, with the run folder
        self._teachers: set[str] = set()  # actors whose chunks are demonstrations
        self.tensorboard: TensorBoardLog | None = None  # opened by __enter__
        # Zenoh publishers: declared here, closed by __exit__
        self.broadcaster = WeightsBroadcaster(session, cfg.run, self._signer())
        self.acks = AckSender(session, cfg.run)

    # ---- set-up ------------------------------------------------------------------------
    def _signer(self) -> WeightsSigner:
        """The weights' signer: --signing-key, or the run's own key (made if absent)."""
        try:
            return signer_from(self.cfg.signing_key or run_key(self.run_dir)[0])
        except SigningError as exc:
            raise LearnerError(f"--signing-key: {exc}") from None

    def _load_resume(self):
        """The newest sound checkpoint; the ones passed over are named in `resume_note`."""
        loaded, skipped = load_sound_checkpoint(self.ckpt_dir)
        passed = "; ".join(f"{p.name} {why}" for p, why in skipped)
        if loaded is None:
            what = f"sound checkpoint (passed over {passed})" if skipped else "checkpoint"
            raise LearnerError(f"--resume {self.cfg.run}: no {what} under {self.ckpt_dir}")
        if skipped:
            self.resume_note = f"passed over {passed}; resuming from {loaded.path.name}"
        return loaded

    def _load_demo_files(self) -> int:
        """--demos: every file's records into the demonstration partition; their count."""
        if not self.cfg.demo_files:
            return 0
        if self.replay.demos is None:  # before reading what could not be kept
            raise LearnerError("--demos needs a demonstration partition (--demo-capacity)")
        try:
            demos = read_demo_files(list(self.cfg.demo_files), self.agent.net_config)
            return load_demo_files(self.replay, demos)
        except DemoFileError as exc:
            raise LearnerError(f"--demos: {exc}") from None

    def _check_pretraining(self) -> None:
        ring = self.replay.demos
        if self._pretrain_left() and (ring is None or not ring.transitions_added):
            raise LearnerError(
                "--pretrain-updates: the run holds no demonstrations to pre-train on (--demos)"
            )

    def _pretrain_left(self) -> int:
        return max(0, self.dqn_cfg.pretrain_updates - self.pretrained)

    def __enter__(self) -> Learner:
        run, s = self.cfg.run, self.session
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self._write_resolved_config()
        self._episode_log = self._stack.enter_context(
            open(self.run_dir / "learner_episodes.jsonl", "a")
        )
        for key, channel in ((keys.exp_all(run), EXP), (keys.episodes_all(run), EPISODE)):
            sub = s.declare_subscriber(key, self._callback(channel))
            self._stack.callback(sub.undeclare)
        self._stack.callback(self.broadcaster.close)
        self._stack.callback(self.acks.close)
        if self.cfg.tensorboard:  # runs/<run>/tensorboard/: CleanRL's names, global step
            self.tensorboard = TensorBoardLog(self.run_dir / TB_DIR, s, run)
            self._stack.callback(self.tensorboard.close)
        self._publish_metrics()
        self._stack.enter_context(
            serve_metrics(s, run, "learner", self.cfg.ident, lambda: self.stats.frozen)
        )
        self.broadcast()  # actors that start now act with these weights at once
        return self

    def _callback(self, channel: str):
        inbox = self.inbox

        def on_sample(sample: zenoh.Sample) -> None:  # Zenoh thread: size check + enqueue only
            inbox.offer(channel, str(sample.key_expr), sample.payload)

        return on_sample

    def _write_resolved_config(self) -> None:
        doc = {
            **asdict(replace(self.cfg, dqn=self.dqn_cfg)),
            "net": self.agent.net_config.to_json(),
        }
        doc["runs_dir"], doc["resumed_from"] = str(self.cfg.runs_dir), self.resumed_from
        (self.run_dir / "learner_config.json").write_text(json.dumps(doc, indent=1, default=str))

    def __exit__(self, *exc) -> None:
        try:
            if self.cfg.checkpoint_on_exit:
                self.writer.wait()
                self.checkpoint(block=True)
        finally:
            self._stack.close()

    # ---- the loop ----------------------------------------------------------------------
    def run(self, stop: threading.Event | None = None) -> None:
        """Drain, train, publish, checkpoint until `stop` is set or `max_updates` reached."""
        stop = stop or threading.Event()
        now = time.monotonic()
        next_metrics, next_ckpt = now, now + (self.cfg.checkpoint_every_s or float("inf"))
        while not stop.is_set() and not self._budget_spent():
            due = self._due() if self._can_sample else 0  # nothing to sample: wait for data
            if self.cfg.delivery != FIXED or not self._behind():
                self._drain(timeout_s=0.0 if due else 0.02)  # adaptive: always, time-bounded
            self._insert_staged()
            self._refresh_acks()
            self.acks.flush()
            self._train_slice()
            now = time.monotonic()
            if now >= next_metrics:
                self._publish_metrics()
                next_metrics = now + self.cfg.metrics_every_s
            if now >= next_ckpt:
                self.checkpoint(block=False)
                next_ckpt = now + self.cfg.checkpoint_every_s
        while item := self.staging.pop():  # acked chunks are kept: into the last checkpoint
            self._insert(*item)
        self._publish_metrics()
        if self.tensorboard is not None:  # the final figures, whatever the throttle says
            self.tensorboard.scalars(self.stats.frozen, self.stats.inserted, force=True)

    def _budget_spent(self) -> bool:
        return self.cfg.max_updates is not None and self.agent.updates >= self.cfg.max_updates

    def _due(self) -> int:
        """Updates to run now: pre-training's first (online data waits in staging, the
        actors' credit shrinks), then the replay ratio's on online updates alone."""
        if left := self._pretrain_left():
            return left
        online = self.agent.updates - self.pretrained
        return updates_due(self.stats.inserted, online, self.dqn_cfg)

    def _behind(self) -> bool:
        """More than `max_update_lag` updates behind the replay ratio: insert nothing now."""
        lag = self.cfg.max_update_lag
        return lag is not None and self._can_sample and self._due() > lag

    def _drain(self, timeout_s: float) -> None:
        """Decode, validate, stage and ack what the inbox holds, for at most ingest_slice_s."""
        t0 = time.monotonic()
        deadline = t0 + self.cfg.ingest_slice_s
        while msgs := self.inbox.take(max_items=16, timeout_s=timeout_s):
            timeout_s = 0.0
            for msg in msgs:
                self._handle(msg)
            if time.monotonic() >= deadline:
                break
        self.stats.ingest_s += time.monotonic() - t0

    def _insert_staged(self) -> None:
        """Staged chunks into the replay buffer while the replay ratio allows (fixed: all)."""
        while len(self.staging) and (self.cfg.delivery == FIXED or not self._behind()):
            actor, chunk = self.staging.pop()
            try:
                self._insert(actor, chunk)
            except wire.WireError as err:
                self.stats.reject(err.reason)
            if self.cfg.delivery != FIXED:  # its credit grew: say so (flush skips repeats)
                self._note_ack(actor, force=False)

    def _note_ack(self, actor: str, force: bool) -> None:
        st, now = self.staging, time.monotonic()
        credit = None if self.cfg.delivery == FIXED else st.credit(actor, now)
        self.acks.note(actor, st.acked_seq(actor), credit, force=force)

    def _refresh_acks(self) -> None:
        now = time.monotonic()
        if self.cfg.delivery == FIXED or now < self._next_ack_refresh:
            return
        self._next_ack_refresh = now + self.cfg.ack_refresh_s
        for actor in self.staging.actors():
            self._note_ack(actor, force=True)
        self.staging.forget_idle(now)

    def _handle(self, msg: Message) -> None:
        try:
            if msg.channel == EXP:
                self._ingest(msg)
            else:
                self._episode(msg)
        except wire.WireError as err:
            self.stats.reject(err.reason)
        except Exception:  # garbage must never stop the learner: counted, dropped
            self.stats.reject("internal")

    def _ingest(self, msg: Message) -> None:
        """Decode and validate a chunk, stage it and ack it as received (issue 18)."""
        r = self.replay
        chunk = decode_chunk(
            msg.payload, r.frame_shape, r.frame_dtype, r.vec_dim, self.agent.net_config.n_actions
        )
        actor = keys.last_chunk(msg.key)
        if chunk.actor != actor:
            raise wire.WireError("bad_value", f"actor {chunk.actor!r} on key of {actor!r}")
        if chunk.demo:  # its episodes are the teacher's, not the policy's being trained
            self._teachers.add(actor)
        known = r.is_duplicate(actor, chunk.seq, chunk.incarnation)
        verdict = self.staging.offer(actor, chunk, known, time.monotonic())
        if verdict == FULL:  # not acked: the actor resends it once there is room
            self.stats.reject("staging_full")
            return
        self.stats.chunks += 1
        if verdict == DUPLICATE:
            self.stats.duplicates += 1
        if self.cfg.delivery == FIXED and verdict == NEW:  # before issue 18: insert, then ack
            self._insert(*self.staging.pop())
        # Ack the highest seq of the actor's current stream (a resend of an older chunk, or
        # a new incarnation restarting at 0, must not ack more or less than that).
        self._note_ack(actor, force=True)

    def _insert(self, actor: str, chunk: wire.ExpChunk) -> None:
        r = self.replay
        try:
            res = r.add_chunk(chunk)
        except ValueError as exc:  # e.g. a chunk larger than the whole buffer
            raise wire.WireError("bad_shape", str(exc)) from None
        if res.duplicate:  # staging lets none through; counted if one ever is
            self.stats.duplicates += 1
            return
        self.stats.inserted += res.transitions
        self._can_sample = self._can_sample or res.transitions > 0
        if self.version >= 0:
            self.stats.lags.append(self.version - chunk.policy_version)

    def _episode(self, msg: Message) -> None:
        ep = wire.decode(msg.payload, wire.Episode)
        teacher = ep.actor in self._teachers
        line = {**M.episode_log_line(ep.as_json()), "learner_updates": self.agent.updates}
        self._episode_log.write(json.dumps({**line, "teacher": teacher}) + "\n")
        if teacher:  # a demonstration flight says nothing of the policy: not in the charts
            self.stats.teacher_episodes += 1
            return
        self.stats.episode(ep.return_, ep.success, ep.event)
        if self.tensorboard is not None:
            self.tensorboard.episode(ep.return_, ep.length, ep.success, self.stats.inserted)
        score = self.best.offer(ep.success, ep.return_)
        if score is not None:  # the best training window so far: keep these weights
            meta = weights_metadata(self.agent, self.counters())
            meta |= {self.best.meta_key: f"{score:.4f}", "window_episodes": str(self.best.window)}
            try:
                self.best.save(net_to_bytes(self.agent.online, meta))
            except OSError as exc:  # e.g. a full disk: keep training, say so in the metrics
                self.best.last_error = f"{type(exc).__name__}: {exc}"

    def _train_slice(self) -> None:
        """Updates for at most train_slice_s: the first always runs (training never starves
        behind ingest); a further one only if its expected cost fits, else it is deferred
        (ingest never starves behind training)."""
        t0 = time.monotonic()
        deadline, done = t0 + self.cfg.train_slice_s, 0
        while self._due() > 0 and not self._budget_spent():
            start = time.monotonic()
            if done and start + self.stats.update_s_mean > deadline:
                self.stats.deferred += 1
                break
            pretraining = self._pretrain_left() > 0
            try:
                batch = self.replay.sample(self.dqn_cfg.batch_size, demos_only=pretraining)
            except ValueError:  # too few valid transitions yet (e.g. all chains broken)
                self._can_sample = False  # until the next chunk stores something
                return
            cloning = pretraining and self.dqn_cfg.pretrain_loss == "bc"
            st = self.agent.imitate(batch) if cloning else self.agent.update(batch)
            if pretraining:
                self.pretrained += 1
                if not self._pretrain_left():  # online TD starts from the pre-trained net,
                    self.agent.sync_target()  # and the actors fly it at once
                    self.broadcast()
            if st.td_abs is not None:  # no-op unless PER; cloning leaves priorities be
                self.replay.update_priorities(batch.indices, st.td_abs)
            self.stats.updates = self.agent.updates
            self.stats.losses.append(st.loss)
            self.stats.mean_qs.append(st.mean_q)
            if self.agent.updates % self.dqn_cfg.weights_every == 0:
                self.broadcast()
            done += 1
            self.stats.note_update_s(time.monotonic() - start)
        self.stats.train_s += time.monotonic() - t0

    # ---- outputs -----------------------------------------------------------------------
    def broadcast(self) -> None:
        """Put the online weights with the next version number (and keep them as latest)."""
        self.version += 1
        self.broadcaster.publish(
            wire.Weights(
                version=self.version,
                algo=self.dqn_cfg.algo,
                net=self.agent.net_config.to_json(),
                step=self.stats.inserted,
                data=net_to_bytes(self.agent.online),
            )
        )

    def counters(self) -> dict[str, Any]:
        s = self.stats
        return {
            "updates": self.agent.updates,
            "inserted": s.inserted,
            "step": s.inserted,
            "version": self.version,
            "episodes": s.episodes,
            "pretrained": self.pretrained,
        }

    def checkpoint(self, block: bool) -> bool:
        """Snapshot now and write in the background (or wait, at exit)."""
        snap = take_snapshot(self.agent, self.counters(), self.replay)
        started = self.writer.submit(snap, self.replay)
        if block:
            self.writer.wait()
        return started

    def _publish_metrics(self) -> None:
        r, d, w, b = self.replay, self.dqn_cfg, self.writer, self.best
        learning_inserts = max(self.stats.inserted - d.min_fill, 1)
        online_updates = self.agent.updates - self.pretrained  # pre-training's are not paid for
        rejected = dict(self.stats.rejected)
        for reason, n in self.inbox.dropped.items():  # dropped before decoding, same counter
            rejected[reason] = rejected.get(reason, 0) + n
        self.stats.publish(
            {
                M.ALGO: d.algo,
                M.ENV: self.cfg.env_id,
                M.POLICY_VERSION: self.version,
                M.SAMPLES_PER_INSERT: online_updates * d.batch_size / learning_inserts,
                M.REPLAY_RATIO: d.replay_ratio,
                M.REPLAY_SIZE: r.size,
                M.REPLAY_CAPACITY: r.capacity,
                M.REPLAY_FILL: r.size / r.capacity,
                M.ACTORS_SEEN: len(r.streams),
                M.PRETRAIN_UPDATES: self.pretrained,
                M.PRETRAIN_TARGET: d.pretrain_updates,
                M.DEMO_FILE_RECORDS: self.demo_file_records,
                M.LOST_CHUNKS: sum(r.lost_by_actor.values()),
                **M.by(M.LOST_CHUNKS, r.lost_by_actor),
                M.REJECTED: sum(rejected.values()),
                **M.by(M.REJECTED, rejected),
                M.INBOX: len(self.inbox),
                M.STAGED: len(self.staging),
                M.DELIVERY_MODE: self.cfg.delivery,
                M.ACKS_SENT: self.acks.sent,
                M.WEIGHTS_QUERIES: self.broadcaster.queries,
                M.WEIGHTS_SIGNED: self.broadcaster.signer is not None,
                M.BEST_WINDOW_SUCCESS: b.best if b.has_best and b.by == SUCCESS else None,
                M.BEST_WINDOW_RETURN: b.best if b.has_best and b.by == RETURN else None,
                M.BEST_ERROR: self.best.last_error,
                M.CHECKPOINTS: w.written,
                M.CHECKPOINT_S: w.last_seconds,
                M.CHECKPOINT_ERROR: w.last_error,
            }
        )
        if self.tensorboard is not None:
            self.tensorboard.scalars(self.stats.frozen, self.stats.inserted)
