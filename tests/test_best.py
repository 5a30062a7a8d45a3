"""The best-window keeper: hand-made success sequences decide when weights are kept."""

from __future__ import annotations

import pytest

from common.weights import read_metadata, state_dict_to_bytes
from learner.best import BestKeeper


def _weights(tag: str, key: str = "window_success") -> bytes:
    import torch

    return state_dict_to_bytes({"w": torch.zeros(2)}, {key: tag})


def test_a_new_best_needs_a_full_window_that_beats_every_earlier_one(tmp_path):
    keeper = BestKeeper(tmp_path, window=3)
    # windows: [1], [1,0] not full; [1,0,1] 2/3 best; [0,1,1] tie; [1,1,0] tie; [1,0,0]
    # 1/3; [0,0,1] 1/3; [0,1,1] tie; [1,1,1] 3/3 best
    outcomes = [True, False, True, True, False, False, True, True, True]
    got = [keeper.offer(o) for o in outcomes]
    assert got == [None, None, pytest.approx(2 / 3), None, None, None, None, None, 1.0]
    assert keeper.best == 1.0


def test_save_replaces_the_file_and_a_resumed_keeper_keeps_the_bar(tmp_path):
    keeper = BestKeeper(tmp_path, window=2)
    assert keeper.offer(True) is None and keeper.offer(True) == 1.0
    path = keeper.save(_weights("1.0000"))
    assert path == tmp_path / "best.safetensors" and keeper.saved == 1
    assert read_metadata(path.read_bytes())["window_success"] == "1.0000"
    assert not list(tmp_path.glob("*.tmp"))  # written through a temporary, then renamed
    again = BestKeeper(tmp_path, window=2)  # e.g. `oda learner --resume`
    assert again.best == 1.0
    assert again.offer(True) is None and again.offer(True) is None  # 1.0 does not beat 1.0


def test_a_corrupt_best_file_sets_no_bar_and_a_bad_window_is_refused(tmp_path):
    (tmp_path / "best.safetensors").write_bytes(b"garbage")
    assert BestKeeper(tmp_path, window=1).best == -1.0
    with pytest.raises(ValueError, match="window"):
        BestKeeper(tmp_path, window=0)


def test_without_a_success_flag_the_window_with_the_best_mean_return_wins(tmp_path):
    keeper = BestKeeper(tmp_path, window=2, by="return")
    assert keeper.best == float("-inf") and not keeper.has_best
    # windows: [-5] not full; [-5, 9] 2.0 best; [9, 1] 5.0 best; [1, 3] 2.0; [3, 500] 251.5
    got = [keeper.offer(False, r) for r in (-5.0, 9.0, 1.0, 3.0, 500.0)]
    assert got == [None, 2.0, 5.0, None, 251.5]
    keeper.save(_weights("251.5000", key="window_return"))
    again = BestKeeper(tmp_path, window=2, by="return")  # resumed: keeps its own bar
    assert again.best == 251.5 and again.offer(False, 500.0) is None
    assert BestKeeper(tmp_path, window=2).best == -1.0  # a success keeper sets no bar from it


def test_the_env_picks_what_a_window_is_scored_by():
    from learner.best import best_by_env

    assert best_by_env("oda/UavNav-v0") == "success"
    assert best_by_env("CartPole-v1") == "return"
    with pytest.raises(ValueError, match="by must be"):
        BestKeeper(".", by="length")
