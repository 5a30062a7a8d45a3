"""Fixtures several test files share."""

import pytest

from common import zenoh_setup as zs


@pytest.fixture
def pair():
    """Two peers on loopback: (learner side, actor side)."""
    port = zs.free_port()
    with (
        zs.open_session(zs.ZenohOptions(listen=(zs.loopback(port),))) as learner,
        zs.open_session(
            zs.ZenohOptions(connect=(zs.loopback(port),), connect_timeout_s=5)
        ) as actor,
    ):
        yield learner, actor
