import numpy as np

from common.depth_codec import DEPTH_MAX_M, DEPTH_MIN_M, dequantize, quantize


def test_range_ends_map_to_byte_ends():
    q = quantize(np.array([DEPTH_MIN_M, DEPTH_MAX_M, 0.01, 1000.0, np.nan]))
    assert q.tolist() == [255, 0, 255, 0, 255]


def test_hand_computed_value():
    # 1 m: (1/1 - 1/40) / (1/0.2 - 1/40) * 255 = 0.975 / 4.975 * 255 = 49.97 -> 50
    assert quantize(np.array([1.0]))[0] == 50


def test_round_trip_is_fine_near_and_coarse_far():
    near = np.array([0.5, 0.6, 0.8], dtype=np.float32)
    assert np.all(np.abs(dequantize(quantize(near)) - near) < 0.01)
    far = np.array([20.0], dtype=np.float32)
    assert abs(dequantize(quantize(far))[0] - 20.0) < 4.0
