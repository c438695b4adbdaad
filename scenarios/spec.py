"""The frozen description of one intersection scenario (:class:`ScenarioSpec`).

A spec is pure data: geometry of the arms, junction control, demand, driver
behaviour, static scene objects, a seed and a duration. ``scenarios.build``
turns it into SUMO files. Specs round-trip through JSON (``to_dict`` /
``from_dict``); loading rejects unknown keys by name and every constructor
validates its values, naming the bad one.

Conventions:
    * Arm angles are **math degrees, counter-clockwise from +x** (east = 0,
      north = 90), the direction from the junction centre out along the arm.
      The junction centre is the world origin.
    * Zones: zone 1 is ``arms[0]``; the other arms follow **clockwise** from it
      (see ``scenarios.zones``). Arms may be listed in any order; the builder
      sorts them clockwise starting at ``arms[0]``.
    * Units: metres, seconds, metres per second, vehicles per hour.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

from scenarios.dictio import from_dict, to_jsonable

MIN_ARM_SEPARATION_DEG = 20.0
"""Arms closer than this (degrees) cannot be built as separate approaches."""

CONTROL_KINDS = ("traffic_light", "priority", "all_way_stop", "right_before_left")
"""Junction control kinds; the SUMO node types are in ``scenarios.build``."""


class SpecError(ValueError):
    """A scenario spec value is invalid; the message names the field and value."""


def _check(cond: bool, msg: str) -> None:
    if not cond:
        raise SpecError(msg)


def _check_range(name: str, value: tuple[float, float], lo: float = 0.0) -> None:
    _check(
        len(value) == 2 and lo <= value[0] <= value[1],
        f"{name}={value!r}: expected a (low, high) pair with {lo} <= low <= high",
    )


@dataclass(frozen=True)
class ArmSpec:
    """One arm (approach + exit) of the intersection.

    Attributes:
        angle_deg: direction from the centre along the arm, math degrees CCW from +x.
        lanes_in: through lanes towards the junction (>= 1).
        lanes_out: lanes leaving the junction (>= 1).
        speed_limit_mps: speed limit on both directions (> 0).
        length_m: length of the arm from the junction centre (>= 40).
        left_turn_lanes: dedicated left-turn lanes added near the junction.
        right_turn_lanes: dedicated right-turn lanes added near the junction.
        turn_lane_length_m: length of the turn-lane pocket.
        lane_width_m: width of each vehicle lane.
        sidewalk: sidewalks on both sides of the arm.
        sidewalk_width_m: width of each sidewalk.
        crossing: a pedestrian crossing over this arm at the junction (needs a sidewalk).
        major: part of the major road (used by ``priority`` control; if no arm is
            major, the most opposite pair of arms is taken).
    """

    angle_deg: float
    lanes_in: int = 1
    lanes_out: int = 1
    speed_limit_mps: float = 13.89
    length_m: float = 100.0
    left_turn_lanes: int = 0
    right_turn_lanes: int = 0
    turn_lane_length_m: float = 35.0
    lane_width_m: float = 3.2
    sidewalk: bool = False
    sidewalk_width_m: float = 2.0
    crossing: bool = False
    major: bool = False

    def __post_init__(self) -> None:
        _check(math.isfinite(self.angle_deg), f"angle_deg={self.angle_deg!r} must be finite")
        _check(1 <= self.lanes_in <= 6, f"lanes_in={self.lanes_in!r}: expected 1..6")
        _check(1 <= self.lanes_out <= 6, f"lanes_out={self.lanes_out!r}: expected 1..6")
        _check(
            0.5 <= self.speed_limit_mps <= 40.0,
            f"speed_limit_mps={self.speed_limit_mps!r}: expected 0.5..40 m/s",
        )
        _check(40.0 <= self.length_m <= 1000.0, f"length_m={self.length_m!r}: expected 40..1000")
        _check(
            0 <= self.left_turn_lanes <= 2,
            f"left_turn_lanes={self.left_turn_lanes!r}: expected 0..2",
        )
        _check(
            0 <= self.right_turn_lanes <= 2,
            f"right_turn_lanes={self.right_turn_lanes!r}: expected 0..2",
        )
        _check(
            10.0 <= self.turn_lane_length_m <= self.length_m - 20.0,
            f"turn_lane_length_m={self.turn_lane_length_m!r}: expected 10..length_m-20"
            f" ({self.length_m - 20.0})",
        )
        _check(
            2.5 <= self.lane_width_m <= 4.5,
            f"lane_width_m={self.lane_width_m!r}: expected 2.5..4.5",
        )
        _check(
            1.0 <= self.sidewalk_width_m <= 6.0,
            f"sidewalk_width_m={self.sidewalk_width_m!r}: expected 1..6",
        )
        _check(
            not self.crossing or self.sidewalk,
            f"crossing=True needs sidewalk=True (arm at {self.angle_deg} deg)",
        )

    @property
    def has_turn_lanes(self) -> bool:
        return self.left_turn_lanes + self.right_turn_lanes > 0


@dataclass(frozen=True)
class ControlSpec:
    """Junction control.

    Attributes:
        kind: one of :data:`CONTROL_KINDS`.
        green_s: green time per main phase (traffic lights).
        yellow_s: yellow time after each green.
        all_red_s: all-red clearance after each yellow.
        protected_left: give left turns their own phase. With dedicated left-turn
            lanes this is a leading left-green phase of ``left_green_s``; without
            them each approach gets its own phase (split phasing).
        left_green_s: duration of the protected left phase.
    """

    kind: str = "priority"
    green_s: float = 30.0
    yellow_s: float = 3.0
    all_red_s: float = 2.0
    protected_left: bool = False
    left_green_s: float = 8.0

    def __post_init__(self) -> None:
        _check(
            self.kind in CONTROL_KINDS,
            f"unknown control kind {self.kind!r}; known: {list(CONTROL_KINDS)}",
        )
        _check(5.0 <= self.green_s <= 120.0, f"green_s={self.green_s!r}: expected 5..120")
        _check(2.0 <= self.yellow_s <= 6.0, f"yellow_s={self.yellow_s!r}: expected 2..6")
        _check(0.0 <= self.all_red_s <= 6.0, f"all_red_s={self.all_red_s!r}: expected 0..6")
        _check(
            3.0 <= self.left_green_s <= 40.0,
            f"left_green_s={self.left_green_s!r}: expected 3..40",
        )


@dataclass(frozen=True)
class StaticObjectsSpec:
    """Static scene objects placed around the junction (LiDAR targets).

    Attributes:
        buildings: place buildings along both sides of each arm.
        building_setback_m: (low, high) gap between the sidewalk (or road) edge and
            the building front.
        building_height_m: (low, high) building height.
        building_frontage_m: (low, high) building length along the arm.
        building_depth_m: (low, high) building depth away from the arm.
        building_gap_m: (low, high) gap between neighbouring buildings.
        parked_cars_per_100m: parked cars per 100 m of arm side, on a paved lay-by
            beside the road (0 = none).
        pole_spacing_m: spacing of street-light poles along the arms (0 = none).
        pole_height_m: pole height.
        tree_spacing_m: spacing of trees along the arms (0 = none).
        tree_height_m: (low, high) tree height.
    """

    buildings: bool = True
    building_setback_m: tuple[float, float] = (3.0, 8.0)
    building_height_m: tuple[float, float] = (6.0, 18.0)
    building_frontage_m: tuple[float, float] = (12.0, 28.0)
    building_depth_m: tuple[float, float] = (10.0, 18.0)
    building_gap_m: tuple[float, float] = (2.0, 8.0)
    parked_cars_per_100m: float = 0.0
    pole_spacing_m: float = 30.0
    pole_height_m: float = 7.0
    tree_spacing_m: float = 0.0
    tree_height_m: tuple[float, float] = (4.0, 9.0)

    def __post_init__(self) -> None:
        _check_range("building_setback_m", self.building_setback_m)
        _check_range("building_height_m", self.building_height_m, lo=2.0)
        _check_range("building_frontage_m", self.building_frontage_m, lo=3.0)
        _check_range("building_depth_m", self.building_depth_m, lo=3.0)
        _check_range("building_gap_m", self.building_gap_m)
        _check_range("tree_height_m", self.tree_height_m, lo=1.0)
        _check(
            0.0 <= self.parked_cars_per_100m <= 20.0,
            f"parked_cars_per_100m={self.parked_cars_per_100m!r}: expected 0..20",
        )
        _check(
            self.pole_spacing_m == 0.0 or self.pole_spacing_m >= 5.0,
            f"pole_spacing_m={self.pole_spacing_m!r}: expected 0 (none) or >= 5",
        )
        _check(
            self.tree_spacing_m == 0.0 or self.tree_spacing_m >= 4.0,
            f"tree_spacing_m={self.tree_spacing_m!r}: expected 0 (none) or >= 4",
        )
        _check(
            2.0 <= self.pole_height_m <= 20.0,
            f"pole_height_m={self.pole_height_m!r}: expected 2..20",
        )


@dataclass(frozen=True)
class VehicleTypeSpec:
    """One vehicle class of the traffic mix (a SUMO vType).

    Attributes:
        name: vType id prefix, e.g. "car".
        vclass: SUMO vClass ("passenger", "truck", "bus", "motorcycle", "bicycle").
        share: relative share in the mix (>= 0; shares are normalised).
        length_m, width_m, height_m: bounding box.
        accel_mps2, decel_mps2: comfortable acceleration / deceleration.
        max_speed_mps: top speed of the class.
        min_gap_m: standstill gap to the leader.
    """

    name: str
    vclass: str
    share: float
    length_m: float
    width_m: float
    height_m: float
    accel_mps2: float
    decel_mps2: float
    max_speed_mps: float
    min_gap_m: float = 2.5

    def __post_init__(self) -> None:
        _check(
            self.vclass in VEHICLE_VCLASSES,
            f"vclass={self.vclass!r} of vehicle type {self.name!r}; known: {VEHICLE_VCLASSES}",
        )
        _check(self.name.isidentifier(), f"vehicle type name {self.name!r} must be an identifier")
        _check(self.share >= 0.0, f"share={self.share!r} of {self.name!r} must be >= 0")
        for attr in ("length_m", "width_m", "height_m", "accel_mps2", "decel_mps2"):
            v = getattr(self, attr)
            _check(v > 0.0, f"{attr}={v!r} of {self.name!r} must be > 0")
        _check(self.max_speed_mps > 1.0, f"max_speed_mps={self.max_speed_mps!r} must be > 1")
        _check(self.min_gap_m >= 0.0, f"min_gap_m={self.min_gap_m!r} must be >= 0")


VEHICLE_VCLASSES = ("passenger", "truck", "bus", "motorcycle", "bicycle", "delivery")

DEFAULT_VEHICLE_TYPES: tuple[VehicleTypeSpec, ...] = (
    VehicleTypeSpec("car", "passenger", 0.80, 4.6, 1.85, 1.5, 2.6, 4.5, 50.0, 2.5),
    VehicleTypeSpec("truck", "truck", 0.06, 10.0, 2.5, 3.4, 1.3, 4.0, 33.0, 2.5),
    VehicleTypeSpec("bus", "bus", 0.04, 12.0, 2.55, 3.2, 1.2, 4.0, 28.0, 2.5),
    VehicleTypeSpec("motorcycle", "motorcycle", 0.05, 2.2, 0.8, 1.4, 4.0, 7.0, 50.0, 1.5),
    VehicleTypeSpec("bicycle", "bicycle", 0.05, 1.8, 0.65, 1.7, 1.0, 3.0, 6.0, 1.0),
)
"""Typical dimensions (European urban fleet) and dynamics per class."""


@dataclass(frozen=True)
class TurnRatios:
    """Share of each approach's inflow by turn (normalised; used without an OD matrix)."""

    right: float = 0.2
    straight: float = 0.6
    left: float = 0.2

    def __post_init__(self) -> None:
        for k in ("right", "straight", "left"):
            _check(getattr(self, k) >= 0.0, f"turn ratio {k}={getattr(self, k)!r} must be >= 0")
        _check(self.right + self.straight + self.left > 0.0, "turn ratios must not all be 0")


