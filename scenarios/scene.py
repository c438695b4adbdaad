"""Static 3D scene description shared by the builder and the LiDAR simulator.

A :class:`StaticScene` is pure data: ground patches (road, paint, sidewalk, curb,
grass) as flat polygons at a height, and solid objects (buildings, parked cars,
poles, trees) as vertical prisms. ``scenarios.build`` writes it as
``static_scene.json``; ``sim.lidar`` ray-casts against it. World frame, metres.
"""

from __future__ import annotations

import enum
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

SCHEMA_VERSION = 1


class Material(enum.IntEnum):
    """Surface materials; each has a LiDAR reflectivity (see ``sim.lidar``)."""

    ASPHALT = 0
    LANE_PAINT = 1
    SIDEWALK = 2
    CURB = 3
    GRASS = 4
    BUILDING = 5
    VEHICLE = 6
    POLE = 7
    VEGETATION = 8
    PEDESTRIAN = 9


@dataclass(frozen=True)
class GroundPatch:
    """A flat horizontal polygon.

    Attributes:
        material: surface material.
        z_m: height of the surface above the road datum (road = 0, sidewalk ~0.15).
        polygon_xy_m: ``(P, 2)`` float64 outline in the world frame, metres.
        priority: later (higher) patches overwrite earlier ones where they overlap
            (paint over asphalt over grass).
    """

    material: Material
    z_m: float
    polygon_xy_m: np.ndarray
    priority: int = 0


@dataclass(frozen=True)
class Prism:
    """A vertical prism (extruded polygon), e.g. a building, parked car, pole, tree.

    Attributes:
        kind: "building", "parked_car", "pole", "tree", ...
        material: surface material for LiDAR intensity.
        polygon_xy_m: ``(P, 2)`` float64 footprint in the world frame, metres.
        z0_m: bottom height; z1_m: top height (metres).
    """

    kind: str
    material: Material
    polygon_xy_m: np.ndarray
    z0_m: float
    z1_m: float


@dataclass(frozen=True)
class StaticScene:
    """Everything static a LiDAR could see. World frame, metres.

    Attributes:
        ground: ground patches, drawn in ascending ``priority``.
        objects: solid static objects.
        bounds_xy_m: ``(2, 2)`` [[xmin, ymin], [xmax, ymax]] of the scene.
    """

    ground: tuple[GroundPatch, ...] = field(default_factory=tuple)
    objects: tuple[Prism, ...] = field(default_factory=tuple)
    bounds_xy_m: np.ndarray = field(default_factory=lambda: np.zeros((2, 2)))

    def to_json(self) -> dict:
        return {
            "schema_version": SCHEMA_VERSION,
            "bounds_xy_m": np.asarray(self.bounds_xy_m).tolist(),
            "ground": [
                {
                    "material": g.material.name,
                    "z_m": float(g.z_m),
                    "priority": int(g.priority),
                    "polygon_xy_m": np.asarray(g.polygon_xy_m).round(4).tolist(),
                }
                for g in self.ground
            ],
            "objects": [
                {
                    "kind": o.kind,
                    "material": o.material.name,
                    "z0_m": float(o.z0_m),
                    "z1_m": float(o.z1_m),
                    "polygon_xy_m": np.asarray(o.polygon_xy_m).round(4).tolist(),
                }
                for o in self.objects
            ],
        }

    @staticmethod
    def from_json(d: dict) -> StaticScene:
        if d.get("schema_version") != SCHEMA_VERSION:
            raise ValueError(
                f"static scene schema_version {d.get('schema_version')!r} is not {SCHEMA_VERSION}"
            )

        def mat(name: str) -> Material:
            try:
                return Material[name]
            except KeyError:
                raise ValueError(
                    f"unknown material {name!r}; known: {[m.name for m in Material]}"
                ) from None

        ground = tuple(
            GroundPatch(
                mat(g["material"]),
                float(g["z_m"]),
                np.asarray(g["polygon_xy_m"], dtype=np.float64).reshape(-1, 2),
                int(g.get("priority", 0)),
            )
            for g in d.get("ground", [])
        )
        objects = tuple(
            Prism(
                str(o["kind"]),
                mat(o["material"]),
                np.asarray(o["polygon_xy_m"], dtype=np.float64).reshape(-1, 2),
                float(o["z0_m"]),
                float(o["z1_m"]),
            )
            for o in d.get("objects", [])
        )
        return StaticScene(ground, objects, np.asarray(d["bounds_xy_m"], dtype=np.float64))

    def save(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(self.to_json()))

    @staticmethod
    def load(path: str | Path) -> StaticScene:
        return StaticScene.from_json(json.loads(Path(path).read_text()))
