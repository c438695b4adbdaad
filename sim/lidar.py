"""Simulated spinning LiDAR (Velodyne HDL-64E-like) cast against a static scene and agent boxes.

The sensor is a set of ``B`` beams (fixed elevations) swept over ``A`` azimuths; every
(beam, azimuth) pair is one ray, so one scan is a ``(B, A)`` range image. The scene is
flat ground patches at fixed heights (road, paint, sidewalk, curb, grass), vertical
prisms (buildings, parked cars, poles, trees) and agent boxes. The sensor is levelled
(no roll or pitch), which is what makes the fast path possible:

* Ground (:func:`sim.lidar_scene.ground_hits`): a ray of elevation ``el < 0`` meets
  the plane ``z = L`` at the horizontal distance ``(z_sensor - L) / tan(-el)``, the same
  for all azimuths of the beam. For each distinct patch height ``L`` (highest first) the
  crossing is looked up in a fine surface raster built once per scene; the nearest
  crossing over a surface at that height wins. A crossing over a *higher* surface
  means the ray hit that surface's vertical face (a curb): the hit is put half-way
  down the face, on the ray.
* Objects (:mod:`sim.prisms`): every object is split into convex pieces of at most four
  vertices. The horizontal part of the ray/prism test depends only on the azimuth, so
  it is done once per (piece, azimuth column) inside the piece's azimuth span; the
  hitting beams of each column are then a contiguous range found analytically. First
  hit along each ray wins (``np.minimum.at`` of packed keys into the range image),
  against the ground too, so objects cast shadows.
* Returns: intensity = reflectivity(material) x (f + (1 - f) cos(incidence)) /
  (1 + range / falloff), plus Gaussian noise, clipped to [0, 1]. Dropout is Bernoulli,
  with a higher probability for weak returns. Range noise is Gaussian along the ray.

Random numbers: each scan draws three offsets from the caller's ``rng`` into pools of
standard normals and uniforms that :class:`LidarScene` draws once from
``LidarConfig.noise_seed``; a scan is deterministic given ``rng``'s state. Within one
scan the values are independent draws; different scans reuse (shifted) parts of the
pools, which is invisible at the BEV level and saves ~1.5 ms per scan.

Speed: a full-resolution scan (64 x 2118 rays, ~120k returns) with its BEV projection
takes ~10-13 ms of one core in an intersection with ~30 agents (``bench/bench_lidar.py``).
Worker processes should set ``OPENBLAS_NUM_THREADS=1``.

Frames: the scene and agent boxes are in the world frame (metres, z up); points are
returned in the **sensor** frame (x forward, y left, z up, origin at the sensor), as a
real scan would be.
"""

from __future__ import annotations

import sys
import threading
import time
from dataclasses import dataclass

import numpy as np

from scenarios.scene import Material
from sim.conventions import AgentClass
from sim.lidar_scene import (
    DEFAULT_REFLECTIVITY,
    MAX_GROUND_CELLS,
    LidarConfig,
    LidarScene,
    ground_hits,
)
from sim.prisms import column_hits, convex_pieces, edge_planes

__all__ = [
    "DEFAULT_REFLECTIVITY",
    "MAX_GROUND_CELLS",
    "PROFILE",
    "AgentBoxes",
    "LidarConfig",
    "LidarScene",
    "Scan",
    "agent_material",
    "convex_pieces",
    "scan",
    "scan_labeled",
    "sensor_pose",
]


