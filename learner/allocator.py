"""Keep freed heap memory in the learner process instead of handing it back to the kernel.

Every update allocates and frees tens of MB of temporaries (the batch's frames widened for
the first conv, activations and their gradients). glibc's malloc serves large blocks with
fresh mmaps and trims the heap's free top, so the next update page-faults the same memory
back in, zeroed: 2,200–7,000 minor faults an update of the thesis net here, ≈ 5 % of its
CPU (bench/bench_update.py "allocator"). Fixing the two thresholds (mallopt(3)) turns the
dynamic mmap threshold off and keeps freed blocks for reuse; the process then holds its
peak heap, which for the learner is the replay buffer plus one update's temporaries.
"""

from __future__ import annotations

import ctypes
import ctypes.util

M_TRIM_THRESHOLD = -1  # glibc's mallopt parameter numbers (malloc.h)
M_MMAP_THRESHOLD = -3
MMAP_THRESHOLD = 32 * 2**20  # glibc's largest allowed: blocks below it come from the heap
TRIM_THRESHOLD = 2**30  # free heap top kept before any is returned


def keep_freed_memory() -> bool:
    """Set both thresholds; False where the C library is not glibc (nothing changed)."""
    name = ctypes.util.find_library("c")
    try:
        libc = ctypes.CDLL(name)
        mallopt = libc.mallopt
    except (OSError, AttributeError, TypeError):
        return False
    return bool(mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD)) and bool(
        mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD)
    )