@dataclass(frozen=True)
class DemandSpec:
    """Traffic demand.

    Either ``od_vph`` (an ``n x n`` matrix in zone order: row = origin zone - 1,
    column = destination zone - 1, veh/h; the diagonal must be 0, no U-turns) or
    ``inflow_vph`` per arm (in zone order) split by turn ratios: ``turn_ratios``
    for every arm, or ``turn_ratios_per_arm`` (zone order) if given. With neither
    OD matrix nor inflows, every arm gets ``default_inflow_vph``.

    Attributes:
        od_vph: OD matrix, veh/h, or None.
        inflow_vph: per-arm inflow, veh/h, or None.
        default_inflow_vph: inflow per arm when neither is given.
        turn_ratios: turn split used with ``inflow_vph``.
        turn_ratios_per_arm: per-arm turn splits (zone order), or None.
        vehicle_types: the vehicle class mix.
        pedestrians_per_h: pedestrians per hour in total (needs sidewalks).
        poisson: random (Poisson) arrivals; False gives evenly spaced departures.
    """

    od_vph: tuple[tuple[float, ...], ...] | None = None
    inflow_vph: tuple[float, ...] | None = None
    default_inflow_vph: float = 300.0
    turn_ratios: TurnRatios = field(default_factory=TurnRatios)
    turn_ratios_per_arm: tuple[TurnRatios, ...] | None = None
    vehicle_types: tuple[VehicleTypeSpec, ...] = DEFAULT_VEHICLE_TYPES
    pedestrians_per_h: float = 0.0
    poisson: bool = True

    def __post_init__(self) -> None:
        _check(
            0.0 <= self.default_inflow_vph <= 3000.0,
            f"default_inflow_vph={self.default_inflow_vph!r}: expected 0..3000",
        )
        _check(
            0.0 <= self.pedestrians_per_h <= 5000.0,
            f"pedestrians_per_h={self.pedestrians_per_h!r}: expected 0..5000",
        )
        _check(len(self.vehicle_types) >= 1, "vehicle_types must not be empty")
        names = [v.name for v in self.vehicle_types]
        _check(len(set(names)) == len(names), f"vehicle type names repeat: {names}")
        _check(
            sum(v.share for v in self.vehicle_types) > 0.0,
            "vehicle type shares must not all be 0",
        )
        if self.od_vph is not None:
            n = len(self.od_vph)
            for i, row in enumerate(self.od_vph):
                _check(len(row) == n, f"od_vph row {i} has {len(row)} values, expected {n}")
                for j, v in enumerate(row):
                    _check(0.0 <= v <= 3600.0, f"od_vph[{i}][{j}]={v!r}: expected 0..3600")
                _check(row[i] == 0.0, f"od_vph[{i}][{i}]={row[i]!r}: U-turns are not built")
        if self.inflow_vph is not None:
            for i, v in enumerate(self.inflow_vph):
                _check(v >= 0.0, f"inflow_vph[{i}]={v!r} must be >= 0")


