"""A shadow SUMO: look-aheads from a saved state, in a process of their own.

A look-ahead that saves the simulation's state, steps it forward and loads the state
back (``simulation.saveState`` / ``loadState``) does not leave the simulation as it
was: SUMO's own documentation warns that on ``loadState`` "vehicles from an
incrementally loaded route file as well as flow-vehicles may be missing", and in the
presets (flows, person flows) the vehicles that a look-ahead saw depart are never
inserted in the real continuation, and no pedestrian survives the load (SUMO leaves
persons out of a saved state unless ``--save-state.transportables`` is on). Run every
half second, such look-aheads empty the sidewalks and thin the traffic out.

:class:`ShadowSimulation` leaves the simulation alone: the caller saves its state
(saving changes nothing: the continuation stays the same to the bit), and a second
SUMO, in a child process (``python -m sim.shadow``; libsumo runs one simulation per
process), loads that state and steps forward. The child runs the same scenario with
the same options; it is started on first use, kept between look-aheads, started
again when the scenario or the options change, and ends with its parent (it exits
when its input closes).

What the look-ahead can see is what SUMO's state holds: pedestrians only if the
simulation that saved it runs with ``--save-state.transportables true`` (the env's
does), and the agents that would depart during the look-ahead may be missing from it.
An agent the state lacks is reported as not seen.
"""

from __future__ import annotations

import dataclasses
import json
import os
import struct
import subprocess
import sys
import weakref
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from sim.runner import SumoError, SumoSimulation

_HEADER = struct.Struct("<Q")
_DTYPES = {"float32": np.float32, "bool": np.bool_}


def _send(stream, msg: dict, arrays: Sequence[np.ndarray] = ()) -> None:
    """One message: a length-prefixed JSON header, then the raw bytes of ``arrays``
    (float32 or bool, their dtypes and shapes in the header). No pickle: nothing the
    pipe carries is ever executed."""
    arrays = [np.ascontiguousarray(a) for a in arrays]
    head = dict(msg, arrays=[[a.dtype.name, list(a.shape)] for a in arrays])
    data = json.dumps(head).encode()
    stream.write(_HEADER.pack(len(data)))
    stream.write(data)
    for a in arrays:
        stream.write(a.tobytes())
    stream.flush()


def _read(stream, n: int) -> bytes:
    data = stream.read(n)
    if len(data) < n:
        raise EOFError("the other end closed the pipe")
    return data


def _recv(stream) -> tuple[dict, list[np.ndarray]]:
    (n,) = _HEADER.unpack(_read(stream, _HEADER.size))
    head = json.loads(_read(stream, n))
    arrays = []
    for dtype, shape in head.pop("arrays", []):
        dt = np.dtype(_DTYPES[dtype])
        size = int(np.prod(shape, dtype=np.int64)) * dt.itemsize
        arrays.append(np.frombuffer(_read(stream, size), dt).reshape(shape).copy())
    return head, arrays


def _stop(proc: subprocess.Popen) -> None:
    """End a child: close its input (it exits on EOF), then kill it if it lingers."""
    try:
        if proc.stdin is not None:
            proc.stdin.close()
    except OSError:
        pass
    try:
        proc.wait(timeout=5.0)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
    try:
        if proc.stdout is not None:
            proc.stdout.close()
    except OSError:
        pass


