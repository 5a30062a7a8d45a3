"""The cost of signed weights per broadcast: sign (learner) and verify (each actor), in ms.

The thesis Q-network's weights (common/net_config.py `uav_net_config`, safetensors bytes)
as the learner broadcasts them: the learner's side is `WeightsSigner.sign` (two SHA-256
digests and one Ed25519 signature, common/signing.py) beside `wire.encode`, the actor's
`WeightsVerifier.verify` beside `wire.decode` and loading the bytes into the network, so
the figure reads against what a broadcast already costs. Medians of --repeats, one torch
thread, all in this process.

    .venv/bin/python bench/bench_signing.py           # writes docs/bench_signing.json
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def _median_ms(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1000 * statistics.median(times)


def measure(repeats: int) -> dict:
    import torch

    from common import signing, wire
    from common.net_config import uav_net_config
    from common.qnet import build_qnet
    from common.weights import load_net_bytes, net_to_bytes

    torch.set_num_threads(1)
    cfg = uav_net_config()
    net = build_qnet(cfg)
    msg = wire.Weights(7, "dqn", cfg.to_json(), 7000, net_to_bytes(net), epoch=1)
    with tempfile.TemporaryDirectory() as tmp:
        private, public = signing.run_key(Path(tmp))
        signer, verifier = signing.signer_from(private), signing.verifier_from(public, "bench")
    signed = signer.sign("bench", msg)
    payload = wire.encode(signed)
    assert verifier.verify(wire.decode(payload, wire.Weights))
    assert not verifier.verify(replace(signed, version=8))
    r = {
        "weights_bytes": len(msg.data),
        "encode_ms": _median_ms(lambda: wire.encode(msg), repeats),
        "sign_ms": _median_ms(lambda: signer.sign("bench", msg), repeats),
        "decode_ms": _median_ms(lambda: wire.decode(payload, wire.Weights), repeats),
        "verify_ms": _median_ms(lambda: verifier.verify(signed), repeats),
        "load_ms": _median_ms(lambda: load_net_bytes(net, msg.data), repeats),
        "repeats": repeats,
    }
    r["sign_plus_verify_ms"] = r["sign_ms"] + r["verify_ms"]
    unsigned = r["encode_ms"] + r["decode_ms"] + r["load_ms"]
    r["overhead_vs_unsigned_broadcast"] = r["sign_plus_verify_ms"] / unsigned
    return r


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=50, help="Timed repetitions of each step.")
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "bench_signing.json")
    args = ap.parse_args()
    r = measure(args.repeats)
    r["command"] = "bench/bench_signing.py " + " ".join(sys.argv[1:])
    for k, v in r.items():
        print(f"{k:32s} {v:.3f}" if isinstance(v, float) else f"{k:32s} {v}")
    args.out.write_text(json.dumps(r, indent=2) + "\n")


if __name__ == "__main__":
    main()