@dataclass(frozen=True)
class DriverBehaviourSpec:
    """Spread of driver behaviour.

    A share ``reckless_share`` of drivers gets a separate vType (in the same
    vTypeDistribution) that ignores right of way with the given probabilities,
    so that real conflicts happen.

    Attributes:
        speed_factor_mean: mean of the speed factor (multiplies the speed limit).
        speed_factor_dev: standard deviation of the speed factor.
        sigma: Krauss driver imperfection, 0..1.
        impatience: willingness to force gaps after waiting, 0..1.
        reckless_share: share of drivers who may ignore right of way, 0..1.
        reckless_ignore_foe_prob: ``jmIgnoreFoeProb`` (ignore slow foes with
            right of way).
        reckless_ignore_foe_speed_mps: ``jmIgnoreFoeSpeed``: foes slower than this
            may be ignored.
        reckless_ignore_junction_foe_prob: ``jmIgnoreJunctionFoeProb`` (ignore
            foes already inside the junction).
        reckless_drive_after_red_s: ``jmDriveAfterRedTime`` (run a red light this
            long after it turned red).
    """

    speed_factor_mean: float = 1.0
    speed_factor_dev: float = 0.1
    sigma: float = 0.5
    impatience: float = 0.2
    reckless_share: float = 0.05
    reckless_ignore_foe_prob: float = 0.5
    reckless_ignore_foe_speed_mps: float = 5.0
    reckless_ignore_junction_foe_prob: float = 0.3
    reckless_drive_after_red_s: float = 2.0

    def __post_init__(self) -> None:
        _check(
            0.3 <= self.speed_factor_mean <= 2.0,
            f"speed_factor_mean={self.speed_factor_mean!r}: expected 0.3..2",
        )
        _check(
            0.0 <= self.speed_factor_dev <= 0.5,
            f"speed_factor_dev={self.speed_factor_dev!r}: expected 0..0.5",
        )
        for k in (
            "sigma",
            "impatience",
            "reckless_share",
            "reckless_ignore_foe_prob",
            "reckless_ignore_junction_foe_prob",
        ):
            v = getattr(self, k)
            _check(0.0 <= v <= 1.0, f"{k}={v!r}: expected 0..1")
        _check(
            0.0 <= self.reckless_ignore_foe_speed_mps <= 30.0,
            f"reckless_ignore_foe_speed_mps={self.reckless_ignore_foe_speed_mps!r}: expected 0..30",
        )
        _check(
            0.0 <= self.reckless_drive_after_red_s <= 10.0,
            f"reckless_drive_after_red_s={self.reckless_drive_after_red_s!r}: expected 0..10",
        )


