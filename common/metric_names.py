"""Every metric key, in one place: CleanRL's namespaces (`charts/…`, `losses/…`, `perf/…`).

Producers (actors, learner, depth service) build their snapshot dicts from these names and
readers (`oda metrics`, `oda up`'s live row and status line, bench/, tests) look them up by
the same names, so no key is spelled twice. A key is `<group>/<name>`; the group says what
the figure is about (docs/PROTOCOL.md "Metric names" has the table):

- `charts/`   learning progress and its x-axes: episodes, returns, success, ε, steps
- `losses/`   the learner's TD loss and Q values (CleanRL's `losses/td_loss`, `q_values`)
- `perf/`     throughput and time: steps/s, updates/s, inserts/s, update cost, pacing
- `replay/`   the learner's replay buffer: size, fill, samples per insert, lost chunks
- `delivery/` the experience stream, sender side (actor) and receiver side (learner)
- `weights/`  weights broadcast (learner) and adoption (actor)
- `depth/`    an actor's depth-service client; `depthsvc/` the service's own figures
- `shield/`, `teacher/` the training layers of an actor
- `checkpoint/`, `best/` the learner's checkpoints and best-window weights
- `restarts/<role>` a supervisor's restarts of crashed children (`oda up`, `oda actor`)
- `rejected/<reason>`, `events/<event>`: counters by reason / episode end

Identity fields stay un-prefixed: `role`, `id`, `time`, `error`, `algo`, `env`,
`policy_version`, `depth` (the actor's depth source), `delivery` (the delivery mode).
"""

from __future__ import annotations

# ---- identity (un-prefixed) -------------------------------------------------------------
ROLE, IDENT, TIME, ERROR = "role", "id", "time", "error"
ALGO, ENV, POLICY_VERSION = "algo", "env", "policy_version"
DEPTH_SOURCE, DELIVERY_MODE = "depth", "delivery"
IDENTITY = (ROLE, IDENT, TIME, ERROR, ALGO, ENV, POLICY_VERSION, DEPTH_SOURCE, DELIVERY_MODE)

# ---- charts/: learning progress ---------------------------------------------------------
EPISODES = "charts/episodes"
EPISODIC_RETURN = "charts/episodic_return"  # mean over the last 100 episodes in metrics
EPISODIC_LENGTH = "charts/episodic_length"  # in the episode logs (one episode per line)
SUCCESS_RATE = "charts/success_rate"  # last 100 episodes
EPSILON = "charts/epsilon"
ENV_STEPS = "charts/env_steps"  # an actor's steps (CleanRL's global_step)
UPDATES = "charts/updates"  # the learner's gradient steps

# ---- losses/ ----------------------------------------------------------------------------
TD_LOSS = "losses/td_loss"  # mean over the last 100 updates
Q_VALUES = "losses/q_values"  # mean Q(s, a) of the batch, last 100 updates

# ---- perf/ ------------------------------------------------------------------------------
ENV_STEPS_PER_S = "perf/env_steps_per_s"  # CleanRL's SPS
SPS = "charts/SPS"  # CleanRL's own name: TensorBoard's env steps/s (learner/tensorboard.py)
PACED_S = "perf/paced_s"  # seconds the env loop waited for room in the backlog
UPDATES_PER_S = "perf/updates_per_s"
INSERTS_PER_S = "perf/inserts_per_s"
UPDATE_MS = "perf/update_ms"  # running mean of one update's wall time
UPDATES_DEFERRED = "perf/updates_deferred"
INGEST_S = "perf/ingest_s"  # learner-thread seconds draining the inbox
TRAIN_S = "perf/train_s"  # learner-thread seconds in train slices
POLICY_LAG = "perf/policy_lag"  # versions between acting and inserting, last 200 chunks

# ---- replay/ ----------------------------------------------------------------------------
INSERTS = "replay/inserts"  # transitions ever inserted (drives ε)
REPLAY_SIZE = "replay/size"
REPLAY_CAPACITY = "replay/capacity"
REPLAY_FILL = "replay/fill"
REPLAY_RATIO = "replay/ratio"  # the configured updates · batch per transition
SAMPLES_PER_INSERT = "replay/samples_per_insert"  # the measured one
ACTORS_SEEN = "replay/actors_seen"
LOST_CHUNKS = "replay/lost_chunks"  # total; per actor: LOST_CHUNKS + "/<actor>"

# ---- delivery/: the actor's sender ------------------------------------------------------
CHUNKS_SUBMITTED = "delivery/chunks_submitted"
CHUNKS_SENT = "delivery/chunks_sent"
CHUNKS_RESENT = "delivery/chunks_resent"
CHUNKS_ACKED = "delivery/chunks_acked"
CHUNKS_DROPPED = "delivery/chunks_dropped"
TRANSITIONS_DROPPED = "delivery/transitions_dropped"
CHUNKS_ABANDONED = "delivery/chunks_abandoned"
RESEND_TIMEOUTS = "delivery/resend_timeouts"
BACKLOG = "delivery/backlog"
IN_FLIGHT = "delivery/in_flight"
CREDIT = "delivery/credit"
RTO_S = "delivery/rto_s"
SRTT_S = "delivery/srtt_s"
ACKS_REJECTED = "delivery/acks_rejected"  # by reason: ACKS_REJECTED + "/<reason>"

# ---- delivery/: the learner's receiver --------------------------------------------------
CHUNKS_RECEIVED = "delivery/chunks_received"  # accepted (new or duplicate), acked
DUPLICATES = "delivery/duplicates"
INBOX = "delivery/inbox"
STAGED = "delivery/staged"
ACKS_SENT = "delivery/acks_sent"

