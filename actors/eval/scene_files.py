"""`oda eval --scene-file PATH`: the user's own scene files as validation scenes.

Each file (or every `*.json` in a folder) is read with `actors.sim.scenes.load_scene_file`
(format in docs/SIMULATOR.md) and flown like a named scene: every policy, the same seeds
(the layout is the file's; the seed still draws textures and lighting), the same tables,
top-view figure and baselines. A file's scene is called by its `name` (else its file
name), which labels its table and its figure `traj_<name>.png`.
"""

from __future__ import annotations

import re
from pathlib import Path

from actors.eval.flights import EvalConfig, make_eval_env
from actors.sim.scenes import SCENES, SceneError, load_scene_file
from actors.sim.spec import ENV_ID

SAFE_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,63}")


class SceneFileError(ValueError):
    """A scene file that cannot be flown; the message names the file and what is wrong."""


def scene_paths(paths: list[Path]) -> list[Path]:
    """The files the arguments name: a file as given, a folder's `*.json` sorted by name."""
    files: list[Path] = []
    for p in paths:
        if p.is_dir():
            found = sorted(p.glob("*.json"))
            if not found:
                raise SceneFileError(f"scene folder {str(p)!r} holds no .json scene files")
            files += found
        elif p.is_file():
            files.append(p)
        else:
            raise SceneFileError(f"scene file {str(p)!r} does not exist")
    return files


def load_scene_files(paths: list[Path]) -> dict[str, Path]:
    """{scene name: file} for every file the arguments name, each checked by loading it."""
    named: dict[str, Path] = {}
    for path in scene_paths(paths):
        try:
            name = load_scene_file(path).name
        except SceneError as exc:
            raise SceneFileError(str(exc)) from None
        if not SAFE_NAME.fullmatch(name):
            raise SceneFileError(
                f"scene file {str(path)!r}: name {name!r} must be letters, digits, '-', '_' "
                "or '.' (up to 64; it names the figure traj_<name>.png)"
            )
        if name in SCENES:
            raise SceneFileError(
                f"scene file {str(path)!r}: name {name!r} is a built-in scene's; rename it"
            )
        if name in named:
            raise SceneFileError(
                f"scene files {str(named[name])!r} and {str(path)!r} are both named {name!r}"
            )
        named[name] = path
    return named


def env_maker(files: dict[str, Path]):
    """make_env(scene, cfg) for the campaign: a file's scene from its file, a named scene
    as `make_eval_env` makes it."""
    if not files:
        return make_eval_env

    def make(scene: str, cfg: EvalConfig):
        if scene not in files:
            return make_eval_env(scene, cfg)
        import gymnasium as gym

        import actors.sim  # noqa: F401  (registers oda/UavNav-v0)

        return gym.make(
            ENV_ID,
            scene_file=str(files[scene]),
            obs_mode="rgb" if cfg.depth == "svc" else "depth",
            max_steps=cfg.max_steps,
            max_episode_steps=cfg.max_steps,
        )

    return make
