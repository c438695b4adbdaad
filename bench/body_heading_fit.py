"""How well the planner's body models turn SUMO's vehicles: headings along true futures.

    python bench/body_heading_fit.py [--scenarios urban-4way-signal,priority-4way]
        [--seconds 500] [--seeds 0,1,2,3] [--json bench/results/body_heading_fit.json]
        [--plot docs/img/body_heading_fit.png]

The prediction-aware planner turns each agent's box along a predicted path of its
centre (:func:`envs.planners._travel_dirs`): towards each step's direction of travel,
at most ``|step| / agent_turn_radius_m`` per step, and with ``agent_rear_axle_frac``
about a rear axle that fraction of its length behind the centre. How a body turns
decides whether a long vehicle's rear swings into the ego's margin. This script
scores each setting without the closed loop: SUMO's own traffic on the presets is
recorded at 10 Hz (``--seconds`` after a minute of warm-up, within the presets' ten
minutes of demand, once per SUMO seed of ``--seeds``), and for every vehicle
that is moving, every 0.5 s, its true centre path over the planner's 2.5 s is fed to
the body model from its heading now; the headings it gives are compared with SUMO's.
The error that matters for a margin is how far a body's end lands from where SUMO
puts it: half the length times the sine of the heading error, the largest over the
2.5 s, reported as medians and 95th percentiles, for cars (under 6 m) and long
vehicles, turning (the heading changes by more than 20 degrees over the window) or
not. ``agent_heading="tangent"`` turns a body towards its path's tangent (from the step
before to the step after) instead of the direction of the step that reached it;
``agent_heading="chord"`` towards the chord of its path from ``agent_chord_frac`` of its
length behind its centre to as far ahead (a body whose front and rear stay on the path).
"""

from __future__ import annotations

import argparse
import io
import json
import math
import os
import sys
from pathlib import Path

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from envs.planners import PredictionPlannerParams, _travel_dirs  # noqa: E402
from sim.conventions import wrap_angle  # noqa: E402

_DEFAULT = PredictionPlannerParams()
HORIZON = _DEFAULT.horizon_steps
"""Steps scored (the planner's ``horizon_steps``: 2.5 s at 10 Hz)."""
EVERY = 5
"""Window start every this many steps (2 Hz, the replanning rate)."""
LONG_M = 6.0
"""Vehicles at least this long count as long (buses, trucks)."""
TURN_RAD = math.radians(20.0)
"""A window is turning when the heading changes by more than this over it."""
MOVING_MPS = 0.5
"""Windows start only where the vehicle moves at least this fast."""
_R = _DEFAULT.agent_turn_radius_m


def _label(text: str, r: float, rear: float, heading: str, chord: float) -> str:
    """``text``, marked where it is the planner's default."""
    d = _DEFAULT
    same = (r, rear, heading) == (d.agent_turn_radius_m, d.agent_rear_axle_frac, d.agent_heading)
    if same and (heading != "chord" or chord == d.agent_chord_frac):
        return f"{text} (the default)"
    return text


_SETTINGS = (
    ("faces its direction of travel", 0.0, 0.0, "step", 0.0),
    (f"turn radius {_R:g} m, towards each step's direction", _R, 0.0, "step", 0.0),
    *(
        (f"turn radius {_R:g} m, rear axle {f:g}", _R, f, "step", 0.0)
        for f in (0.2, 0.25, 0.3, 0.4, 0.45)
    ),
    ("faces its path's tangent", 0.0, 0.0, "tangent", 0.0),
    (f"turn radius {_R:g} m, towards the path's tangent", _R, 0.0, "tangent", 0.0),
    ("faces the chord from L/4 behind to L/4 ahead", 0.0, 0.0, "chord", 0.25),
    *(
        (f"turn radius {_R:g} m, towards the chord of +-{f:g} L", _R, 0.0, "chord", f)
        for f in (0.2, 0.25, 0.3)
    ),
)
SETTINGS = tuple((_label(*s), *s[1:]) for s in _SETTINGS)
"""(label, ``agent_turn_radius_m``, ``agent_rear_axle_frac``, ``agent_heading``,
``agent_chord_frac``) scored."""


def record(scenario: str, seconds: float, seed: int) -> tuple[dict, dict]:
    """SUMO's traffic at 10 Hz: per vehicle ``(steps, xy (n, 2), yaw (n,), speed (n,))``
    (rows in time order; gaps where it was absent) and ``id -> (length, vulnerable,
    width)``."""
    from envs.scenario_source import resolve_scenario
    from envs.traffic import VULNERABLE
    from sim.runner import SumoSimulation

    files = resolve_scenario(scenario)
    tracks: dict[str, list] = {}
    static: dict[str, tuple[float, bool]] = {}
    with SumoSimulation(files.sumocfg, seed=seed, extra_args=("--end", "1e7")) as sim:
        sim.fast_forward(60.0)
        for st in sim.known_agents().values():
            static[st.agent_id] = (st.size_m[0], st.agent_class in VULNERABLE, st.size_m[1])
        for step in range(int(round(seconds * 10))):
            f = sim.step()
            for st in f.departed:
                static[st.agent_id] = (st.size_m[0], st.agent_class in VULNERABLE, st.size_m[1])
            for i, vid in enumerate(f.ids):
                tracks.setdefault(vid, []).append(
                    (step, f.xyz_m[i, 0], f.xyz_m[i, 1], f.yaw_rad[i], f.speed_mps[i])
                )
    out = {}
    for vid, rows in tracks.items():
        a = np.array(rows, np.float64)
        out[vid] = (a[:, 0].astype(np.int64), a[:, 1:3], a[:, 3], a[:, 4])
    return out, static


