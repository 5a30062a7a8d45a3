"""The layers over a policy: the depth shield, the map guide and the temporary-goal escape.

They read the task from `actors.sim.spec` and the path geometry from `actors.sim.geometry`
only: no PyBullet, no env, no evaluation (an import-linter contract in pyproject.toml).
"""
