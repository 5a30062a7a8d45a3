"""The config that fixes a Q-network's architecture, and the layer tables it names.

Torch-free: it travels with the weights (JSON on the wire and in the safetensors
metadata), and an actor or a tool reads and checks it without importing torch; the
network itself is built from it in common/qnet.py (the table of the thesis's conv trunk
is in that module's docstring).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace
from typing import Any

from common.task import FRAME_SHAPE, GOAL_DIM, N_ACTIONS, STACK

# (out_channels, (kh, kw), (sh, sw)) for the thesis's 120×160 stack; see the table above.
THESIS_CONV = [
    [32, [6, 8], [8, 8]],
    [64, [6, 8], [2, 2]],
    [64, [3, 4], [1, 1]],
    [64, [2, 3], [1, 1]],
]
# The cheaper option (`small_input`): the stack averaged 2×2 to 60×80 inside the network,
# then conv 4×4/4 → 32×15×20, 3×4/2 → 64×7×9, 3×3/2 → 64×3×4, 2×3/1 → 64×2×2 = 256
# features, as the thesis trunk's; ≈ 2.8 M multiply-adds a sample instead of ≈ 6.1 M.
SMALL_CONV = [
    [32, [4, 4], [4, 4]],
    [64, [3, 4], [2, 2]],
    [64, [3, 3], [2, 2]],
    [64, [2, 3], [1, 1]],
]
NET_INPUTS = ("thesis", "small")
# How uint8 frames enter the first conv. "linear": q / 255 (the reference). "log":
# ln(1 + q) / ln 256 — on the UAV's inverse-depth codes (common/depth_codec.py) all of a
# layout beyond 5 m is q ≤ 8, i.e. ≤ 0.03 linearly: a barrier 12 m ahead (q = 3) and the
# gap beside it (q ≤ 1) differ by 0.008; after the log by 0.12, 16× more, while near
# range keeps its order (q = 50 at 1 m: 0.71).
FRAME_SCALES = ("linear", "log")
# Mnih et al. 2015 layers, for other image envs (any size ≥ 36×36).
NATURE_CONV = [[32, [8, 8], [4, 4]], [64, [4, 4], [2, 2]], [64, [3, 3], [1, 1]]]


TRUNKS = ("conv", "mlp")
Layers = tuple[tuple[int, tuple[int, int], tuple[int, int]], ...]  # (out, (kh, kw), (sh, sw))


@dataclass(frozen=True)
class NetConfig:
    """Everything that fixes a Q-network's architecture; it travels with the weights (as
    JSON: `to_json` / `from_json`), so an actor rebuilds the net without the learner's code."""

    trunk: str
    """conv (stacked 2-D frames, or H×W×C images) or mlp (vectors)."""
    frame_shape: tuple[int, ...]
    """One frame's shape, e.g. (120, 160) for the UAV's depth."""
    frame_dtype: str
    """uint8 (images, ÷255 inside) or float32."""
    stack: int
    """Frames per observation, oldest first."""
    vec_dim: int
    """Width of the vector joined after the trunk (the goal: 4; 0 for none)."""
    n_actions: int
    dueling: bool = False
    """The V + A − mean A head of eq. 4.10."""
    hidden: int = 512
    """Width of the fully connected layers."""
    conv: Layers = ()
    """The conv layers (conv trunk only)."""
    downsample: int = 1
    """Frames averaged f×f inside the net before the convs (the small input: 2)."""
    memory: int = 0
    """The last `memory` entries of the vector are the map memory's bearing sectors
    (actors/map_memory.py), appended to the goal; 0: none. Whoever feeds the net builds
    them: the actors and the evaluation flights."""
    frame_scale: str = "linear"
    """How uint8 frames are scaled for the first conv: linear (÷255) or log (FRAME_SCALES)."""

    def __post_init__(self) -> None:
        if self.trunk not in TRUNKS:
            raise ValueError(f"unknown trunk {self.trunk!r} (conv or mlp)")
        if self.frame_dtype not in ("uint8", "float32"):
            raise ValueError(f"frame_dtype {self.frame_dtype!r}: uint8 or float32")
        sizes = (self.stack, self.n_actions, self.hidden, self.downsample, *self.frame_shape)
        if min(sizes) < 1 or self.vec_dim < 0 or (self.trunk == "conv" and not self.conv):
            raise ValueError(f"net config out of range: {self}")
        if self.frame_scale not in FRAME_SCALES:
            raise ValueError(f"frame_scale {self.frame_scale!r}: one of {', '.join(FRAME_SCALES)}")
        if not 0 <= self.memory <= self.vec_dim:
            raise ValueError(f"memory {self.memory} must be within the vector ({self.vec_dim})")

    def to_json(self) -> dict[str, Any]:
        d = asdict(self)
        d["frame_shape"] = list(self.frame_shape)
        d["conv"] = [[o, list(k), list(s)] for o, k, s in self.conv]
        for key, default in (("downsample", 1), ("memory", 0), ("frame_scale", "linear")):
            if d[key] == default:
                del d[key]  # the thesis config's JSON is what it always was
        return d

    @classmethod
    def from_json(cls, d: Any) -> NetConfig:
        """A config from its JSON form (a message, a file); ValueError says what is wrong."""
        if not isinstance(d, dict):
            raise ValueError(f"a net config is a JSON object, not {type(d).__name__}")
        try:
            return cls(
                trunk=str(d["trunk"]),
                frame_shape=tuple(int(x) for x in d["frame_shape"]),
                frame_dtype=str(d["frame_dtype"]),
                stack=int(d["stack"]),
                vec_dim=int(d["vec_dim"]),
                n_actions=int(d["n_actions"]),
                dueling=bool(d.get("dueling", False)),
                hidden=int(d.get("hidden", 512)),
                conv=tuple(
                    (int(o), (int(k[0]), int(k[1])), (int(s[0]), int(s[1])))
                    for o, k, s in d.get("conv", ())
                ),
                downsample=int(d.get("downsample", 1)),
                memory=int(d.get("memory", 0)),
                frame_scale=str(d.get("frame_scale", "linear")),
            )
        except (KeyError, TypeError, IndexError) as exc:
            raise ValueError(f"bad net config ({type(exc).__name__}: {exc})") from None


