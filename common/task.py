"""The task's numbers that cross process boundaries (DESIGN.md "Numbers that stay true").

Every process reads them from here: the actors' simulator (actors/sim/spec.py holds the
rest of the task), the learner's network and replay shapes, the depth service's frames and
the wire checks. One home each, so they cannot drift apart.
"""

from __future__ import annotations

ENV_ID = "oda/UavNav-v0"
FRAME_SHAPE = (120, 160)  # a camera frame's (height, width): 160×120 (DESIGN.md)
STACK = 4  # depth frames in one observation, oldest → newest (thesis sec. 4.1 F.i)
GOAL_DIM = 4  # the goal vector [v, ω, d, θ]
N_ACTIONS = 5  # the yaw rates of table 4.1
REPLAY_CAPACITY = 60_000  # transitions (thesis table 4.3)
