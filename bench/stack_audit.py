"""Every transition in a replay buffer against what its actor saw (issue 21, the soak's check).

The actors of a run started with `ODA_AUDIT_DIR=DIR` log every chunk they build
(actors/audit.py). This reads those logs and a learner checkpoint's replay buffer (its
online ring and its demonstration partition) and checks every stored transition whose
chain is live: the frames of s and s′ (`stack + 1` records, followed along the replay's
`prev` pointers), the vectors of s and s′, the action, the stored reward and the terminal
flag must together equal a window that one actor flew. A transition stitched from two
streams, a frame from the wrong slot after a ring wrap or a restore, or a corrupted byte
fails it.

    .venv/bin/python bench/stack_audit.py --checkpoints runs/R/checkpoints --audit DIR
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from actors.audit import crc, windows  # noqa: E402


def transitions(ring) -> list[tuple]:
    """The ring's live transitions in the audit's form (actors.audit.Window)."""
    held = np.flatnonzero(ring.is_transition[: ring.size])
    if not len(held):
        return []
    chain, live = ring._chains(held)
    found = []
    for ids in chain[live]:
        slots = ids[::-1] % ring.capacity  # oldest → newest: c_stack … c0
        s, s_next = slots[-2], slots[-1]
        found.append((
            tuple(crc(ring.frames[k]) for k in slots), crc(ring.vecs[s]), crc(ring.vecs[s_next]),
            int(ring.actions[s_next]), float(ring.rewards[s_next]), bool(ring.terminated[s_next]),
        ))  # fmt: skip
    return found


def check_stacks(replay, audit_dir: Path) -> dict:
    """{checked, matched, mismatched, ok} over every live transition of both rings."""
    expected = windows(audit_dir, replay.stack)
    rings = [("online", replay)] + ([("demo", replay.demos)] if replay.demos is not None else [])
    report: dict = {"logged_windows": len(expected), "rings": {}}
    for name, ring in rings:
        got = transitions(ring)
        bad = sum(t not in expected for t in got)
        report["rings"][name] = {"checked": len(got), "mismatched": bad}
    report["checked"] = sum(r["checked"] for r in report["rings"].values())
    report["mismatched"] = sum(r["mismatched"] for r in report["rings"].values())
    report["ok"] = report["checked"] > 0 and report["mismatched"] == 0
    return report


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--checkpoints", type=Path, required=True, help="runs/<run>/checkpoints")
    ap.add_argument("--audit", type=Path, required=True, help="the actors' ODA_AUDIT_DIR")
    args = ap.parse_args()
    from learner.checkpoint import load_sound_checkpoint

    loaded, _ = load_sound_checkpoint(args.checkpoints)
    if loaded is None or loaded.replay is None:
        sys.exit(f"no sound checkpoint with a replay buffer under {args.checkpoints}")
    print(json.dumps(check_stacks(loaded.replay, args.audit), indent=1))


if __name__ == "__main__":
    main()