@dataclass(frozen=True)
class AgentBoxes:
    """Dynamic agents of one frame as boxes. World frame, SI units.

    Attributes:
        xyz_m: ``(K, 3)`` box centre x, y and **bottom** z.
        yaw_rad: ``(K,)`` heading, CCW from +x.
        size_m: ``(K, 3)`` length, width, height.
        agent_class: ``(K,)`` :class:`sim.conventions.AgentClass` values.
    """

    xyz_m: np.ndarray
    yaw_rad: np.ndarray
    size_m: np.ndarray
    agent_class: np.ndarray

    def __post_init__(self) -> None:
        k = np.shape(self.yaw_rad)[0] if np.ndim(self.yaw_rad) == 1 else -1
        shapes = {
            "xyz_m": (k, 3),
            "yaw_rad": (k,),
            "size_m": (k, 3),
            "agent_class": (k,),
        }
        for name, shape in shapes.items():
            if np.shape(getattr(self, name)) != shape:
                raise ValueError(
                    f"AgentBoxes.{name} has shape {np.shape(getattr(self, name))}, expected "
                    f"{shape} (K = len(yaw_rad))"
                )
        for name in ("xyz_m", "yaw_rad", "size_m"):
            if not np.all(np.isfinite(getattr(self, name))):
                raise ValueError(f"AgentBoxes.{name} contains NaN or inf")

    @staticmethod
    def empty() -> AgentBoxes:
        return AgentBoxes(np.zeros((0, 3)), np.zeros(0), np.zeros((0, 3)), np.zeros(0, np.int64))

    def __len__(self) -> int:
        return int(self.yaw_rad.shape[0])

    @staticmethod
    def from_tracks(tracks, frame: int) -> AgentBoxes:
        """The valid agents of ``tracks`` (a :class:`sim.tracks.Tracks`) at ``frame``."""
        if not 0 <= frame < tracks.num_frames:
            raise ValueError(f"frame {frame} outside the episode's 0..{tracks.num_frames - 1}")
        v = tracks.valid[:, frame]
        return AgentBoxes(
            tracks.xyz_m[v, frame].astype(np.float64),
            tracks.yaw_rad[v, frame].astype(np.float64),
            tracks.size_m[v].astype(np.float64),
            tracks.agent_class[v].astype(np.int64),
        )

    def corners_xy(self) -> np.ndarray:
        """``(K, 4, 2)`` footprint corners, counter-clockwise."""
        c, s = np.cos(self.yaw_rad), np.sin(self.yaw_rad)
        hl, hw = 0.5 * self.size_m[:, 0], 0.5 * self.size_m[:, 1]
        lx = np.array([1.0, -1.0, -1.0, 1.0])[None] * hl[:, None]
        ly = np.array([1.0, 1.0, -1.0, -1.0])[None] * hw[:, None]
        x = self.xyz_m[:, :1] + c[:, None] * lx - s[:, None] * ly
        y = self.xyz_m[:, 1:2] + s[:, None] * lx + c[:, None] * ly
        return np.stack([x, y], axis=-1)


def sensor_pose(ego_xyz_m: np.ndarray, ego_yaw_rad: float, config: LidarConfig) -> np.ndarray:
    """``(4, 4)`` world_from_sensor of a sensor on the roof centre of an ego box.

    Args:
        ego_xyz_m: ``(3,)`` ego box centre x, y and bottom z (world frame).
        ego_yaw_rad: ego heading.
        config: gives ``mount_height_m``.
    """
    x, y, z = np.asarray(ego_xyz_m, dtype=np.float64).reshape(3)
    c, s = np.cos(ego_yaw_rad), np.sin(ego_yaw_rad)
    return np.array(
        [[c, -s, 0, x], [s, c, 0, y], [0, 0, 1, z + config.mount_height_m], [0, 0, 0, 1]],
        dtype=np.float64,
    )


def _levelled_pose(world_from_sensor: np.ndarray) -> tuple[float, float, float, float]:
    """(x, y, z, yaw) of a 4x4 pose; rejects roll or pitch above ~0.06 deg."""
    t = np.asarray(world_from_sensor, dtype=np.float64)
    if t.shape != (4, 4) or not np.all(np.isfinite(t)):
        raise ValueError(f"sensor pose must be a finite (4, 4) matrix, got shape {t.shape}")
    if abs(t[2, 0]) > 1e-3 or abs(t[2, 1]) > 1e-3 or abs(t[2, 2] - 1.0) > 1e-3:
        raise ValueError(
            "sensor pose has roll/pitch; the simulated LiDAR needs a levelled sensor "
            f"(rotation about z only), got rotation rows {t[:3, :3].round(4).tolist()}"
        )
    return float(t[0, 3]), float(t[1, 3]), float(t[2, 3]), float(np.arctan2(t[1, 0], t[0, 0]))


