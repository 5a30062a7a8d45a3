"""Signed weights (issue 21, part 2) over real Zenoh with no access control: the learner's
broadcaster signs, the actor's WeightsClient verifies before loading; forged, replayed
(another run's, an older one of this run) and truncated weights are each rejected and
counted, and a restarted learner (a later epoch) is obeyed again."""

from __future__ import annotations

import stat
from dataclasses import replace

import pytest
import torch
from cryptography.hazmat.primitives import serialization
from cryptography.hazmat.primitives.asymmetric import ec
from typer.testing import CliRunner
from waiting import wait_until

from actors.weights_client import WeightsClient
from common import keys, signing, wire
from common.app.cli import app
from common.net_config import generic_net_config
from common.qnet import build_qnet
from common.weights import net_to_bytes
from learner.broadcast import WeightsBroadcaster

RUN = "signed"
NET = generic_net_config((4,), "float32", n_actions=2, stack=1, hidden=8)


def _weights(version: int, fill: float = 0.0) -> wire.Weights:
    net = build_qnet(NET)
    with torch.no_grad():
        for p in net.parameters():
            p.fill_(fill)
    return wire.Weights(version, "dqn", NET.to_json(), step=10 * version, data=net_to_bytes(net))


@pytest.fixture
def keypair(tmp_path):
    return signing.run_key(tmp_path / RUN)


@pytest.fixture
def link(pair, keypair):
    """(broadcaster on the learner side, verifying client on the actor side, a raw put)."""
    learner, actor = pair
    private, public = keypair
    broadcaster = WeightsBroadcaster(learner, RUN, signing.signer_from(private))
    client = WeightsClient(
        actor, RUN, (4,), 0, 2, query_timeout_s=0.2, verifier=signing.verifier_from(public, RUN)
    )
    yield broadcaster, client, lambda payload: learner.put(keys.weights(RUN), payload)
    client.close()
    broadcaster.close()


def _arrives(client: WeightsClient, send, counter: str | None = None) -> bool:
    """Send until the client adopts it (counter None) or counts it under `counter`."""
    before = dict(client.rejected)

    def landed() -> bool:
        send()
        adopted = client.poll()
        return (
            adopted if counter is None else client.rejected.get(counter, 0) > before.get(counter, 0)
        )

    return wait_until(landed, timeout_s=10, poll_s=0.05)


def test_signed_weights_are_adopted_and_forged_ones_rejected(link, tmp_path):
    broadcaster, client, put = link
    assert _arrives(client, lambda: broadcaster.publish(_weights(1, 0.5)))
    assert client.version == 1 and client.epoch == broadcaster.epoch
    other_private, _ = signing.run_key(tmp_path / "attacker")  # a key of the attacker's own
    forged = signing.signer_from(other_private).sign(
        RUN, replace(_weights(10**6, 9.0), epoch=broadcaster.epoch + 1)
    )
    assert _arrives(client, lambda: put(wire.encode(forged)), "signature")
    unsigned = replace(_weights(10**6, 9.0), epoch=broadcaster.epoch + 1)  # no sig at all
    assert _arrives(client, lambda: put(wire.encode(unsigned)), "signature")
    assert client.version == 1 and client.adopted == 1  # obeyed none of them
    assert float(next(iter(client.net.parameters())).detach().flatten()[0]) == 0.5


def test_replays_are_rejected_another_runs_and_an_older_one_of_this_run(link, keypair):
    broadcaster, client, put = link
    signer = signing.signer_from(keypair[0])
    old = signer.sign(RUN, replace(_weights(1), epoch=broadcaster.epoch))
    assert _arrives(client, lambda: broadcaster.publish(_weights(2)))
    # the same key signed weights of another run (a key shared via oda certs): run bound in
    other_run = signer.sign("other", replace(_weights(50), epoch=broadcaster.epoch))
    assert _arrives(client, lambda: put(wire.encode(other_run)), "signature")
    # this run's own version 1, validly signed, sent again after version 2
    assert _arrives(client, lambda: put(wire.encode(old)), "replayed")
    # a signed message whose version an attacker raised: the version is signed too
    bumped = replace(old, version=99)
    assert _arrives(client, lambda: put(wire.encode(bumped)), "signature")
    assert client.version == 2 and client.adopted == 1


def test_truncated_weights_are_rejected(link, keypair):
    broadcaster, client, put = link
    assert _arrives(client, lambda: broadcaster.publish(_weights(1)))
    msg = signing.signer_from(keypair[0]).sign(RUN, replace(_weights(5), epoch=broadcaster.epoch))
    payload = wire.encode(msg)
    assert _arrives(client, lambda: put(payload[: len(payload) // 2]), "not_msgpack")
    cut = replace(msg, data=msg.data[: len(msg.data) - 16])  # re-encoded, the data cut short
    assert _arrives(client, lambda: put(wire.encode(cut)), "signature")
    assert client.version == 1


def test_a_restarted_learner_outranks_the_last_one_even_from_version_zero(pair, keypair):
    learner, actor = pair
    private, public = keypair
    client = WeightsClient(
        actor, RUN, (4,), 0, 2, query_timeout_s=0.2, verifier=signing.verifier_from(public, RUN)
    )
    first = WeightsBroadcaster(learner, RUN, signing.signer_from(private))
    try:
        assert _arrives(client, lambda: first.publish(_weights(7)))
        first.close()
        second = WeightsBroadcaster(learner, RUN, signing.signer_from(private))
        second.epoch = first.epoch + 1  # started later (its clock: ms since 1970)
        try:
            assert _arrives(client, lambda: second.publish(_weights(0)))
            assert (client.epoch, client.version) == (second.epoch, 0)
        finally:
            second.close()
    finally:
        client.close()


def test_the_run_key_is_owner_only_and_a_bad_key_is_named(tmp_path):
    private, public = signing.run_key(tmp_path / "r")
    assert stat.S_IMODE(private.stat().st_mode) == 0o600
    assert signing.run_key(tmp_path / "r") == (private, public)  # kept, not replaced
    with pytest.raises(signing.SigningError, match=r"weights-key\.pem: not a PEM key"):
        signing.load_public_key(private)  # the private half where the public one goes
    ec_pub = tmp_path / "tls.pub"  # a TLS key (P-256, as oda certs makes): not Ed25519
    ec_pub.write_bytes(
        ec.generate_private_key(ec.SECP256R1())
        .public_key()
        .public_bytes(serialization.Encoding.PEM, serialization.PublicFormat.SubjectPublicKeyInfo)
    )
    with pytest.raises(signing.SigningError, match=r"tls\.pub: not an Ed25519 public key"):
        signing.load_public_key(ec_pub)
    missing = tmp_path / "nope.pub"
    result = CliRunner().invoke(app, ["actor", "--weights-key", str(missing)])
    assert result.exit_code == 2 and "nope.pub" in result.output


def test_oda_certs_writes_a_weights_key_the_learner_and_actors_load(tmp_path):
    out = tmp_path / "site"
    args = ["certs", "--out", str(out), "--actors", "0", "--no-users", "--weights-key"]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    private, public = out / signing.PRIVATE_NAME, out / signing.PUBLIC_NAME
    assert stat.S_IMODE(private.stat().st_mode) == 0o600
    msg = signing.signer_from(private).sign(RUN, _weights(3))
    assert signing.verifier_from(public, RUN).verify(msg)
