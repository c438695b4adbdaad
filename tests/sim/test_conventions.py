"""``sim.conventions``: SUMO's compass degrees, front bumper and vClass, there and back."""

from __future__ import annotations

import numpy as np
import pytest

from scenarios.spec import VEHICLE_VCLASSES
from sim.conventions import (
    MAX_SPEED_MPS,
    AgentClass,
    centre_from_front_bumper,
    class_from_hid_name,
    class_from_sumo_vclass,
    front_bumper_from_centre,
    sumo_angle_from_yaw,
    wrap_angle,
    yaw_from_sumo_angle,
)

RNG = np.random.default_rng(0)


@pytest.mark.parametrize(
    ("compass_deg", "yaw_rad"),
    [(0.0, np.pi / 2), (90.0, 0.0), (180.0, -np.pi / 2), (270.0, -np.pi), (45.0, np.pi / 4)],
)
def test_compass_degrees_to_yaw(compass_deg, yaw_rad):
    # north (+y) is 0 deg clockwise in SUMO and pi/2 CCW from +x here; west wraps to -pi
    assert yaw_from_sumo_angle(compass_deg) == pytest.approx(yaw_rad, abs=1e-12)
    assert sumo_angle_from_yaw(yaw_rad) == pytest.approx(compass_deg, abs=1e-12)


def test_yaw_round_trip_and_wrap():
    compass = RNG.uniform(0.0, 360.0, 1000)
    yaw = yaw_from_sumo_angle(compass)
    assert yaw.min() >= -np.pi and yaw.max() < np.pi
    np.testing.assert_allclose(sumo_angle_from_yaw(yaw), compass, atol=1e-9)
    raw = RNG.uniform(-20.0, 20.0, 1000)
    np.testing.assert_allclose(yaw_from_sumo_angle(sumo_angle_from_yaw(raw)), wrap_angle(raw))
    wrapped = wrap_angle(raw)
    assert wrapped.min() >= -np.pi and wrapped.max() < np.pi
    np.testing.assert_allclose(np.cos(wrapped), np.cos(raw), atol=1e-12)
    np.testing.assert_allclose(np.sin(wrapped), np.sin(raw), atol=1e-12)
    assert wrap_angle(np.pi) == pytest.approx(-np.pi)  # [-pi, pi): pi itself maps to -pi


def test_front_bumper_and_box_centre():
    # a 4 m car heading north with its front bumper at (10, 20): centre 2 m south of it
    yaw = yaw_from_sumo_angle(0.0)
    np.testing.assert_allclose(
        centre_from_front_bumper(np.array([10.0, 20.0]), yaw, 4.0), [10.0, 18.0], atol=1e-12
    )
    # a 12 m bus heading west (compass 270): centre 6 m east of the bumper
    np.testing.assert_allclose(
        centre_from_front_bumper(np.array([0.0, 0.0]), yaw_from_sumo_angle(270.0), 12.0),
        [6.0, 0.0],
        atol=1e-12,
    )
    front = RNG.uniform(-100.0, 100.0, (50, 7, 2))  # (agents, time, 2)
    yaws = RNG.uniform(-np.pi, np.pi, (50, 7))
    lengths = RNG.uniform(0.5, 18.0, (50, 7))
    centre = centre_from_front_bumper(front, yaws, lengths)
    assert centre.shape == front.shape
    np.testing.assert_allclose(np.linalg.norm(front - centre, axis=-1), 0.5 * lengths)
    np.testing.assert_allclose(front_bumper_from_centre(centre, yaws, lengths), front, atol=1e-9)


def test_vclass_to_agent_class():
    expect = {
        "passenger": AgentClass.CAR,
        "truck": AgentClass.TRUCK,
        "bus": AgentClass.BUS,
        "motorcycle": AgentClass.MOTORCYCLE,
        "bicycle": AgentClass.BICYCLE,
        "pedestrian": AgentClass.PEDESTRIAN,
    }
    assert {v: class_from_sumo_vclass(v) for v in expect} == expect
    # every vClass a built scenario writes comes back as a class of its own
    for vclass in VEHICLE_VCLASSES:
        assert class_from_sumo_vclass(vclass) != AgentClass.OTHER_VEHICLE, vclass
    assert class_from_sumo_vclass("rail") == AgentClass.OTHER_VEHICLE
    # classes are stored as int8/int in Tracks and come back unchanged
    for c in AgentClass:
        assert AgentClass(int(c)) is c
        assert c in MAX_SPEED_MPS


def test_hid_names_cover_every_class():
    names = [
        "Car",
        "Truck",
        "Bus",
        "Motorcyclist",
        "Cyclist",
        "Pedestrian",
        "Other vehicle",
        "Animals",
    ]
    assert [class_from_hid_name(n) for n in names] == list(AgentClass)
    assert class_from_hid_name("  PEDESTRIAN ") == AgentClass.PEDESTRIAN
    with pytest.raises(ValueError, match="unknown HID class name 'tram'; known: \\["):
        class_from_hid_name("tram")
