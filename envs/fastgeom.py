"""Compiled kernels for the per-step geometry of the closed loop (numba).

Each kernel computes exactly what a NumPy reference elsewhere computes, in one
pass without temporaries, so a 10 Hz step spends microseconds rather than a
millisecond on it:

* :func:`time_to_collision_s` = :func:`envs.metrics.time_to_collision_s` (stepped
  oriented boxes under constant velocity);
* :func:`overlapping` = :func:`envs.geometry.box_corners` followed by
  :func:`envs.geometry.boxes_overlap` (the separating-axis test of one box
  against many), restricted to the boxes whose centres are close enough to touch;
* :func:`project_on_path` = :func:`envs.planners.project_on_path` (points onto a
  polyline: arc length, lateral distance, unit tangent);
* :func:`speed_profiles` and :func:`disc_hits` = their namesakes in
  :mod:`envs.planners` (the prediction-aware planner's candidates and conflicts;
  :func:`disc_hits` tests the nine disc pairs of a step only where the two bodies'
  centres are near enough for any pair to touch);
* :func:`box_hits` and :func:`box_gaps` = their namesakes in :mod:`envs.planners`
  (the same conflicts with the bodies as oriented boxes and the margin a true
  distance between them; separating axes, then the nearest corner);
* :func:`ego_poses` = :func:`envs.planners.along_path` at the candidates' arc
  lengths and a little further on (centres and unit headings);
* :func:`curve_speed` = the allowed speed of
  :func:`envs.planners.curve_speed_accel_reference`;
* :func:`agent_futures` = the selection, futures and gaps of
  :func:`envs.planners.agent_futures_reference`, and :func:`near_rows` its pre-filter
  of the agents whose futures come near the ego's candidates;
* :func:`const_vel` = the futures of :class:`drogon.predictor.ConstVelPredictor` (the
  env's Const-Vel predictions at every replan);
* :func:`project_near` = :meth:`envs.road.LanePath.project_near_reference` (the
  ego's arc length on its paths every step);
* :func:`max_outside_m` = :meth:`envs.road.DrivableArea.distance_outside_m` of the
  ego's corners, maximum;
* :func:`in_lane_leader` = the in-lane search of
  :func:`envs.planners.leader_reference` (the IDM leader);
* :func:`agent_table` and :func:`points_at` = the ``agents`` table and the route
  points of :class:`envs.observations.Kinematics` (the rotations into the ego
  frame stay in NumPy, so the values are the same to the bit).

``tests/envs/test_fastgeom.py`` checks each against its reference on random
inputs. World or ego frame alike, metres, radians CCW from +x, float64. The
kernels are compiled on first use and cached on disk (``cache=True``).
"""

from __future__ import annotations

import math

import numba
import numpy as np

_TWO_PI = 2.0 * math.pi


@numba.njit(cache=True, inline="always")
def _corners(x, y, yaw, length, width, out, row):  # pragma: no cover - compiled
    """Write the 4 corners of a box into ``out[row]`` (``(R, 4, 2)``), in
    :func:`envs.geometry.box_corners`' order."""
    c, s = math.cos(yaw), math.sin(yaw)
    hl, hw = 0.5 * length, 0.5 * width
    fx, fy = c * hl, s * hl
    lx, ly = -s * hw, c * hw
    out[row, 0, 0], out[row, 0, 1] = x + (fx + lx), y + (fy + ly)
    out[row, 1, 0], out[row, 1, 1] = x + (-fx + lx), y + (-fy + ly)
    out[row, 2, 0], out[row, 2, 1] = x + (-fx - lx), y + (-fy - ly)
    out[row, 3, 0], out[row, 3, 1] = x + (fx - lx), y + (fy - ly)


@numba.njit(cache=True)
def _separated_on(ax, ay, a, ia, b, ib):  # pragma: no cover - compiled
    """True if the projections of boxes ``a[ia]`` and ``b[ib]`` on axis (ax, ay) do not overlap."""
    pa_min = pa_max = ax * a[ia, 0, 0] + ay * a[ia, 0, 1]
    pb_min = pb_max = ax * b[ib, 0, 0] + ay * b[ib, 0, 1]
    for k in range(1, 4):
        p = ax * a[ia, k, 0] + ay * a[ia, k, 1]
        pa_min, pa_max = min(pa_min, p), max(pa_max, p)
        q = ax * b[ib, k, 0] + ay * b[ib, k, 1]
        pb_min, pb_max = min(pb_min, q), max(pb_max, q)
    return pa_max < pb_min or pb_max < pa_min


@numba.njit(cache=True)
def _overlap(a, ia, b, ib):  # pragma: no cover - compiled
    """Separating-axis test of boxes ``a[ia]`` and ``b[ib]`` (``(4, 2)`` corners each)."""
    for box, j in ((a, ia), (b, ib)):
        for e in range(2):
            ex = box[j, e + 1, 0] - box[j, e, 0]
            ey = box[j, e + 1, 1] - box[j, e, 1]
            if _separated_on(-ey, ex, a, ia, b, ib):
                return False
    return True


@numba.njit(cache=True)
def _ttc(
    ex, ey, eyaw, ev, elen, ewid, xy, yaw, v, length, width, horizon_s, step_s, stopped, same
):  # pragma: no cover - compiled  # noqa: E501
    n = xy.shape[0]
    if ev < stopped or n == 0:
        return math.inf
    c, s = math.cos(eyaw), math.sin(eyaw)
    keep = np.empty(n, np.int64)
    m = 0
    for i in range(n):
        rx, ry = xy[i, 0] - ex, xy[i, 1] - ey
        size = 0.5 * (elen + length[i]) + 0.5 * (ewid + width[i])
        reach = (ev + v[i]) * horizon_s + size
        if rx * rx + ry * ry > reach * reach:
            continue
        ahead = rx * c + ry * s
        d = (yaw[i] - eyaw + math.pi) % _TWO_PI
        dyaw = abs(d - math.pi)
        if ahead < 0 and dyaw < same:
            continue
        wx = v[i] * math.cos(yaw[i]) - ev * c
        wy = v[i] * math.sin(yaw[i]) - ev * s
        ww = max(wx * wx + wy * wy, 1e-12)
        tc = min(max(-(rx * wx + ry * wy) / ww, 0.0), horizon_s)
        if math.hypot(rx + wx * tc, ry + wy * tc) > size:
            continue
        keep[m] = i
        m += 1
    if m == 0:
        return math.inf
    n_t = int(math.ceil((horizon_s + 1e-9) / step_s))  # = len(np.arange(0, h + 1e-9, step))
    ebox = np.empty((1, 4, 2))
    abox = np.empty((1, 4, 2))
    for k in range(n_t):
        t = k * step_s
        _corners(ex + t * ev * c, ey + t * ev * s, eyaw, elen, ewid, ebox, 0)
        for j in range(m):
            i = keep[j]
            vx, vy = v[i] * math.cos(yaw[i]), v[i] * math.sin(yaw[i])
            _corners(xy[i, 0] + t * vx, xy[i, 1] + t * vy, yaw[i], length[i], width[i], abox, 0)
            if _overlap(ebox, 0, abox, 0):
                return t
    return math.inf


