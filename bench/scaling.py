"""Scale on paper: how many actors one learner, one depth replica and one router serve.

    .venv/bin/python bench/scaling.py        # reads docs/bench_*.json, writes docs/SCALING.md

Every figure comes from a measured JSON in docs/ (the command that made it is quoted);
a missing one is said to be missing, never invented. Costs are per CPU-second of the
process that pays them wherever the bench measured CPU time, because the machine that
measured them is shared (wall-clock rates there understate a dedicated core).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

DOCS = Path(__file__).resolve().parents[1] / "docs"


@dataclass(frozen=True)
class Figure:
    """One measured number and where it came from."""

    value: float | None
    source: str

    def fmt(self, spec: str = ",.0f") -> str:
        if self.value is None:
            return "not measured yet"
        if spec == "count" or (spec == ",.0f" and abs(self.value) < 10):
            spec = ",.2f" if abs(self.value) < 10 else ",.0f"
        return format(self.value, spec)


def _load(name: str) -> dict | None:
    path = DOCS / f"bench_{name}.json"
    return json.loads(path.read_text()) if path.exists() else None


def _get(doc: dict | None, *path, default=None):
    for part in path:
        if not isinstance(doc, dict | list):
            return default
        try:
            doc = doc[part]
        except (KeyError, IndexError, TypeError):
            return default
    return doc


def actor_rate() -> Figure:
    """Env steps per actor-CPU-second, in the order of preference: with the depth service
    (what a deployed actor does), with transport, the bare env."""
    svc = _load("depthsvc")
    if (ms := _get(svc, "decision", "cpu_ms_per_decision")) is not None:
        source = "bench_depthsvc.json decision.cpu_ms_per_decision (RGB → depth service → action, actor + service CPU)"
        return Figure(1000.0 / ms, source)
    blocks = _get(_load("transport"), "blocks") or []
    per_cpu = sorted(b["transport_per_cpu_s"] for b in blocks if "transport_per_cpu_s" in b)
    if per_cpu:
        source = "bench_transport.json median transport_per_cpu_s (gt depth, publishing)"
        return Figure(per_cpu[len(per_cpu) // 2], source)
    env = _load("env")
    if (ms := _get(env, "step_rate", "env_step_cpu_ms")) is not None:
        return Figure(1000.0 / ms, "bench_env.json step_rate.env_step_cpu_ms")
    return Figure(None, "bench_depthsvc / bench_transport / bench_env")


def wire_bytes_per_transition() -> Figure:
    """Experience bytes per transition: PNG depth frames as the actors send them (issue 20),
    else the raw chunks of bench_ingest."""
    png = _get(_load("codecs"), "bytes", "experience_per_transition", "svc_png")
    if png is not None:
        return Figure(png, "bench_codecs.json experience_per_transition.svc_png (PNG depth)")
    ing = _load("ingest")
    if ing and ing.get("chunk_bytes") and ing.get("records_per_chunk"):
        return Figure(
            ing["chunk_bytes"] / ing["records_per_chunk"],
            "bench_ingest.json chunk_bytes / records_per_chunk",
        )
    rep = _load("replay")
    return Figure(_get(rep, "bytes_per_transition"), "bench_replay.json bytes_per_transition")


def learner_ingest() -> Figure:
    """bench_ingest's raw-chunk rate, plus decoding one PNG frame per transition when the
    actors send PNG (bench_codecs.json): the costs per transition add."""
    raw = _get(_load("ingest"), "transitions_per_learner_cpu_s")
    source = "bench_ingest.json transitions_per_learner_cpu_s"
    png_us = _get(_load("codecs"), "cpu_us_per_frame", "png_decode_us")
    if raw and png_us:
        return Figure(
            1.0 / (1.0 / raw + png_us * 1e-6), source + " + bench_codecs.json png_decode_us"
        )
    return Figure(raw, source)


def depth_bytes_per_step() -> Figure:
    """Depth-service traffic per env step (JPEG request + uint8 reply), bench_codecs.json."""
    steps = _get(_load("codecs"), "bytes_per_env_step")
    if not steps:
        return Figure(None, "bench_codecs.json")
    value = steps["svc_after"] - _get(
        _load("codecs"), "bytes", "experience_per_transition", "svc_png"
    )
    return Figure(value, "bench_codecs.json bytes_per_env_step.svc_after − experience")


def learner_updates() -> Figure:
    for name in ("update", "learner"):
        doc = _load(name)
        if (v := _get(doc, "updates_per_cpu_s")) is not None:
            device = _get(doc, "device", default="cpu")
            return Figure(v, f"bench_{name}.json updates_per_cpu_s ({device})")
    return Figure(None, "bench_update.json")


def depth_replica() -> Figure:
    """Frames per CPU-second of one replica at its most loaded measured level."""
    levels = _get(_load("depthsvc"), "service_levels") or []
    if isinstance(levels, dict):
        levels = list(levels.values())
    best = max(levels, key=lambda lv: lv.get("clients", 0), default=None)
    if best is None:
        return Figure(None, "bench_depthsvc.json service_levels")
    value = best.get("cpu_fps") or best.get("fps")
    return Figure(
        value, f"bench_depthsvc.json service_levels (clients={best.get('clients')}) cpu_fps"
    )


def router_bytes_per_core() -> Figure:
    res = _get(_load("router"), "results", "chunk_154KB", "tls_mtls_usrpwd_acl")
    if not res:
        return Figure(None, "bench_router.json")
    return Figure(
        1e9 / res["router_cpu_s_per_gb"],
        "bench_router.json chunk_154KB tls_mtls_usrpwd_acl router_cpu_s_per_gb",
    )


def capacity_rows() -> list[tuple[str, Figure, Figure]]:
    """(who, what one core of it does, how many actors that is)."""
    rate, wire = actor_rate(), wire_bytes_per_transition()
    per_actor_bytes = None if None in (rate.value, wire.value) else rate.value * wire.value

    def actors(fig: Figure, per_actor: float | None) -> Figure:
        ok = fig.value is not None and per_actor
        return Figure(fig.value / per_actor if ok else None, "")

    upd = learner_updates()
    batch, ratio = 64, 8  # learner/dqn.py defaults: batch (table 4.3), samples per insert
    inserts_fed = Figure(upd.value * batch / ratio if upd.value else None, upd.source)
    return [
        (
            "learner ingest (decode, validate, insert)",
            learner_ingest(),
            actors(learner_ingest(), rate.value),
        ),
        (
            f"learner training (batch {batch}, {ratio} samples per insert)",
            inserts_fed,
            actors(inserts_fed, rate.value),
        ),
        (
            "depth replica: frames/s (one per actor step)",
            depth_replica(),
            actors(depth_replica(), rate.value),
        ),
        (
            "router, mTLS + usrpwd + ACL (bytes/s)",
            router_bytes_per_core(),
            actors(router_bytes_per_core(), per_actor_bytes),
        ),
    ]


def render() -> str:
    rate, wire = actor_rate(), wire_bytes_per_transition()
    rows = capacity_rows()
    lines = [
        "# Scaling on paper",
        "",
        "Generated by `python bench/scaling.py` from the measured `docs/bench_*.json`; rerun it",
        "after any bench. Costs per CPU-core-second where the benches measured CPU time.",
        "",
        f"- one actor: **{rate.fmt(',.1f')} env steps per CPU-second** ({rate.source});",
        f"- each transition on the wire: **{wire.fmt(',.0f')} bytes** ({wire.source}): the new",
        "  depth frame once, never the 4-frame stack;",
        f"- so one actor sends {Figure(rate.value * wire.value if None not in (rate.value, wire.value) else None, '').fmt(',.0f')} bytes/s of experience;",
        f"- and to and from the depth service, per step: {depth_bytes_per_step().fmt(',.0f')} bytes ({depth_bytes_per_step().source}).",
        "",
        "| stage (one core of it) | measured rate | actors it serves | source |",
        "|---|---|---|---|",
    ]
    for who, fig, n in rows:
        lines.append(f"| {who} | {fig.fmt()} | {n.fmt('count')} | {fig.source} |")
    known = [(who, n.value) for who, _, n in rows if n.value is not None]
    if known:
        who, n = min(known, key=lambda r: r[1])
        lines += [
            "",
            f"**First bottleneck: {who.split(':')[0]}**, at about {Figure(n, '').fmt('count')} actors per core.",
        ]
    return "\n".join(lines) + "\n"


NOTES = "<!-- hand-written below: bench/scaling.py keeps it -->"


def main() -> None:
    text = render()
    out = DOCS / "SCALING.md"
    old = out.read_text() if out.exists() else ""
    notes = old[old.index(NOTES) :] if NOTES in old else NOTES + "\n"
    out.write_text(text + "\n" + notes)
    print(text)


if __name__ == "__main__":
    main()
