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


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """A depth data set of one train, one val and one test scene, 5 frames each."""
    from actors.sim.dataset import DatasetConfig, build_dataset

    root = tmp_path_factory.mktemp("depth") / "data"
    build_dataset(DatasetConfig(str(root), train_scenes=1, val_scenes=1, test_scenes=1, frames=5))
    return root