# --------------------------------------------------------------------------- scan


@dataclass(frozen=True)
class Scan:
    """One labelled scan.

    Attributes:
        points: ``(N, 4)`` float32 x, y, z (sensor frame, metres) and intensity in [0, 1].
        material: ``(N,)`` int8 :class:`scenarios.scene.Material` of the surface hit.
        agent_index: ``(N,)`` int32 index into the scan's :class:`AgentBoxes`, -1 for
            static surfaces (ground and static objects).
    """

    points: np.ndarray
    material: np.ndarray
    agent_index: np.ndarray

    @property
    def static_mask(self) -> np.ndarray:
        """``(N,)`` bool: returns off static surfaces (for the static map)."""
        return self.agent_index < 0


_LITTLE_ENDIAN = sys.byteorder == "little"

_SCRATCH = threading.local()


def _scratch(name: str, shape: tuple[int, ...], dtype) -> np.ndarray:
    """A work array reused by every scan of this thread (fresh megabyte-sized arrays
    per scan cost page faults); nothing a scan returns is a view of one."""
    cache = _SCRATCH.__dict__
    a = cache.get(name)
    if a is None or a.shape != shape or a.dtype != dtype:
        a = cache[name] = np.empty(shape, dtype)
    return a


_NO_HIT_KEY = np.int64(0x7F800000) << 32
"""Packed hit key of "no object": float32 +inf in the distance bits."""

PROFILE: dict[str, float] | None = None
"""Set to a dict to accumulate the CPU seconds spent per scan stage (for ``bench/``)."""


def _now() -> float:
    """CPU seconds, read only while :data:`PROFILE` is set (a clock read per stage of
    every scan is not free)."""
    return time.process_time() if PROFILE is not None else 0.0


def _tick(name: str, t0: float) -> float:
    if PROFILE is None:
        return 0.0
    t1 = time.process_time()
    PROFILE[name] = PROFILE.get(name, 0.0) + (t1 - t0)
    return t1


def agent_material(agent_class: np.ndarray) -> np.ndarray:
    """:class:`scenarios.scene.Material` of agent boxes: PEDESTRIAN or VEHICLE by class."""
    cls = np.asarray(agent_class, dtype=np.int64)
    return np.where(
        cls == int(AgentClass.PEDESTRIAN), int(Material.PEDESTRIAN), int(Material.VEHICLE)
    )


def object_prisms(
    ls: LidarScene, agents: AgentBoxes, exclude: int | None, sensor_xy: np.ndarray
) -> tuple[np.ndarray, ...]:
    """The convex pieces a scan from ``sensor_xy`` can see: static pieces in range, then
    agent boxes (minus ``exclude``).

    Returns:
        poly ``(O, 4, 2)``, normals ``(O, 4, 2)``, offsets ``(O, 4)`` (see
        :func:`sim.prisms.edge_planes`), bottom and top heights ``(O,)`` (world z),
        material ``(O,)`` and agent index ``(O,)`` (-1 for static pieces).
    """
    rays = ls.rays
    far = np.linalg.norm(rays.piece_centre - sensor_xy, axis=1) - rays.piece_radius
    st = np.flatnonzero(far <= ls.config.max_range_m)
    keep_agents = np.ones(len(agents), bool)
    if exclude is not None:
        keep_agents[exclude] = False
    ag = np.flatnonzero(keep_agents)
    box = agents.corners_xy()[ag]
    bn, bc = edge_planes(box)
    return (
        np.concatenate([ls.pieces_xy_m[st], box]),
        np.concatenate([rays.piece_normals[st], bn]),
        np.concatenate([rays.piece_offsets[st], bc]),
        np.concatenate([ls.pieces_z_m[st, 0], agents.xyz_m[ag, 2]]),
        np.concatenate([ls.pieces_z_m[st, 1], agents.xyz_m[ag, 2] + agents.size_m[ag, 2]]),
        np.concatenate([ls.pieces_material[st], agent_material(agents.agent_class[ag])]),
        np.concatenate([np.full(len(st), -1, np.int64), ag]),
    )


