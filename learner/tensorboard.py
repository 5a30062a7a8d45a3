"""TensorBoard event files for a run: `runs/<run>/tensorboard/`, under CleanRL's names.

`tensorboard --logdir runs` then shows every run's curves beside those of other libraries
(CleanRL writes `charts/episodic_return`, `charts/SPS`, `losses/td_loss`, `losses/q_values`
the same way). The x-axis of every scalar is the global step: transitions inserted, the
env steps of all actors (CleanRL's `global_step`).

- each training episode (the actors' summaries; teacher flights excluded):
  `charts/episodic_return`, `charts/episodic_length`, `charts/success`;
- every `every_s` from the learner's own metrics: TD loss, mean Q, `charts/SPS` (env
  steps per second as the learner inserts them), updates/s, replay fill, policy lag, and
  the windows behind `oda metrics` (return and success of the last 100 episodes);
- every `fleet_every_s` from the other processes' metrics (one Zenoh query on a thread of
  its own, never the learner's): the actors' depth round trip (p50 and worst p99), the
  depth service's forward p99 and the actors' ε.

The learner thread calls `episode` and `scalars`; the writer's own thread writes the file.
"""

from __future__ import annotations

import math
import threading
import time
from pathlib import Path

from common import metric_names as M

TB_DIR = "tensorboard"  # runs/<run>/tensorboard/
SUCCESS = "charts/success"  # one episode's success (0/1); M.SUCCESS_RATE is its window

# The learner's metrics written as they are named (common/metric_names.py), and SPS.
LEARNER_SCALARS = (
    M.TD_LOSS,
    M.Q_VALUES,
    M.UPDATES_PER_S,
    M.REPLAY_FILL,
    M.SAMPLES_PER_INSERT,
    M.POLICY_LAG,
    M.EPISODIC_RETURN,
    M.SUCCESS_RATE,
    M.UPDATES,
)
EPISODIC_RETURN_WINDOW = "charts/episodic_return_mean100"  # the window, apart from episodes


def _number(x: object) -> float | None:
    if isinstance(x, bool) or not isinstance(x, int | float) or not math.isfinite(x):
        return None
    return float(x)


def fleet_scalars(components: list) -> dict[str, float]:
    """The other processes' figures worth a curve, from `collect_metrics`'s list."""
    out: dict[str, float] = {}
    actors = [c.values for c in components if c.role == "actor"]
    svcs = [c.values for c in components if c.role == "depthsvc"]

    def values(rows: list[dict], key: str) -> list[float]:
        return [v for r in rows if (v := _number(r.get(key))) is not None]

    if p50 := values(actors, M.DEPTH_RTT_MS_P50):
        out[M.DEPTH_RTT_MS_P50] = sum(p50) / len(p50)  # the actors' mean
    if p99 := values(actors, M.DEPTH_RTT_MS_P99):
        out[M.DEPTH_RTT_MS_P99] = max(p99)  # the worst actor's
    if infer := values(svcs, M.SVC_INFER_MS_P99):
        out[M.SVC_INFER_MS_P99] = max(infer)
    if eps := values(actors, M.EPSILON):
        out[M.EPSILON] = sum(eps) / len(eps)
    if sps := values(actors, M.ENV_STEPS_PER_S):
        out[M.ENV_STEPS_PER_S] = sum(sps)  # all actors' env loops together
    return out


class TensorBoardLog:
    """One run's event files; `close()` flushes them (use as a context manager)."""

    def __init__(
        self,
        log_dir: Path,
        session=None,
        run: str | None = None,
        every_s: float = 5.0,
        fleet_every_s: float = 10.0,
    ) -> None:
        from torch.utils.tensorboard import SummaryWriter

        self.log_dir = Path(log_dir)
        self.writer = SummaryWriter(str(self.log_dir), flush_secs=10)
        self.every_s, self._next = every_s, 0.0
        self._step = 0  # the latest global step, for the fleet thread's points
        self._stop = threading.Event()
        self._fleet: threading.Thread | None = None
        if session is not None and run is not None:
            self._fleet = threading.Thread(
                target=self._poll_fleet, args=(session, run, fleet_every_s), daemon=True,
                name="tensorboard-fleet",
            )  # fmt: skip
            self._fleet.start()

    def episode(self, ret: float, length: int, success: bool, step: int) -> None:
        """One training episode at global step `step`."""
        self.writer.add_scalar(M.EPISODIC_RETURN, ret, step)
        self.writer.add_scalar(M.EPISODIC_LENGTH, length, step)
        self.writer.add_scalar(SUCCESS, 1.0 if success else 0.0, step)

    def scalars(self, snap: dict, step: int, force: bool = False) -> bool:
        """The learner's metrics snapshot at `step`, at most every `every_s` (or `force`).
        True when written."""
        self._step = step
        now = time.monotonic()
        if not force and now < self._next:
            return False
        self._next = now + self.every_s
        for key in LEARNER_SCALARS:
            if (v := _number(snap.get(key))) is not None:
                tag = EPISODIC_RETURN_WINDOW if key == M.EPISODIC_RETURN else key
                self.writer.add_scalar(tag, v, step)
        if (sps := _number(snap.get(M.INSERTS_PER_S))) is not None:
            self.writer.add_scalar(M.SPS, sps, step)
        return True

    def _poll_fleet(self, session, run: str, every_s: float) -> None:
        from common.metrics import collect_metrics

        while not self._stop.wait(every_s):
            try:
                found = fleet_scalars(collect_metrics(session, run, timeout_s=1.0))
            except Exception:  # a closing session must not end in a traceback
                return
            for tag, v in found.items():
                self.writer.add_scalar(tag, v, self._step)

    def flush(self) -> None:
        self.writer.flush()

    def close(self) -> None:
        self._stop.set()
        if self._fleet is not None:
            self._fleet.join(timeout=3.0)
        self.writer.close()

    def __enter__(self) -> TensorBoardLog:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