def time_to_collision_s(
    ego_xy_m: np.ndarray,
    ego_yaw_rad: float,
    ego_speed_mps: float,
    ego_size_m: tuple[float, float],
    xy_m: np.ndarray,
    yaw_rad: np.ndarray,
    speed_mps: np.ndarray,
    length_m: np.ndarray,
    width_m: np.ndarray,
    horizon_s: float,
    step_s: float,
    stopped_speed_mps: float,
    same_direction_rad: float,
) -> float:
    """Compiled :func:`envs.metrics.time_to_collision_s` (same arguments and result;
    the metric's constants are passed in).

    Args:
        ego_xy_m: ``(2,)`` ego centre; ego_yaw_rad, ego_speed_mps: its heading and speed.
        ego_size_m: (length, width).
        xy_m: ``(A, 2)`` agent centres; yaw_rad, speed_mps, length_m, width_m: ``(A,)``.
        horizon_s, step_s: look-ahead and its time step.
        stopped_speed_mps: no TTC while the ego is slower than this.
        same_direction_rad: agents behind with headings this close are ignored.

    Returns:
        Seconds (0 if touching now), ``inf`` if no contact within ``horizon_s``.
    """
    f = np.float64
    return float(
        _ttc(
            float(ego_xy_m[0]),
            float(ego_xy_m[1]),
            float(ego_yaw_rad),
            float(ego_speed_mps),
            float(ego_size_m[0]),
            float(ego_size_m[1]),
            np.ascontiguousarray(xy_m, f).reshape(-1, 2),
            np.ascontiguousarray(yaw_rad, f).reshape(-1),
            np.ascontiguousarray(speed_mps, f).reshape(-1),
            np.ascontiguousarray(length_m, f).reshape(-1),
            np.ascontiguousarray(width_m, f).reshape(-1),
            float(horizon_s),
            float(step_s),
            float(stopped_speed_mps),
            float(same_direction_rad),
        )
    )


@numba.njit(cache=True)
def _overlapping(a, xy, yaw, length, width, reach_x, reach_y, reach_r):  # pragma: no cover
    n = xy.shape[0]
    out = np.empty(n, np.int64)
    m = 0
    box = np.empty((1, 4, 2))
    a3 = a.reshape(1, 4, 2)
    for i in range(n):
        r = reach_r + 0.5 * math.hypot(length[i], width[i])
        if math.hypot(xy[i, 0] - reach_x, xy[i, 1] - reach_y) > r:
            continue
        _corners(xy[i, 0], xy[i, 1], yaw[i], length[i], width[i], box, 0)
        if _overlap(a3, 0, box, 0):
            out[m] = i
            m += 1
    return out[:m]


def overlapping(
    corners: np.ndarray,
    xy_m: np.ndarray,
    yaw_rad: np.ndarray,
    length_m: np.ndarray,
    width_m: np.ndarray,
    centre_xy_m: np.ndarray,
    half_diagonal_m: float,
) -> np.ndarray:
    """Rows of the boxes that intersect one box (touching counts).

    Boxes whose centres are farther from ``centre_xy_m`` than ``half_diagonal_m`` plus
    their own half-diagonal cannot touch and are skipped.

    Args:
        corners: ``(4, 2)`` corners of the one box (as :func:`envs.geometry.box_corners`).
        xy_m: ``(N, 2)`` centres of the others; yaw_rad, length_m, width_m: ``(N,)``.
        centre_xy_m: ``(2,)`` centre of the one box; half_diagonal_m: its half-diagonal.

    Returns:
        ``(M,)`` int64 rows, ascending.
    """
    f = np.float64
    return _overlapping(
        np.ascontiguousarray(corners, f).reshape(4, 2),
        np.ascontiguousarray(xy_m, f).reshape(-1, 2),
        np.ascontiguousarray(yaw_rad, f).reshape(-1),
        np.ascontiguousarray(length_m, f).reshape(-1),
        np.ascontiguousarray(width_m, f).reshape(-1),
        float(centre_xy_m[0]),
        float(centre_xy_m[1]),
        float(half_diagonal_m),
    )


@numba.njit(cache=True)
def _project(path, s, xy):  # pragma: no cover - compiled
    n, m = xy.shape[0], path.shape[0] - 1
    s_out = np.empty(n)
    lat = np.empty(n)
    tan = np.empty((n, 2))
    for i in range(n):
        best, bk, bt = math.inf, 0, 0.0
        for k in range(m):
            dx, dy = path[k + 1, 0] - path[k, 0], path[k + 1, 1] - path[k, 1]
            ll = max(dx * dx + dy * dy, 1e-12)
            rx, ry = xy[i, 0] - path[k, 0], xy[i, 1] - path[k, 1]
            t = min(max((rx * dx + ry * dy) / ll, 0.0), 1.0)
            fx, fy = xy[i, 0] - (path[k, 0] + t * dx), xy[i, 1] - (path[k, 1] + t * dy)
            d = math.sqrt(fx * fx + fy * fy)
            if d < best:
                best, bk, bt = d, k, t
        dx, dy = path[bk + 1, 0] - path[bk, 0], path[bk + 1, 1] - path[bk, 1]
        ln = math.sqrt(max(dx * dx + dy * dy, 1e-12))
        s_out[i] = s[bk] + bt * ln
        lat[i] = best
        tan[i, 0], tan[i, 1] = dx / ln, dy / ln
    return s_out, lat, tan


