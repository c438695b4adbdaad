"""The oracle predictor: SUMO's own futures, by looking ahead and coming back.

At each prediction the oracle saves the simulation state
(:meth:`sim.runner.SumoSimulation.save_state`), steps SUMO ``T`` times while the
ego **keeps its current speed**, records where the asked-for agents go, then
restores the state and the runner's bookkeeping. Its K samples are copies of
that one future (weights 1/K); its intention is one-hot on the zone (relative to
the ego) each agent occupies at the horizon.

Exactness: the future is exactly what SUMO then does when the ego really keeps
its speed and the drivers are deterministic (``sigma = 0``). SUMO does not bring
its random-number streams back on ``loadState`` exactly (its per-lane generators
are re-drawn), so with driver imperfection (``sigma > 0``) the oracle's future is
one draw of SUMO's futures: in the presets the gap to the real continuation is a
few centimetres to a few decimetres over 4 s.
"""

from __future__ import annotations

import atexit
import shutil
import tempfile
from pathlib import Path

import numpy as np

from envs.ego import EGO_ID, LANE_STRATEGIC_ONLY
from envs.prediction import WorldPrediction
from sim.conventions import NUM_ZONES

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

    def predict(self, env, agent_ids, num_samples: int, horizon_steps: int) -> WorldPrediction:
        ids = tuple(agent_ids)
        sim = env.sim
        t0 = sim.time_s
        n, steps = len(ids), horizon_steps
        xy = np.zeros((n, steps, 2), np.float32)
        seen = np.zeros((n, steps), bool)
        if n == 0:
            return WorldPrediction.empty(ids, num_samples, steps, t0)
        row = {v: i for i, v in enumerate(ids)}
        path = _state_dir() / "state.xml"
        book = sim.bookkeeping()
        sim.save_state(path)
        speed = float(env.ego.state.speed_mps)
        try:
            for t in range(steps):
                try:
                    sim.set_speed(EGO_ID, speed)
                except Exception:  # noqa: BLE001 - the ego may have left during the look-ahead
                    pass
                f = sim.step()
                for k, vid in enumerate(f.ids):
                    i = row.get(vid)
                    if i is not None:
                        xy[i, t] = f.xyz_m[k, :2]
                        seen[i, t] = True
        finally:
            sim.restore_bookkeeping(book)
            sim.load_state(path)
            if EGO_ID in sim.api.vehicle.getIDList():
                sim.set_ego_manual(EGO_ID)
                sim.api.vehicle.setLaneChangeMode(EGO_ID, LANE_STRATEGIC_ONLY)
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
        return WorldPrediction(
            ids,
            traj,
            np.full((n, num_samples), 1.0 / num_samples, np.float32),
            intention,
            valid,
            t0,
        )
