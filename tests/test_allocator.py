"""The learner's allocator setting: freed update-sized blocks are reused, not faulted in again."""

import subprocess
import sys

PROBE = """
import resource, numpy as np
import sys
from learner.allocator import keep_freed_memory
if sys.argv[1] == "keep":
    assert keep_freed_memory()
def faults():
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt
sizes = [20 * 2**20, 9 * 2**20, 5 * 2**20, 20 * 2**20]  # an update's temporaries, roughly
for n in sizes:  # the heap grows once
    a = np.empty(n, np.uint8); a.fill(1); del a
before = faults()
for _ in range(10):
    blocks = [np.empty(n, np.uint8) for n in sizes]
    for b in blocks:
        b.fill(1)
    del blocks, b
print(faults() - before)
"""


def _faults(setting: str) -> int:
    cmd = [sys.executable, "-c", PROBE, setting]
    return int(subprocess.run(cmd, capture_output=True, text=True, check=True).stdout)


def test_freed_blocks_are_reused_without_page_faults():
    # 10 rounds touch 540 MB: 138,000 pages if each were faulted in afresh; glibc's
    # defaults fault ~20,000 of them here, kept blocks ~1,500 (numpy's own hugepage advice)
    default, keep = _faults("default"), _faults("keep")
    assert keep * 4 < default, (keep, default)
