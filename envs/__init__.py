"""Closed-loop gymnasium environments on SUMO intersections.

Importing :mod:`envs` registers the environment ids (entry points are strings,
so nothing heavy is imported until ``gymnasium.make``):

* ``drogon_sim/Intersection-v0``: continuous acceleration along the route,
  kinematics observation.
* ``drogon_sim/IntersectionDiscrete-v0``: discrete target speeds (0, 4.5, 9 m/s),
  as highway-env's ``intersection-v0``.
* ``drogon_sim/IntersectionSteering-v0``: acceleration and steering (the ego may
  leave its lane and the road).
"""

from __future__ import annotations

import gymnasium

ENV_IDS: dict[str, dict] = {
    "drogon_sim/Intersection-v0": {},
    "drogon_sim/IntersectionDiscrete-v0": {"action": "target_speed"},
    "drogon_sim/IntersectionSteering-v0": {"action": "acceleration_steering"},
}
"""Registered ids and the config overrides each one applies."""

for _id, _kwargs in ENV_IDS.items():
    if _id not in gymnasium.registry:
        gymnasium.register(
            id=_id, entry_point="envs.intersection_env:IntersectionEnv", kwargs=dict(_kwargs)
        )
