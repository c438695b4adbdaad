"""A 60 s libsumo run of every preset: traffic flows in all directions and every
vehicle leaves in its destination zone."""

from __future__ import annotations

import pytest

from scenarios.build import build
from scenarios.demand import turn_kind
from scenarios.presets import get_preset, preset_names
from scenarios.zones import Zones

pytestmark = [pytest.mark.sumo, pytest.mark.slow]

RUN_S = 60.0


@pytest.mark.parametrize("name", preset_names())
def test_sixty_seconds_of_traffic(name, tmp_path):
    import libsumo

    spec = get_preset(name)
    files = build(spec, tmp_path / name)
    zones = Zones.load(files.zones)
    bearing = {a.zone: a.bearing_deg for a in zones.arms}
    libsumo.start(["sumo", "-c", str(files.sumocfg), "--no-warnings", "true"])
    try:
        origin: dict[str, int] = {}
        dest: dict[str, int] = {}
        last_edge: dict[str, str] = {}
        last_xy: dict[str, tuple[float, float]] = {}
        crossed: set[tuple[int, int]] = set()
        arrived_ok, arrived_bad = 0, []
        persons = 0
        for _ in range(round(RUN_S / 0.1)):
            libsumo.simulationStep()
            for v in libsumo.vehicle.getIDList():
                if v not in dest:
                    route = libsumo.vehicle.getRoute(v)
                    origin[v] = zones.arm_of_edge(route[0])
                    dest[v] = zones.arm_of_edge(route[-1])
                edge = libsumo.vehicle.getRoadID(v)
                last_edge[v] = edge
                last_xy[v] = libsumo.vehicle.getPosition(v)
                if zones.arm_of_edge(edge) == dest[v]:
                    crossed.add((origin[v], dest[v]))
            persons = max(persons, libsumo.person.getIDCount())
            for v in libsumo.simulation.getArrivedIDList():
                if v not in last_edge:
                    continue
                z_edge = zones.arm_of_edge(last_edge[v])
                z_pos = int(zones.zone_of(last_xy[v]))
                if z_edge == dest[v] and z_pos == dest[v]:
                    arrived_ok += 1
                else:
                    arrived_bad.append((v, last_edge[v], z_pos, dest[v]))
        teleports = libsumo.simulation.getStartingTeleportNumber()
    finally:
        libsumo.close()

    n = len(spec.arms)
    assert set(origin.values()) == set(range(1, n + 1))
    assert all(1 <= d <= n for d in dest.values())
    # Vehicles crossed the junction from every arm and into every arm, with every turn kind.
    assert {o for o, _ in crossed} == set(range(1, n + 1)), crossed
    assert {d for _, d in crossed} == set(range(1, n + 1)), crossed
    kinds = {turn_kind(bearing[d] - bearing[o]) for o, d in crossed}
    assert kinds == {"right", "straight", "left"}, crossed
    # Every vehicle that left did so in its destination zone.
    assert arrived_ok >= 5
    assert arrived_bad == []
    assert teleports == 0
    if spec.demand.pedestrians_per_h > 0:
        assert persons > 0
