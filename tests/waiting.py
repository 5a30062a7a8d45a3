"""Waiting on a condition with a timeout: how the tests synchronise (never a bare sleep)."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any


def wait_until(cond: Callable[[], Any], timeout_s: float = 10.0, poll_s: float = 0.01) -> bool:
    """Poll `cond` until it is truthy; False after `timeout_s` (for `assert wait_until(...)`)."""
    deadline = time.monotonic() + timeout_s
    while not cond():
        if time.monotonic() >= deadline:
            return False
        time.sleep(poll_s)
    return True


def wait_for(
    cond: Callable[[], Any], timeout_s: float = 30.0, what: str = "condition", poll_s: float = 0.02
) -> Any:
    """Poll `cond` until it returns a truthy value and return it; fail the test naming `what`."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = cond()
        if value:
            return value
        time.sleep(poll_s)
    raise AssertionError(f"timed out after {timeout_s:g} s waiting for {what}")