def _objects(
    ls: LidarScene, agents: AgentBoxes, exclude: int | None, sx, sy, sz, yaw, cw, sw, keys
):
    """Object hits: lowers ``keys`` (``(B * A,)`` int64 packed first-hit keys, see
    :func:`sim.prisms.beam_hits`) in place; None if no object is hit.

    Returns:
        pairs: the :class:`sim.prisms.ColumnHits`; refl_pair: reflectivity of each
        pair's object; mat, who: material and agent index (-1 static) of each object.
    """
    from sim.lidar_kernels import beam_first_hits

    t0 = _now()
    cfg, rays = ls.config, ls.rays
    s = np.array([sx, sy])
    poly, normals, offsets, z0, z1, mat, who = object_prisms(ls, agents, exclude, s)
    z0, z1 = z0 - sz, z1 - sz
    t0 = _tick("objects.prep", t0)
    pairs = column_hits(poly, normals, offsets, s, yaw, cw, sw, cfg.max_range_m, (z0, z1), rays.el)
    t0 = _tick("objects.columns", t0)
    if pairs is None:
        return None
    assert len(pairs.col) < 1 << 23 and len(rays.el) <= 128, "payload bits of the hit keys"
    keys.fill(_NO_HIT_KEY)
    n_hits = beam_first_hits(
        pairs.obj, pairs.col, pairs.t_in, pairs.t_out, z0, z1,
        rays.tan_el.astype(np.float64), rays.tan_el, rays.first_up_beam, len(rays.az), keys,
    )  # fmt: skip
    _tick("objects.beams", t0)
    if n_hits == 0:
        return None
    return pairs, rays.reflectivity[mat[pairs.obj]], mat, who


def _cast(
    ls: LidarScene,
    agents: AgentBoxes | None,
    world_from_sensor: np.ndarray,
    rng: np.random.Generator,
    exclude: int | None,
    labels: bool,
) -> Scan | np.ndarray:
    t0 = _now()
    if not isinstance(ls, LidarScene):
        raise TypeError(f"scan needs a LidarScene (LidarScene.build(scene)), got {type(ls)}")
    agents = AgentBoxes.empty() if agents is None else agents
    if exclude is not None and not 0 <= exclude < len(agents):
        raise ValueError(f"exclude={exclude} is not an agent index in 0..{len(agents) - 1}")
    sx, sy, sz, yaw = _levelled_pose(world_from_sensor)
    rays = ls.rays
    n_beams, n_az = len(rays.el), len(rays.az)
    cy_, sy_ = np.float32(np.cos(yaw)), np.float32(np.sin(yaw))
    cw = rays.cos_az * cy_ - rays.sin_az * sy_  # world direction of each column
    sw = rays.sin_az * cy_ + rays.cos_az * sy_
    t_img = _scratch("t", (n_beams, n_az), np.float32)
    t_img.fill(np.inf)
    t0 = _tick("setup", t0)
    g = ground_hits(ls, sx, sy, sz, cw, sw, into=(t_img, _scratch("code", t_img.shape, np.uint8)))
    b0, code_img = 0, _NO_GROUND
    if g is not None:
        beams, _, code_img = g  # written into t_img's rows of those beams
        b0 = beams[0]
    t0 = _tick("ground", t0)
    keys = _scratch("keys", (n_beams * n_az,), np.int64)
    o = _objects(ls, agents, exclude, sx, sy, sz, yaw, cw, sw, keys)
    t0 = _now()
    if o is None:
        t_obj, low = _EMPTY_F32, _EMPTY_U32
        refl_pair = wall_cos = _EMPTY_F32
        obj_pair, mat_o, who_o = _EMPTY_I64, _EMPTY_I64, _EMPTY_I64
    else:
        pairs, refl_pair, mat_o, who_o = o
        if _LITTLE_ENDIAN:  # the words of each key, without copies
            t_obj = keys.view(np.float32)[1::2]
            low = keys.view(np.uint32)[0::2]
        else:
            t_obj = (keys >> 32).astype(np.int32).view(np.float32)
            low = (keys & 0xFFFFFFFF).astype(np.uint32)
        wall_cos = pairs.wall_cos.astype(np.float32)
        obj_pair = pairs.obj
    t0 = _tick("objects.merge", t0)
    out = _returns(
        ls, rng, t_img, code_img, b0, t_obj, low, refl_pair, wall_cos, obj_pair, mat_o, who_o
    )
    _tick("returns", t0)
    return out if labels else out.points


