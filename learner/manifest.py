"""A checkpoint that proves itself: `manifest.json` lists every file of the checkpoint
with its size and SHA-256, and is written last (tmp + rename), so its presence says the
writer finished and its digests say the bytes are still the ones written.

`check(path)` answers None for a sound checkpoint or one short line saying what is wrong
(a file missing, cut short, or changed: a torn write, a bad disk, a hand edit), which
`--resume` prints when it falls back to the checkpoint before (learner/checkpoint.py).
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

MANIFEST = "manifest.json"
CHUNK = 1 << 20  # hashed a MiB at a time: a multi-GB replay array is never held whole


def sha256_of(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as f:
        while block := f.read(CHUNK):
            h.update(block)
    return h.hexdigest()


def _files(root: Path) -> list[Path]:
    return sorted(p for p in root.rglob("*") if p.is_file() and p.name != MANIFEST)


def write_manifest(root: Path, known: dict[str, dict] | None = None) -> Path:
    """Hash every file under `root` into root/manifest.json (atomically, last). `known`:
    entries already hashed (files hard-linked from a checkpoint that vouched for them),
    taken as they are where the size still matches."""
    known = known or {}

    def entry(rel: str, p: Path) -> dict:
        size = p.stat().st_size
        if rel in known and known[rel].get("bytes") == size:
            return known[rel]
        return {"bytes": size, "sha256": sha256_of(p)}

    files = {(rel := p.relative_to(root).as_posix()): entry(rel, p) for p in _files(root)}
    tmp = root / (MANIFEST + ".tmp")
    tmp.write_text(json.dumps({"files": files}, indent=1))
    os.replace(tmp, root / MANIFEST)
    return root / MANIFEST


def check(root: Path) -> str | None:
    """None if every file the manifest lists is there, whole and unchanged; else why not."""
    try:
        listed = json.loads((root / MANIFEST).read_text())["files"]
    except FileNotFoundError:
        return f"no {MANIFEST} (torn: its writer never finished)"
    except (OSError, ValueError, KeyError, TypeError) as exc:
        return f"{MANIFEST} unreadable ({type(exc).__name__})"
    for name, want in listed.items():
        path = root / name
        if not path.is_file():
            return f"{name} is missing"
        if (size := path.stat().st_size) != want["bytes"]:
            return f"{name} has {size} bytes, the manifest {want['bytes']}"
        if sha256_of(path) != want["sha256"]:
            return f"{name} does not match its sha256"
    return None
