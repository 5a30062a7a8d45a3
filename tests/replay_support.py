"""Test helper: an ExpChunk from the loose arrays the replay tests build."""

import numpy as np

from common.wire import ExpChunk


def chunk(
    actor: str,
    seq: int,
    frames: np.ndarray,
    vecs: np.ndarray,
    first: np.ndarray,
    actions: np.ndarray,
    rewards: np.ndarray,
    terminated: np.ndarray,
    truncated: np.ndarray,
    incarnation: int = 0,
    demo: bool = False,
) -> ExpChunk:
    """The chunk an actor would send (policy_version 0)."""
    return ExpChunk(
        actor=actor,
        seq=seq,
        policy_version=0,
        frames=np.asarray(frames),
        vecs=np.asarray(vecs, np.float32),
        first=np.asarray(first, bool),
        actions=np.asarray(actions, np.int64),
        rewards=np.asarray(rewards, np.float32),
        terminated=np.asarray(terminated, bool),
        truncated=np.asarray(truncated, bool),
        incarnation=incarnation,
        demo=demo,
    )
