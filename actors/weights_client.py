"""The actor's local copy of the Q-network, kept current without blocking the env loop.

A subscriber on `oda/<run>/weights` with a ring channel of capacity 1 (a slow actor skips
stale versions, never queues them) and, at start, a query of the same key so a new actor
acts with the latest weights at once. `poll()` runs between env steps: it never waits, and
loads a new version only when one has arrived. Bad weights are counted, never fatal.

With a verifier (`oda actor --weights-key`, common/signing.py) a message is loaded only if
its signature holds for this run (else `weights/rejected/signature`) and its (epoch,
version) is above the adopted one's (else `weights/rejected/replayed`): a restarted
learner has a later epoch, so its first versions count even below the last ones seen.
"""

from __future__ import annotations

import time
from collections import deque
from typing import Any

import numpy as np
import zenoh

from common import keys, wire
from common import metric_names as M
from common.net_config import NetConfig
from common.signing import WeightsVerifier


class WeightsClient:
    def __init__(
        self,
        session: zenoh.Session,
        run: str,
        frame_shape: tuple[int, ...],
        vec_dim: int,
        n_actions: int,
        query_timeout_s: float = 5.0,
        stack: int = 1,
        verifier: WeightsVerifier | None = None,
    ) -> None:
        self.verifier = verifier
        self.frame_shape, self.vec_dim, self.n_actions = tuple(frame_shape), vec_dim, n_actions
        self.net: Any = None
        self.version = 0  # 0 with net None: no weights yet (random actions)
        self.epoch = 0  # the adopted weights' learner epoch (signed weights)
        self.step = 0
        self.stack = stack  # frames per network input; the net config's once weights arrive
        self.adopted = 0
        self.rejected: dict[str, int] = {}
        self.adoptions: deque[tuple[int, float]] = deque(maxlen=1000)  # (version, monotonic)
        self._sub = session.declare_subscriber(keys.weights(run), zenoh.handlers.RingChannel(1))
        # At start, before the first step: ask the learner's queryable for the latest, so
        # the first action already uses it. Returns at once when no learner answers.
        self._replies = [
            r.ok.payload.to_bytes()
            for r in session.get(keys.weights(run), timeout=query_timeout_s)
            if r.ok is not None
        ]

    def poll(self) -> bool:
        """Adopt the newest weights that arrived since the last call; True if adopted."""
        adopted = False
        while self._replies:  # the start-up query: only if newer than what we have
            adopted |= self._adopt(self._replies.pop(), only_newer=True)
        sample = self._sub.try_recv()
        if sample is not None:  # a broadcast: in order, so a restarted learner's v0 counts too
            adopted |= self._adopt(sample.payload.to_bytes(), only_newer=False)
        return adopted

    def _reject(self, reason: str) -> bool:
        self.rejected[reason] = self.rejected.get(reason, 0) + 1
        return False

    def _adopt(self, payload: bytes, only_newer: bool) -> bool:
        try:
            msg = wire.decode(payload, wire.Weights)
        except wire.WireError as err:
            return self._reject(err.reason)
        if self.verifier is not None:
            if not self.verifier.verify(msg):  # before anything of it is used
                return self._reject("signature")
            if self.net is not None and (msg.epoch, msg.version) <= (self.epoch, self.version):
                # the same message again (a query's answer and the broadcast): not an attack
                same = (msg.epoch, msg.version) == (self.epoch, self.version)
                return False if same else self._reject("replayed")
        elif self.net is not None and (
            msg.version == self.version or (only_newer and msg.version < self.version)
        ):
            return False
        try:
            net = NetConfig.from_json(msg.net)
        except ValueError:
            return self._reject("bad_value")
        if (net.frame_shape, net.vec_dim, net.n_actions) != (
            self.frame_shape,
            self.vec_dim,
            self.n_actions,
        ):
            return self._reject("bad_shape")
        try:
            self._load(net, msg.data)
        except (ValueError, RuntimeError):
            return self._reject("bad_value")
        self.version, self.step, self.epoch = msg.version, msg.step, msg.epoch
        self.adopted += 1
        self.adoptions.append((msg.version, time.monotonic()))  # adoption latency (bench)
        return True

    def _load(self, config: NetConfig, data: bytes) -> None:
        from common.qnet import build_qnet
        from common.weights import load_net_bytes

        net = self.net if self.net is not None and self.net.net_config == config else None
        net = net or build_qnet(config)
        load_net_bytes(net, data)  # ValueError on bytes that do not fit
        self.net = net.eval()
        self.stack = config.stack

    def greedy_action(self, frames: np.ndarray, vec: np.ndarray) -> int:
        """argmax_a Q(s, a) with the local copy. frames [stack, *frame_shape], vec [vec_dim]."""
        return int(self.greedy_actions(np.asarray(frames)[None], np.asarray(vec)[None])[0])

    def greedy_actions(self, frames: np.ndarray, vecs: np.ndarray) -> np.ndarray:
        """argmax_a Q(s_i, a) for N states in one forward (a vectorised actor's envs).
        frames [N, stack, *frame_shape], vecs [N, vec_dim] → int64 [N]."""
        import torch

        with torch.inference_mode():
            f = torch.from_numpy(np.ascontiguousarray(frames))  # [N, stack, ...]
            v = torch.from_numpy(np.ascontiguousarray(vecs, dtype=np.float32))  # [N, vec_dim]
            return self.net(f, v).argmax(dim=1).numpy()  # [N]

    def snapshot(self) -> dict:
        return {
            M.POLICY_VERSION: self.version,
            M.LEARNER_STEP: self.step,
            M.WEIGHTS_ADOPTED: self.adopted,
            M.WEIGHTS_VERIFIED: self.verifier is not None,
            **M.by(M.WEIGHTS_REJECTED, self.rejected),
        }

    def close(self) -> None:
        self._sub.undeclare()