# ---- rejected/, events/ -----------------------------------------------------------------
REJECTED = "rejected"  # total; by reason: REJECTED + "/<reason>"
EVENTS = "events"  # episode ends by event: EVENTS + "/<event>"

# ---- weights/ ---------------------------------------------------------------------------
WEIGHTS_QUERIES = "weights/queries"  # learner: queries for the latest weights answered
WEIGHTS_ADOPTED = "weights/adopted"  # actor
WEIGHTS_REJECTED = "weights/rejected"  # actor, by reason: WEIGHTS_REJECTED + "/<reason>"
WEIGHTS_SIGNED = "weights/signed"  # learner: whether its broadcasts carry a signature
WEIGHTS_VERIFIED = "weights/verified"  # actor: whether it checks signatures (--weights-key)
LEARNER_STEP = "weights/learner_step"  # actor: the step the adopted weights carry

# ---- checkpoint/, best/ -----------------------------------------------------------------
CHECKPOINTS = "checkpoint/written"
CHECKPOINT_S = "checkpoint/last_s"
CHECKPOINT_ERROR = "checkpoint/error"
BEST_WINDOW_SUCCESS = "best/window_success"  # envs with a success flag (oda/UavNav-v0)
BEST_WINDOW_RETURN = "best/window_return"  # envs without one: by mean return (CartPole-v1)
BEST_ERROR = "best/error"

# ---- restarts/: a supervisor's (role "supervisor") -------------------------------------
RESTARTS = "restarts"  # by role: RESTARTS + "/<role>"; the live row: the sum
SUPERVISOR = "supervisor"  # the role a supervisor's metrics answer under

# ---- depth/: an actor's depth-service client --------------------------------------------
DEPTH_REQUESTS = "depth/requests"
DEPTH_FAILED_ROUNDS = "depth/failed_rounds"
DEPTH_OUTAGES = "depth/outages"
DEPTH_MODEL_VERSION = "depth/model_version"
DEPTH_RTT_MS_P50 = "depth/rtt_ms_p50"
DEPTH_RTT_MS_P99 = "depth/rtt_ms_p99"

# ---- shield/, teacher/ ------------------------------------------------------------------
SHIELD_VETOES = "shield/vetoes"
SHIELD_EPISODE_VETOES = "shield/episode_vetoes"
SHIELD_P = "shield/p"
SHIELD_EPISODES = "shield/episodes"
TEACHER = "teacher/name"
TEACHER_BASE = "teacher/base"
TEACHER_EPISODES = "teacher/episodes"  # the learner: demonstration flights, kept out of charts/
PRETRAIN_UPDATES = "teacher/pretrain_updates"  # the learner: DQfD pre-training updates done
PRETRAIN_TARGET = "teacher/pretrain_target"  # … of how many (--pretrain-updates)
DEMO_FILE_RECORDS = "teacher/demo_file_records"  # records loaded from --demos files
DAGGER_LABELS = "teacher/dagger_labels"  # a DAgger student: states the planner labelled
DAGGER_AGREEMENT = "teacher/dagger_agreement"  # … of which the flown action was the label's

# ---- depthsvc/: the depth service -------------------------------------------------------
SVC_REQUESTS = "depthsvc/requests"
SVC_REQUESTS_PER_S = "depthsvc/requests_per_s"
SVC_REPLIES = "depthsvc/replies"
SVC_BATCHES = "depthsvc/batches"
SVC_BATCH_SIZE_MEAN = "depthsvc/batch_size_mean"
SVC_QUEUE_DEPTH = "depthsvc/queue_depth"
SVC_QUEUE_MS_P50 = "depthsvc/queue_ms_p50"
SVC_QUEUE_MS_P99 = "depthsvc/queue_ms_p99"
SVC_INFER_MS_P50 = "depthsvc/infer_ms_p50"
SVC_INFER_MS_P99 = "depthsvc/infer_ms_p99"
SVC_MODEL_VERSION = "depthsvc/model_version"
SVC_MAX_BATCH = "depthsvc/max_batch"
SVC_ERRORS = "depthsvc/errors"  # by kind: SVC_ERRORS + "/<kind>"


# ---- the live row's own (common/app/progress.py `summarize`) ----------------------------
ACTORS = "actors"  # actors answering
SVC_REPLICAS = "depthsvc/replicas"  # depth-service replicas answering
SVC_P99_MS = "depthsvc/p99_ms"  # worst replica's queue p99 + forward p99

# The order `oda metrics` shows the groups in (identity first; others after, by name).
GROUPS = (
    "", "charts", "losses", "perf", "replay", "delivery", "weights", "rejected", "events",
    "depth", "depthsvc", "shield", "teacher", "checkpoint", "best", "restarts",
)  # fmt: skip


def by(group: str, counts: dict[str, int]) -> dict[str, int]:
    """{reason: n} → {"<group>/<reason>": n}, sorted: counters by reason as flat keys."""
    return {f"{group}/{k}": v for k, v in sorted(counts.items())}


def group_of(key: str) -> str:
    """The namespace of a key ("perf/updates_per_s" → "perf"); identity fields → ""."""
    return key.split("/", 1)[0] if "/" in key else ""


def episode_log_line(episode: dict) -> dict:
    """An `Episode`'s JSON (common/wire.py, unchanged) with CleanRL's names beside its own,
    as runs/<run>/episodes.jsonl and learner_episodes.jsonl write it."""
    return {
        **episode,
        EPISODIC_RETURN: episode["return"],
        EPISODIC_LENGTH: episode["length"],
    }
