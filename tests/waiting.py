"""Waiting on a condition with a timeout: how the tests synchronise (never a bare sleep)."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any


def _poll(cond: Callable[[], Any], timeout_s: float, poll_s: float) -> Any:
    """`cond()`'s first truthy value, or its last falsy one once `timeout_s` has passed."""
    deadline = time.monotonic() + timeout_s
    while True:
        value = cond()
        if value or time.monotonic() >= deadline:
            return value
        time.sleep(poll_s)


def wait_until(cond: Callable[[], Any], timeout_s: float = 10.0, poll_s: float = 0.01) -> bool:
    """Poll `cond` until it is truthy; False after `timeout_s` (for `assert wait_until(...)`)."""
    return bool(_poll(cond, timeout_s, poll_s))


def wait_for(
    cond: Callable[[], Any], timeout_s: float = 30.0, what: str = "condition", poll_s: float = 0.02
) -> Any:
    """Poll `cond` until it returns a truthy value and return it; fail the test naming `what`."""
    value = _poll(cond, timeout_s, poll_s)
    if not value:
        raise AssertionError(f"timed out after {timeout_s:g} s waiting for {what}")
    return value
