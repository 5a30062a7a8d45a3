"""The Q-network: thesis layer sizes, the dueling combination (eq. 4.10), generic trunks,
and weights as safetensors bytes."""

import json
from dataclasses import replace

import pytest
import torch

from common.net_config import (
    SMALL_CONV,
    NetConfig,
    generic_net_config,
    small_input,
    uav_net_config,
)
from common.qnet import block_mean, build_qnet, dueling_combine
from common.weights import (
    bytes_to_state_dict,
    load_net_bytes,
    net_to_bytes,
    read_metadata,
)

torch.set_num_threads(1)


def test_conv_layer_outputs_match_thesis_sizes():
    net = build_qnet(uav_net_config())
    x = torch.zeros(1, 4, 120, 160)
    shapes = []
    for layer in net.trunk.body:
        x = layer(x)
        if isinstance(layer, torch.nn.Conv2d):
            shapes.append(tuple(x.shape[1:]))
    # thesis fig. 4.10 (W×H×C): 20×15×32, 7×5×64, 4×3×64, 2×2×64; torch is C×H×W
    assert shapes == [(32, 15, 20), (64, 5, 7), (64, 3, 4), (64, 2, 2)]
    first = net.trunk.body[0]
    assert first.kernel_size == (6, 8) and first.stride == (8, 8)


@pytest.mark.parametrize("dueling", [False, True])
def test_uav_net_gives_five_q_values_and_uses_goal(dueling):
    torch.manual_seed(0)
    net = build_qnet(uav_net_config(dueling=dueling))
    frames = torch.randint(0, 256, (3, 4, 120, 160), dtype=torch.uint8)
    goal = torch.zeros(3, 4)
    q = net(frames, goal)
    assert q.shape == (3, 5)
    q2 = net(frames, goal + torch.tensor([0.0, 0.0, 5.0, 1.0]))
    assert not torch.allclose(q, q2)  # the goal vector reaches the output


def test_dueling_combine_hand_computed():
    value = torch.tensor([[10.0]])
    advantage = torch.tensor([[1.0, 2.0, 3.0, 4.0, 5.0]])  # mean 3
    q = dueling_combine(value, advantage)
    assert q.tolist() == [[8.0, 9.0, 10.0, 11.0, 12.0]]


def test_dueling_net_q_mean_equals_value():
    net = build_qnet(uav_net_config(dueling=True))
    frames = torch.randint(0, 256, (2, 4, 120, 160), dtype=torch.uint8)
    goal = torch.randn(2, 4)
    q = net(frames, goal)
    x = torch.cat([net.trunk(frames), goal], dim=1)
    # eq. 4.10: the mean over actions of Q is V
    assert torch.allclose(q.mean(dim=1, keepdim=True), net.value_head(x), atol=1e-5)


def test_uint8_input_is_scaled():
    net = build_qnet(uav_net_config())
    frames = torch.full((1, 4, 120, 160), 255, dtype=torch.uint8)
    goal = torch.zeros(1, 4)
    assert torch.allclose(net(frames, goal), net(torch.ones(1, 4, 120, 160), goal))


def test_mlp_trunk_for_cartpole_like_vectors():
    cfg = generic_net_config((4,), "float32", n_actions=2, stack=1)
    assert cfg.trunk == "mlp"
    net = build_qnet(NetConfig.from_json(json.loads(json.dumps(cfg.to_json()))))  # survives JSON
    q = net(torch.randn(7, 1, 4), torch.zeros(7, 0))
    assert q.shape == (7, 2)


def test_conv_trunk_for_generic_rgb_images():
    cfg = generic_net_config((64, 64, 3), "uint8", n_actions=3, stack=2, dueling=True)
    net = build_qnet(cfg)
    q = net(torch.randint(0, 256, (2, 2, 64, 64, 3), dtype=torch.uint8))
    assert q.shape == (2, 3)


def test_weights_round_trip_with_metadata():
    torch.manual_seed(1)
    cfg = uav_net_config(dueling=True)
    src, dst = build_qnet(cfg), build_qnet(cfg)
    data = net_to_bytes(src, {"version": "7"})
    assert read_metadata(data) == {"version": "7"}
    load_net_bytes(dst, data)
    frames = torch.randint(0, 256, (2, 4, 120, 160), dtype=torch.uint8)
    assert torch.equal(src(frames, torch.ones(2, 4)), dst(frames, torch.ones(2, 4)))


def test_bad_weight_bytes_raise_value_error():
    net = build_qnet(uav_net_config())
    with pytest.raises(ValueError):
        bytes_to_state_dict(b"\x00garbage")
    with pytest.raises(ValueError):
        read_metadata(b"\xff" * 16)
    other = net_to_bytes(build_qnet(uav_net_config(dueling=True)))
    with pytest.raises(ValueError):
        load_net_bytes(net, other)  # dueling weights into a plain net


def test_frame_conv_equals_conv2d_values_and_weight_grads():
    from common.qnet import FrameConv2d

    torch.manual_seed(3)
    fast = FrameConv2d(4, 32, (6, 8), (8, 8))
    ref = torch.nn.Conv2d(4, 32, (6, 8), (8, 8))
    ref.load_state_dict(fast.state_dict())  # the same parameters, the same keys
    x = torch.randint(0, 256, (3, 4, 120, 160), dtype=torch.uint8)
    y_fast = fast(x, 1 / 255)
    y_ref = ref(x.float() / 255)
    assert y_fast.shape == (3, 32, 15, 20)
    assert torch.allclose(y_fast, y_ref, atol=1e-4)
    with torch.no_grad():  # the inference path (actors, target net)
        assert torch.allclose(fast(x, 1 / 255), y_ref, atol=1e-4)
    y_fast.square().sum().backward()
    y_ref.square().sum().backward()
    assert torch.allclose(fast.weight.grad, ref.weight.grad, rtol=1e-3, atol=1e-3)
    assert torch.allclose(fast.bias.grad, ref.bias.grad, rtol=1e-3, atol=1e-3)
    overlapping = FrameConv2d(4, 8, (8, 8), (4, 4))  # falls back to the plain conv
    ref2 = torch.nn.Conv2d(4, 8, (8, 8), (4, 4))
    ref2.load_state_dict(overlapping.state_dict())
    assert torch.allclose(overlapping(x, 1 / 255), ref2(x.float() / 255), atol=1e-5)