def windows(tracks: dict, static: dict) -> dict[str, np.ndarray]:
    """Every scored window: centre now ``pos0 (n, 2)``, heading now ``yaw0 (n,)``, true
    centres ``fut (n, T, 2)`` and headings ``yaw (n, T)`` after it, ``length (n,)`` and
    ``width (n,)``."""
    keys = ("pos0", "yaw0", "fut", "yaw", "length", "width")
    cols: dict[str, list] = {k: [] for k in keys}
    for vid, (steps, xy, yaw, speed) in tracks.items():
        length, vulnerable, width = static.get(vid, (0.0, True, 0.0))
        if vulnerable or length <= 0.0:
            continue
        for s in range(0, len(steps) - HORIZON, EVERY):
            if steps[s + HORIZON] - steps[s] != HORIZON or speed[s] < MOVING_MPS:
                continue  # absent somewhere in the window, or standing now
            cols["pos0"].append(xy[s])
            cols["yaw0"].append(yaw[s])
            cols["fut"].append(xy[s + 1 : s + 1 + HORIZON])
            cols["yaw"].append(yaw[s + 1 : s + 1 + HORIZON])
            cols["length"].append(length)
            cols["width"].append(width)
    return {k: np.array(v, np.float64) for k, v in cols.items()}


def model_headings(
    w: dict[str, np.ndarray],
    turn_radius_m: float,
    rear_frac: float,
    heading: str = "step",
    chord_frac: float = 0.0,
) -> np.ndarray:
    """``(n, T)`` the planner's body headings (rad) along each window's true centres
    (as the planner turns a vehicle's body: ``"chord"`` with the tangent behind it)."""
    n = len(w["length"])
    h0 = np.stack([np.cos(w["yaw0"]), np.sin(w["yaw0"])], -1)
    dirs = _travel_dirs(
        w["fut"][:, None],
        w["pos0"],
        h0,
        np.full(n, turn_radius_m),
        rear_frac * w["length"],
        heading in ("tangent", "chord"),
        (chord_frac if heading == "chord" else 0.0) * w["length"],
    )[:, 0]  # (n, T, 2)
    return np.arctan2(dirs[..., 1], dirs[..., 0])


def end_errors(w: dict[str, np.ndarray], headings: np.ndarray) -> np.ndarray:
    """``(n,)`` the largest distance (m) over each window between a body end with
    ``headings`` and with SUMO's: ``L / 2 * |sin(heading error)|``."""
    err = wrap_angle(headings - w["yaw"])
    return (0.5 * w["length"][:, None] * np.abs(np.sin(err))).max(axis=1)


PLOTTED = (
    ("each step's direction", "step", "tab:red"),
    ("the path's tangent (the default)", "tangent", "tab:blue"),
    ("the chord of +-L/4", "chord", "tab:green"),
)
"""Body headings drawn by :func:`plot` (label, ``agent_heading``, colour), each with the
default turn radius."""