class ShadowSimulation:
    """Look-aheads from states saved by another simulation (see the module docstring).

    Args:
        sumocfg, step_length_s, extra_args: as the simulation whose states it loads
            (:class:`sim.runner.SumoSimulation`).
        seed: SUMO's seed in the child. ``loadState`` does not bring SUMO's random
            streams back, so with driver imperfection (``sigma > 0``) a look-ahead is
            one draw of SUMO's futures, whatever the seed.
    """

    def __init__(
        self,
        sumocfg: str | os.PathLike,
        seed: int = 0,
        step_length_s: float = 0.1,
        extra_args: Sequence[str] = (),
    ) -> None:
        self.key = (str(Path(sumocfg).resolve()), float(step_length_s), tuple(extra_args))
        self.seed = int(seed)
        self._proc: subprocess.Popen | None = None
        self._finalizer = None
        self.calls = 0

    @classmethod
    def like(cls, sim: SumoSimulation) -> ShadowSimulation:
        """A shadow of ``sim``'s scenario and options."""
        return cls(sim.sumocfg, sim.seed, sim.step_length_s, sim.extra_args)

    def matches(self, sim: SumoSimulation) -> bool:
        """Whether ``sim`` runs the scenario and options this shadow runs."""
        return self.key == (str(Path(sim.sumocfg).resolve()), float(sim.step_length_s),
                            tuple(sim.extra_args))  # fmt: skip

    # ------------------------------------------------------------------ life cycle
    def start(self) -> ShadowSimulation:
        if self._proc is not None and self._proc.poll() is None:
            return self
        sumocfg, step, extra = self.key
        args = {"sumocfg": sumocfg, "seed": self.seed, "step_length_s": step, "extra_args": extra}
        proc = subprocess.Popen(
            [sys.executable, "-m", "sim.shadow"],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            cwd=str(Path(__file__).resolve().parents[1]),
        )
        self._proc = proc
        self._finalizer = weakref.finalize(self, _stop, proc)
        try:
            self._ask(args, f"the shadow SUMO for {sumocfg} did not start")
        except SumoError:
            self.close()
            raise
        return self

    def _ask(self, msg: dict, failed: str) -> list[np.ndarray]:
        """Send ``msg`` to the child and return the arrays of its answer; a child that
        dies is closed, and either failure raises :class:`SumoError` with ``failed``."""
        proc = self._proc
        try:
            _send(proc.stdin, msg)
            reply, arrays = _recv(proc.stdout)
        except (OSError, EOFError) as exc:
            self.close()
            raise SumoError(f"{failed}: the child died ({exc})") from exc
        if reply.get("error"):
            raise SumoError(f"{failed}: {reply['error']}")
        return arrays

    def close(self) -> None:
        """End the child (idempotent)."""
        fin, self._finalizer, self._proc = self._finalizer, None, None
        if fin is not None:
            fin()

    @property
    def running(self) -> bool:
        return self._proc is not None and self._proc.poll() is None

    # ------------------------------------------------------------------ look-ahead
    def look_ahead(
        self,
        state_path: str | os.PathLike,
        agent_ids: Sequence[str],
        steps: int,
        ego_id: str | None = None,
        ego_speed_mps: float | None = None,
        ego_lane_change_mode: int | None = None,
        restart_seed: int | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Load ``state_path``, step ``steps`` times and record the box centres of
        ``agent_ids``.

        The ego ``ego_id`` (if it is in the state) gets SUMO's safety checks off, as the
        env drives it, ``ego_lane_change_mode`` if given, and keeps ``ego_speed_mps`` at
        every step. With ``restart_seed`` the child's SUMO starts afresh with that seed
        first (about 10 ms): ``loadState`` keeps SUMO's random streams where the last
        look-ahead left them, so only a restarted look-ahead is the same whatever ran in
        the child before (the oracle restarts every one: the suite's episodes stay
        reproducible however they are spread over workers).

        Returns:
            ``xy_m`` ``(N, steps, 2)`` float32 (0 where not seen) and ``seen``
            ``(N, steps)`` bool.

        Raises:
            SumoError: the child failed (its message), or died (it is started again
                at the next call).
        """
        self.start()
        req = {
            "state": str(state_path),
            "ids": list(agent_ids),
            "steps": int(steps),
            "ego_id": ego_id,
            "ego_speed_mps": None if ego_speed_mps is None else float(ego_speed_mps),
            "ego_lane_change_mode": ego_lane_change_mode,
            "restart_seed": None if restart_seed is None else int(restart_seed),
        }
        xy, seen = self._ask(req, "the shadow SUMO's look-ahead failed")
        self.calls += 1
        return xy, seen


# ---------------------------------------------------------------------- the child
def _look_ahead(sim: SumoSimulation, req: dict) -> tuple[np.ndarray, np.ndarray]:
    api = sim.api
    # forget the agents of the last look-ahead: an id of a new episode's traffic may
    # name another vehicle (another type, another size)
    sim.restore_bookkeeping(({}, {}, 0))
    sim.load_state(req["state"])
    sim.adopt_present()
    ego = req["ego_id"]
    has_ego = ego is not None and ego in api.vehicle.getIDList()
    if has_ego:
        sim.set_ego_manual(ego)
        if req["ego_lane_change_mode"] is not None:
            api.vehicle.setLaneChangeMode(ego, int(req["ego_lane_change_mode"]))
    ids, steps = req["ids"], req["steps"]
    row = {v: i for i, v in enumerate(ids)}
    xy = np.zeros((len(ids), steps, 2), np.float32)
    seen = np.zeros((len(ids), steps), bool)
    for t in range(steps):
        if has_ego and req["ego_speed_mps"] is not None:
            try:
                sim.set_speed(ego, req["ego_speed_mps"])
            except Exception:  # noqa: BLE001 - the ego may have left during the look-ahead
                has_ego = False
        f = sim.step()
        for k, vid in enumerate(f.ids):
            i = row.get(vid)
            if i is not None:
                xy[i, t] = f.xyz_m[k, :2]
                seen[i, t] = True
    return xy, seen


def main() -> int:
    """The child: read the scenario, start SUMO, then answer look-aheads until EOF."""
    out = os.fdopen(os.dup(1), "wb")
    os.dup2(2, 1)  # SUMO's own messages must not reach the protocol's pipe
    inp = sys.stdin.buffer
    try:
        args, _ = _recv(inp)
    except EOFError:
        return 0
    try:
        sim = SumoSimulation(
            Path(args["sumocfg"]),
            seed=args["seed"],
            step_length_s=args["step_length_s"],
            extra_args=tuple(args["extra_args"]),
            backend="libsumo",
        ).start()
    except Exception as exc:  # noqa: BLE001 - reported to the parent
        _send(out, {"error": f"{type(exc).__name__}: {exc}"})
        return 1
    _send(out, {"ok": True})
    try:
        while True:
            try:
                req, _ = _recv(inp)
            except EOFError:
                return 0
            try:
                if req.get("restart_seed") is not None:
                    sim.close()
                    sim = dataclasses.replace(sim, seed=req["restart_seed"]).start()
                xy, seen = _look_ahead(sim, req)
            except Exception as exc:  # noqa: BLE001 - reported to the parent
                _send(out, {"error": f"{type(exc).__name__}: {exc}"})
            else:
                _send(out, {"ok": True}, (xy, seen))
    finally:
        sim.close()


if __name__ == "__main__":
    sys.exit(main())