def test_small_input_net_resizes_inside_and_rebuilds_from_its_config():
    cfg = small_input(uav_net_config())
    assert cfg.downsample == 2 and cfg.to_json()["conv"] == SMALL_CONV
    assert cfg.frame_shape == (120, 160)  # the wire and the replay keep full frames
    assert small_input(cfg) == cfg  # idempotent (a resumed run applies it again)
    net = build_qnet(cfg)
    # 60×80 → 15×20 → 7×9 → 3×4 → 2×2 (·64 = 256 features, as the thesis trunk)
    assert net.trunk.out_dim == 256
    frames = torch.randint(0, 256, (2, 4, 120, 160), dtype=torch.uint8)
    vecs = torch.zeros(2, 4)
    # the 2×2 average is the resize: a frame constant on 2×2 blocks gives the same Q as
    # the 60×80 frame fed to the same convs with no downsampling
    blocks = torch.randint(0, 256, (2, 4, 60, 80), dtype=torch.uint8)
    big = blocks.repeat_interleave(2, dim=2).repeat_interleave(2, dim=3)
    ref = build_qnet(replace(cfg, frame_shape=(60, 80), downsample=1))
    ref.load_state_dict(net.state_dict())
    with torch.no_grad():
        assert torch.allclose(net(big, vecs), ref(blocks, vecs), atol=1e-5)
    actor_net = build_qnet(cfg)  # what an actor builds from the weights message's config
    actor_net.load_state_dict(bytes_to_state_dict(net_to_bytes(net)))
    with torch.no_grad():
        assert torch.equal(actor_net(frames, vecs), net(frames, vecs))


def test_log_frame_scale_feeds_the_first_conv_ln_1_plus_q_over_ln_256():
    cfg = replace(uav_net_config(), frame_scale="log")
    net = build_qnet(cfg)
    conv1 = net.trunk.body[0]
    with torch.no_grad():
        conv1.weight.fill_(1.0)
        conv1.bias.zero_()
    seen = []
    conv1.register_forward_hook(lambda m, i, out: seen.append(out))
    goal = torch.zeros(1, 4)
    for q, f in ((0, 0.0), (3, 0.25), (15, 0.5), (255, 1.0)):  # ln(1+q)/ln 256: 0, 2/8, 4/8, 1
        with torch.no_grad():
            net(torch.full((1, 4, 120, 160), q, dtype=torch.uint8), goal)
        # every output of the 6×8 kernel over 4 frames sums 192 equal inputs
        assert torch.allclose(seen[-1], torch.full_like(seen[-1], 192 * f), atol=1e-4)
    # the learner's patch path (gradients on) computes the same as the actors' conv
    frames = torch.randint(0, 256, (2, 4, 120, 160), dtype=torch.uint8)
    with torch.no_grad():
        acting = net(frames, torch.zeros(2, 4))
    assert torch.allclose(net(frames, torch.zeros(2, 4)), acting, atol=1e-4)
    # the same weights in the thesis's linear net (same state_dict keys): float frames
    # are fed as they are by both, uint8 frames differ
    ref = build_qnet(uav_net_config())
    ref.load_state_dict(net.state_dict())
    x = torch.rand(1, 4, 120, 160)
    with torch.no_grad():
        assert torch.equal(net.trunk(x), ref.trunk(x))
        assert not torch.allclose(net.trunk(frames), ref.trunk(frames))


def test_the_frame_scale_travels_with_the_weights_and_the_thesis_json_is_unchanged():
    assert "frame_scale" not in uav_net_config().to_json()
    cfg = replace(uav_net_config(), frame_scale="log")
    assert NetConfig.from_json(json.loads(json.dumps(cfg.to_json()))) == cfg
    net = build_qnet(cfg)
    blob = net_to_bytes(net, {"net_config": json.dumps(cfg.to_json())})
    assert NetConfig.from_json(json.loads(read_metadata(blob)["net_config"])) == cfg
    with pytest.raises(ValueError, match="frame_scale"):
        replace(uav_net_config(), frame_scale="sqrt")


@pytest.mark.parametrize(
    "f, shape", [(2, (3, 4, 120, 160)), (3, (2, 2, 13, 17)), (2, (1, 1, 5, 7))]
)
def test_block_mean_is_avg_pool_exactly_including_the_cropped_edge(f, shape):
    frames = torch.randint(0, 256, shape, dtype=torch.uint8)
    want = torch.nn.functional.avg_pool2d(frames.float(), f)  # drops the partial edge blocks
    got = block_mean(frames, f)  # uint8 sums in int16: exact; ÷4 exact, ÷9 to rounding
    assert torch.equal(got, want) if f == 2 else torch.allclose(got, want, rtol=1e-6)
    floats = torch.rand(shape)
    assert torch.allclose(block_mean(floats, f), torch.nn.functional.avg_pool2d(floats, f))
    hand = torch.tensor([[[[0, 2, 4], [6, 8, 255]]]], dtype=torch.uint8)  # one 2×2 block + edge
    assert block_mean(hand, 2).tolist() == [[[[4.0]]]]  # (0 + 2 + 6 + 8) / 4
