"""Named scenario presets (a small registry: name -> spec factory).

Arms are listed clockwise starting with the south arm (zone 1 = south for the
four-way presets): south (270 deg), west (180), north (90), east (0).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

from scenarios.spec import (
    ArmSpec,
    ControlSpec,
    DemandSpec,
    DriverBehaviourSpec,
    ScenarioSpec,
    StaticObjectsSpec,
    TurnRatios,
)

KMH = 1.0 / 3.6

_REGISTRY: dict[str, Callable[[], ScenarioSpec]] = {}


def register(name: str) -> Callable[[Callable[[], ScenarioSpec]], Callable[[], ScenarioSpec]]:
    def deco(fn: Callable[[], ScenarioSpec]) -> Callable[[], ScenarioSpec]:
        if name in _REGISTRY:
            raise ValueError(f"preset {name!r} registered twice")
        _REGISTRY[name] = fn
        return fn

    return deco


def preset_names() -> list[str]:
    """Names of all presets, sorted."""
    return sorted(_REGISTRY)


def get_preset(name: str, seed: int | None = None) -> ScenarioSpec:
    """The preset's spec (with ``seed`` replaced if given).

    Raises:
        KeyError: unknown name (the message lists the known ones).
    """
    if name not in _REGISTRY:
        raise KeyError(f"unknown scenario preset {name!r}; known: {preset_names()}")
    spec = _REGISTRY[name]()
    if seed is not None:
        spec = dataclasses.replace(spec, seed=seed)
    return spec


def preset_description(name: str) -> str:
    doc = (_REGISTRY[name].__doc__ or "").strip()
    return doc.splitlines()[0] if doc else ""


def _four(angles=(270.0, 180.0, 90.0, 0.0), **arm) -> tuple[ArmSpec, ...]:
    return tuple(ArmSpec(angle_deg=a, **arm) for a in angles)


@register("urban-4way-signal")
def urban_4way_signal() -> ScenarioSpec:
    """Downtown four-way, 2 lanes each way, traffic lights, crossings, pedestrians."""
    return ScenarioSpec(
        name="urban-4way-signal",
        arms=_four(
            lanes_in=2,
            lanes_out=2,
            speed_limit_mps=50 * KMH,
            length_m=110.0,
            sidewalk=True,
            sidewalk_width_m=2.5,
            crossing=True,
        ),
        control=ControlSpec(kind="traffic_light", green_s=25.0, yellow_s=3.0, all_red_s=2.0),
        demand=DemandSpec(default_inflow_vph=500.0, pedestrians_per_h=240.0),
        objects=StaticObjectsSpec(
            building_setback_m=(1.0, 4.0),
            building_height_m=(10.0, 30.0),
            parked_cars_per_100m=6.0,
            pole_spacing_m=25.0,
        ),
        seed=1,
    )


@register("residential-4way-stop")
def residential_4way_stop() -> ScenarioSpec:
    """Residential all-way stop, one lane each way, sidewalks, trees, parked cars."""
    return ScenarioSpec(
        name="residential-4way-stop",
        arms=_four(speed_limit_mps=40 * KMH, length_m=90.0, sidewalk=True, crossing=True),
        control=ControlSpec(kind="all_way_stop"),
        demand=DemandSpec(
            default_inflow_vph=240.0,
            pedestrians_per_h=80.0,
            turn_ratios=TurnRatios(right=0.3, straight=0.4, left=0.3),
        ),
        behaviour=DriverBehaviourSpec(reckless_share=0.08),
        objects=StaticObjectsSpec(
            building_setback_m=(5.0, 10.0),
            building_height_m=(5.0, 9.0),
            building_frontage_m=(10.0, 16.0),
            parked_cars_per_100m=8.0,
            pole_spacing_m=35.0,
            tree_spacing_m=14.0,
        ),
        seed=2,
    )


@register("priority-4way")
def priority_4way() -> ScenarioSpec:
    """Major east-west road with priority over a minor north-south road."""
    major = dict(lanes_in=1, lanes_out=1, speed_limit_mps=50 * KMH, length_m=120.0, major=True)
    minor = dict(lanes_in=1, lanes_out=1, speed_limit_mps=30 * KMH, length_m=100.0)
    return ScenarioSpec(
        name="priority-4way",
        arms=(
            ArmSpec(angle_deg=270.0, **minor),
            ArmSpec(angle_deg=180.0, **major),
            ArmSpec(angle_deg=90.0, **minor),
            ArmSpec(angle_deg=0.0, **major),
        ),
        control=ControlSpec(kind="priority"),
        demand=DemandSpec(inflow_vph=(200.0, 450.0, 200.0, 450.0)),
        behaviour=DriverBehaviourSpec(reckless_share=0.08),
        objects=StaticObjectsSpec(tree_spacing_m=20.0, pole_spacing_m=40.0),
        seed=3,
    )


@register("skewed-4way")
def skewed_4way() -> ScenarioSpec:
    """Skewed four-way: the crossing road meets at 65 degrees; right-before-left."""
    return ScenarioSpec(
        name="skewed-4way",
        arms=_four(
            angles=(245.0, 180.0, 65.0, 0.0),
            speed_limit_mps=40 * KMH,
            length_m=100.0,
            sidewalk=True,
            crossing=True,
        ),
        control=ControlSpec(kind="right_before_left"),
        demand=DemandSpec(default_inflow_vph=220.0, pedestrians_per_h=60.0),
        objects=StaticObjectsSpec(parked_cars_per_100m=4.0, tree_spacing_m=18.0),
        seed=4,
    )


@register("t-junction")
def t_junction() -> ScenarioSpec:
    """T-junction: a minor road from the south joins an east-west priority road."""
    return ScenarioSpec(
        name="t-junction",
        arms=(
            ArmSpec(angle_deg=270.0, speed_limit_mps=30 * KMH, length_m=100.0, sidewalk=True),
            ArmSpec(
                angle_deg=180.0, speed_limit_mps=50 * KMH, length_m=120.0, major=True, sidewalk=True
            ),
            ArmSpec(
                angle_deg=0.0, speed_limit_mps=50 * KMH, length_m=120.0, major=True, sidewalk=True
            ),
        ),
        control=ControlSpec(kind="priority"),
        demand=DemandSpec(inflow_vph=(300.0, 400.0, 400.0)),
        objects=StaticObjectsSpec(pole_spacing_m=30.0, tree_spacing_m=25.0),
        seed=5,
    )


@register("arterial-4way")
def arterial_4way() -> ScenarioSpec:
    """Multi-lane arterial: 3 through lanes, left and right turn pockets, signals."""
    arterial = dict(
        lanes_in=3,
        lanes_out=3,
        left_turn_lanes=1,
        right_turn_lanes=1,
        turn_lane_length_m=45.0,
        speed_limit_mps=60 * KMH,
        length_m=150.0,
        lane_width_m=3.5,
        sidewalk=True,
        crossing=True,
    )
    side = dict(
        lanes_in=2,
        lanes_out=2,
        left_turn_lanes=1,
        turn_lane_length_m=35.0,
        speed_limit_mps=50 * KMH,
        length_m=120.0,
        lane_width_m=3.3,
        sidewalk=True,
        crossing=True,
    )
    return ScenarioSpec(
        name="arterial-4way",
        arms=(
            ArmSpec(angle_deg=270.0, **side),
            ArmSpec(angle_deg=180.0, **arterial),
            ArmSpec(angle_deg=90.0, **side),
            ArmSpec(angle_deg=0.0, **arterial),
        ),
        control=ControlSpec(
            kind="traffic_light", green_s=30.0, protected_left=True, left_green_s=10.0
        ),
        demand=DemandSpec(inflow_vph=(500.0, 900.0, 500.0, 900.0), pedestrians_per_h=120.0),
        objects=StaticObjectsSpec(
            building_setback_m=(4.0, 12.0),
            building_height_m=(8.0, 25.0),
            building_frontage_m=(20.0, 40.0),
            pole_spacing_m=30.0,
        ),
        seed=6,
    )
