"""The oracle predictor: SUMO's own futures, looked ahead in a shadow simulation.

At each prediction the oracle saves the simulation's state
(:meth:`sim.runner.SumoSimulation.save_state`), and a second SUMO in a process of its
own (:class:`sim.shadow.ShadowSimulation`) loads it and steps ``T`` times while the
ego **keeps its current speed**, recording where the asked-for agents go. The
simulation the ego drives in is never rewound: a look-ahead that loads a state back
into it loses traffic (SUMO does not restore the flow vehicles that departed during
the look-ahead, nor the pedestrians of person flows), and the oracle's episodes then
ran in thinner traffic, without pedestrians, unlike every other predictor's. Its K
samples are copies of that one future (weights 1/K); its intention is one-hot on the
zone (relative to the ego) each agent occupies at the horizon. The env's SUMO saves
pedestrians in its states (``--save-state.transportables``, off in SUMO by default); an
agent the shadow still does not see at the first step (one the loaded state lacks)
gets Const-Vel's future (:attr:`OraclePredictor.lost` counts them). The shadow's SUMO
starts afresh, with the simulation's seed, before every look-ahead (about 10 ms): a
look-ahead is then a function of the saved state alone, whatever ran in the child
before, and libsumo, which after some tens of ``loadState`` calls of states that hold
pedestrians dies in its own code, never loads twice.

Exactness: the future is what SUMO then does when the ego really keeps its speed,
the drivers are deterministic (``sigma = 0``) and no agent departs during the
look-ahead. SUMO does not bring its random-number streams back on ``loadState``, so
with driver imperfection (``sigma > 0``) the oracle's future is one draw of SUMO's
futures: in the presets the gap to the real continuation is a few centimetres to a
few decimetres over 4 s.
"""

from __future__ import annotations

import atexit
import shutil
import tempfile
from pathlib import Path

import numpy as np

from envs.ego import EGO_ID, LANE_STRATEGIC_ONLY
from envs.prediction import WorldPrediction, const_vel_prediction
from sim.conventions import NUM_ZONES
from sim.runner import SumoError
from sim.shadow import ShadowSimulation

_STATE_DIR: Path | None = None


def _state_dir() -> Path:
    global _STATE_DIR
    if _STATE_DIR is None:
        _STATE_DIR = Path(tempfile.mkdtemp(prefix="drogon-oracle-"))
        atexit.register(shutil.rmtree, _STATE_DIR, True)
    return _STATE_DIR


class OraclePredictor:
    """SUMO's true futures (see the module docstring)."""

    name = "oracle"
    frames = "true futures"

    def __init__(self) -> None:
        self.calls = 0
        self.lost = 0  # agents given Const-Vel's future, over all calls
        self._shadow: ShadowSimulation | None = None
        self.restarts = 0  # look-aheads asked again after the shadow's process died

    def close(self) -> None:
        """End the shadow simulation's process (idempotent; the next prediction starts
        another)."""
        shadow, self._shadow = self._shadow, None
        if shadow is not None:
            shadow.close()

    def _shadow_of(self, sim) -> ShadowSimulation:
        if self._shadow is None or not self._shadow.matches(sim):
            self.close()
            self._shadow = ShadowSimulation.like(sim)
        return self._shadow

    def predict(self, env, agent_ids, num_samples: int, horizon_steps: int) -> WorldPrediction:
        ids = tuple(agent_ids)
        sim = env.sim
        t0 = sim.time_s
        n, steps = len(ids), horizon_steps
        if n == 0:
            return WorldPrediction.empty(ids, num_samples, steps, t0)
        path = _state_dir() / "state.xml"
        sim.save_state(path)
        shadow = self._shadow_of(sim)
        ask = dict(
            ego_id=EGO_ID,
            ego_speed_mps=float(env.ego.state.speed_mps),
            ego_lane_change_mode=LANE_STRATEGIC_ONLY,
            restart_seed=sim.seed,  # each look-ahead from a fresh SUMO (module docstring)
        )
        try:
            xy, seen = shadow.look_ahead(path, ids, steps, **ask)
        except SumoError:
            if shadow.running:  # the child answered with an error: nothing to retry
                raise
            self.restarts += 1  # the child died: once more, in a new one
            xy, seen = shadow.look_ahead(path, ids, steps, **ask)
        self.calls += 1
        # Hold the last seen position after an agent left the network.
        for i in range(n):
            if seen[i].any() and not seen[i].all():
                last = -1
                for t in range(steps):
                    if seen[i, t]:
                        last = t
                    elif last >= 0:
                        xy[i, t] = xy[i, last]
        valid = seen[:, 0]
        intention = np.full((n, NUM_ZONES), 1.0 / NUM_ZONES, np.float32)
        zones = env.road.zones
        final = xy[:, -1].astype(np.float64)
        z = zones.zone_of(final)
        rel = zones.relabel(np.maximum(z, -1), env.ego.route.origin_arm)
        for i in range(n):
            if valid[i] and 0 <= rel[i] < NUM_ZONES:
                intention[i] = 0.0
                intention[i, rel[i]] = 1.0
        traj = np.repeat(xy[:, None], num_samples, axis=1)
        lost = ~valid
        if lost.any():  # not in the state SUMO loaded: Const-Vel's future
            cv = const_vel_prediction(env, ids, num_samples, steps)
            lost &= cv.valid
            traj[lost], intention[lost] = cv.xy_m[lost], cv.intention[lost]
            valid = valid | lost
        self.lost += int(lost.sum())
        return WorldPrediction(
            ids,
            traj,
            np.full((n, num_samples), 1.0 / num_samples, np.float32),
            intention,
            valid,
            t0,
        )