def plot(w: dict[str, np.ndarray], groups: dict[str, np.ndarray], png: str) -> None:
    """One typical window of each turning group: the one whose chord error is nearest the
    group's median chord error. SUMO's bodies (gray) and each model's outlines after
    0.5 s, 1.5 s and the whole window, along the true centres (black)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from scenarios.atomic import atomic_write_bytes

    names = [g for g in ("cars, turning", "long vehicles, turning") if groups[g].any()]
    if not names:
        return
    heads = {h: model_headings(w, _R, 0.0, h, 0.25) for _, h, _ in PLOTTED}
    err = {h: end_errors(w, y) for h, y in heads.items()}
    fig, axes = plt.subplots(1, len(names), figsize=(6.0 * len(names), 5.5), squeeze=False)

    def box(ax, c, yaw, length, width, **kw):
        u = np.array([math.cos(yaw), math.sin(yaw)])
        v = np.array([-u[1], u[0]])
        pts = [c + sl * 0.5 * length * u + sw * 0.5 * width * v
               for sl, sw in ((1, 1), (1, -1), (-1, -1), (-1, 1), (1, 1))]  # fmt: skip
        pts = np.array(pts)
        if kw.pop("fill", False):
            ax.fill(pts[:, 0], pts[:, 1], **kw)
        else:
            ax.plot(pts[:, 0], pts[:, 1], **kw)

    for ax, g in zip(axes[0], names, strict=True):
        idx = np.flatnonzero(groups[g])
        e = err["chord"][idx]
        i = int(idx[np.argmin(np.abs(e - np.median(e)))])
        length, width = w["length"][i], max(w["width"][i], 1.0)
        path = np.vstack([w["pos0"][i][None], w["fut"][i]])
        for t in (4, HORIZON // 2 + 1, HORIZON - 1):
            box(ax, w["fut"][i][t], w["yaw"][i][t], length, width, fill=True, color="0.85")
            for _, h, colour in PLOTTED:
                box(ax, w["fut"][i][t], heads[h][i][t], length, width, color=colour, lw=1.4)
        ax.plot(path[:, 0], path[:, 1], "k-", lw=1.0)
        ax.set_aspect("equal")
        ax.set_title(
            f"{g}: a {length:.1f} m vehicle; its largest body-end error (m): "
            + ", ".join(f"{h} {err[h][i]:.2f}" for _, h, _ in PLOTTED),
            fontsize=8,
        )
        ax.set_xticks([])
        ax.set_yticks([])
    handles = [plt.Rectangle((0, 0), 1, 1, color="0.85", label="SUMO's body")]
    handles += [plt.Line2D([], [], color=c, label=f"towards {lab}") for lab, _, c in PLOTTED]
    fig.legend(handles=handles, loc="lower center", ncol=len(handles), fontsize=8)
    fig.suptitle(
        f"Body headings along SUMO's true centres (black) after 0.5 s, 1.5 s and {HORIZON / 10:g} s,"
        f" turn radius {_R:g} m",
        fontsize=10,
    )
    fig.tight_layout(rect=(0, 0.06, 1, 0.95))
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    atomic_write_bytes(png, buf.getvalue())


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenarios", default="urban-4way-signal,priority-4way")
    ap.add_argument("--seconds", type=float, default=500.0)
    ap.add_argument("--seeds", default="0,1,2,3", help="SUMO seeds, one recording each.")
    ap.add_argument("--json", default=None)
    ap.add_argument("--plot", default=None, help="PNG: a typical turning car and long vehicle.")
    args = ap.parse_args(argv)
    if args.seconds < HORIZON / 10.0:
        ap.error(f"--seconds must be at least {HORIZON / 10.0:g} (one window)")
    from scenarios.atomic import atomic_write_text

    scenarios = [s for s in args.scenarios.split(",") if s]
    try:
        seeds = [int(x) for x in args.seeds.split(",") if x.strip()]
    except ValueError:
        ap.error(f"--seeds {args.seeds!r}: expected integers separated by commas")
    if not scenarios or not seeds:
        ap.error("--scenarios and --seeds need at least one each")
    parts = []
    for sc in scenarios:
        for seed in seeds:
            print(f"recording {sc}, seed {seed} ({args.seconds:g} s)...", flush=True)
            parts.append(windows(*record(sc, args.seconds, seed)))
    w = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    if len(w["length"]) == 0:
        print("no moving vehicle to score", file=sys.stderr)
        return 1
    turn = np.abs(wrap_angle(w["yaw"][:, -1] - w["yaw0"]))
    groups = {
        "cars, turning": (w["length"] < LONG_M) & (turn > TURN_RAD),
        "cars, not turning": (w["length"] < LONG_M) & (turn <= TURN_RAD),
        "long vehicles, turning": (w["length"] >= LONG_M) & (turn > TURN_RAD),
        "long vehicles, not turning": (w["length"] >= LONG_M) & (turn <= TURN_RAD),
    }
    rows = []
    for label, r, frac, heading, chord in SETTINGS:
        e = end_errors(w, model_headings(w, r, frac, heading, chord))
        row = {
            "setting": label,
            "agent_turn_radius_m": r,
            "agent_rear_axle_frac": frac,
            "agent_heading": heading,
            "agent_chord_frac": chord,
        }
        for g, mask in groups.items():
            x = e[mask]
            row[g] = {
                "windows": int(mask.sum()),
                "median_m": float(np.median(x)) if len(x) else None,
                "p95_m": float(np.percentile(x, 95)) if len(x) else None,
            }
        rows.append(row)
        print(
            f"{label:52s} "
            + "  ".join(
                f"{g}: {row[g]['median_m'] or 0:.2f}/{row[g]['p95_m'] or 0:.2f} m" for g in groups
            ),
            flush=True,
        )
    if args.plot:
        plot(w, groups, args.plot)
    if args.json:
        setup = {
            "scenarios": scenarios,
            "seconds": args.seconds,
            "seeds": seeds,
            "horizon_steps": HORIZON,
            "every_steps": EVERY,
            "long_m": LONG_M,
            "turn_deg": math.degrees(TURN_RAD),
        }
        atomic_write_text(args.json, json.dumps({"setup": setup, "rows": rows}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
