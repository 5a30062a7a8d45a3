"""Procedural textures: photometric self-supervision needs texture everywhere it looks.

Each surface class (floor, wall, column) gets a small bank of 64×64 RGB images made from
multi-octave blocky value noise between two random colours, with a class pattern on top
(floor tiles, wall bricks, column bands). Blocky noise gives sharp gradients at several
scales, which is what a photometric loss can lock onto. The bank comes from a seed, so
`texture_seed` reproduces the look; which texture a body wears is drawn per episode.
"""

from __future__ import annotations

import struct
import zlib
from pathlib import Path

import numpy as np

TEXTURE_PX = 64
BANK_SIZE = 4  # textures per surface class
SURFACES = ("floor", "wall", "column")


def write_png(path: Path, rgb: np.ndarray) -> None:
    """A minimal 8-bit RGB PNG writer (pybullet's loadTexture needs a file)."""
    h, w, _ = rgb.shape
    rows = b"".join(b"\x00" + rgb[i].tobytes() for i in range(h))  # filter 0 per row

    def chunk(tag: bytes, data: bytes) -> bytes:
        crc = zlib.crc32(tag + data) & 0xFFFFFFFF
        return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", crc)

    header = struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0)
    png = b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header) + chunk(b"IDAT", zlib.compress(rows, 1))
    path.write_bytes(png + chunk(b"IEND", b""))


def _value_noise(rng: np.random.Generator, px: int) -> np.ndarray:
    """Sum of blocky noise octaves (cells of 32, 16, 8, 4 px), scaled to [0, 1]. [px, px]"""
    out = np.zeros((px, px), np.float32)
    for cells, weight in ((2, 0.4), (4, 0.3), (8, 0.2), (16, 0.1)):
        grid = rng.random((cells, cells), dtype=np.float32)
        out += weight * np.kron(grid, np.ones((px // cells, px // cells), np.float32))
    return (out - out.min()) / max(float(np.ptp(out)), 1e-6)


def _pattern(surface: str, rng: np.random.Generator, px: int) -> np.ndarray:
    """Dark lines of the surface's pattern, 1 = line. [px, px]"""
    ii, jj = np.indices((px, px))
    if surface == "floor":  # square tiles, 2 per texture side
        return ((ii % (px // 2) < 2) | (jj % (px // 2) < 2)).astype(np.float32)
    if surface == "wall":  # running-bond bricks
        course = px // 4
        offset = (ii // course) % 2 * (px // 4)
        return ((ii % course < 2) | ((jj + offset) % (px // 2) < 2)).astype(np.float32)
    bands = int(rng.integers(2, 5))  # column: horizontal bands
    return (ii % (px // bands) < 3).astype(np.float32)


def make_texture(surface: str, rng: np.random.Generator, px: int = TEXTURE_PX) -> np.ndarray:
    """One texture of a surface class. [px, px, 3] uint8"""
    c0, c1 = rng.uniform(0.1, 0.95, size=(2, 3)).astype(np.float32)
    noise = _value_noise(rng, px)[..., None]
    img = c0 * (1 - noise) + c1 * noise
    img *= 1.0 - 0.5 * _pattern(surface, rng, px)[..., None]
    return np.clip(img * 255.0, 0, 255).astype(np.uint8)


def make_bank(seed: int | None, directory: Path) -> dict[str, list[Path]]:
    """Write BANK_SIZE PNGs per surface class into `directory`; seed None means 0."""
    rng = np.random.default_rng(0 if seed is None else seed)
    bank: dict[str, list[Path]] = {}
    for surface in SURFACES:
        bank[surface] = []
        for k in range(BANK_SIZE):
            path = directory / f"{surface}_{k}.png"
            write_png(path, make_texture(surface, rng))
            bank[surface].append(path)
    return bank
