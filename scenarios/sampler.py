"""A seeded random sampler of scenario specs for dataset diversity.

``sample_specs(n, seed)`` draws ``n`` specs from one ``numpy`` generator, so
the same (n, seed) gives the same list, and spec ``i`` of a longer list equals
spec ``i`` of a shorter one (each spec uses its own child generator).

Sampled: 3 or 4 arms with skew (bearings jittered around a regular layout;
occasionally closer than the builder allows, so that the rejection path is
exercised), lanes and turn pockets, speed limits, arm lengths, control kind
and phase plan, sidewalks/crossings, demand level and turn ratios, class mix,
pedestrian rate, driver behaviour, and static-object density.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from scenarios.spec import (
    CONTROL_KINDS,
    DEFAULT_VEHICLE_TYPES,
    ArmSpec,
    ControlSpec,
    DemandSpec,
    DriverBehaviourSpec,
    ScenarioSpec,
    SpecError,
    StaticObjectsSpec,
    TurnRatios,
)

CONTROL_WEIGHTS = {
    "traffic_light": 0.4,
    "priority": 0.3,
    "all_way_stop": 0.15,
    "right_before_left": 0.15,
}
assert set(CONTROL_WEIGHTS) == set(CONTROL_KINDS)


@dataclasses.dataclass(frozen=True)
class Rejected:
    """A sample the spec validation refused.

    Attributes:
        index: position in the sampled list.
        reason: the validation message.
    """

    index: int
    reason: str


def _r(x: float, nd: int = 2) -> float:
    return float(round(float(x), nd))


def sample_one(rng: np.random.Generator, name: str) -> ScenarioSpec:
    """Draw one spec.

    Raises:
        SpecError: the draw is invalid (e.g. arms too close); callers record it.
    """
    n_arms = 4 if rng.random() < 0.75 else 3
    rot = rng.uniform(0.0, 360.0)
    if n_arms == 4:
        base = np.array([270.0, 180.0, 90.0, 0.0])
        skew = rng.random()
        sd = 0.0 if skew < 0.4 else 12.0 if skew < 0.85 else 30.0
        jitter = rng.normal(0.0, sd, size=4)
    else:
        base = (
            np.array([270.0, 180.0, 0.0]) if rng.random() < 0.7 else np.array([270.0, 150.0, 30.0])
        )
        jitter = rng.normal(0.0, 12.0, size=3)
    angles = [(_r(a + j + rot, 1)) % 360.0 for a, j in zip(base, jitter, strict=True)]
    kind = str(rng.choice(list(CONTROL_WEIGHTS), p=list(CONTROL_WEIGHTS.values())))
    urban = rng.random() < 0.6
    big = kind == "traffic_light" and rng.random() < 0.5
    arms = []
    major_pair = {0, 2} if n_arms == 4 else {1, 2}
    for i, a in enumerate(angles):
        major = kind == "priority" and i in major_pair
        lanes = (
            int(rng.choice([1, 2, 3], p=[0.2, 0.5, 0.3]))
            if big
            else int(rng.choice([1, 2], p=[0.75, 0.25]))
        )
        if major and not big:
            lanes = max(lanes, int(rng.choice([1, 2], p=[0.5, 0.5])))
        left = int(big and rng.random() < 0.6)
        right = int(big and lanes >= 2 and rng.random() < 0.3)
        length = _r(rng.uniform(80.0, 160.0), 1)
        sidewalk = urban or rng.random() < 0.3
        arms.append(
            ArmSpec(
                angle_deg=a,
                lanes_in=lanes,
                lanes_out=max(1, lanes - int(rng.random() < 0.2)),
                speed_limit_mps=_r(
                    rng.choice([30.0, 40.0, 50.0, 60.0] if big else [30.0, 40.0, 50.0]) / 3.6
                ),
                length_m=length,
                left_turn_lanes=left,
                right_turn_lanes=right,
                turn_lane_length_m=_r(rng.uniform(25.0, 50.0), 1),
                lane_width_m=_r(rng.uniform(3.0, 3.6)),
                sidewalk=sidewalk,
                sidewalk_width_m=_r(rng.uniform(1.5, 3.5)),
                crossing=sidewalk and rng.random() < 0.8,
                major=major,
            )
        )
    control = ControlSpec(
        kind=kind,
        green_s=_r(rng.uniform(15.0, 45.0), 0),
        yellow_s=_r(rng.uniform(3.0, 4.0), 0),
        all_red_s=_r(rng.uniform(1.0, 3.0), 0),
        protected_left=bool(rng.random() < 0.3),
        left_green_s=_r(rng.uniform(6.0, 12.0), 0),
    )
    # Busy, interactive junctions (HID selects highly interactive scenes).
    level = rng.uniform(300.0, 900.0 if big else 650.0)
    inflow = tuple(_r(level * rng.uniform(0.5, 1.5), 0) for _ in arms)
    tr = rng.dirichlet([2.0, 5.0, 2.0])
    shares = rng.dirichlet([40.0, 3.0, 2.0, 2.5, 2.5])
    vtypes = tuple(
        dataclasses.replace(v, share=_r(s, 4))
        for v, s in zip(DEFAULT_VEHICLE_TYPES, shares, strict=True)
    )
    n_cross = sum(a.crossing for a in arms)
    peds = _r(rng.uniform(20.0, 300.0), 0) if (n_cross >= 2 and rng.random() < 0.8) else 0.0
    demand = DemandSpec(
        inflow_vph=inflow,
        turn_ratios=TurnRatios(right=_r(tr[0], 3), straight=_r(tr[1], 3), left=_r(tr[2], 3)),
        vehicle_types=vtypes,
        pedestrians_per_h=peds,
    )
    behaviour = DriverBehaviourSpec(
        speed_factor_mean=_r(rng.uniform(0.9, 1.15)),
        speed_factor_dev=_r(rng.uniform(0.05, 0.2)),
        sigma=_r(rng.uniform(0.2, 0.8)),
        impatience=_r(rng.uniform(0.0, 0.5)),
        reckless_share=_r(rng.uniform(0.0, 0.15), 3),
        reckless_ignore_foe_prob=_r(rng.uniform(0.2, 0.8)),
        reckless_ignore_junction_foe_prob=_r(rng.uniform(0.0, 0.5)),
        reckless_drive_after_red_s=_r(rng.uniform(0.0, 4.0), 1),
    )
    objects = StaticObjectsSpec(
        buildings=bool(rng.random() < 0.85),
        building_setback_m=(_r(rng.uniform(0.5, 4.0), 1), _r(rng.uniform(4.0, 12.0), 1)),
        building_height_m=(
            _r(rng.uniform(4.0, 8.0), 1),
            _r(rng.uniform(9.0, 35.0 if urban else 12.0), 1),
        ),
        parked_cars_per_100m=_r(rng.uniform(0.0, 10.0), 1) if rng.random() < 0.5 else 0.0,
        pole_spacing_m=_r(rng.uniform(20.0, 45.0), 0) if rng.random() < 0.8 else 0.0,
        tree_spacing_m=_r(rng.uniform(10.0, 30.0), 0) if rng.random() < 0.5 else 0.0,
    )
    return ScenarioSpec(
        name=name,
        arms=tuple(arms),
        control=control,
        demand=demand,
        behaviour=behaviour,
        objects=objects,
        seed=int(rng.integers(0, 2**31 - 1)),
        duration_s=600.0,
    )


def sample_specs_with_rejects(
    n: int, seed: int, prefix: str = "random"
) -> tuple[list[ScenarioSpec | None], list[Rejected]]:
    """Draw ``n`` specs; invalid draws become None with a :class:`Rejected` reason.

    Spec ``i`` is named ``<prefix>-<i:04d>`` and drawn from child generator ``i``
    of ``np.random.SeedSequence(seed)``.
    """
    if n < 0:
        raise ValueError(f"n={n} must be >= 0")
    children = np.random.SeedSequence(seed).spawn(n)
    specs: list[ScenarioSpec | None] = []
    rejected: list[Rejected] = []
    for i, ss in enumerate(children):
        try:
            specs.append(sample_one(np.random.default_rng(ss), f"{prefix}-{i:04d}"))
        except SpecError as e:
            specs.append(None)
            rejected.append(Rejected(i, str(e)))
    return specs, rejected


def sample_specs(n: int, seed: int, prefix: str = "random") -> list[ScenarioSpec]:
    """``n`` valid specs, deterministic per ``seed`` (invalid draws are redrawn from
    the following child generators)."""
    out: list[ScenarioSpec] = []
    ss = np.random.SeedSequence(seed)
    while len(out) < n:
        child = ss.spawn(1)[0]
        try:
            out.append(sample_one(np.random.default_rng(child), f"{prefix}-{len(out):04d}"))
        except SpecError:
            continue
    return out
