"""OD matrices from inflows and turn ratios; routes file contents."""

from __future__ import annotations

import numpy as np

from scenarios.demand import RouteFlow, od_matrix, turn_kind, write_routes
from scenarios.spec import DemandSpec, DriverBehaviourSpec, TurnRatios

FOUR = [270.0, 180.0, 90.0, 0.0]  # south, west, north, east (zone order, clockwise)


def test_turn_kinds_right_hand_traffic():
    # From the south arm: east is a right turn, north straight, west left.
    assert turn_kind(0.0 - 270.0) == "right"
    assert turn_kind(90.0 - 270.0) == "straight"
    assert turn_kind(180.0 - 270.0) == "left"


def test_od_from_inflow_and_turn_ratios():
    d = DemandSpec(inflow_vph=(100.0, 200.0, 300.0, 400.0), turn_ratios=TurnRatios(0.25, 0.5, 0.25))
    od = od_matrix(d, FOUR)
    np.testing.assert_allclose(od.sum(axis=1), [100.0, 200.0, 300.0, 400.0])
    np.testing.assert_allclose(od[0], [0.0, 25.0, 50.0, 25.0])  # left to west, right to east
    np.testing.assert_allclose(np.diag(od), 0.0)


def test_t_junction_gives_missing_turn_share_to_the_others():
    # Stem from the south: only right (east) and left (west); straight share is redistributed.
    d = DemandSpec(inflow_vph=(100.0, 100.0, 100.0), turn_ratios=TurnRatios(0.2, 0.6, 0.2))
    od = od_matrix(d, [270.0, 180.0, 0.0])
    np.testing.assert_allclose(od[0], [0.0, 50.0, 50.0])
    # From the west arm: east is straight (0.6), south is a right turn (0.2).
    np.testing.assert_allclose(od[1], [25.0, 0.0, 75.0])


def test_per_arm_ratios_and_od_passthrough():
    per = (TurnRatios(1, 0, 0), TurnRatios(0, 1, 0), TurnRatios(0, 0, 1), TurnRatios(1, 1, 0))
    od = od_matrix(DemandSpec(default_inflow_vph=60.0, turn_ratios_per_arm=per), FOUR)
    assert od[0].tolist() == [0.0, 0.0, 0.0, 60.0]
    assert od[1].tolist() == [0.0, 0.0, 0.0, 60.0]
    assert od[2].tolist() == [0.0, 0.0, 0.0, 60.0]
    assert od[3].tolist() == [0.0, 30.0, 30.0, 0.0]
    m = ((0, 1, 2), (3, 0, 4), (5, 6, 0))
    assert od_matrix(DemandSpec(od_vph=m), [270.0, 180.0, 0.0]).tolist() == [
        [0, 1, 2],
        [3, 0, 4],
        [5, 6, 0],
    ]


def test_routes_file(tmp_path):
    flows = [RouteFlow(1, 3, ("a1_in", "a3_out"), 360.0), RouteFlow(3, 1, ("a3_in", "a1_out"), 0.0)]
    b = DriverBehaviourSpec(reckless_share=0.1)
    write_routes(tmp_path / "r.rou.xml", flows, [], DemandSpec(), b, 100.0)
    text = (tmp_path / "r.rou.xml").read_text()
    assert '<route id="r_1_3" edges="a1_in a3_out"/>' in text
    assert 'id="f_1_3"' in text and 'probability="0.1"' in text
    assert "f_3_1" not in text  # zero flows are left out
    assert 'id="car_reckless"' in text and 'jmIgnoreFoeProb="0.5"' in text
    assert 'id="car" probability="0.72"' in text  # 0.8 share x 0.9 careful drivers
    assert 'vClass="bicycle"' in text and 'length="1.8"' in text
