"""actors package: the PyBullet UAV simulator (`oda/UavNav-v0`) and the actors that fly it.

Importing it only registers the env id (cheap: no pybullet import until `gym.make`).
"""

from gymnasium.envs.registration import register, registry

ENV_ID = "oda/UavNav-v0"

if ENV_ID not in registry:
    register(id=ENV_ID, entry_point="actors.env:UavNavEnv", max_episode_steps=80)
