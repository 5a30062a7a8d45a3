"""Random-shift augmentation of stacked frames (DrQ, Kostrikov et al. 2020, sec. 3.1).

Pad each image by `pad` pixels with edge replication, then crop a random window of the
original size: an integer shift of up to ±pad pixels, the same for every frame of one stack
(so the stack stays a consistent history) and drawn afresh for each stack. The learner
applies it to s and s′ independently at update time.

The padded batch is made once (F.pad, replicate); each stack's window is then a view of
it, and one `torch.stack` copies the B windows into the output: B view operations, no
per-pixel Python, exact on uint8 frames (integer shifts, no interpolation). Measured for a
batch of 64 4×120×160 uint8 stacks on one CPU thread (CPU time, bench/bench_update.py):
≈ 2 ms a call, two calls an update; an unfold view + one advanced-indexing read took
≈ 8 ms and two clamped-index `gather`s ≈ 18 ms.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F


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
    if frames.dim() == 5:  # [B, S, H, W, C] → channels beside the stack, and back
        b, s, h, w, c = frames.shape
        chw = frames.permute(0, 1, 4, 2, 3).reshape(b, s * c, h, w)
        out = random_shift(chw, pad, generator, shift)
        return out.view(b, s, c, h, w).permute(0, 1, 3, 4, 2).contiguous()
    b, s, h, w = frames.shape
    if shift is None:
        shift = torch.randint(0, 2 * pad + 1, (b, 2), generator=generator) - pad
    p = max(pad, int(shift.abs().max()))
    padded = F.pad(frames, (p, p, p, p), mode="replicate")  # [B, S, H+2p, W+2p]
    offsets = (shift + p).tolist()  # [B] of (oy, ox) into the padded frames
    return torch.stack([padded[i, :, y : y + h, x : x + w] for i, (y, x) in enumerate(offsets)])
