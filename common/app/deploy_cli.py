"""`oda router` and `oda certs`: running oda across machines, secured.

Only typer at module level (so `oda --help` stays fast); the work is in `common.app.router`,
`common.app.security` and `common.app.certs`, imported inside the commands.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from common.options import ListenOpt, ZenohConfigOpt

FileOpt = dict(exists=True, dir_okay=False)
TlsCaOpt = Annotated[
    Path | None,
    typer.Option("--tls-ca", help="CA certificate (PEM) that signs every oda node.", **FileOpt),
]
TlsCertOpt = Annotated[
    Path | None, typer.Option("--tls-cert", help="This node's TLS certificate (PEM).", **FileOpt)
]
TlsKeyOpt = Annotated[
    Path | None, typer.Option("--tls-key", help="This node's TLS private key (PEM).", **FileOpt)
]
MtlsOpt = Annotated[
    bool,
    typer.Option(
        "--mtls", help="Mutual TLS: every connecting node must show a CA-signed certificate."
    ),
]
UsersOpt = Annotated[
    Path | None,
    typer.Option(
        "--users",
        help="usrpwd dictionary (user:password lines): only these users may connect.",
        **FileOpt,
    ),
]
AclOpt = Annotated[
    bool,
    typer.Option(
        "--acl",
        help="Access control: only the learner puts weights, actors only their own exp/episodes, only depthsvc serves depth.",
    ),
]
AclRunOpt = Annotated[
    str,
    typer.Option("--acl-run", help="Run the access control covers ('*': every run under oda/)."),
]
AclIdentityOpt = Annotated[
    list[str] | None,
    typer.Option(
        "--acl-identity",
        help="An identity (learner*, depthsvc*, actor*, observer*); default: the --users names, else the certificate names beside --tls-ca. Repeatable.",
    ),
]
AclByOpt = Annotated[
    str | None,
    typer.Option(
        "--acl-by",
        help="Match identities by 'username' (usrpwd) or 'cert' (certificate common name); default: username with --users, else cert.",
    ),
]


def _fail(message: str) -> None:
    typer.echo(f"error: {message}", err=True)
    raise typer.Exit(2)


def _acl_identities(
    identities: list[str] | None, users: Path | None, tls_ca: Path | None
) -> list[str]:
    from common.app import certs, security

    if identities:
        return identities
    if users is not None:
        return list(security.read_users_file(users))
    if tls_ca is not None:
        pems = sorted(
            p
            for p in tls_ca.parent.glob("*.pem")
            if not p.name.endswith("-key.pem") and p != tls_ca
        )
        return [certs.common_name_of(p) for p in pems]
    _fail(
        "--acl needs identities: --acl-identity NAME, --users FILE or --tls-ca beside the role certificates"
    )
    return []


def _users_file_in(config_file: Path | None) -> Path | None:
    """The usrpwd dictionary a Zenoh config file names, if any."""
    if config_file is None:
        return None
    import json5

    doc = json5.loads(config_file.read_text())
    path = doc.get("transport", {}).get("auth", {}).get("usrpwd", {}).get("dictionary_file")
    return Path(path) if path else None


def router_command(
    listen: ListenOpt = None,
    zenoh_config: ZenohConfigOpt = None,
    tls_ca: TlsCaOpt = None,
    tls_cert: TlsCertOpt = None,
    tls_key: TlsKeyOpt = None,
    mtls: MtlsOpt = False,
    users: UsersOpt = None,
    acl: AclOpt = False,
    acl_run: AclRunOpt = "*",
    acl_identity: AclIdentityOpt = None,
    acl_by: AclByOpt = None,
    print_config: Annotated[
        bool,
        typer.Option(
            "--print-config",
            help="Print the complete router config (JSON, e.g. for zenohd -c) and exit.",
        ),
    ] = False,
) -> None:
    """Run a Zenoh router in this process until Ctrl-C / SIGTERM; other processes connect as clients."""
    from common.app import security
    from common.app.router import RouterOptions, router_config, run_router
    from common.zenoh_setup import ZenohSetupError

    settings: security.Settings = {}
    try:
        if tls_ca is not None:
            settings |= security.tls_settings(
                security.TlsFiles(tls_ca, tls_cert, tls_key, mutual=mtls)
            )
        elif tls_cert or tls_key or mtls:
            _fail("--tls-cert/--tls-key/--mtls need --tls-ca")
        settings |= security.usrpwd_settings(users_file=users)
        if acl:
            known_users = users or _users_file_in(zenoh_config)
            names = _acl_identities(acl_identity, known_users, tls_ca)
            by = acl_by or ("username" if known_users else "cert")
            settings |= security.acl_settings(acl_run, security.roles_from_names(names), by)
        opts = RouterOptions(zenoh_config, tuple(listen or ()), settings)
        if print_config:
            typer.echo(str(router_config(opts)))
            return
        run_router(opts)
    except (ValueError, ZenohSetupError) as exc:
        _fail(str(exc))


def certs_command(
    out: Annotated[
        Path, typer.Option("--out", help="Folder for the CA, the certificates and keys.")
    ] = Path("certs"),
    name: Annotated[
        list[str] | None,
        typer.Option(
            "--name",
            help="A role certificate to issue (its common name). Repeatable; default: router learner depthsvc observer.",
        ),
    ] = None,
    actors: Annotated[
        int, typer.Option("--actors", min=0, help="Also issue actor-0 ... actor-<N-1>.")
    ] = 2,
    host: Annotated[
        list[str] | None,
        typer.Option(
            "--host",
            help="DNS name or IP address the nodes are reached at (subjectAltName). Repeatable; default: localhost 127.0.0.1.",
        ),
    ] = None,
    users: Annotated[
        bool,
        typer.Option(
            "--users/--no-users", help="Also write users.txt: a random password per name (usrpwd)."
        ),
    ] = True,
    router_host: Annotated[
        str | None,
        typer.Option(
            "--router-host",
            help="Address clients dial the router at; also writes bundles/<name>/ (certificates + a ready config) per host.",
        ),
    ] = None,
    install_dir: Annotated[
        Path,
        typer.Option(
            "--install-dir", help="Where a bundle goes on its host (the paths in its config)."
        ),
    ] = Path("/etc/oda"),
    weights_key: Annotated[
        bool,
        typer.Option(
            "--weights-key/--no-weights-key",
            help="Also write weights-key.pem (private, 0600: oda learner --signing-key) and "
            "weights-key.pub (for every actor: oda actor --weights-key), an Ed25519 pair "
            "that signs the weights.",
        ),
    ] = False,
) -> None:
    """Make a CA and per-role certificates (and passwords) for TLS, mutual TLS and access control."""
    from common.app import bundles, certs, security

    names = list(name or ["router", "learner", "depthsvc", "observer"])
    names += [f"actor-{i}" for i in range(actors)]
    extra = [router_host] if router_host else []
    hosts = tuple(dict.fromkeys([*(host or certs.DEFAULT_HOSTS), *extra]))
    pairs = certs.make_site(out, names, hosts)
    for role, pair in pairs.items():
        typer.echo(f"{role:>12}: {pair.cert}  {pair.key}")
    passwords: dict[str, str] = {}
    if users:
        passwords = security.write_users_file(
            out / "users.txt", [n for n in names if n != "router"]
        )
        typer.echo(f"{'passwords':>12}: {out / 'users.txt'} (user:password, keep it on the router)")
    typer.echo(f"subjectAltName of every certificate: {', '.join(hosts)}")
    if weights_key:
        from common import signing

        private, public = out / signing.PRIVATE_NAME, out / signing.PUBLIC_NAME
        signing.write_key_pair(private, public)
        typer.echo(f"{'weights key':>12}: {private} (learner)  {public} (actors)")
    if router_host:
        configs = bundles.write_bundles(out, pairs, passwords, router_host, install_dir)
        typer.echo(
            f"bundles, one per host (copy to its {install_dir}): {out / 'bundles'}/ {' '.join(configs)}"
        )
