"""Random-shift augmentation of stacked frames (DrQ, Kostrikov et al. 2020, sec. 3.1).

Pad each image by `pad` pixels with edge replication, then crop a random window of the
original size: an integer shift of up to ±pad pixels, the same for every frame of one stack
(so the stack stays a consistent history) and drawn afresh for each stack. The learner
applies it to s and s′ independently at update time.

Edge-replicated padding followed by a crop is the same as reading the source pixel at the
shifted coordinate clamped into the image, so the shift is two `gather`s of clamped indices:
no padded copy, no interpolation, exact on uint8 frames (bench: bench/bench_update.py).
"""

from __future__ import annotations

import torch


def random_shift(
    frames: torch.Tensor,  # [B, S, H, W] or [B, S, H, W, C]
    pad: int = 4,
    generator: torch.Generator | None = None,
    shift: torch.Tensor | None = None,  # [B, 2] (dy, dx) to apply; None: drawn
) -> torch.Tensor:
    """DrQ's random shift: out[b, s, y, x] = frames[b, s, clamp(y + dy_b), clamp(x + dx_b)]
    with dy_b, dx_b uniform in {−pad … pad}, one pair per stack b. Same shape and dtype."""
    if pad <= 0 and shift is None:
        return frames
    b, s, h, w = frames.shape[:4]
    dev = frames.device
    if shift is None:
        shift = torch.randint(0, 2 * pad + 1, (b, 2), generator=generator) - pad
    shift = shift.to(dev)  # [B, 2]: (dy, dx)
    rows = (torch.arange(h, device=dev)[None, :] + shift[:, :1]).clamp_(0, h - 1)  # [B, H]
    cols = (torch.arange(w, device=dev)[None, :] + shift[:, 1:]).clamp_(0, w - 1)  # [B, W]
    trailing = frames.shape[4:]
    ones = (1,) * len(trailing)
    rows = rows.view(b, 1, h, 1, *ones).expand(b, s, h, w, *trailing)  # [B, S, H, W(, C)]
    out = frames.gather(2, rows)  # rows shifted
    cols = cols.view(b, 1, 1, w, *ones).expand(b, s, h, w, *trailing)
    return out.gather(3, cols)  # then columns
