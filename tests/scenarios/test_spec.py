"""ScenarioSpec validation and JSON round trip."""

from __future__ import annotations

import dataclasses
import json

import pytest

from scenarios.presets import get_preset, preset_names
from scenarios.spec import (
    ArmSpec,
    ControlSpec,
    DemandSpec,
    ScenarioSpec,
    SpecError,
    StaticObjectsSpec,
)


def four(**kw) -> tuple[ArmSpec, ...]:
    return tuple(ArmSpec(angle_deg=a, **kw) for a in (270.0, 180.0, 90.0, 0.0))


def test_one_arm_is_rejected():
    with pytest.raises(SpecError, match=r"1 arm\(s\) given: an intersection needs 3 or 4 arms"):
        ScenarioSpec(name="x", arms=(ArmSpec(angle_deg=0.0),))


def test_zero_lanes_is_rejected_naming_the_value():
    with pytest.raises(SpecError, match=r"lanes_in=0: expected 1\.\.6"):
        ArmSpec(angle_deg=0.0, lanes_in=0)
    with pytest.raises(SpecError, match=r"lanes_out=0"):
        ArmSpec(angle_deg=0.0, lanes_out=0)


def test_zero_speed_is_rejected():
    with pytest.raises(SpecError, match=r"speed_limit_mps=0"):
        ArmSpec(angle_deg=0.0, speed_limit_mps=0.0)


def test_unknown_control_lists_known_kinds():
    with pytest.raises(SpecError, match=r"unknown control kind 'roundabout'.*traffic_light"):
        ControlSpec(kind="roundabout")


def test_arms_closer_than_20_degrees_are_rejected():
    arms = (ArmSpec(angle_deg=0.0), ArmSpec(angle_deg=15.0), ArmSpec(angle_deg=180.0))
    with pytest.raises(SpecError, match=r"arms at 0 and 15 deg are 15 deg apart"):
        ScenarioSpec(name="x", arms=arms)
    # Across the 0/360 wrap too.
    arms = (ArmSpec(angle_deg=350.0), ArmSpec(angle_deg=5.0), ArmSpec(angle_deg=180.0))
    with pytest.raises(SpecError, match=r"15 deg apart"):
        ScenarioSpec(name="x", arms=arms)
    ScenarioSpec(
        name="x", arms=(ArmSpec(angle_deg=0.0), ArmSpec(angle_deg=20.0), ArmSpec(angle_deg=180.0))
    )


def test_other_checks():
    with pytest.raises(SpecError, match="crossing=True needs sidewalk=True"):
        ArmSpec(angle_deg=0.0, crossing=True)
    with pytest.raises(SpecError, match=r"od_vph is 3x3 but there are 4 arms"):
        ScenarioSpec(
            name="x", arms=four(), demand=DemandSpec(od_vph=((0, 1, 1), (1, 0, 1), (1, 1, 0)))
        )
    with pytest.raises(SpecError, match=r"od_vph\[1\]\[1\]=5.0: U-turns"):
        DemandSpec(od_vph=((0, 1), (1, 5.0)))
    with pytest.raises(SpecError, match=r"pedestrians_per_h=100.0 needs sidewalks"):
        ScenarioSpec(name="x", arms=four(), demand=DemandSpec(pedestrians_per_h=100.0))
    with pytest.raises(SpecError, match=r"1 arm\(s\) marked major"):
        arms = (
            ArmSpec(angle_deg=0.0, major=True),
            ArmSpec(angle_deg=90.0),
            ArmSpec(angle_deg=180.0),
        )
        ScenarioSpec(name="x", arms=arms)
    with pytest.raises(SpecError, match=r"building_height_m=\(9.0, 3.0\)"):
        StaticObjectsSpec(building_height_m=(9.0, 3.0))
    with pytest.raises(SpecError, match=r"name='a b'"):
        ScenarioSpec(name="a b", arms=four())


@pytest.mark.parametrize("name", preset_names())
def test_json_round_trip(name):
    spec = get_preset(name)
    text = json.dumps(spec.to_dict())
    back = ScenarioSpec.from_dict(json.loads(text))
    assert back == spec
    assert back.to_dict() == spec.to_dict()


def test_from_dict_rejects_unknown_keys_by_name():
    d = get_preset("urban-4way-signal").to_dict()
    d["colour"] = "red"
    with pytest.raises(SpecError, match=r"spec: unknown key\(s\) \['colour'\]"):
        ScenarioSpec.from_dict(d)
    d = get_preset("urban-4way-signal").to_dict()
    d["arms"][2]["lanez"] = 2
    with pytest.raises(SpecError, match=r"spec\.arms\[2\]: unknown key\(s\) \['lanez'\]"):
        ScenarioSpec.from_dict(d)
    d = get_preset("urban-4way-signal").to_dict()
    d["control"]["kind"] = "roundabout"
    with pytest.raises(SpecError, match=r"spec\.control: unknown control kind 'roundabout'"):
        ScenarioSpec.from_dict(d)


def test_from_dict_rejects_wrong_types_and_missing_keys():
    d = get_preset("t-junction").to_dict()
    d["arms"][0]["lanes_in"] = 1.5
    with pytest.raises(SpecError, match=r"spec\.arms\[0\]\.lanes_in: expected an integer, got 1.5"):
        ScenarioSpec.from_dict(d)
    d = get_preset("t-junction").to_dict()
    del d["arms"]
    with pytest.raises(SpecError, match=r"missing required key 'arms'"):
        ScenarioSpec.from_dict(d)
    d = get_preset("t-junction").to_dict()
    d["objects"]["building_height_m"] = [1.0, 2.0, 3.0]
    with pytest.raises(SpecError, match=r"expected 2 values"):
        ScenarioSpec.from_dict(d)


def test_minimal_dict_uses_defaults():
    spec = ScenarioSpec.from_dict({"name": "m", "arms": [{"angle_deg": a} for a in (0, 120, 240)]})
    assert spec.control == ControlSpec()
    assert [a.angle_deg for a in spec.arms] == [0.0, 120.0, 240.0]
    assert dataclasses.replace(spec, seed=4).seed == 4