def _layers(layers: list) -> Layers:
    return tuple((o, tuple(k), tuple(s)) for o, k, s in layers)


def uav_net_config(dueling: bool = False, hidden: int = 512) -> NetConfig:
    """The thesis network for `oda/UavNav-v0`: STACK stacked 120×160 uint8 frames + the goal."""
    return NetConfig(
        trunk="conv",
        frame_shape=FRAME_SHAPE,
        frame_dtype="uint8",
        stack=STACK,
        vec_dim=GOAL_DIM,
        n_actions=N_ACTIONS,
        dueling=dueling,
        hidden=hidden,
        conv=_layers(THESIS_CONV),
    )


def generic_net_config(
    frame_shape: tuple[int, ...],
    frame_dtype: str,
    n_actions: int,
    stack: int,
    vec_dim: int = 0,
    dueling: bool = False,
    hidden: int = 256,
) -> NetConfig:
    """A config for any Gymnasium env: a conv trunk for uint8 images (H×W or H×W×C), an
    MLP trunk for vectors."""
    image = frame_dtype == "uint8" and len(frame_shape) in (2, 3)
    return NetConfig(
        trunk="conv" if image else "mlp",
        frame_shape=tuple(frame_shape),
        frame_dtype=frame_dtype,
        stack=stack,
        vec_dim=vec_dim,
        n_actions=n_actions,
        dueling=dueling,
        hidden=hidden,
        conv=_layers(NATURE_CONV) if image else (),
    )


def with_map_memory(net_config: NetConfig, sectors: int) -> NetConfig:
    """The same net with `sectors` map-memory entries appended to its vector (issue 17,
    part 6; actors/map_memory.py); 0 leaves it as it is."""
    if sectors < 0:
        raise ValueError(f"map memory sectors must be ≥ 0, got {sectors}")
    if sectors == 0:
        return net_config
    if net_config.memory:
        raise ValueError("the net config already has a map memory")
    return replace(net_config, vec_dim=net_config.vec_dim + sectors, memory=sectors)


def small_input(net_config: NetConfig) -> NetConfig:
    """The same net config with the frames resized 2× smaller inside the network (2×2
    average, so the actor, which rebuilds the net from this config, resizes alike) and a
    matching conv stack (SMALL_CONV for the 120×160 UAV frames; other image sizes keep
    their stack). The thesis network stays the reference default."""
    if net_config.trunk != "conv" or len(net_config.frame_shape) != 2:
        raise ValueError("the small input is for stacks of 2-D frames (a conv trunk)")
    conv = _layers(SMALL_CONV) if net_config.frame_shape == FRAME_SHAPE else net_config.conv
    return replace(net_config, downsample=2, conv=conv)
