"""Signed weights: the learner signs every weights message, actors verify before loading.

Without this, the only thing keeping forged weights out is the router's access control:
on the embedded default, or any site without ACL, any client that puts a well-formed
weights message with a higher version is obeyed by every actor. Now each message carries
an Ed25519 signature (`Weights.sig`) over `signed_bytes`: a domain tag, the run's name,
the learner's `epoch` (its start time, ms), the version, the step, the algorithm, and
SHA-256 digests of the net config and the safetensors bytes. So a message is accepted
only if this run's private key signed exactly these weights for exactly this run; a
message signed for another run (a key shared across runs: `oda certs --weights-key`,
`oda learner --signing-key`) or an older one of this run (replayed: actors keep (epoch,
version) rising) is refused.

The run key lives in runs/<run>/: `weights-key.pem` (PKCS#8, private, mode 0600, the
learner's) and `weights-key.pub` (the public half, for actors: `oda actor --weights-key`;
on another machine, copy that one file). `oda up` makes it before anything starts.
"""

from __future__ import annotations

import hashlib
import json
import os
import struct
from dataclasses import replace
from pathlib import Path

from cryptography.exceptions import InvalidSignature
from cryptography.hazmat.primitives import serialization
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey, Ed25519PublicKey

from common import wire

DOMAIN = b"oda-weights-v1\0"  # these bytes sign weights, nothing else
PRIVATE_NAME, PUBLIC_NAME = "weights-key.pem", "weights-key.pub"


class SigningError(ValueError):
    """A key file that is missing or not an Ed25519 key (the message names the file)."""


def signed_bytes(run: str, msg: wire.Weights) -> bytes:
    """What the signature covers: everything that decides what an actor would load."""
    net = json.dumps(msg.net, sort_keys=True, separators=(",", ":")).encode()
    run_b, algo = run.encode(), msg.algo.encode()
    return b"".join(
        [
            DOMAIN,
            struct.pack("<H", len(run_b)), run_b,
            struct.pack("<qqq", msg.epoch, msg.version, msg.step),
            struct.pack("<H", len(algo)), algo,
            hashlib.sha256(net).digest(),
            hashlib.sha256(msg.data).digest(),
        ]
    )  # fmt: skip


class WeightsSigner:
    def __init__(self, key: Ed25519PrivateKey) -> None:
        self._key = key

    def sign(self, run: str, msg: wire.Weights) -> wire.Weights:
        return replace(msg, sig=self._key.sign(signed_bytes(run, msg)))


class WeightsVerifier:
    def __init__(self, key: Ed25519PublicKey, run: str) -> None:
        self._key, self.run = key, run

    def verify(self, msg: wire.Weights) -> bool:
        """Whether `msg` was signed by this run's key, for this run, as it is."""
        if len(msg.sig) != 64:  # Ed25519 signatures are 64 bytes; absent: unsigned
            return False
        try:
            self._key.verify(msg.sig, signed_bytes(self.run, msg))
        except InvalidSignature:
            return False
        return True


# ---- key files ----------------------------------------------------------------------------
def write_key_pair(private_path: Path, public_path: Path) -> None:
    """A new Ed25519 pair: the private key owner-only from its first byte."""
    key = Ed25519PrivateKey.generate()
    private_path.parent.mkdir(parents=True, exist_ok=True)
    pem = key.private_bytes(
        serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption()
    )
    fd = os.open(private_path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "wb") as f:
        f.write(pem)
    public_path.write_bytes(
        key.public_key().public_bytes(
            serialization.Encoding.PEM, serialization.PublicFormat.SubjectPublicKeyInfo
        )
    )


def run_key(run_dir: Path) -> tuple[Path, Path]:
    """runs/<run>/weights-key.pem and .pub, made if absent (a resumed run keeps its key)."""
    private, public = run_dir / PRIVATE_NAME, run_dir / PUBLIC_NAME
    if not private.is_file():
        write_key_pair(private, public)
    elif not public.is_file():  # the public half can always be derived again
        public.write_bytes(
            load_private_key(private)
            .public_key()
            .public_bytes(
                serialization.Encoding.PEM, serialization.PublicFormat.SubjectPublicKeyInfo
            )
        )
    return private, public


def load_private_key(path: Path) -> Ed25519PrivateKey:
    key = _load(path, serialization.load_pem_private_key, password=None)
    if not isinstance(key, Ed25519PrivateKey):
        raise SigningError(f"{path}: not an Ed25519 private key ({type(key).__name__})")
    return key


def load_public_key(path: Path) -> Ed25519PublicKey:
    key = _load(path, serialization.load_pem_public_key)
    if not isinstance(key, Ed25519PublicKey):
        raise SigningError(f"{path}: not an Ed25519 public key ({type(key).__name__})")
    return key


def _load(path: Path, loader, **kwargs):
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise SigningError(f"cannot read the weights key {path}: {exc.strerror}") from None
    try:
        return loader(data, **kwargs)
    except (ValueError, TypeError) as exc:
        raise SigningError(f"{path}: not a PEM key: {exc}") from None


def signer_from(path: Path) -> WeightsSigner:
    return WeightsSigner(load_private_key(path))


def verifier_from(path: Path, run: str) -> WeightsVerifier:
    return WeightsVerifier(load_public_key(path), run)
