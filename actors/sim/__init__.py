"""The PyBullet UAV simulator: the Gymnasium env `oda/UavNav-v0`, its scenes and camera.

Importing it only registers the env id (cheap: no pybullet import until `gym.make`).
"""

from gymnasium.envs.registration import register, registry

from actors.sim.spec import ENV_ID, MAX_STEPS

if ENV_ID not in registry:
    register(id=ENV_ID, entry_point="actors.sim.env:UavNavEnv", max_episode_steps=MAX_STEPS)
