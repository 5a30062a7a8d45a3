"""Network weights as safetensors bytes: what the learner broadcasts and actors load.

safetensors holds only tensors and a str→str metadata map, so loading weights from the
network can never run code (no pickle anywhere).
"""

from __future__ import annotations

import json
import struct

import torch
from safetensors.torch import load as st_load
from safetensors.torch import save as st_save

MAX_HEADER_BYTES = 100_000_000  # safetensors' own header limit


def state_dict_to_bytes(
    state_dict: dict[str, torch.Tensor], metadata: dict[str, str] | None = None
) -> bytes:
    """A state_dict → safetensors bytes. Tensors are made contiguous CPU copies first."""
    tensors = {k: v.detach().to("cpu").contiguous() for k, v in state_dict.items()}
    return st_save(tensors, metadata=metadata)


def bytes_to_state_dict(data: bytes) -> dict[str, torch.Tensor]:
    """safetensors bytes → a state_dict of CPU tensors (raises ValueError on bad bytes)."""
    try:
        return st_load(bytes(data))
    except Exception as exc:  # safetensors raises its own error types for malformed input
        raise ValueError(f"bad safetensors bytes: {exc}") from exc


def read_metadata(data: bytes) -> dict[str, str]:
    """The metadata map of safetensors bytes, read from the JSON header alone."""
    if len(data) < 8:
        raise ValueError("bad safetensors bytes: shorter than the 8-byte header length")
    (n,) = struct.unpack("<Q", data[:8])
    if n > MAX_HEADER_BYTES or 8 + n > len(data):
        raise ValueError(f"bad safetensors bytes: header length {n} out of range")
    try:
        header = json.loads(bytes(data[8 : 8 + n]))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"bad safetensors header: {exc}") from exc
    return dict(header.get("__metadata__") or {})


def net_to_bytes(net: torch.nn.Module, metadata: dict[str, str] | None = None) -> bytes:
    """A module's weights → safetensors bytes."""
    return state_dict_to_bytes(net.state_dict(), metadata)


def load_net_bytes(net: torch.nn.Module, data: bytes) -> None:
    """Load safetensors bytes into `net` (strict: every key and shape must match)."""
    try:
        net.load_state_dict(bytes_to_state_dict(data), strict=True)
    except RuntimeError as exc:  # missing/unexpected keys or shape mismatch
        raise ValueError(f"weights do not fit the network: {exc}") from exc
