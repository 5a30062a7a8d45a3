"""TLS, mutual TLS, usrpwd and access control, each on a real Zenoh router on loopback."""

from __future__ import annotations

import stat

import pytest
import zenoh
from cryptography import x509
from secure_net import RUN, cannot_connect, client, router, site, tls_of
from waiting import wait_until

from common import keys
from common.app import certs, security


@pytest.fixture(scope="module")
def pairs(tmp_path_factory):
    return site(tmp_path_factory.mktemp("certs"))


def test_role_certificate_is_signed_by_the_ca_and_names_its_role(pairs):
    ca = x509.load_pem_x509_certificate(pairs["ca"].cert.read_bytes())
    leaf = x509.load_pem_x509_certificate(pairs["actor-1"].cert.read_bytes())
    leaf.verify_directly_issued_by(ca)  # raises if the signature or issuer is wrong
    assert certs.common_name_of(pairs["actor-1"].cert) == "actor-1"
    san = leaf.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert san.get_values_for_type(x509.DNSName) == ["localhost"]
    assert stat.S_IMODE(pairs["actor-1"].key.stat().st_mode) == 0o600


def test_settings_use_zenoh_paths_and_nest_into_a_document(tmp_path):
    tls = security.tls_settings(
        security.TlsFiles(tmp_path / "ca.pem", tmp_path / "a.pem", tmp_path / "k.pem", True)
    )
    assert tls["transport/link/tls/enable_mtls"] is True
    assert tls["transport/link/tls/connect_private_key"] == str(tmp_path / "k.pem")
    doc = security.as_document(security.usrpwd_settings("actor-0", "pw"))
    assert doc == {"transport": {"auth": {"usrpwd": {"user": "actor-0", "password": "pw"}}}}
    with pytest.raises(ValueError, match="mutual TLS"):
        security.tls_settings(security.TlsFiles(tmp_path / "ca.pem", mutual=True))
    with pytest.raises(ValueError, match="bad Zenoh setting"):
        security.apply_settings(zenoh.Config(), {"transport/link/tls/no_such_field": 1})


def test_roles_by_name_and_acl_rules_per_identity():
    roles = security.roles_from_names(["router", "learner", "depthsvc-gpu", "actor-0", "observer"])
    assert roles == security.AclRoles(("learner",), ("depthsvc-gpu",), ("actor-0",), ("observer",))
    acl = security.access_control("r", roles)
    rules = {r["id"]: r for r in acl["rules"]}
    assert rules["actor-0/put"]["key_exprs"] == [
        "oda/r/exp/actor-0",
        "oda/r/exp/actor-0-$*",
        "oda/r/episodes/actor-0",
        "oda/r/episodes/actor-0-$*",
    ]
    assert "oda/r/weights" in rules["learner/put"]["key_exprs"]
    assert rules["depthsvc-gpu/serve"]["messages"] == ["declare_queryable", "reply"]
    assert {p["id"]: p["rules"] for p in acl["policies"]}["observer"] == ["deliver", "ask"]
    assert acl["default_permission"] == "deny" and len(acl["subjects"]) == 4


def test_users_file_keeps_existing_passwords(tmp_path):
    path = tmp_path / "users.txt"
    first = security.write_users_file(path, ["learner"])
    second = security.write_users_file(path, ["learner", "actor-0"])
    assert second["learner"] == first["learner"] and len(second["actor-0"]) >= 20
    assert security.read_users_file(path) == second
    assert stat.S_IMODE(path.stat().st_mode) == 0o600


def _pubsub_works(a: zenoh.Session, b: zenoh.Session, key: str) -> bool:
    got = []
    sub = b.declare_subscriber(key, lambda s: got.append(s.payload.to_bytes()))
    try:
        return wait_until(lambda: a.put(key, b"x") or bool(got), timeout_s=5.0)
    finally:
        sub.undeclare()


@pytest.mark.parametrize("mutual", [False, True])
def test_tls_link_carries_data(pairs, mutual):
    with (
        router(tls_of(pairs, "router", mutual), proto="tls") as (_, ep),
        client(ep, tls_of(pairs, "learner", mutual)) as a,
        client(ep, tls_of(pairs, "actor-0", mutual)) as b,
    ):
        assert ep.startswith("tls/127.0.0.1:")
        assert _pubsub_works(a, b, keys.weights(RUN))


def test_mutual_tls_refuses_a_client_without_certificate(pairs):
    with router(tls_of(pairs, "router", True), proto="tls") as (_, ep):
        assert cannot_connect(ep, tls_of(pairs, None, False))
        assert not cannot_connect(ep, tls_of(pairs, "actor-0", True))


