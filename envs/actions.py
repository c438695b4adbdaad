"""Action types of the closed-loop env (a registry: name -> class).

Every action type turns the agent's action into an :class:`EgoCommand` (a
longitudinal acceleration and, for steering, a steering angle). Validation is the
same everywhere:

* wrong shape or dtype kind, or non-finite values (NaN, inf) -> :class:`ActionError`
  (a ``ValueError``) naming the value and the expected space; nothing reaches SUMO;
* finite values outside the bounds -> clipped to the bounds (documented clip);
  the clip is reported in ``info["action_clipped"]``.

With ``config.normalize_actions`` the continuous types take values in [-1, 1]
(gymnasium's recommended normalized ``Box``): a value ``u`` maps to
``u * max`` for ``u >= 0`` and ``-u * min`` for ``u < 0`` (so 0 is no acceleration,
-1 the strongest braking and 1 the strongest acceleration; steering scales by
``steer_max_rad``), after clipping ``u`` to [-1, 1].
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from gymnasium import spaces

from envs.config import IntersectionConfig
from envs.geometry import clip_number


class ActionError(ValueError):
    """An action is malformed (shape, type, NaN/inf); the message names it."""


@dataclass(frozen=True)
class EgoCommand:
    """What the ego does during the next step.

    Attributes:
        accel_mps2: longitudinal acceleration, already within the configured bounds.
        steer_rad: steering angle (None: follow the route's lanes).
        target_speed_mps: the target speed a discrete action asked for (None otherwise).
        clipped: the action was outside its bounds and was clipped.
    """

    accel_mps2: float
    steer_rad: float | None = None
    target_speed_mps: float | None = None
    clipped: bool = False


def _as_vector(action: object, n: int, name: str) -> np.ndarray:
    try:
        a = np.asarray(action, dtype=np.float64)
    except (TypeError, ValueError):
        raise ActionError(
            f"{name} action {action!r} is not numeric; expected shape ({n},)"
        ) from None
    if a.shape == () and n == 1:
        a = a.reshape(1)
    if a.shape != (n,):
        raise ActionError(f"{name} action has shape {a.shape}, expected ({n},)")
    if not all(map(math.isfinite, a.tolist())):
        raise ActionError(f"{name} action {a.tolist()} is not finite (NaN or inf)")
    return a


def _denormalize(u: float, lo: float, hi: float) -> float:
    """[-1, 1] -> [lo, hi] with 0 -> 0 (``lo < 0 < hi``)."""
    return u * hi if u >= 0 else -u * lo


class ActionType:
    """Base class: a gymnasium space and the mapping to an :class:`EgoCommand`."""

    name = ""
    steering = False

    def __init__(self, config: IntersectionConfig) -> None:
        self.config = config

    @property
    def space(self) -> spaces.Space:
        raise NotImplementedError

    def command(self, action: object, speed_mps: float) -> EgoCommand:
        raise NotImplementedError


class Acceleration(ActionType):
    """``Box(1,)``: longitudinal acceleration along the route, m/s^2, clipped to
    ``accel_range_mps2``."""

    name = "acceleration"

    @property
    def space(self) -> spaces.Box:
        if self.config.normalize_actions:
            return spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
        lo, hi = self.config.accel_range_mps2
        return spaces.Box(np.float32(lo), np.float32(hi), shape=(1,), dtype=np.float32)

    def command(self, action: object, speed_mps: float) -> EgoCommand:
        x = float(_as_vector(action, 1, self.name)[0])  # finite
        lo, hi = self.config.accel_range_mps2
        if self.config.normalize_actions:
            u = clip_number(x, -1.0, 1.0)
            return EgoCommand(_denormalize(u, lo, hi), clipped=u != x)
        c = clip_number(x, float(lo), float(hi))
        return EgoCommand(c, clipped=c != x)


class TargetSpeed(ActionType):
    """``Discrete(len(target_speeds_mps))``: a target speed (as highway-env's
    intersection, 0 / 4.5 / 9 m/s by default), tracked by a proportional controller
    ``a = speed_gain_per_s * (v_target - v)`` within ``accel_range_mps2``."""

    name = "target_speed"

    @property
    def space(self) -> spaces.Discrete:
        return spaces.Discrete(len(self.config.target_speeds_mps))

    def command(self, action: object, speed_mps: float) -> EgoCommand:
        n = len(self.config.target_speeds_mps)
        a = np.asarray(action)
        if a.shape not in ((), (1,)) or not np.issubdtype(a.dtype, np.integer):
            if (
                a.shape in ((), (1,))
                and np.issubdtype(a.dtype, np.floating)
                and np.isfinite(a).all()
                and float(a.reshape(-1)[0]).is_integer()
            ):
                a = a.astype(np.int64)
            else:
                raise ActionError(
                    f"target_speed action {action!r}: expected an integer in 0..{n - 1}"
                )
        k = int(a.reshape(-1)[0])
        if not 0 <= k < n:
            raise ActionError(f"target_speed action {k} is out of range: expected 0..{n - 1}")
        v_t = float(self.config.target_speeds_mps[k])
        lo, hi = self.config.accel_range_mps2
        acc = float(np.clip(self.config.speed_gain_per_s * (v_t - speed_mps), lo, hi))
        return EgoCommand(acc, target_speed_mps=v_t)


class AccelerationSteering(ActionType):
    """``Box(2,)``: [acceleration m/s^2, steering angle rad]; a kinematic bicycle
    moves the ego (it may leave its lane and the road). Both are clipped to
    ``accel_range_mps2`` and ``+-steer_max_rad``."""

    name = "acceleration_steering"
    steering = True

    @property
    def space(self) -> spaces.Box:
        if self.config.normalize_actions:
            return spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        lo, hi = self.config.accel_range_mps2
        s = self.config.steer_max_rad
        return spaces.Box(
            np.array([lo, -s], np.float32), np.array([hi, s], np.float32), dtype=np.float32
        )

    def command(self, action: object, speed_mps: float) -> EgoCommand:
        a = _as_vector(action, 2, self.name)
        lo, hi = self.config.accel_range_mps2
        s = self.config.steer_max_rad
        if self.config.normalize_actions:
            u = np.clip(a, -1.0, 1.0)
            return EgoCommand(
                _denormalize(float(u[0]), lo, hi),
                steer_rad=float(u[1]) * s,
                clipped=bool(np.any(u != a)),
            )
        c = np.array([np.clip(a[0], lo, hi), np.clip(a[1], -s, s)])
        return EgoCommand(float(c[0]), steer_rad=float(c[1]), clipped=bool(np.any(c != a)))


ACTION_TYPES: dict[str, type[ActionType]] = {
    Acceleration.name: Acceleration,
    TargetSpeed.name: TargetSpeed,
    AccelerationSteering.name: AccelerationSteering,
}
"""Registered action types; add your own with :func:`register_action_type`."""


def register_action_type(cls: type[ActionType]) -> type[ActionType]:
    if not cls.name or cls.name in ACTION_TYPES:
        raise ValueError(f"action type name {cls.name!r} is empty or already registered")
    ACTION_TYPES[cls.name] = cls
    return cls


def make_action_type(name: str, config: IntersectionConfig) -> ActionType:
    """Instantiate a registered action type.

    Raises:
        KeyError: unknown name (the message lists the known ones).
    """
    if name not in ACTION_TYPES:
        raise KeyError(f"unknown action type {name!r}; known: {sorted(ACTION_TYPES)}")
    return ACTION_TYPES[name](config)