_NO_GROUND = np.zeros((0, 1), np.uint8)
_EMPTY_F32 = np.zeros(0, np.float32)
_EMPTY_U32 = np.zeros(0, np.uint32)
_EMPTY_I64 = np.zeros(0, np.int64)


def _returns(ls, rng, t_img, code_img, b0, t_obj, low, refl_pair, wall_cos, obj_pair, mat_o, who_o):
    """Merge the ground and object hits; range filter, intensity, dropout and range
    noise; range image -> points (one compiled pass, see
    :func:`sim.lidar_kernels.returns_to_points`)."""
    from sim.lidar_kernels import returns_to_points

    cfg, rays = ls.config, ls.rays
    n = t_img.size
    pool = len(ls.noise_normal) - n
    o1, o2, o3 = (int(v) for v in rng.integers(0, pool, size=3))
    f = np.float32(cfg.incidence_floor)
    consts = np.array(
        [
            cfg.max_range_m,
            cfg.min_range_m,
            np.float32(1.0) - f,
            f,
            1.0 / cfg.range_falloff_m,
            cfg.intensity_noise,
            cfg.dropout_prob,
            cfg.low_intensity_threshold,
            cfg.low_intensity_dropout_prob,
        ],
        np.float32,
    )
    full = _scratch("points", (4, n), np.float32)
    mat = _scratch("material", (n,), np.int8)
    who = _scratch("agent", (n,), np.int32)
    k = returns_to_points(
        t_img, code_img, int(b0), ls.code_reflectivity, ls.code_material,
        t_obj, low, refl_pair, wall_cos, obj_pair, mat_o, who_o,
        rays.sec_el, rays.cos_el, rays.sin_abs_el, rays.tan_el, rays.cos_az, rays.sin_az,
        np.float32(cfg.range_noise_m) * rays.cos_el, ls.noise_normal, ls.noise_uniform, o1, o2, o3, consts,
        full, mat, who,
    )  # fmt: skip
    # (N, 4) as the transpose of a (4, N) array: each coordinate is contiguous, which
    # makes the column-wise work downstream (projection) about twice as fast.
    pts = np.ascontiguousarray(full[:, :k]).T
    return Scan(pts, mat[:k].copy(), who[:k].copy())


def scan(
    lidar_scene: LidarScene,
    agents: AgentBoxes | None,
    world_from_sensor: np.ndarray,
    rng: np.random.Generator,
    *,
    exclude: int | None = None,
) -> np.ndarray:
    """Cast one full sweep.

    Args:
        lidar_scene: the static scene, prepared by :meth:`LidarScene.build`.
        agents: dynamic agents of this frame (None = none). Boxes whose footprint
            contains the sensor (the ego itself) are invisible.
        world_from_sensor: ``(4, 4)`` levelled sensor pose (see :func:`sensor_pose`).
        rng: source of this scan's randomness.
        exclude: index of an agent box to leave out (the ego's own box).

    Returns:
        ``(N, 4)`` float32 ``[x, y, z, intensity]`` in the sensor frame (x forward,
        y left, z up, metres; intensity in [0, 1]), in range-image order (beam, azimuth).
        The array is Fortran-ordered (each column contiguous), which speeds up the
        column-wise projection; ``np.ascontiguousarray`` gives row order.
    """
    return _cast(lidar_scene, agents, world_from_sensor, rng, exclude, labels=False)


def scan_labeled(
    lidar_scene: LidarScene,
    agents: AgentBoxes | None,
    world_from_sensor: np.ndarray,
    rng: np.random.Generator,
    *,
    exclude: int | None = None,
) -> Scan:
    """:func:`scan` plus the material and agent index of every return."""
    return _cast(lidar_scene, agents, world_from_sensor, rng, exclude, labels=True)