@dataclass(frozen=True)
class ScenarioSpec:
    """A complete intersection scenario.

    Attributes:
        name: scenario name (letters, digits, ``-``, ``_``).
        arms: 3 or 4 arms; ``arms[0]`` is zone 1, the rest follow clockwise.
        control: junction control.
        demand: vehicle and pedestrian demand.
        behaviour: driver-behaviour spread.
        objects: static scene objects.
        seed: seed of SUMO and of the static-object placement.
        duration_s: simulated time in seconds.
    """

    name: str
    arms: tuple[ArmSpec, ...]
    control: ControlSpec = field(default_factory=ControlSpec)
    demand: DemandSpec = field(default_factory=DemandSpec)
    behaviour: DriverBehaviourSpec = field(default_factory=DriverBehaviourSpec)
    objects: StaticObjectsSpec = field(default_factory=StaticObjectsSpec)
    seed: int = 0
    duration_s: float = 600.0

    def __post_init__(self) -> None:
        _check(
            bool(self.name) and all(c.isalnum() or c in "-_" for c in self.name),
            f"name={self.name!r}: use letters, digits, '-' and '_'",
        )
        n = len(self.arms)
        _check(n in (3, 4), f"{n} arm(s) given: an intersection needs 3 or 4 arms")
        bearings = sorted(a.angle_deg % 360.0 for a in self.arms)
        for i in range(n):
            a, b = bearings[i], bearings[(i + 1) % n]
            gap = (b - a) % 360.0
            _check(
                gap >= MIN_ARM_SEPARATION_DEG,
                f"arms at {a:g} and {b:g} deg are {gap:g} deg apart; they must be at "
                f"least {MIN_ARM_SEPARATION_DEG:g} deg apart",
            )
        majors = sum(a.major for a in self.arms)
        _check(majors in (0, 2), f"{majors} arm(s) marked major: mark 0 (automatic) or 2")
        _check(0 <= self.seed < 2**31, f"seed={self.seed!r}: expected 0..2**31-1")
        _check(
            10.0 <= self.duration_s <= 86400.0,
            f"duration_s={self.duration_s!r}: expected 10..86400",
        )
        d = self.demand
        if d.od_vph is not None:
            _check(
                len(d.od_vph) == n,
                f"od_vph is {len(d.od_vph)}x{len(d.od_vph)} but there are {n} arms",
            )
        if d.inflow_vph is not None:
            _check(
                len(d.inflow_vph) == n,
                f"inflow_vph has {len(d.inflow_vph)} values but there are {n} arms",
            )
        if d.turn_ratios_per_arm is not None:
            _check(
                len(d.turn_ratios_per_arm) == n,
                f"turn_ratios_per_arm has {len(d.turn_ratios_per_arm)} entries but there are "
                f"{n} arms",
            )
        if d.pedestrians_per_h > 0.0:
            _check(
                sum(a.sidewalk for a in self.arms) >= 2,
                f"pedestrians_per_h={d.pedestrians_per_h!r} needs sidewalks on >= 2 arms",
            )

    def to_dict(self) -> dict[str, Any]:
        """JSON-able dict (tuples become lists)."""
        return to_jsonable(dataclasses.asdict(self))

    @staticmethod
    def from_dict(d: dict[str, Any], where: str | None = None) -> ScenarioSpec:
        """Build a spec from a dict as written by :meth:`to_dict`; ``where`` (a file)
        prefixes the messages.

        Raises:
            SpecError: an unknown or missing key (named with its path), a value of
                the wrong type, or an invalid value.
        """
        return from_dict(ScenarioSpec, d, f"{where}: spec" if where else "spec", SpecError)

    def replace(self, **changes: Any) -> ScenarioSpec:
        """``dataclasses.replace`` shorthand."""
        return dataclasses.replace(self, **changes)