def project_on_path(
    path: np.ndarray, s: np.ndarray, xy: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Compiled :func:`envs.planners.project_on_path`.

    Args:
        path: ``(M, 2)`` polyline; s: ``(M,)`` its arc length; xy: ``(A, 2)`` points.

    Returns:
        Arc length ``(A,)``, lateral distance ``(A,)`` and unit tangent ``(A, 2)``
        of the nearest point on the polyline (the first segment on ties).
    """
    f = np.float64
    return _project(
        np.ascontiguousarray(path, f),
        np.ascontiguousarray(s, f),
        np.ascontiguousarray(xy, f).reshape(-1, 2),
    )


@numba.njit(cache=True)
def _speed_profiles(
    v, a0, targets, jerk_down, jerk_up, limit_jerk, v_max, t_n, dt
):  # pragma: no cover
    c_n = targets.shape[0]
    out = np.empty((c_n, t_n))
    v_top = max(v_max, v)
    for c in range(c_n):
        a, vv, s = a0, v, 0.0
        for i in range(t_n):
            if limit_jerk:
                a = min(max(targets[c], a - jerk_down * dt), a + jerk_up * dt)
            else:
                a = targets[c]
            v_new = min(max(vv + a * dt, 0.0), v_top)
            s = s + 0.5 * (vv + v_new) * dt
            vv = v_new
            out[c, i] = s
    return out


def speed_profiles(
    v_mps: float,
    a0_mps2: float,
    targets_mps2: np.ndarray,
    jerk_down_mps3: float,
    jerk_up_mps3: float,
    limit_jerk: bool,
    v_max_mps: float,
    steps: int,
    dt_s: float,
) -> np.ndarray:
    """Compiled :func:`envs.planners.speed_profiles` (same arguments and result).

    Returns:
        ``(C, steps)`` arc lengths (m) travelled at ``dt_s .. steps * dt_s``.
    """
    return _speed_profiles(
        float(v_mps),
        float(a0_mps2),
        np.ascontiguousarray(targets_mps2, np.float64).reshape(-1),
        float(jerk_down_mps3),
        float(jerk_up_mps3),
        bool(limit_jerk),
        float(v_max_mps),
        int(steps),
        float(dt_s),
    )


@numba.njit(cache=True, inline="always")
def _path_point(q, s_cum, s, hx, hy, lx, ly):  # pragma: no cover - compiled
    """The point at arc length ``s`` of the path ``q`` (``(T + 1, 2)``, arc lengths
    ``s_cum``): before its start back along ``(hx, hy)``, past its end on along
    ``(lx, ly)`` (as :func:`envs.planners._chord_dirs`)."""
    t = q.shape[0] - 1
    if s < 0.0:
        return q[0, 0] + s * hx, q[0, 1] + s * hy
    if s > s_cum[t]:
        e = s - s_cum[t]
        return q[t, 0] + e * lx, q[t, 1] + e * ly
    j = 0
    while j < t - 1 and s_cum[j + 1] < s:
        j += 1
    ln = s_cum[j + 1] - s_cum[j]
    f = (s - s_cum[j]) / ln if ln > 0.0 else 0.0
    return q[j, 0] + f * (q[j + 1, 0] - q[j, 0]), q[j, 1] + f * (q[j + 1, 1] - q[j, 1])


@numba.njit(cache=True, inline="always")
def _travel_dirs(
    fut, pos0, h0, turn_r, rear, tangent, chord, i, k, out, q, s_cum
):  # pragma: no cover - compiled
    """``out[t]``: the unit heading of agent i's body at step t of its sample k
    (:func:`envs.planners._travel_dirs`): with ``turn_r[i]`` and ``rear[i]`` 0 its
    direction of travel from step t-1 (its centre now for t = 0) to step t, its heading
    now ``h0[i]`` while it barely moves; with a radius ``R > 0`` the heading so far (from
    ``h0[i]``) turned towards that direction by at most ``|step| / R``, kept while it
    barely moves; with a rear axle ``rear[i] = d > 0`` behind the centre the direction
    turned towards is the one from the rear axle to step t's centre, and the rear axle
    then lies ``d`` behind that centre along the heading; with ``tangent`` the direction
    of travel at step t is the one from step t-1 to step t+1 (the last step: to t);
    with ``chord[i] = c > 0`` it is the chord of the path from ``c`` behind the centre
    to ``c`` ahead of it (before the rear axle's). ``q`` (``(T + 1, 2)``) and ``s_cum``
    (``(T + 1,)``) are the caller's scratch for the path and its arc lengths."""
    t_n = fut.shape[2]
    px, py = pos0[i, 0], pos0[i, 1]
    hx, hy = h0[i, 0], h0[i, 1]
    r, d, c = turn_r[i], rear[i], chord[i]
    lx, ly = hx, hy  # the direction the path goes on in past its end
    if c > 0.0:  # the path (the centre now, then every step) and its arc lengths
        q[0, 0], q[0, 1], s_cum[0] = px, py, 0.0
        for t in range(t_n):
            q[t + 1, 0], q[t + 1, 1] = fut[i, k, t, 0], fut[i, k, t, 1]
            sx, sy = q[t + 1, 0] - q[t, 0], q[t + 1, 1] - q[t, 1]
            sn = math.sqrt(sx * sx + sy * sy)
            s_cum[t + 1] = s_cum[t] + sn
            if sn > 0.0:
                lx, ly = sx / sn, sy / sn
    follow = r > 0.0 or d > 0.0
    rx, ry = px - d * hx, py - d * hy
    for t in range(fut.shape[2]):
        fx, fy = fut[i, k, t, 0], fut[i, k, t, 1]
        dx, dy = fx - px, fy - py
        nrm = math.sqrt(dx * dx + dy * dy)
        if nrm > 0.05:
            ux, uy = dx / max(nrm, 1e-9), dy / max(nrm, 1e-9)
            if tangent and t + 1 < t_n:
                gx, gy = fut[i, k, t + 1, 0] - px, fut[i, k, t + 1, 1] - py
                gn = math.sqrt(gx * gx + gy * gy)
                if gn > 1e-9:
                    ux, uy = gx / max(gn, 1e-9), gy / max(gn, 1e-9)
            if c > 0.0:
                bx, by = _path_point(q, s_cum, s_cum[t + 1] - c, h0[i, 0], h0[i, 1], lx, ly)
                ax, ay = _path_point(q, s_cum, s_cum[t + 1] + c, h0[i, 0], h0[i, 1], lx, ly)
                cx, cy = ax - bx, ay - by
                cn = math.sqrt(cx * cx + cy * cy)
                if cn > 1e-9:
                    ux, uy = cx / max(cn, 1e-9), cy / max(cn, 1e-9)
            if d > 0.0:
                cx, cy = fx - rx, fy - ry
                cn = math.sqrt(cx * cx + cy * cy)
                if cn > 1e-9:
                    ux, uy = cx / cn, cy / cn
            if follow:
                ang = math.atan2(hx * uy - hy * ux, hx * ux + hy * uy)
                if r > 0.0:
                    lim = nrm / r
                    ang = min(max(ang, -lim), lim)
                ca, sa = math.cos(ang), math.sin(ang)
                hx, hy = ca * hx - sa * hy, sa * hx + ca * hy
                out[t, 0], out[t, 1] = hx, hy
            else:
                out[t, 0], out[t, 1] = ux, uy
        elif follow:
            out[t, 0], out[t, 1] = hx, hy
        else:
            out[t, 0], out[t, 1] = h0[i, 0], h0[i, 1]
        if d > 0.0:
            rx, ry = fx - d * hx, fy - d * hy
        px, py = fx, fy


@numba.njit(cache=True)
def _disc_hits(
    e_xy, e_dir, e_len, e_r, fut, pos0, h0, a_len, a_r, margin, soon, turn_r, rear, tangent, chord
):  # pragma: no cover
    c_n, t_n = e_xy.shape[0], e_xy.shape[1]
    n, k_n = fut.shape[0], fut.shape[1]
    hit = np.zeros((c_n, n, k_n), np.bool_)
    hit_soon = np.zeros((c_n, n, k_n), np.bool_)
    third = 1.0 / 3.0
    e_disc = np.empty((c_n, t_n, 3, 2))  # the ego's three discs per candidate and step
    for c in range(c_n):
        for t in range(t_n):
            for je in range(3):
                off = e_len * (je - 1) * third
                e_disc[c, t, je, 0] = e_xy[c, t, 0] + off * e_dir[c, t, 0]
                e_disc[c, t, je, 1] = e_xy[c, t, 1] + off * e_dir[c, t, 1]
    a_disc = np.empty((t_n, 3, 2))
    a_dir = np.empty((t_n, 2))
    q, s_cum = np.empty((t_n + 1, 2)), np.empty(t_n + 1)  # scratch of _travel_dirs
    for i in range(n):
        lim = (a_r[i] + e_r + margin[i]) ** 2
        # Disc centres lie within L/3 of their body's centre (directions of unit length,
        # up to float32 rounding): bodies whose centres are farther apart than
        # ``reach`` cannot have a pair of discs within the limit.
        reach = math.sqrt(lim) + (a_len[i] + e_len) * third * 1.001 + 1e-6
        reach2 = reach * reach
        for k in range(k_n):
            # the agent's three discs along its direction of travel at every step
            _travel_dirs(fut, pos0, h0, turn_r, rear, tangent, chord, i, k, a_dir, q, s_cum)
            for t in range(t_n):
                fx, fy = fut[i, k, t, 0], fut[i, k, t, 1]
                for j in range(3):
                    off = a_len[i] * (j - 1) * third
                    a_disc[t, j, 0] = fx + off * a_dir[t, 0]
                    a_disc[t, j, 1] = fy + off * a_dir[t, 1]
            for c in range(c_n):
                for t in range(t_n):
                    cx, cy = fut[i, k, t, 0] - e_xy[c, t, 0], fut[i, k, t, 1] - e_xy[c, t, 1]
                    if cx * cx + cy * cy > reach2:
                        continue
                    found = False
                    for je in range(3):
                        ex, ey = e_disc[c, t, je, 0], e_disc[c, t, je, 1]
                        for ja in range(3):
                            ddx, ddy = a_disc[t, ja, 0] - ex, a_disc[t, ja, 1] - ey
                            if ddx * ddx + ddy * ddy < lim:
                                found = True
                                break
                        if found:
                            break
                    if found:
                        hit[c, i, k] = True
                        hit_soon[c, i, k] = t < soon
                        break
    return hit, hit_soon


def disc_hits(
    e_xy: np.ndarray,
    e_dir: np.ndarray,
    e_len_m: float,
    e_r_m: float,
    fut: np.ndarray,
    pos0: np.ndarray,
    h0: np.ndarray,
    a_len_m: np.ndarray,
    a_r_m: np.ndarray,
    margin_m: np.ndarray,
    soon_steps: int,
    turn_radius_m: np.ndarray | float = 0.0,
    rear_axle_m: np.ndarray | float = 0.0,
    tangent: bool = False,
    chord_m: np.ndarray | float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Compiled :func:`envs.planners.disc_hits` (same arguments and result).

    Returns:
        ``(C, n, K)`` bool: candidate c and sample k of agent i come within the
        margin at some step, and ``(C, n, K)`` bool: they do before ``soon_steps``.
    """
    f = np.float64
    return _disc_hits(
        np.ascontiguousarray(e_xy, f),
        np.ascontiguousarray(e_dir, f),
        float(e_len_m),
        float(e_r_m),
        np.ascontiguousarray(fut, f),
        np.ascontiguousarray(pos0, f).reshape(-1, 2),
        np.ascontiguousarray(h0, f).reshape(-1, 2),
        np.ascontiguousarray(a_len_m, f).reshape(-1),
        np.ascontiguousarray(a_r_m, f).reshape(-1),
        np.ascontiguousarray(np.broadcast_to(margin_m, np.shape(a_r_m)), f).reshape(-1),
        int(soon_steps),
        np.ascontiguousarray(np.broadcast_to(turn_radius_m, np.shape(a_r_m)), f).reshape(-1),
        np.ascontiguousarray(np.broadcast_to(rear_axle_m, np.shape(a_r_m)), f).reshape(-1),
        bool(tangent),
        np.ascontiguousarray(np.broadcast_to(chord_m, np.shape(a_r_m)), f).reshape(-1),
    )


@numba.njit(cache=True, inline="always")
def _point_box_d2(px, py, cx, cy, ux, uy, hl, hw):  # pragma: no cover - compiled
    """Squared distance from a point to an oriented box (0 inside)."""
    dx, dy = px - cx, py - cy
    lx = abs(dx * ux + dy * uy) - hl
    ly = abs(dy * ux - dx * uy) - hw
    lx, ly = max(lx, 0.0), max(ly, 0.0)
    return lx * lx + ly * ly


@numba.njit(cache=True)
def _box_gap2(ax, ay, aux, auy, ahl, ahw, bx, by, bux, buy, bhl, bhw):  # pragma: no cover
    """Squared distance between two oriented boxes (centre, unit heading, half length
    and half width each); -1 where they overlap (separating-axis test)."""
    dx, dy = bx - ax, by - ay
    cc = abs(aux * bux + auy * buy)  # |cos| of the angle between the headings
    ss = abs(aux * buy - auy * bux)  # |sin|
    separated = (
        abs(dx * aux + dy * auy) > ahl + bhl * cc + bhw * ss
        or abs(dy * aux - dx * auy) > ahw + bhl * ss + bhw * cc
        or abs(dx * bux + dy * buy) > bhl + ahl * cc + ahw * ss
        or abs(dy * bux - dx * buy) > bhw + ahl * ss + ahw * cc
    )
    if not separated:
        return -1.0
    # Apart, two convex polygons are nearest at a corner of one of them.
    best = math.inf
    for sl in (-1.0, 1.0):
        for sw in (-1.0, 1.0):
            px = ax + sl * ahl * aux - sw * ahw * auy
            py = ay + sl * ahl * auy + sw * ahw * aux
            best = min(best, _point_box_d2(px, py, bx, by, bux, buy, bhl, bhw))
            qx = bx + sl * bhl * bux - sw * bhw * buy
            qy = by + sl * bhl * buy + sw * bhw * bux
            best = min(best, _point_box_d2(qx, qy, ax, ay, aux, auy, ahl, ahw))
    return best


@numba.njit(cache=True)
def _box_hits(
    e_xy, e_dir, e_hl, e_hw, fut, pos0, h0, a_hl, a_hw, margin, soon, turn_r, rear, tangent, chord
):  # pragma: no cover - compiled
    c_n, t_n = e_xy.shape[0], e_xy.shape[1]
    n, k_n = fut.shape[0], fut.shape[1]
    hit = np.zeros((c_n, n, k_n), np.bool_)
    hit_soon = np.zeros((c_n, n, k_n), np.bool_)
    a_dir = np.empty((t_n, 2))
    q, s_cum = np.empty((t_n + 1, 2)), np.empty(t_n + 1)  # scratch of _travel_dirs
    e_diag = math.hypot(e_hl, e_hw)
    for i in range(n):
        lim = margin[i] * margin[i]
        # boxes whose centres are farther apart than the margin plus both half
        # diagonals cannot come within the margin
        reach = margin[i] + e_diag + math.hypot(a_hl[i], a_hw[i]) + 1e-6
        reach2 = reach * reach
        for k in range(k_n):
            # the agent's heading at every step
            _travel_dirs(fut, pos0, h0, turn_r, rear, tangent, chord, i, k, a_dir, q, s_cum)
            for c in range(c_n):
                for t in range(t_n):
                    fx, fy = fut[i, k, t, 0], fut[i, k, t, 1]
                    cx, cy = fx - e_xy[c, t, 0], fy - e_xy[c, t, 1]
                    if cx * cx + cy * cy > reach2:
                        continue
                    g2 = _box_gap2(
                        e_xy[c, t, 0], e_xy[c, t, 1], e_dir[c, t, 0], e_dir[c, t, 1], e_hl, e_hw,
                        fx, fy, a_dir[t, 0], a_dir[t, 1], a_hl[i], a_hw[i],
                    )  # fmt: skip
                    if g2 < lim:
                        hit[c, i, k] = True
                        hit_soon[c, i, k] = t < soon
                        break
    return hit, hit_soon


def box_hits(
    e_xy: np.ndarray,
    e_dir: np.ndarray,
    e_len_m: float,
    e_wid_m: float,
    fut: np.ndarray,
    pos0: np.ndarray,
    h0: np.ndarray,
    a_len_m: np.ndarray,
    a_wid_m: np.ndarray,
    margin_m: np.ndarray,
    soon_steps: int,
    turn_radius_m: np.ndarray | float = 0.0,
    rear_axle_m: np.ndarray | float = 0.0,
    tangent: bool = False,
    chord_m: np.ndarray | float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Compiled :func:`envs.planners.box_hits` (same arguments and result).

    Returns:
        ``(C, n, K)`` bool: candidate c and sample k of agent i come within the
        margin at some step (or overlap), and ``(C, n, K)`` bool: they do before
        ``soon_steps``.
    """
    f = np.float64
    return _box_hits(
        np.ascontiguousarray(e_xy, f),
        np.ascontiguousarray(e_dir, f),
        0.5 * float(e_len_m),
        0.5 * float(e_wid_m),
        np.ascontiguousarray(fut, f),
        np.ascontiguousarray(pos0, f).reshape(-1, 2),
        np.ascontiguousarray(h0, f).reshape(-1, 2),
        0.5 * np.ascontiguousarray(a_len_m, f).reshape(-1),
        0.5 * np.ascontiguousarray(a_wid_m, f).reshape(-1),
        np.ascontiguousarray(np.broadcast_to(margin_m, np.shape(a_len_m)), f).reshape(-1),
        int(soon_steps),
        np.ascontiguousarray(np.broadcast_to(turn_radius_m, np.shape(a_len_m)), f).reshape(-1),
        np.ascontiguousarray(np.broadcast_to(rear_axle_m, np.shape(a_len_m)), f).reshape(-1),
        bool(tangent),
        np.ascontiguousarray(np.broadcast_to(chord_m, np.shape(a_len_m)), f).reshape(-1),
    )


@numba.njit(cache=True)
def _box_gaps(pos0, h0, a_hl, a_hw, e_hl, e_hw):  # pragma: no cover - compiled
    out = np.empty(pos0.shape[0])
    for i in range(pos0.shape[0]):
        g2 = _box_gap2(
            0.0, 0.0, 1.0, 0.0, e_hl, e_hw,
            pos0[i, 0], pos0[i, 1], h0[i, 0], h0[i, 1], a_hl[i], a_hw[i],
        )  # fmt: skip
        out[i] = math.sqrt(max(g2, 0.0))
    return out


def box_gaps(
    pos0: np.ndarray,
    h0: np.ndarray,
    a_len_m: np.ndarray,
    a_wid_m: np.ndarray,
    e_len_m: float,
    e_wid_m: float,
) -> np.ndarray:
    """Distance (m, 0 where they overlap) between the ego's box (at the origin,
    heading +x) and each agent's box now (= :func:`envs.planners.box_gaps_reference`).

    Args:
        pos0, h0: ``(n, 2)`` agent centres and unit headings (ego frame);
        a_len_m, a_wid_m: ``(n,)``; e_len_m, e_wid_m: the ego's length and width.
    """
    f = np.float64
    return _box_gaps(
        np.ascontiguousarray(pos0, f).reshape(-1, 2),
        np.ascontiguousarray(h0, f).reshape(-1, 2),
        0.5 * np.ascontiguousarray(a_len_m, f).reshape(-1),
        0.5 * np.ascontiguousarray(a_wid_m, f).reshape(-1),
        0.5 * float(e_len_m),
        0.5 * float(e_wid_m),
    )


@numba.njit(cache=True)
def _agent_table(xy, vel, yaw, length, width, cls, rows, ego_yaw, vul_a, vul_b, lo, hi, out):
    # pragma: no cover - compiled
    out[:] = 0.0
    for r in range(rows.shape[0]):
        i = rows[r]
        dyaw = yaw[i] - ego_yaw
        out[r, 0] = 1.0
        out[r, 1], out[r, 2] = xy[r, 0], xy[r, 1]
        out[r, 3], out[r, 4] = vel[r, 0], vel[r, 1]
        out[r, 5] = math.cos(dyaw)
        out[r, 6] = math.sin(dyaw)
        out[r, 7] = length[i]
        out[r, 8] = width[i]
        out[r, 9] = 1.0 if (cls[i] == vul_a or cls[i] == vul_b) else 0.0
    for r in range(out.shape[0]):
        for c in range(out.shape[1]):
            out[r, c] = min(max(out[r, c], lo[r, c]), hi[r, c])


def agent_table(
    xy_local_m: np.ndarray,
    velocity_local_mps: np.ndarray,
    yaw_rad: np.ndarray,
    length_m: np.ndarray,
    width_m: np.ndarray,
    agent_class: np.ndarray,
    rows: np.ndarray,
    ego_yaw_rad: float,
    vulnerable: tuple[int, int],
    lo: np.ndarray,
    hi: np.ndarray,
) -> np.ndarray:
    """The ``agents`` table of :class:`envs.observations.Kinematics` in one pass.

    Row r describes agent ``rows[r]``: present, x, y (``xy_local_m[r]``), vx, vy
    (``velocity_local_mps[r]``), cos and sin of its heading relative to
    ``ego_yaw_rad``, length, width, vulnerable (class in ``vulnerable``); the
    remaining rows are 0; every entry is clipped to ``[lo, hi]``.

    Args:
        xy_local_m, velocity_local_mps: ``(R, 2)`` positions and velocities of the
            listed agents, already in the ego frame.
        yaw_rad, length_m, width_m, agent_class: ``(A,)`` of all agents.
        rows: ``(R,)`` the listed agents' indices into those.
        lo, hi: ``(N, 10)`` float32 bounds.

    Returns:
        ``(N, 10)`` float32.
    """
    f = np.float64
    out = np.empty(lo.shape, np.float32)
    _agent_table(
        np.ascontiguousarray(xy_local_m, f).reshape(-1, 2),
        np.ascontiguousarray(velocity_local_mps, f).reshape(-1, 2),
        np.ascontiguousarray(yaw_rad, f).reshape(-1),
        np.ascontiguousarray(length_m, f).reshape(-1),
        np.ascontiguousarray(width_m, f).reshape(-1),
        np.ascontiguousarray(agent_class, np.int64).reshape(-1),
        np.ascontiguousarray(rows, np.int64).reshape(-1),
        float(ego_yaw_rad),
        int(vulnerable[0]),
        int(vulnerable[1]),
        lo,
        hi,
        out,
    )
    return out


@numba.njit(cache=True)
def _search_right(a, q):  # pragma: no cover - compiled
    """= np.searchsorted(a, q, side="right") on a sorted 1-D array."""
    lo, hi = 0, a.shape[0]
    while lo < hi:
        mid = (lo + hi) // 2
        if q < a[mid]:
            hi = mid
        else:
            lo = mid + 1
    return lo


@numba.njit(cache=True)
def _search_left(a, q):  # pragma: no cover - compiled
    """= np.searchsorted(a, q, side="left") on a sorted 1-D array."""
    lo, hi = 0, a.shape[0]
    while lo < hi:
        mid = (lo + hi) // 2
        if a[mid] < q:
            lo = mid + 1
        else:
            hi = mid
    return lo


@numba.njit(cache=True)
def _points_at(xy, s, s0, spacing, out):  # pragma: no cover - compiled
    n_s = s.shape[0]
    for j in range(out.shape[0]):
        q = s0 + spacing * j
        i = min(max(_search_right(s, q) - 1, 0), n_s - 2)  # the segment of q
        u = (q - s[i]) / (s[i + 1] - s[i])
        out[j, 0] = xy[i, 0] + u * (xy[i + 1, 0] - xy[i, 0])
        out[j, 1] = xy[i, 1] + u * (xy[i + 1, 1] - xy[i, 1])


def points_at(xy_m: np.ndarray, s_m: np.ndarray, s0_m: float, spacing_m: float, points: int):
    """Compiled :meth:`envs.road.LanePath.point_at` at the arc lengths
    ``s0_m + spacing_m * (0 .. points - 1)`` of the polyline ``xy_m`` with arc length
    ``s_m`` (straight past the ends).

    Returns:
        ``(points, 2)`` float64.
    """
    out = np.empty((points, 2))
    _points_at(
        np.ascontiguousarray(xy_m, np.float64),
        np.ascontiguousarray(s_m, np.float64),
        float(s0_m),
        float(spacing_m),
        out,
    )
    return out


@numba.njit(cache=True)
def _leader(path, ag, ego_len, half_width, same_cos):  # pragma: no cover - compiled
    m = path.shape[0]
    s = np.empty(m)
    s[0] = 0.0
    for k in range(m - 1):  # = path_arclength
        dx, dy = path[k + 1, 0] - path[k, 0], path[k + 1, 1] - path[k, 1]
        s[k + 1] = s[k] + math.sqrt(dx * dx + dy * dy)
    n = 0
    for i in range(ag.shape[0]):
        if ag[i, 0] > 0.5:
            n += 1
    rows = np.empty(n, np.int64)
    xy = np.empty((n, 2))
    n = 0
    for i in range(ag.shape[0]):
        if ag[i, 0] > 0.5:
            rows[n] = i
            xy[n, 0], xy[n, 1] = ag[i, 1], ag[i, 2]
            n += 1
    sa, lat, tan = _project(path, s, xy)
    best, bj = math.inf, -1
    for j in range(n):
        i = rows[j]
        along = float(ag[i, 5]) * tan[j, 0] + float(ag[i, 6]) * tan[j, 1]
        if sa[j] > 0.0 and lat[j] < half_width and along > same_cos and sa[j] < s[m - 1]:
            if sa[j] < best:
                best, bj = sa[j], j
    if bj < 0:
        return -1, 0.0, 0.0, 0.0
    i = rows[bj]
    gap = sa[bj] - 0.5 * (ego_len + ag[i, 7])  # float32 sum, as the observation's
    return i, gap, tan[bj, 0], tan[bj, 1]


def in_lane_leader(
    path: np.ndarray, agents: np.ndarray, ego_length_m: float, half_width_m: float, same_cos: float
) -> tuple[int, float, np.ndarray]:
    """The agent leading along ``path`` in the agents table of the kinematics
    observation (:func:`envs.planners.leader` without the signal; see there): the
    nearest present agent ahead whose centre projects onto the path within
    ``half_width_m`` and whose heading follows it (cosine above ``same_cos``).

    Args:
        path: ``(M, 2)`` the route ahead, ego frame; agents: ``(N, 10)`` the table.
        ego_length_m: the ego's length (a NumPy scalar keeps its precision).

    Returns:
        The leader's row (-1 if none), the gap bumper to bumper (m) and the path's
        unit tangent ``(2,)`` at its projection.
    """
    # the gap's half-length sum in the observation's precision, as NumPy would
    dt = np.result_type(np.asarray(ego_length_m).dtype, np.asarray(agents).dtype)
    if dt not in (np.float32, np.float64):
        dt = np.dtype(np.float64)
    i, gap, tx, ty = _leader(
        np.ascontiguousarray(path, np.float64),
        np.ascontiguousarray(agents, dt),
        dt.type(ego_length_m),
        float(half_width_m),
        float(same_cos),
    )
    return int(i), float(gap), np.array([tx, ty])


@numba.njit(cache=True)
def _curve_speed(path, heading, max_lat, max_yaw, c2):  # pragma: no cover - compiled
    m = path.shape[0] - 1
    head, seg = np.empty(m), np.empty(m)
    n = 0
    for k in range(m):
        g = math.hypot(path[k + 1, 0] - path[k, 0], path[k + 1, 1] - path[k, 1])
        if g > 1e-6:
            head[n], seg[n] = heading[k], g
            n += 1
    if n < 3:
        return math.inf
    h = np.empty(n)  # headings, unwrapped as np.unwrap does
    h[0] = head[0]
    prev, corr = h[0], 0.0
    for i in range(1, n):
        a = head[i]
        dd = a - prev
        ddmod = (dd - (-math.pi)) % _TWO_PI + (-math.pi)
        if ddmod == -math.pi and dd > 0:
            ddmod = math.pi
        pc = ddmod - dd
        if abs(dd) < math.pi:
            pc = 0.0
        corr += pc
        h[i] = a + corr
        prev = a
    s_mid = np.empty(n)
    acc = 0.0
    for i in range(n):
        acc += seg[i]
        s_mid[i] = acc - 0.5 * seg[i]
    v_allow = math.inf
    for i in range(n - 1):
        kappa = max(abs(h[i + 1] - h[i]) / max(s_mid[i + 1] - s_mid[i], 1e-6), 1e-9)
        v_c = min(math.sqrt(max_lat / kappa), max_yaw / kappa)
        v_allow = min(v_allow, math.sqrt(v_c * v_c + c2 * max(s_mid[i], 0.0)))
    return v_allow


def curve_speed(
    path: np.ndarray,
    max_lat_accel_mps2: float,
    max_yaw_rate_radps: float,
    decel_mps2: float,
) -> float:
    """The highest speed (m/s) from which the ego can still slow, at ``decel_mps2``,
    to every point's curve speed on ``path`` (the ``v_allow`` of
    :func:`envs.planners.curve_speed_accel_reference`; +inf with fewer than three
    segments).

    Args:
        path: ``(M, 2)`` polyline ahead, starting at the ego.
    """
    path = np.ascontiguousarray(path, np.float64)
    d = np.diff(path, axis=0)
    return float(
        _curve_speed(
            path,
            np.arctan2(d[:, 1], d[:, 0]),  # NumPy's arctan2 (numba's differs in the last bit)
            float(max_lat_accel_mps2),
            float(max_yaw_rate_radps),
            2.0 * float(decel_mps2),
        )
    )


@numba.njit(cache=True)
def _along(path, s, q):  # pragma: no cover - compiled
    """= envs.planners.along_path for one arc length: (x, y)."""
    n_s = s.shape[0]
    i = min(max(_search_right(s, q) - 1, 0), n_s - 2)
    seg = max(s[i + 1] - s[i], 1e-9)
    u = (q - s[i]) / seg
    return (
        path[i, 0] + u * (path[i + 1, 0] - path[i, 0]),
        path[i, 1] + u * (path[i + 1, 1] - path[i, 1]),
    )


@numba.njit(cache=True)
def _ego_poses(path, st, lookahead):  # pragma: no cover - compiled
    m = path.shape[0]
    s = np.empty(m)
    s[0] = 0.0
    for k in range(m - 1):  # = path_arclength
        dx, dy = path[k + 1, 0] - path[k, 0], path[k + 1, 1] - path[k, 1]
        s[k + 1] = s[k] + math.sqrt(dx * dx + dy * dy)
    c_n, t_n = st.shape
    xy = np.empty((c_n, t_n, 2))
    direction = np.empty((c_n, t_n, 2))
    for c in range(c_n):
        for t in range(t_n):
            x, y = _along(path, s, st[c, t])
            nx, ny = _along(path, s, st[c, t] + lookahead)
            dx, dy = nx - x, ny - y
            nrm = max(math.sqrt(dx * dx + dy * dy), 1e-9)
            xy[c, t, 0], xy[c, t, 1] = x, y
            direction[c, t, 0], direction[c, t, 1] = dx / nrm, dy / nrm
    return xy, direction


def ego_poses(
    path: np.ndarray, s_m: np.ndarray, lookahead_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """Centres and unit headings of the ego at arc lengths ``s_m`` along ``path``
    (:func:`envs.planners.along_path` at ``s_m`` and, for the heading, at
    ``s_m + lookahead_m``; straight past the path's end).

    Args:
        path: ``(M, 2)`` polyline; s_m: ``(C, T)`` arc lengths.

    Returns:
        ``(C, T, 2)`` centres and ``(C, T, 2)`` unit directions.
    """
    return _ego_poses(
        np.ascontiguousarray(path, np.float64),
        np.ascontiguousarray(s_m, np.float64).reshape(np.shape(s_m)[0], -1),
        float(lookahead_m),
    )


@numba.njit(cache=True)
def _agent_futures(
    ag, pred, pvalid, t_n, cos_same, x_behind, dt, e_len, e_r
):  # pragma: no cover - compiled
    m = 0
    sel = np.empty(ag.shape[0], np.int64)
    for i in range(ag.shape[0]):
        present = ag[i, 0] > 0.5
        follower = ag[i, 5] > cos_same and ag[i, 1] < x_behind
        if present and not follower:
            sel[m] = i
            m += 1
    sel = sel[:m]
    k_n = pred.shape[1]
    fut = np.empty((m, k_n, t_n, 2))
    a_len, a_r, gap = np.empty(m), np.empty(m), np.empty(m)
    third = 1.0 / 3.0
    e_off = (e_len * -third, e_len * 0.0, e_len * third)
    for r in range(m):
        i = sel[r]
        px, py = np.float64(ag[i, 1]), np.float64(ag[i, 2])
        vx, vy = np.float64(ag[i, 3]), np.float64(ag[i, 4])
        for t in range(t_n):
            if pvalid[i, t] > 0.5:
                for k in range(k_n):
                    fut[r, k, t, 0] = np.float64(pred[i, k, t, 0])
                    fut[r, k, t, 1] = np.float64(pred[i, k, t, 1])
            else:  # keeps its velocity
                tm = dt * (t + 1)
                cx, cy = px + tm * vx, py + tm * vy
                for k in range(k_n):
                    fut[r, k, t, 0], fut[r, k, t, 1] = cx, cy
        ln = np.float64(ag[i, 7])
        a_len[r] = ln
        a_r[r] = math.hypot(ln / 6.0, np.float64(ag[i, 8]) / 2.0)
        hx, hy = np.float64(ag[i, 5]), np.float64(ag[i, 6])
        best = math.inf  # nearest pair of discs now (ego at the origin, heading +x)
        for off in (ln * -third, ln * 0.0, ln * third):
            ax, ay = px + off * hx, py + off * hy
            for eo in e_off:
                dx, dy = ax - eo * 1.0, ay - eo * 0.0
                best = min(best, dx * dx + dy * dy)
        gap[r] = math.sqrt(best) - (a_r[r] + e_r)
    same = k_n > 1
    for r in range(m):
        if not same:
            break
        for t in range(t_n):
            for c in range(2):
                lo = hi = fut[r, 0, t, c]
                for k in range(1, k_n):
                    lo, hi = min(lo, fut[r, k, t, c]), max(hi, fut[r, k, t, c])
                if not hi - lo < 1e-6:
                    same = False
    return sel, fut, same, a_len, a_r, gap


def agent_futures(
    agents: np.ndarray,
    pred_xy: np.ndarray,
    pred_valid: np.ndarray,
    t_n: int,
    same_direction_cos: float,
    behind_x_m: float,
    dt_s: float,
    ego_length_m: float,
    ego_disc_radius_m: float,
) -> tuple[np.ndarray, np.ndarray, bool, np.ndarray, np.ndarray, np.ndarray]:
    """The agents the prediction-aware planner scores and their futures (the
    selection, futures and gaps of :func:`envs.planners.agent_futures_reference`).

    An agent is scored when present and not a follower (heading cosine above
    ``same_direction_cos`` and ``x`` below ``behind_x_m``). Where its prediction is
    invalid it keeps its velocity. Thresholds are compared in the observation's
    precision, as NumPy compares an array with a Python float.

    Args:
        agents: ``(N, 10)`` agents table; pred_xy ``(N, K, T, 2)``, pred_valid ``(N, T)``
            of :class:`envs.wrappers.PredictionObservation`; t_n: steps used (<= T).
        ego_length_m: the ego's length; ego_disc_radius_m: its disc radius.

    Returns:
        rows ``(n,)``; futures ``(n, K, t_n, 2)`` float64; whether all K samples are
        the same (within 1e-6 m); lengths, disc radii and the gap between the nearest
        discs of ego and agent now (m), each ``(n,)``.
    """
    ag = np.ascontiguousarray(agents)
    if ag.dtype not in (np.float32, np.float64):
        ag = ag.astype(np.float64)
    f = ag.dtype.type
    return _agent_futures(
        ag,
        np.ascontiguousarray(pred_xy),
        np.ascontiguousarray(pred_valid),
        int(t_n),
        f(same_direction_cos),
        f(behind_x_m),
        float(dt_s),
        float(ego_length_m),
        float(ego_disc_radius_m),
    )


@numba.njit(cache=True)
def _near_rows(e_xy, fut, reach):  # pragma: no cover - compiled
    lo_x = lo_y = math.inf
    hi_x = hi_y = -math.inf
    nan = False
    for c in range(e_xy.shape[0]):
        for t in range(e_xy.shape[1]):
            x, y = e_xy[c, t, 0], e_xy[c, t, 1]
            nan = nan or x != x or y != y
            lo_x, hi_x = min(lo_x, x), max(hi_x, x)
            lo_y, hi_y = min(lo_y, y), max(hi_y, y)
    out = np.empty(fut.shape[0], np.int64)
    m = 0
    if nan or e_xy.size == 0:
        return out[:0]
    for i in range(fut.shape[0]):
        f_lo_x = f_lo_y = math.inf
        f_hi_x = f_hi_y = -math.inf
        bad = fut.shape[1] * fut.shape[2] == 0
        for k in range(fut.shape[1]):
            for t in range(fut.shape[2]):
                x, y = fut[i, k, t, 0], fut[i, k, t, 1]
                bad = bad or x != x or y != y
                f_lo_x, f_hi_x = min(f_lo_x, x), max(f_hi_x, x)
                f_lo_y, f_hi_y = min(f_lo_y, y), max(f_hi_y, y)
        r = reach[i]
        if (
            not bad
            and f_lo_x <= hi_x + r
            and f_hi_x >= lo_x - r
            and f_lo_y <= hi_y + r
            and f_hi_y >= lo_y - r
        ):
            out[m] = i
            m += 1
    return out[:m]


def near_rows(e_xy: np.ndarray, fut: np.ndarray, reach: np.ndarray) -> np.ndarray:
    """Rows of the agents whose futures' bounding box comes within ``reach`` of the
    bounding box of the ego's candidate centres (the prediction-aware planner's
    pre-filter: the agents whose predicted swept box comes near the ego's).

    Args:
        e_xy: ``(C, T, 2)`` the ego's candidate centres; fut: ``(n, K, T', 2)`` the
            agents' futures; reach: ``(n,)`` how near (m) each agent may come.

    Returns:
        The rows ``i`` (ascending) with ``min fut[i] <= max e_xy + reach[i]`` and
        ``max fut[i] >= min e_xy - reach[i]`` in x and y; a NaN (or nothing to bound)
        on either side leaves the agent out, as NumPy's comparisons with NaN do.
    """
    return _near_rows(
        np.ascontiguousarray(e_xy, np.float64),
        np.ascontiguousarray(fut, np.float64),
        np.ascontiguousarray(reach, np.float64),
    )


@numba.njit(cache=True)
def _const_vel(past, valid, delta, dt, k):  # pragma: no cover - compiled
    n, tau = valid.shape
    out = np.zeros((n, k, delta, 2), np.float32)
    for i in range(n):
        last = -1
        for j in range(tau):
            if valid[i, j]:
                last = j
        if not valid[i, tau - 1]:
            continue  # not present now: zeros (as ConstVelPredictor leaves them)
        prev = -1
        for j in range(last):
            if valid[i, j]:
                prev = j
        lx, ly = np.float64(past[i, last, 0]), np.float64(past[i, last, 1])
        vx = vy = 0.0
        if prev >= 0:
            gap = max(last - prev, 1) * dt
            vx = (lx - np.float64(past[i, prev, 0])) / gap
            vy = (ly - np.float64(past[i, prev, 1])) / gap
        for t in range(delta):
            tm = np.float64(tau - 1 - last + t + 1) * dt
            x, y = np.float32(lx + vx * tm), np.float32(ly + vy * tm)
            for c in range(k):
                out[i, c, t, 0], out[i, c, t, 1] = x, y
    return out


def const_vel(
    past_xy_m: np.ndarray, past_valid: np.ndarray, delta: int, dt_s: float, k: int
) -> np.ndarray:
    """:class:`drogon.predictor.ConstVelPredictor`'s K identical futures of each agent
    (its ``trajectories_m``, to the bit): the velocity from the last two valid past
    positions (divided by their frame gap; zero with one), carried on from the last
    valid one; zeros for an agent not valid in the newest frame.

    Args:
        past_xy_m: ``(N, tau, 2)`` float32 past centres (oldest first); past_valid:
            ``(N, tau)`` bool; delta: steps to predict; dt_s: frame step; k: samples.

    Returns:
        ``(N, k, delta, 2)`` float32.
    """
    return _const_vel(
        np.ascontiguousarray(past_xy_m, np.float32),
        np.ascontiguousarray(past_valid, np.bool_),
        int(delta),
        float(dt_s),
        int(k),
    )


@numba.njit(cache=True)
def _max_outside(xy, ox, oy, res, raster):  # pragma: no cover - compiled
    h, w = raster.shape
    best = np.float32(-np.inf)
    for j in range(xy.shape[0]):
        c = np.int64(np.floor((xy[j, 0] - ox) / res))
        r = np.int64(np.floor((xy[j, 1] - oy) / res))
        if 0 <= c < w and 0 <= r < h:
            d = raster[r, c]
        else:
            d = np.float32(1e3)
        best = max(best, d)
    return best


def max_outside_m(
    xy_m: np.ndarray, origin_xy_m: np.ndarray, res_m: float, outside_m: np.ndarray
) -> float:
    """The largest :meth:`envs.road.DrivableArea.distance_outside_m` of a few points
    (m; points off the raster count as 1000 m outside).

    Args:
        xy_m: ``(P, 2)`` world points (P >= 1); origin_xy_m, res_m, outside_m: the
            drivable area's raster origin, cell size and float32 distances.
    """
    return float(
        _max_outside(
            np.ascontiguousarray(xy_m, np.float64).reshape(-1, 2),
            float(origin_xy_m[0]),
            float(origin_xy_m[1]),
            float(res_m),
            outside_m,
        )
    )


@numba.njit(cache=True)
def _project_near(xy, sm, qx, qy, s_lo, s_hi):  # pragma: no cover - compiled
    n = sm.shape[0]
    i0 = max(_search_right(sm, s_lo) - 1, 0)
    i1 = min(_search_left(sm, s_hi) + 1, n)
    i1 = max(i1, i0 + 2)
    if i1 > n:
        i0, i1 = n - 2, n
    best_d2, best_s, best_lat = math.inf, 0.0, 0.0
    for j in range(i0, i1 - 1):
        ax, ay = xy[j, 0], xy[j, 1]
        dx, dy = xy[j + 1, 0] - ax, xy[j + 1, 1] - ay
        ll = dx * dx + dy * dy
        rx, ry = qx - ax, qy - ay
        t = (rx * dx + ry * dy) / ll
        if 0.0 > t:  # = min(max(t, 0.0), 1.0) as Python evaluates it
            t = 0.0
        if 1.0 < t:
            t = 1.0
        ex, ey = rx - t * dx, ry - t * dy
        d2 = ex * ex + ey * ey
        if d2 < best_d2:
            best_d2 = d2
            best_s = sm[j] + t * math.sqrt(ll)
            best_lat = math.copysign(math.sqrt(d2), dx * ry - dy * rx)
    return best_s, best_lat


def project_near(
    xy_m: np.ndarray, s_m: np.ndarray, point_xy_m, s_lo_m: float, s_hi_m: float
) -> tuple[float, float]:
    """Compiled :meth:`envs.road.LanePath.project_near_reference`: one point onto the
    part ``[s_lo_m, s_hi_m]`` of a polyline (consecutive points distinct).

    Returns:
        Arc length (m) of the nearest point and the signed lateral distance (m,
        positive to the left).
    """
    s, lat = _project_near(
        np.ascontiguousarray(xy_m, np.float64),
        np.ascontiguousarray(s_m, np.float64),
        float(point_xy_m[0]),
        float(point_xy_m[1]),
        float(s_lo_m),
        float(s_hi_m),
    )
    return float(s), float(lat)


@numba.njit(cache=True)
def _nearest(xy, ex, ey, max_n, range_m):  # pragma: no cover - compiled
    n = xy.shape[0]
    idx = np.empty(n, np.int64)
    d = np.empty(n)
    m = 0
    for i in range(n):
        di = math.hypot(xy[i, 0] - ex, xy[i, 1] - ey)
        if di <= range_m:
            j = m  # insertion sort: stable (equal distances keep their order)
            while j > 0 and d[j - 1] > di:
                d[j], idx[j] = d[j - 1], idx[j - 1]
                j -= 1
            d[j], idx[j] = di, i
            m += 1
    return idx[: min(m, max_n)].copy()


def nearest(xy_m: np.ndarray, ego_xy_m: np.ndarray, max_agents: int, range_m: float) -> np.ndarray:
    """Compiled :func:`envs.observations.nearest_agents_reference`: rows of ``xy_m``
    within ``range_m`` of ``ego_xy_m``, nearest first (ties in row order), at most
    ``max_agents``."""
    return _nearest(
        np.ascontiguousarray(xy_m, np.float64).reshape(-1, 2),
        float(ego_xy_m[0]),
        float(ego_xy_m[1]),
        int(max_agents),
        float(range_m),
    )