def test_usrpwd_refuses_missing_or_wrong_credentials(tmp_path):
    users = tmp_path / "users.txt"
    pw = security.write_users_file(users, ["actor-0"])["actor-0"]
    with router(security.usrpwd_settings(users_file=users)) as (_, ep):
        assert cannot_connect(ep, {})
        assert cannot_connect(ep, security.usrpwd_settings("actor-0", pw + "x"))
        assert cannot_connect(ep, security.usrpwd_settings("nobody", pw))
        assert not cannot_connect(ep, security.usrpwd_settings("actor-0", pw))


def _acl_net_settings(tmp_path, by: str, pairs=None):
    """Router and per-identity client settings for an ACL network (usrpwd or mutual TLS)."""
    names = ["learner", "depthsvc", "actor-0", "actor-1"]
    roles = security.roles_from_names(names)
    if by == "username":
        users = security.write_users_file(tmp_path / "users.txt", names)
        rtr = security.usrpwd_settings(users_file=tmp_path / "users.txt")
        who = {n: security.usrpwd_settings(n, users[n]) for n in names}
    else:
        rtr = tls_of(pairs, "router", True)
        who = {n: tls_of(pairs, n, True) for n in names}
    return rtr | security.acl_settings(RUN, roles, by), who, ("tls" if by == "cert" else "tcp")


def _actor_cannot_publish_weights(ep: str, who: dict) -> None:
    """actor-0 puts weights and another actor's exp: neither arrives; the learner's weights do."""
    with (
        client(ep, who["learner"]) as learner,
        client(ep, who["actor-0"]) as actor0,
        client(ep, who["actor-1"]) as actor1,
    ):
        weights, exp = [], []
        s1 = actor1.declare_subscriber(
            keys.weights(RUN), lambda s: weights.append(s.payload.to_bytes())
        )
        s2 = learner.declare_subscriber(keys.exp_all(RUN), lambda s: exp.append(str(s.key_expr)))
        # Both subscriptions are routed once a legitimate put gets through.
        assert wait_until(lambda: learner.put(keys.weights(RUN), b"warmup") or b"warmup" in weights)
        assert wait_until(lambda: actor0.put(keys.exp(RUN, "actor-0"), b"e") or bool(exp))
        actor0.put(keys.weights(RUN), b"forged")
        actor0.put(keys.exp(RUN, "actor-1"), b"forged")
        actor0.put(keys.exp(RUN, "actor-0-3"), b"own")  # same link, after the forgeries
        assert wait_until(lambda: keys.exp(RUN, "actor-0-3") in exp)
        learner.put(keys.weights(RUN), b"good")
        assert wait_until(lambda: b"good" in weights)
        # In-order links: had the router let "forged" through, it would have come first.
        assert b"forged" not in weights
        assert keys.exp(RUN, "actor-1") not in exp
        s1.undeclare()
        s2.undeclare()


def test_acl_by_username_actor_cannot_publish_weights(tmp_path):
    settings, who, _ = _acl_net_settings(tmp_path, "username")
    with router(settings) as (_, ep):
        _actor_cannot_publish_weights(ep, who)


def test_acl_by_certificate_actor_cannot_publish_weights(tmp_path, pairs):
    settings, who, proto = _acl_net_settings(tmp_path, "cert", pairs)
    with router(settings, proto=proto) as (_, ep):
        _actor_cannot_publish_weights(ep, who)


def test_acl_only_the_depth_service_serves_depth(tmp_path):
    settings, who, _ = _acl_net_settings(tmp_path, "username")
    with (
        router(settings) as (_, ep),
        client(ep, who["depthsvc"]) as depthsvc,
        client(ep, who["actor-0"]) as actor0,
        client(ep, who["actor-1"]) as actor1,
    ):
        fake = actor0.declare_queryable(
            keys.depth(RUN, "fake"), lambda q: q.reply(keys.depth(RUN, "fake"), b"forged")
        )
        real = depthsvc.declare_queryable(
            keys.depth(RUN, "r0"), lambda q: q.reply(keys.depth(RUN, "r0"), b"depth")
        )

        def answers() -> dict[str, bytes]:
            replies = actor1.get(keys.depth_all(RUN), timeout=1.0)
            return {
                str(r.ok.key_expr): r.ok.payload.to_bytes() for r in replies if r.ok is not None
            }

        got: dict[str, bytes] = {}
        assert wait_until(lambda: bool(got.update(answers())) or keys.depth(RUN, "r0") in got)
        assert got == {keys.depth(RUN, "r0"): b"depth"}  # the actor's queryable never answered
        fake.undeclare()
        real.undeclare()
