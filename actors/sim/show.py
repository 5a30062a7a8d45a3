"""`oda sim show`: one figure of a scene — top view, the start camera frame, its depth."""

from __future__ import annotations

from pathlib import Path

from actors.sim.env import UavNavEnv


def save_scene_figure(out: Path, seed: int = 0, **env_kwargs) -> Path:
    """Reset a scene with `seed` and save top view + RGB + GT depth as one PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    env = UavNavEnv(obs_mode="rgb", render_mode="rgb_array", **env_kwargs)
    try:
        obs, info = env.reset(seed=seed)
        top = env.render()
    finally:
        env.close()
    fig = plt.figure(figsize=(11, 6.5))
    grid = fig.add_gridspec(2, 2, height_ratios=(1.3, 1))
    ax = fig.add_subplot(grid[0, :])
    ax.imshow(top)
    ax.set_title(
        f"scene-{env.scene} (seed {seed}): {len(env.layout.columns)} columns; start blue, goal green"
    )
    ax.axis("off")
    ax = fig.add_subplot(grid[1, 0])
    ax.imshow(obs["rgb"])
    ax.set_title("camera at the start (160×120)")
    ax.axis("off")
    ax = fig.add_subplot(grid[1, 1])
    im = ax.imshow(info["depth_m"], cmap="magma_r", vmax=30)
    ax.set_title("ground-truth depth (m)")
    ax.axis("off")
    fig.colorbar(im, ax=ax, fraction=0.04)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=100, bbox_inches="tight")
    plt.close(fig)
    return out
