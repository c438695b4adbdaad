"""Fill the result tables of README.md and docs/*.md from bench/results/*.json.

Every number in the README and in docs/results.md is written by this script, so a
figure appears once, in its JSON, and the pages cannot disagree with it. A Markdown
file asks for a table with a pair of marker comments::

    <!-- BEGIN results:closed_loop -->
    (this script writes the table here; edits between the markers are overwritten)
    <!-- END results:closed_loop -->

and the script replaces what lies between them with ``RENDERERS["closed_loop"]()``.
A marker with a name that is not registered is an error that lists the known names.

Usage::

    python bench/make_docs.py            # rewrite README.md and docs/*.md (make docs)
    python bench/make_docs.py --check    # exit 1 and show the diff if they are stale
    python bench/make_docs.py --list     # the registered tables and their JSON files

Adding a table (a new checkpoint's evaluation, a closed-loop planner, a speed figure):

1. Write the JSON under ``bench/results/`` with the command that makes it (``drogon-sim
   evaluate --json``, ``closed-loop --json``, ``bench --json`` ...).
2. Add one function here that reads it with :func:`load` and returns Markdown, and
   register it under a name with ``@renderer("name", "file.json", ...)``. Format figures
   with the helpers below (:func:`num`, :func:`pct`, :func:`pair`, :func:`md_table`);
   :func:`eval_table` already renders any ``drogon-sim evaluate --json`` file and
   :func:`suite_rows` any ``closed-loop --json`` file.
3. Put the two marker comments where the table belongs (README.md or a docs/ page),
   run ``make docs`` and commit the JSON, the script and the pages together.
   ``tests/bench/test_make_docs.py`` fails while the committed pages are stale.

Renderers only format: no figure is computed from anything but its JSON, and the
text around a table says where the JSON comes from instead of repeating its numbers.
"""

from __future__ import annotations

import argparse
import difflib
import json
import re
import sys
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from functools import cache
from pathlib import Path

from app.bench.table import format_number

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "bench" / "results"
PAGES = ("README.md", "docs/*.md")
HELDOUT_FILE = "heldout_drogon.json"
"""``drogon-sim evaluate --json`` of the shipped and the earlier checkpoint on data/heldout30."""
"""Markdown files (globs relative to the repository root) that may hold markers."""

MARKER = re.compile(
    r"(?P<begin><!-- BEGIN results:(?P<name>[\w-]+) -->\n)(?P<body>.*?)(?P<end><!-- END results:(?P=name) -->)",
    re.DOTALL,
)


# ----------------------------------------------------------------------------- registry


@dataclass(frozen=True)
class Renderer:
    """A registered table: its function and the JSON files it reads.

    Attributes:
        name: the marker name, ``<!-- BEGIN results:NAME -->``.
        sources: JSON files under bench/results that the table is made from.
        fn: returns the table as Markdown (a trailing newline is added).
    """

    name: str
    sources: tuple[str, ...]
    fn: Callable[[], str]

    def __call__(self) -> str:
        return self.fn().rstrip("\n") + "\n"


RENDERERS: dict[str, Renderer] = {}
"""Marker name -> renderer; extend with :func:`renderer`."""


def renderer(name: str, *sources: str) -> Callable[[Callable[[], str]], Callable[[], str]]:
    """Register ``fn`` as the table ``name``, made from ``sources`` (bench/results files)."""

    def register(fn: Callable[[], str]) -> Callable[[], str]:
        if name in RENDERERS:
            raise ValueError(f"table {name!r} is registered twice")
        RENDERERS[name] = Renderer(name, sources, fn)
        return fn

    return register


@cache
def load(name: str) -> dict:
    """``bench/results/<name>`` parsed (a missing file is an error naming it)."""
    path = RESULTS / name
    if not path.is_file():
        raise FileNotFoundError(f"{path} does not exist; the table that reads it cannot be made")
    return json.loads(path.read_text())


# ----------------------------------------------------------------------------- formatting


def num(x: float | None, digits: int | None = None) -> str:
    """A figure: ``digits`` decimals, or as many as it deserves (12,345 / 123 / 12.3 / 1.23)."""
    if x is None:
        return "-"
    if digits is not None:
        return f"{x:,.{digits}f}"
    return format_number(x)


def pct(x: float | None, digits: int = 1) -> str:
    """A fraction as a percentage: 0.055 -> ``5.5%``."""
    return "-" if x is None else f"{100.0 * x:.{digits}f}%"


def pair(a: float, b: float, digits: int = 2) -> str:
    """Two figures as ``a / b`` (ADE / FDE)."""
    return f"{a:.{digits}f} / {b:.{digits}f}"


def md_table(header: Sequence[str], rows: Iterable[Sequence[str]], align: str = "") -> str:
    """A Markdown table; ``align`` is one letter per column, ``l`` or ``r`` (default l)."""
    align = align or "l" * len(header)
    sep = ["---:" if a == "r" else "---" for a in align]
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join(sep) + "|"]
    for row in rows:
        cells = [str(c).replace("|", "\\|").replace("\n", " ") for c in row]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


# ----------------------------------------------------------------------------- shared tables

HORIZONS_S = ("1.0", "2.0", "3.0", "4.0")


def eval_table(results: dict, table: str | None = None, map_column: bool = True) -> str:
    """ADE / FDE per horizon, intention accuracy and mAP of ``drogon-sim evaluate --json``.

    Args:
        results: label -> metrics, as the evaluate JSON holds them.
        table: ``single`` or ``multi`` to keep the rows of that table only; None for all.
        map_column: add the intention mAP column.
    """
    header = ["method"] + [f"ADE / FDE {h} s" for h in HORIZONS_S] + ["intention acc."]
    header += ["intention mAP"] if map_column else []
    rows = []
    for label, r in results.items():
        if table is not None and table not in r["tables"]:
            continue
        row = [label] + [pair(r["ade_m"][h], r["fde_m"][h]) for h in HORIZONS_S]
        row.append(pct(r["intention_accuracy"]))
        row += [pct(r["intention_map"])] if map_column else []
        rows.append(row)
    return md_table(header, rows, "l" + "r" * (len(header) - 1))


PREDICTOR_ORDER = {"none": 0, "const-vel": 1, "drogon": 2, "oracle": 3}


def suite_rows(*files: str, key: str = "table") -> list[dict]:
    """The rows of ``closed-loop --json`` files together, blind planner first, by predictor."""
    return sorted((row for f in files for row in load(f)[key]), key=suite_order)


def suite_order(r: dict) -> tuple:
    """Blind planner first, then by predictor (and scenario)."""
    return (r["planner"] != "idm", PREDICTOR_ORDER.get(r["predictor"], 9), r.get("scenario", ""))


def frames_of(row: dict) -> str:
    """What a suite row's predictor read (``frames``; results from before it was
    recorded say so for a BEV predictor)."""
    if "frames" in row:
        return row["frames"]
    from envs.oracle import OraclePredictor
    from envs.predictors import ConstVelEnvPredictor, NoPredictor

    fixed = {c.name: c.frames for c in (NoPredictor, ConstVelEnvPredictor, OraclePredictor)}
    return fixed.get(row["predictor"], "not recorded")


def suite_table(rows: list[dict], by_scenario: bool = False) -> str:
    """Closed-loop metrics, one row per (planner, predictor[, scenario])."""
    header = ["planner", "predictor", "frames"] + (["scenario"] if by_scenario else [])
    header += ["episodes", "collision", "at-fault", "progress", "completed"]
    header += ["time to goal s", "min TTC s (median)", "comfort", "score"]
    body = []
    for r in rows:
        cells = [r["planner"], r["predictor"], frames_of(r)]
        cells += [r["scenario"]] if by_scenario else []
        cells += [f"{r['episodes']:.0f}", pct(r["collision"]), pct(r["at_fault_collision"])]
        cells += [num(r["route_progress"], 2), pct(r["route_completion"])]
        cells += [num(r.get("time_to_goal_s"), 1), num(r["min_ttc_s"], 2), pct(r["comfort"])]
        cells.append(num(r["score"], 3))
        body.append(cells)
    return md_table(header, body, "l" * (len(header) - 9) + "r" * 9)


# ----------------------------------------------------------------------------- the tables


STANDING_WORDS = {
    "const-vel": "handed over to Const-Vel",
    "model": "as the model predicts them",
    "snap": "with their drifting samples stilled",
}
LANES_WORDS = {
    "keep": "samples kept to their lane unless they change it",
    "model": "samples as drawn",
}
EXITS_WORDS = {
    "lane": "samples leaving by an arm their lane does not lead to dropped",
    "model": "",
}


def loop_settings_words(d: dict) -> str:
    """The DROGON adapter's loop settings of a suite (``predictor_settings["drogon"]``) in
    words; a suite run before ``lanes`` or ``exits`` existed drew its samples as the model
    did."""
    lanes, exits = d.get("lanes", "model"), d.get("exits", "model")
    words = [
        f"standing agents {STANDING_WORDS.get(d['standing'], d['standing'])}",
        LANES_WORDS.get(lanes, lanes),
        EXITS_WORDS.get(exits, exits),
    ]
    return ", ".join(w for w in words if w)


CONFIRM_SEEDS = (20, 21, 22, 23, 24)
"""Suite seeds no setting was picked or judged on (``bench/confirm_seeds.sh``)."""
CONFIRM_FILES = tuple(f"closed_loop_confirm_seed{s}.json" for s in CONFIRM_SEEDS)


def pooled_rows(*files: str) -> list[dict]:
    """Each (planner, predictor) pair's episodes of ``closed-loop --json`` files on different
    seeds, pooled (``envs.suite.summarize``), in :func:`suite_order`. The files must hold
    the same pairs, run with the same settings but the seed
    (``envs.suite.config_differences``) and the same predictor settings."""
    from envs.suite import MERGE_MUST_MATCH, config_differences, summarize

    keys = tuple(k for k in MERGE_MUST_MATCH if k != "seed")
    results = [load(f) for f in files]
    first = results[0]
    for f, r in zip(files[1:], results[1:], strict=True):
        pairs = {(x["planner"], x["predictor"]) for x in r["table"]}
        if pairs != {(x["planner"], x["predictor"]) for x in first["table"]}:
            raise ValueError(f"{f} holds other (planner, predictor) pairs than {files[0]}")
        a, b = first["config"], r["config"]
        bad = [k for k, _, _ in config_differences(a, b, keys)]
        if a.get("predictor_settings") != b.get("predictor_settings"):
            bad.append("predictor_settings")
        if bad:
            raise ValueError(f"{f} was run with other settings than {files[0]}: {bad}")
    return sorted(summarize([row for r in results for row in r["rows"]]), key=suite_order)


@renderer("headline", HELDOUT_FILE, *CONFIRM_FILES)
def headline() -> str:
    """Open loop (the held-out test set) beside closed loop (the confirmation seeds, pooled),
    per predictor."""
    ev = load(HELDOUT_FILE)
    closed = {r["predictor"]: r for r in pooled_rows(*CONFIRM_FILES)}
    lines = [
        ("IDM planner, no prediction", None, "none"),
        ("Const-Vel", "Const-Vel", "const-vel"),
        ("DROGON, single-modal (shipped)", "DROGON", None),
        ("DROGON-Prob-20 (shipped)", "DROGON-Prob-20", "drogon"),
        ("Oracle (true futures)", None, "oracle"),
    ]
    body = []
    for label, ev_key, pred in lines:
        r, c = ev.get(ev_key) if ev_key else None, closed.get(pred) if pred else None
        body.append(
            [
                label,
                pair(r["ade_m"]["4.0"], r["fde_m"]["4.0"]) if r else "-",
                pct(r["intention_accuracy"]) if r else "-",
                pct(c["collision"]) if c else "-",
                pct(c["at_fault_collision"]) if c else "-",
                pct(c["route_completion"]) if c else "-",
                pct(c["comfort"]) if c else "-",
                num(c["driving_score"], 3) if c and "driving_score" in c else "-",
            ]
        )
    header = ["predictor", "ADE / FDE 4 s (m)", "intention acc.", "collision", "at fault"]
    header += ["completed", "comfortable", "driving score"]
    c = load(CONFIRM_FILES[0])["config"]
    n = next(iter(ev.values()))["num_agents"]["4.0"]
    episodes = int(next(iter(closed.values()))["episodes"])
    seeds = ", ".join(str(s) for s in CONFIRM_SEEDS)
    caption = (
        f"\n\nOpen loop: {n:,} agents of the held-out test set (24 sampled intersections and the "
        f"six presets, never trained on); Prob-20 is the best of 20. Closed loop: the "
        f"prediction-aware planner (IDM for the first row), {episodes:,} seeded episodes per "
        f"row: {c['episodes']} on each of {' and '.join(f'`{x}`' for x in c['scenarios'])} "
        f"for each of the suite seeds {seeds} (no setting of the planner or of DROGON in the "
        f"loop was picked or judged on them), replanning at {c['replan_hz']:g} Hz with all "
        f"K = {c['num_samples']} weighted samples; driving score in the CARLA Leaderboard's form."
    )
    d = c.get("predictor_settings", {}).get("drogon")
    if d:  # open loop samples with the paper's prior; the loop with the adapter's settings
        caption += (
            f" DROGON in the loop: latent scale {d['latent_scale']:g} (open loop: 1, the "
            f"paper's), {loop_settings_words(d)}."
        )
    return md_table(header, body, "lrrrrrrr") + caption


@renderer("closed_loop_confirm", *CONFIRM_FILES)
def closed_loop_confirm() -> str:
    """Planners x predictors on the confirmation seeds, each pair's episodes pooled."""
    seeds = ", ".join(str(s) for s in CONFIRM_SEEDS)
    return suite_table(pooled_rows(*CONFIRM_FILES)) + (
        f"\n\nSuite seeds {seeds} pooled (`bench/confirm_seeds.sh`); no setting was picked "
        "or judged on them."
    )


@renderer("closed_loop_confirm_paired", "closed_loop_confirm_paired.json")
def closed_loop_confirm_paired() -> str:
    """``drogon-sim compare``: DROGON against Const-Vel on the confirmation seeds."""
    return paired_table(
        "closed_loop_confirm_paired.json",
        seeds_note=", no setting picked or judged on them",
    )


def dataset_table(name: str) -> str:
    """``drogon-sim stats --json`` of one dataset as a two-column table."""
    s = load(name)
    classes = ", ".join(
        f"{k} {v:,}" for k, v in sorted(s["tracks_per_class"].items(), key=lambda kv: -kv[1])
    )
    d = s["track_duration_s"]
    zones = " / ".join(f"{v:,}" for _, v in sorted(s["zone_labels"].items()))
    rows = [
        (
            "Scenarios / intersections / episodes",
            f"{s['scenarios']} / {s['intersections']} / {s['episodes']}",
        ),
        (f"Frames ({s['sampling_rate_hz']:.0f} Hz)", f"{s['frames']:,}"),
        ("Tracks", f"{s['tracks']:,}: {classes}"),
        (
            "Track duration mean / median / max",
            f"{d['mean']:.1f} / {d['median']:.1f} / {d['max']:.1f} s",
        ),
        ("Samples (scene windows)", f"{s['samples']:,}"),
        ("Agent samples", f"{s['agent_samples']:,}"),
        ("Zone labels 0 / 1 / 2 / 3 / 4 (ego-relative)", zones),
        (
            "Collisions / conflicts (PET < 2 s) / near misses (gap < 1 m)",
            f"{s['collisions']} / {s['conflicts']} / {s['near_misses']}",
        ),
    ]
    return md_table(["", ""], rows)


@renderer("dataset", "stats_synth48.json")
def dataset() -> str:
    """``drogon-sim stats --json`` of the earlier (v1) training dataset."""
    return dataset_table("stats_synth48.json")


@renderer("dataset_synth150", "stats_synth150.json")
def dataset_synth150() -> str:
    """``drogon-sim stats --json`` of the HID-scale training dataset."""
    return dataset_table("stats_synth150.json")


@renderer("dataset_heldout30", "stats_heldout30.json")
def dataset_heldout30() -> str:
    """``drogon-sim stats --json`` of the held-out test set."""
    return dataset_table("stats_heldout30.json")


@renderer("open_loop_single", "ablation_small.json")
def open_loop_single() -> str:
    """Single-modal table of the shipped checkpoint and the ablations."""
    return eval_table(load("ablation_small.json"), "single")


@renderer("open_loop_multi", "ablation_small.json")
def open_loop_multi() -> str:
    """Best-of-20 table of the shipped checkpoint and the ablations."""
    return eval_table(load("ablation_small.json"), "multi")


@renderer("finetune", "finetune_compare.json")
def finetune() -> str:
    """Finetune vs scratch vs zero-shot on a held-out junction family."""
    return eval_table(load("finetune_compare.json")["results"], map_column=False)


@renderer("finetune_runs", "finetune_compare.json")
def finetune_runs() -> str:
    """The runs behind :func:`finetune`: data, start, frozen stages, steps, samples, lr."""
    rows = []
    for label, r in load("finetune_compare.json")["runs"].items():
        data = r["data"].replace(str(ROOT) + "/", "")
        if r["exclude_controls"]:
            data += " minus " + ", ".join(r["exclude_controls"])
        start = Path(r["init_from"]).name if r["init_from"] else "random"
        frozen = ", ".join(r["frozen"]) or "-"
        rows.append(
            [
                label,
                data,
                start,
                frozen,
                f"{r['step']:,}",
                f"{r['train_samples']:,}",
                f"{r['lr']:g}",
            ]
        )
    header = ["run", "trained on", "start", "frozen", "steps", "train samples", "peak lr"]
    return md_table(header, rows, "llllrrr")


PAPER_ETHUCY_AVG_M = (0.41, 0.65)
"""DROGON's ETH/UCY average minADE / minFDE (m, best-of-20) as Choi et al. (CoRL 2020) report it."""


@renderer("ethucy", "ethucy_drogon_e.json")
def ethucy() -> str:
    """DROGON-E vs Const-Vel per left-out ETH/UCY scene (minADE / minFDE), the paper's average."""
    e = load("ethucy_drogon_e.json")
    names = list(e["columns"])
    by_scene = [{r["scene"]: r for r in e["columns"][n]} for n in names]
    rows = []
    for scene in by_scene[0]:
        cells = [scene] + [pair(col[scene]["ade_m"], col[scene]["fde_m"]) for col in by_scene]
        cells.append(f"{by_scene[0][scene]['num_peds']:,}")
        rows.append(cells)
    rows.append(["average in the paper (DROGON)", pair(*PAPER_ETHUCY_AVG_M)] + ["-"] * len(names))
    return md_table(["scene", *names, "pedestrians"], rows, "l" + "r" * (len(names) + 1))


ETHUCY_SAMPLING = {
    "ethucy_finetuned_sampling.json": "ethucy_sampling.json",
    "ethucy_finetuned_long.json": "ethucy_sampling_long.json",
}
"""Each evaluation with picked sampling settings -> the validation sweep that picked them
(``bench/sampling_sweep.py``, the same checkpoints)."""

SAMPLING_KEYS = ("goal_temperature", "latent_scale")


def _fold_steps(sweep_file: str) -> str:
    steps = set(load(sweep_file)["steps"].values())
    return f"{steps.pop():,} steps" if len(steps) == 1 else "mixed steps"


@renderer(
    "ethucy_pretrain",
    "ethucy_drogon_e.json",
    "ethucy_finetuned.json",
    *ETHUCY_SAMPLING,
    *ETHUCY_SAMPLING.values(),
)
def ethucy_pretrain() -> str:
    """Each ETH/UCY fold trained from scratch and from DROGON-E pretrained on synthetic
    pedestrians, the same steps; the pretrained folds with the sampling settings picked on
    the validation splits, and trained three times as long; minADE / minFDE of the best
    of 20 (m)."""
    scratch, tuned = load("ethucy_drogon_e.json"), load("ethucy_finetuned.json")
    col = next(n for n in scratch["columns"] if n.startswith("DROGON"))
    cols = [
        (f"{col}, from scratch", scratch["columns"][col]),
        (f"{col}, pretrained on synthetic pedestrians", tuned["columns"][col]),
    ]
    for ev_file, sweep_file in ETHUCY_SAMPLING.items():
        ev, sweep = load(ev_file), load(sweep_file)
        if ev["checkpoints"] != sweep["checkpoints"]:
            raise ValueError(f"{ev_file} scores other checkpoints than {sweep_file} swept")
        used = {key: ev.get(key, 1.0) for key in SAMPLING_KEYS}
        if used != sweep["picked"]:
            raise ValueError(f"{ev_file} was evaluated with {used}, {sweep_file} picked "
                             f"{sweep['picked']}")  # fmt: skip
        name = next(n for n in ev["columns"] if n.startswith("DROGON"))
        cols.append((f"{name}, pretrained, {_fold_steps(sweep_file)}", ev["columns"][name]))
    cols.append(("Const-Vel", scratch["columns"]["Const-Vel"]))
    by = [{r["scene"]: r for r in rows} for _, rows in cols]
    rows = [[scene] + [pair(x[scene]["ade_m"], x[scene]["fde_m"]) for x in by] for scene in by[0]]
    rows.append(
        ["average in the paper (DROGON)", pair(*PAPER_ETHUCY_AVG_M)] + ["-"] * (len(cols) - 1)
    )
    return md_table(["scene", *(n for n, _ in cols)], rows, "l" + "r" * len(cols))


@renderer("ethucy_sampling", *ETHUCY_SAMPLING.values())
def ethucy_sampling() -> str:
    """``bench/sampling_sweep.py``: the mean over the folds of each fold's validation
    minFDE, per goal temperature (rows) and latent scale (columns), the picked setting in
    bold; for each set of fold checkpoints."""
    rows, scales, sweep = [], [], {}
    for sweep_file in ETHUCY_SAMPLING.values():
        sweep = load(sweep_file)
        grid = {(c["goal_temperature"], c["latent_scale"]): c["mean_fde_m"] for c in sweep["grid"]}
        temps = sorted({t for t, _ in grid})
        these = sorted({s for _, s in grid})
        if scales and these != scales:
            raise ValueError(f"{sweep_file} sweeps latent scales {these}, the others {scales}")
        scales = these
        picked = tuple(sweep["picked"][k] for k in SAMPLING_KEYS)
        for t in temps:
            cells = []
            for sc in scales:
                v = grid.get((t, sc))
                cell = "-" if v is None else f"{v:.3f}"
                cells.append(f"**{cell}**" if (t, sc) == picked else cell)
            label = f"{t:g}" + (" (the paper's allotment)" if t == 1.0 else "")
            rows.append([_fold_steps(sweep_file), label, *cells])
    header = ["folds trained", "goal temperature T", *(
        f"s = {sc:g}" + (" (the prior)" if sc == 1.0 else "") for sc in scales
    )]  # fmt: skip
    folds = [r["fold"] for r in sweep["grid"][0]["folds"]]
    return md_table(header, rows, "ll" + "r" * len(scales)) + (
        f"\n\nMean over the folds ({', '.join(folds)}) of the best-of-{sweep['k']} minFDE (m) "
        f"of each fold's checkpoint on that fold's validation windows (every "
        f"{sweep['every']}th), z seed {sweep['seed']}; each fold's own figures are in the "
        "JSON."
    )


def _mean_spread(cell: dict, digits: int = 2) -> str:
    """``mean ± spread`` of an ablation cell (spread = half the range over seeds)."""
    return f"{cell['mean']:.{digits}f} ± {cell['spread']:.{digits}f}"


@renderer("ablation_seeds", "ablation_seeds.json")
def ablation_seeds() -> str:
    """The ablations at today's settings: mean ± half the range over seeds, held-out set."""
    res = load("ablation_seeds.json")
    k = res["setup"]["k"]
    kinds = (("single", "single-modal"), (f"best{k}", f"Best-{k}"), (f"prob{k}", f"Prob-{k}"))
    cv = res["const_vel"]
    rows = [
        ["Const-Vel", "single-modal"]
        + [pair(cv["ade_m"][h], cv["fde_m"][h]) for h in HORIZONS_S]
        + ["-"]
    ]
    for entry in res["variants"].values():
        for kind, label in kinds:
            row = entry["rows"].get(kind)
            if row is None:
                continue
            cells = [
                f"{_mean_spread(row['ade_m'][h])} / {_mean_spread(row['fde_m'][h])}"
                for h in HORIZONS_S
            ]
            acc = row.get("intention_accuracy")
            acc_cell = (
                "-" if acc is None else f"{100 * acc['mean']:.1f} ± {100 * acc['spread']:.1f}%"
            )
            rows.append([entry["title"], label, *cells, acc_cell])
    header = ["variant", "rows", *(f"ADE / FDE {h} s" for h in HORIZONS_S), "intention acc."]
    return md_table(header, rows, "ll" + "r" * (len(HORIZONS_S) + 1))


@renderer("ablation_orderings", "ablation_seeds.json")
def ablation_orderings() -> str:
    """Which of the paper's orderings hold, by the means and with the spreads apart."""
    res = load("ablation_seeds.json")
    k = res["setup"]["k"]
    kinds = {"single": "", f"best{k}": f"-Best-{k}", f"prob{k}": f"-Prob-{k}"}

    def name(ref: str) -> str:  # "drogon/best20" -> "DROGON-Best-20"
        variant, kind = ref.split("/")
        return res["variants"][variant]["title"] + kinds[kind]

    yes = lambda b: "yes" if b else "no"  # noqa: E731
    rows = [
        [o["ordering"], yes(o["holds_by_means"]), yes(o["holds_apart"])]
        + [
            "; ".join(
                f"{name(p['lower'])} < {name(p['higher'])}: {yes(p['by_means'])}"
                + (" (apart)" if p["apart"] else "")
                for p in o["pairs"]
            )
        ]
        for o in res["orderings"]
    ]
    setup = res["setup"]
    table = md_table(
        ["ordering (FDE at 4 s)", "holds by the means", "holds with the spreads apart", "pairs"],
        rows,
        "lll" + "l",
    )
    return (
        table + f"\n\n{len(setup['seeds'])} seeds per variant, {num(setup['steps'])} steps each "
        f"({setup['train_minutes']} min of training in all), {num(setup['agents_last_horizon'])} "
        f"held-out agents at 4 s (every {setup['every']}th scene of {setup['heldout']})."
    )


SWEEP_COLUMNS = (
    "episodes",
    "collision",
    "at-fault",
    "completed",
    "comfortable",
    "blocking /ep",
    "score",
)
"""The metric columns of the planner-parameter sweeps (:func:`sweep_cells`)."""


def sweep_cells(r: dict) -> list[str]:
    """One suite table row's :data:`SWEEP_COLUMNS` cells."""
    return [
        str(int(r["episodes"])),
        pct(r["collision"]),
        pct(r["at_fault_collision"]),
        pct(r["route_completion"]),
        pct(r["comfort"]),
        num(r["junction_blocking"], 3),
        num(r["score"], 3),
    ]


def sweep_table(name: str, params: tuple[str, ...], labels: dict[str, str]) -> str:
    """A ``bench/planner_sweep.py`` JSON as a table: one row per grid point and predictor,
    the swept parameters first (the point of the planner's defaults marked), then
    :data:`SWEEP_COLUMNS`."""
    from envs.planners import PredictionPlannerParams

    res = load(name)
    setup, defaults = res["setup"], PredictionPlannerParams()
    rows = []
    for point in res["points"]:
        for pred in setup["predictors"]:
            cells = []
            for k in params:
                v = point["params"][k]
                text = (
                    f"{v:g} m"
                    if k.endswith("_m")
                    else (f"{v:g}" if isinstance(v, float) else str(v))
                )
                cells.append(text)
            if all(point["params"][k] == getattr(defaults, k) for k in params):
                cells[-1] += " (default)"
            rows.append([*cells, pred, *sweep_cells(point["rows"][pred])])
    fixed = ", ".join(f"{k} = {v}" for k, v in setup["fixed"].items())
    header = [*(labels.get(k, k) for k in params), "predictor", *SWEEP_COLUMNS]
    return md_table(header, rows, "l" * (len(params) + 1) + "r" * len(SWEEP_COLUMNS)) + (
        f"\n\nSuite seed {setup['seed']} (the 200-episode suite uses seed 0), "
        f"{setup['episodes_per_scenario']} episodes on each of {', '.join(setup['scenarios'])}, "
        f"K = {setup['samples']}, {setup['time_limit_s']:g} s limit"
        + (f"; {fixed}" if fixed else "")
        + "; every other planner setting at its default."
    )


@renderer("closed_loop_risk_sweep", "closed_loop_risk_sweep.json")
def closed_loop_risk_sweep() -> str:
    """The prediction-aware planner's ``max_risk`` swept (``bench/planner_sweep.py``)."""
    return sweep_table("closed_loop_risk_sweep.json", ("max_risk",), {})


@renderer("closed_loop_body_margin", "closed_loop_body_margin.json")
def closed_loop_body_margin() -> str:
    """The risk test's body model and safety margin swept (``bench/planner_sweep.py``)."""
    return sweep_table(
        "closed_loop_body_margin.json",
        ("body", "safety_margin_m"),
        {"body": "body model", "safety_margin_m": "safety margin"},
    )


def _in_loop_table(res: dict, pairs, near: bool = False) -> str:
    """``bench/in_loop_accuracy.py`` results as a table: a row per ``(prediction, group)``
    of ``pairs`` that has figures at 2 and 4 s (``near``: with the weight near the truth)."""
    setup = res["setup"]
    rows = []
    for name, g in pairs:
        by = res["summary"][name]
        a, b = by.get(f"{g}@2s"), by.get(f"{g}@4s")
        if a is None or b is None:
            continue
        rows.append(
            [
                name,
                g,
                num(a["n"]),
                f"{a['fde_top_m']:.2f} / {a['fde_expected_m']:.2f} / {a['fde_min_m']:.2f}",
                f"{b['fde_top_m']:.2f} / {b['fde_expected_m']:.2f} / {b['fde_min_m']:.2f}",
                *([pct(b["weight_near"])] if near else []),
                pct(b["weight_far"]),
            ]
        )
    header = [
        "prediction",
        "agents",
        "predictions at 2 s",
        "FDE 2 s: top / expected / best (m)",
        "FDE 4 s: top / expected / best (m)",
        *([f"weight within {setup['near_m']:g} m at 4 s"] if near else []),
        f"weight > {setup['far_m']:g} m off at 4 s",
    ]
    return md_table(header, rows, "ll" + "r" * (len(header) - 2))


@renderer("in_loop_accuracy", "in_loop_accuracy.json")
def in_loop_accuracy() -> str:
    """Predictions scored inside the closed loop: what the planner got, DROGON's own output
    before the hand-over, Const-Vel; per group of agents, at 2 and 4 s."""
    res = load("in_loop_accuracy.json")
    groups = ("all", "standing", "moving, in grid", "moving, leaves grid")
    setup = res["setup"]
    return _in_loop_table(res, [(name, g) for name in res["summary"] for g in groups]) + (
        f"\n\n{setup['episodes_per_scenario']} episodes on each of "
        f"{', '.join(setup['scenarios'])} (suite seed {setup['seed']}), the prediction-aware "
        f"planner driving on `drogon` ({setup['frames']} frames, K = {setup['samples']}); "
        f"top: the most likely sample; expected: weight-averaged over the samples; best: of K. "
        f"Standing: below {setup['standing_mps']} m/s when predicted."
    )


@renderer("in_loop_accuracy_through", "in_loop_accuracy_through.json")
def in_loop_accuracy_through() -> str:
    """``bench/in_loop_accuracy.py --lanes through``: what the planner got (``lanes="keep"``)
    against the same model output with ``lanes="through"``, on the same states, for the
    moving agents in the grid and those inside the junction, at 2 and 4 s."""
    res = load("in_loop_accuracy_through.json")
    setup = res["setup"]
    variant = f"drogon (lanes={setup['lanes_variant']})"
    pairs = [
        (name, g)
        for g in ("moving, in grid", "moving, in the junction")
        for name in ("const-vel", "drogon", variant)
    ]
    return _in_loop_table(res, pairs, near=True) + (
        f"\n\n{setup['episodes_per_scenario']} episodes on each of "
        f"{', '.join(setup['scenarios'])} (suite seed {setup['seed']}), driven on `drogon` "
        f'at the adapter\'s defaults (`lanes="keep"`); `{variant}`: the same model output '
        f"on the same states with that lane prior. In the junction: on an internal edge "
        f"when predicted."
    )


HOLD_BACK_FILES = ("closed_loop_hold_back.json", "closed_loop_hold_back_model.json")
"""``bench/hold_back.py`` at the defaults, and with DROGON's ``standing="model"``."""


@renderer("closed_loop_hold_back", *HOLD_BACK_FILES)
def closed_loop_hold_back() -> str:
    """``bench/hold_back.py``: seconds per episode the prediction-aware planner was held
    back by each predictor, by the kind of agent that did it; over all episodes and over
    the episodes the predictor lost (timed out where another arrived). DROGON at the
    adapter's default, then with ``standing="model"`` (each against Const-Vel)."""
    res, model = (load(f) for f in HOLD_BACK_FILES)
    setup = res["setup"]
    own = ("predictor_kwargs", "predictor_settings")  # the two replays' predictor options
    if {k: v for k, v in model["setup"].items() if k not in own} != {
        k: v for k, v in setup.items() if k not in own
    }:
        raise ValueError(f"{HOLD_BACK_FILES[1]} replayed other episodes than {HOLD_BACK_FILES[0]}")
    options = model["setup"].get("predictor_kwargs", {}).get("drogon", {})
    labelled = list(res["summary"].items())
    if "drogon" in model["summary"]:
        label = f"drogon, {', '.join(f'{k}: {v}' for k, v in options.items())}"
        labelled.append((label, model["summary"]["drogon"]))
    kinds = None
    rows = []
    for label, r in labelled:
        kinds = list(r["held_s_per_episode_by_kind"])
        rows.append(
            [
                label,
                "all",
                f"{r['episodes']:,}",
                f"{r['arrived']:,}",
                f"{r['held_s_per_episode']:.2f}",
            ]
            + [f"{r['held_s_per_episode_by_kind'][k]:.2f}" for k in kinds]
        )
        n = r["timed_out_where_another_arrived"]
        rows.append(
            [label, "timed out where another arrived", f"{n:,}", "0", f"{r['held_s_in_those']:.2f}"]
            + [f"{r['held_s_in_those_by_kind'][k]:.2f}" for k in kinds]
        )
    keys = {k for eps in res["episodes"].values() for k in eps}
    scen = sorted({k.rsplit("/", 1)[0] for k in keys})
    header = ["prediction", "episodes", "n", "arrived", "held back (s per episode)"] + [
        f"by {k} agents" for k in (kinds or [])
    ]
    return md_table(header, rows, "llrrr" + "r" * len(kinds or [])) + (
        f"\n\n{', '.join(scen)}, suite seed {setup['seed']}, K = {setup['samples']}, "
        f"{setup['time_limit_s']:g} s time limit (the suite's episodes). Held back: a decision at "
        "which the planner commanded less than IDM allowed because the profile it wanted was "
        "over `max_risk`, charged to the agent with the largest weight of hitting samples. "
        "*Timed out where another arrived*: against the other predictor of the same file "
        "(Const-Vel)."
    )


STANDING_RUNS = (
    "closed_loop_drogon_latent1.json",
    "closed_loop_drogon_model.json",
    "closed_loop_drogon_snap.json",
)
"""DROGON's suite row at latent scale 1 with ``standing="const-vel"``, ``"model"`` and
``"snap"`` (the suite has the default: ``const-vel`` at the loop's latent scale)."""


@renderer("closed_loop_standing", "closed_loop_suite.json", *STANDING_RUNS)
def closed_loop_standing() -> str:
    """DROGON's standing agents handed over to Const-Vel (the default), as the model
    predicts them, and with their drifting samples stilled, at latent scale 1 (the setting
    they were compared at), beside the default (the suite's row) and Const-Vel; the same
    episodes and settings."""
    from envs.suite import settings_differences

    suite = load("closed_loop_suite.json")
    keys = ("episodes", "seed", "replan_hz", "num_samples", "horizon_steps", "env", "scenarios")
    ps = suite["config"]["planner_settings"]["prediction"]
    for f, standing in zip(STANDING_RUNS, ("const-vel", "model", "snap"), strict=True):
        other = load(f)
        same = all(suite["config"][k] == other["config"][k] for k in keys)
        drove_with = other["config"]["planner_settings"]["prediction"]
        if not same or settings_differences("prediction", ps, drove_with):
            raise ValueError(f"{f} ran other episodes or settings than the suite")
        drove = other["config"].get("predictor_settings", {}).get("drogon")
        label = (1.0, "model", standing, "model")  # what the row's label says it drove with
        if drove is not None and label != (
            drove["latent_scale"],
            drove["lanes"],
            drove["standing"],
            drove.get("exits", "model"),
        ):
            raise ValueError(
                f"{f}: its row is labelled latent scale 1, samples as drawn, standing={standing!r}"
            )
    pick = {r["predictor"]: r for r in suite["table"] if r["planner"] == "prediction"}
    latent1, model, snap = (load(f)["table"][0] for f in STANDING_RUNS)
    d = suite["config"]["predictor_settings"]["drogon"]  # what the suite's row drove with
    rows = [
        ("Const-Vel", pick["const-vel"]),
        (
            f"DROGON, the default: {loop_settings_words(d)}, latent scale {d['latent_scale']:g}",
            pick["drogon"],
        ),
        (
            "DROGON, latent scale 1, samples as drawn: standing agents handed over to Const-Vel (`const-vel`)",
            latent1,
        ),
        (
            "DROGON, latent scale 1, samples as drawn: standing agents as the model predicts them (`model`)",
            model,
        ),
        (
            "DROGON, latent scale 1, samples as drawn: standing agents' drifting samples stilled (`snap`)",
            snap,
        ),
    ]
    return md_table(
        ["prediction", *SWEEP_COLUMNS], [[n, *sweep_cells(r)] for n, r in rows], "l" + "r" * 7
    )


def paired_table(name: str, arms: str | None = None, seeds_note: str = "") -> str:
    """A ``drogon-sim compare --json`` result as its table and a caption; ``arms`` names A
    and B (default: the arms as the comparison labels them)."""
    from envs.compare import markdown

    d = load(name)
    seeds = ", ".join(str(s) for s in d["suite_seeds"])
    arms = arms or f"A = `{d['a']}`, B = `{d['b']}`"
    return (
        f"{markdown(d)}\n\n{arms}: {d['pairs']:,} paired episodes of "
        + ", ".join(d["scenarios"])
        + f" (suite seeds {seeds}{seeds_note}); interval: stratified bootstrap over pairs, "
        + f"{d['resamples']:,} draws; McNemar: exact, on the discordant pairs."
    )


ADAPTER_PICKS = {
    "standing": ('`standing="model"`', '`standing="const-vel"`'),
    "latent": ("`latent_scale=1` (the prior)", "`latent_scale=0.5`"),
    "lanes": ('`lanes="model"`', '`lanes="keep"`'),
    "exits": ('`exits="model"`', '`exits="lane"`'),
    "lane_exits": ('`exits="model"`', '`exits="lane"`'),
    "through": ('`lanes="keep"`', '`lanes="through"`'),
}
"""``closed_loop_<key>_pick``: ``drogon-sim compare`` of two settings of the DROGON adapter
in the loop on the tuning seeds (A's setting, B's setting)."""


def _register_pick(
    key: str,
    a: str,
    b: str,
    of: str,
    name: str | None = None,
    seeds_note: str = ", not the suite's",
    where: str = "on the tuning seeds",
) -> None:
    """Register ``closed_loop_<key>_pick`` (or ``name``): ``drogon-sim compare`` of
    settings A and B of the planner (``of="planner"``: DROGON's file and Const-Vel's
    ``_cv`` file) or of the DROGON adapter (``of="drogon"``: DROGON's file alone)."""
    name = name or f"closed_loop_{key}_pick"
    if of == "planner":  # (file, heading, arms), one per predictor
        files = tuple(
            (f, f"**{who}**\n\n", f"{who}'s predictions. A = the planner with {a}, B = with {b}")
            for f, who in ((f"{name}.json", "DROGON"), (f"{name}_cv.json", "Const-Vel"))
        )
    else:
        files = ((f"{name}.json", "", f"A = DROGON with {a}, B = with {b}"),)

    def render() -> str:
        return "\n\n".join(h + paired_table(f, arms, seeds_note) for f, h, arms in files)

    whose = "the planner's" if of == "planner" else "DROGON's"
    render.__doc__ = f"``drogon-sim compare`` of {whose} {key} setting {where}" + (
        ", with DROGON's predictions and with Const-Vel's." if of == "planner" else "."
    )
    renderer(name, *(f for f, _, _ in files))(render)


for _key, (_a, _b) in ADAPTER_PICKS.items():
    _register_pick(_key, _a, _b, "drogon")


PLANNER_PICKS = {
    "turn": (
        "`agent_turn_radius_m=0` (each body faces each step's direction of travel)",
        "`agent_turn_radius_m=4`",
    ),
    "entry": ("`emergency_before_entry=False`", "`emergency_before_entry=True`"),
    "touch": ("`touch_tiebreak_inside=False`", "`touch_tiebreak_inside=True`"),
    "rear": (
        "`agent_rear_axle_frac=0` (no rear axle)",
        "`agent_rear_axle_frac=0.25` (a rear axle a quarter of the length behind the centre)",
    ),
    "tangent": (
        '`agent_heading="step"` (the default then)',
        '`agent_heading="tangent"` (bodies turn towards their path\'s tangent)',
    ),
    "ebe": (
        "`emergency_before_entry=False` (the default)",
        "`emergency_before_entry=True`",
    ),
    "chord": (
        '`agent_heading="tangent"` (the default)',
        '`agent_heading="chord"` (vehicles face the chord of their path from L/4 behind to'
        " L/4 ahead)",
    ),
}
"""``closed_loop_<key>_pick`` (DROGON's predictions) and ``closed_loop_<key>_pick_cv``
(Const-Vel's): ``drogon-sim compare`` of two settings of the prediction-aware planner on
the tuning seeds (A's setting, B's setting)."""


for _key, (_a, _b) in PLANNER_PICKS.items():
    _register_pick(_key, _a, _b, "planner")

JUDGED = (
    ("rear", "planner", ", none of which the setting was found or picked on"),
    ("tangent", "planner", ", none of which the setting was found or picked on"),
    ("ebe", "planner", ", none of which the setting was picked on"),
    ("lane_exits", "drogon", ", none of which the setting was picked on"),
)
"""``closed_loop_<key>_held_out``: settings judged on the suite's seeds after their pick
(key, whose setting, the seeds' note)."""
for _key, _of, _note in JUDGED:
    _register_pick(
        _key,
        *(PLANNER_PICKS if _of == "planner" else ADAPTER_PICKS)[_key],
        _of,
        name=f"closed_loop_{_key}_held_out",
        seeds_note=_note,
        where="on the suite's seeds",
    )


@renderer("closed_loop_rear_paired", "closed_loop_rear_paired.json")
def closed_loop_rear_paired() -> str:
    """``drogon-sim compare``: DROGON against Const-Vel episode by episode over the suite's
    five seeds, the planner with ``agent_rear_axle_frac=0.25``."""
    return paired_table(
        "closed_loop_rear_paired.json",
        "A = Const-Vel, B = DROGON, the planner with `agent_rear_axle_frac=0.25`",
    )


@renderer("closed_loop_ebe_paired", "closed_loop_ebe_paired.json")
def closed_loop_ebe_paired() -> str:
    """``drogon-sim compare``: DROGON against Const-Vel episode by episode over the suite's
    seven seeds, the planner with ``emergency_before_entry=True``, by seed."""
    pooled = paired_table(
        "closed_loop_ebe_paired.json",
        "A = Const-Vel, B = DROGON, the planner with `emergency_before_entry=True`",
    )
    d = load("closed_loop_ebe_paired.json")
    rows = []
    for seed, m in sorted(d["by_seed"].items(), key=lambda kv: int(kv[0])):
        cells = [seed, f"{m['collision']['pairs']:,}"]
        for k in ("collision", "at_fault_collision", "route_completion", "comfort"):
            x = m[k]
            n = x["pairs"]
            cells.append(
                f"{round(x['a'] * n):,} / {round(x['b'] * n):,} ({x['only_a']} A only, "
                f"{x['only_b']} B only)"
            )
        rows.append(cells)
    header = ["suite seed", "pairs", "collisions A / B", "at fault A / B", "routes A / B",
              "comfortable A / B"]  # fmt: skip
    return pooled + "\n\nBy suite seed (episodes):\n\n" + md_table(header, rows)


@renderer("closed_loop_paired", "closed_loop_paired.json")
def closed_loop_paired() -> str:
    """``drogon-sim compare``: DROGON against Const-Vel episode by episode, pooled over
    the suite seeds of the comparison (B - A, 95 % bootstrap interval, p-value)."""
    return paired_table("closed_loop_paired.json")


@renderer("closed_loop_paired_held_out", "closed_loop_paired_held_out.json")
def closed_loop_paired_held_out() -> str:
    """``drogon-sim compare``: DROGON against Const-Vel on the suite seeds no loop setting
    was picked on."""
    return paired_table(
        "closed_loop_paired_held_out.json", seeds_note=", no setting picked on them"
    )


@renderer("closed_loop_paired_fresh", "closed_loop_paired_fresh.json")
def closed_loop_paired_fresh() -> str:
    """``drogon-sim compare``: DROGON against Const-Vel on the suite seeds run after every
    default was fixed, on which none was found or picked."""
    return paired_table(
        "closed_loop_paired_fresh.json",
        seeds_note=", run after every default was fixed; none was found or picked on them",
    )


@renderer("closed_loop", "closed_loop_suite.json")
def closed_loop() -> str:
    """Planners x predictors, both presets together."""
    return suite_table(suite_rows("closed_loop_suite.json"))


@renderer("closed_loop_by_scenario", "closed_loop_suite.json")
def closed_loop_by_scenario() -> str:
    """Planners x predictors per preset."""
    rows = suite_rows("closed_loop_suite.json", key="by_scenario")
    return suite_table(rows, by_scenario=True)


@renderer("closed_loop_setup", "closed_loop_suite.json")
def closed_loop_setup() -> str:
    """The suites' settings (they must agree, or the rows are not comparable)."""
    keys = ("episodes", "seed", "replan_hz", "num_samples", "horizon_steps", "env", "scenarios")
    configs = [{k: load(f)["config"][k] for k in keys} for f in ("closed_loop_suite.json",)]
    if any(c != configs[0] for c in configs):
        raise ValueError(f"the closed-loop suites ran with different settings: {configs}")
    c = configs[0]
    rows = [
        ("presets", ", ".join(c["scenarios"])),
        ("episodes per preset (same seeds for every pair)", f"{c['episodes']} (seed {c['seed']})"),
        ("episode time limit", f"{c['env'].get('time_limit_s', '-')} s"),
        (
            "replanning",
            f"{c['replan_hz']:g} Hz, K = {c['num_samples']} samples, {c['horizon_steps']} steps ahead",
        ),
    ]
    pp = load("closed_loop_suite.json")["config"]["planner_settings"]["prediction"]
    rows.append(
        (
            "prediction-aware planner",
            f"bodies: {pp['body']}, safety margin {pp['safety_margin_m']:g} m, "
            f"max_risk {pp['max_risk']:g}, {pp['horizon_steps'] * pp['dt_s']:g} s of candidates",
        )
    )
    return md_table(["setting", "value"], rows)


@renderer("bench", "bench.json")
def bench() -> str:
    """``drogon-sim bench --json``: every benchmark in one run, with its goal."""
    b = load("bench.json")
    rows = []
    for r in b["rows"]:
        unit = f" {r['unit']}" if r["unit"] else ""
        value = "-" if r["value"] is None else num(r["value"]) + unit
        if r["baseline_value"] is not None:
            baseline = f"{num(r['baseline_value'])}{unit} ({r['baseline']})"
        else:
            baseline = r["baseline"] or "-"
        ratio = "-" if r["ratio"] is None else f"{r['ratio']:.2f}x"
        met = {True: "met", False: "missed", None: "-"}[r["met"]]
        rows.append([r["bench"], r["measures"], value, baseline, ratio, r["goal"] or "-", met])
    m = b["machine"]
    header = [
        "benchmark",
        "what it measures",
        "value (median)",
        "baseline (same run)",
        "ratio",
        "goal",
        "met",
    ]
    when: dict[str, list[str]] = {}
    for name, t in b.get("created_by_bench", dict.fromkeys(b["wall_s"], b["created"])).items():
        when.setdefault(t, []).append(name)
    created = (
        b["created"]
        if len(when) == 1
        else "; ".join(f"{', '.join(names)} {t}" for t, names in sorted(when.items()))
    )
    caption = (
        f"\n\n`drogon-sim bench` ({b['sizes']} sizes), {created}: {m['cpu']}, {m['cores']} cores, "
        f"Python {m['python']}, torch {m['torch']}; {num(b['total_wall_s'])} s in all. Ratio: value / "
        "baseline, except for latency, where it is baseline / value (the speed-up)."
    )
    return md_table(header, rows, "llrlrll") + caption


ENV_TIME_CASES = {
    "idm": "IDM + Const-Vel, 10 Hz decisions",
    "prediction": "prediction-aware + Const-Vel, 10 Hz decisions",
    "idm_2hz": "IDM + Const-Vel, 2 Hz decisions",
    "runner": "SUMO + sim.runner alone, no env",
    "runner_traci": "SUMO + sim.runner alone, traci",
}


@renderer("bench_env_time", "bench.json")
def bench_env_time() -> str:
    """Where the env bench's wall time goes: inside SUMO's own step or not (bench.json details)."""
    from app.bench.registry import ENV_CASE_GOALS

    env = load("bench.json")["details"]["env"]
    hw = env["highway"]["sim_s_per_wall_s"]
    rows = []
    for key, label in ENV_TIME_CASES.items():
        r = env.get(key)
        if r is None or "sumo_share" not in r:
            continue
        per = 100.0 / r["sim_s_per_wall_s"]  # wall ms per 0.1 s simulated (one SUMO step)
        goal = ENV_CASE_GOALS.get(key)
        budget = f"{100.0 / (goal * hw):.2f} ({goal:g}x)" if goal else "-"
        rounds = " / ".join(num(x["sim_s_per_wall_s"]) for x in r.get("runs", ()))
        rows.append(
            [
                label,
                num(r["sim_s_per_wall_s"]),
                rounds or "-",
                f"{per:.2f}",
                f"{r['sumo_share'] * per:.2f} ({100 * r['sumo_share']:.0f} %)",
                f"{(1 - r['sumo_share']) * per:.2f}",
                budget,
            ]
        )
    header = [
        "case",
        "sim s/s",
        "each round (sim s/s)",
        "wall ms per 0.1 s simulated",
        "inside SUMO's step (ms)",
        "the rest (ms)",
        "the goal's budget (ms)",
    ]
    hw_rounds = " / ".join(num(x["sim_s_per_wall_s"]) for x in env["highway"].get("runs", ()))
    return md_table(header, rows, "lrrrrrr") + (
        f"\n\nThe same run as the env rows above (highway-env {num(hw)} sim s/s; each round "
        f"{hw_rounds}); medians over rounds, resets included. \"Inside SUMO's step\": the wall time of SUMO's "
        "`simulationStep` calls (`sim.runner.SumoSimulation.sumo_wall_s`; on traci the round "
        "trip to the SUMO process); the rest is the env, the planner and the runner's own "
        "Python. The goal's budget: the whole wall time per 0.1 s that the case's goal allows."
    )


@renderer("sumo_step_split", "sumo_step_split.json")
def sumo_step_split() -> str:
    """``bench/sumo_step_split.py``: SUMO's own step after a full env step and after the
    simulation step alone, interleaved within the same episodes."""
    d = load("sumo_step_split.json")
    rows = [
        [f"after a {k}", f"{r['steps']:,}", f"{r['median']:.3f}", f"{r['mean']:.3f}"]
        for k, r in d["sumo_step_ms"].items()
    ]
    su = d["setup"]
    return md_table(["SUMO's step", "steps", "median (ms)", "mean (ms)"], rows, "lrrr") + (
        f"\n\n{su['scenario']}, {su['episodes']} episodes (seed {su['seed']}), blocks of "
        f"{su['block']} steps of each kind in turn, the first of each block left out."
    )


@renderer("body_heading_fit", "body_heading_fit.json")
def body_heading_fit() -> str:
    """``bench/body_heading_fit.py``: the planner's body models along SUMO's true paths."""
    d = load("body_heading_fit.json")
    groups = [
        "cars, turning",
        "long vehicles, turning",
        "cars, not turning",
        "long vehicles, not turning",
    ]
    rows = []
    for r in d["rows"]:
        cells = [r["setting"]]
        for g in groups:
            x = r[g]
            cells.append(
                "-" if x["median_m"] is None else f"{x['median_m']:.2f} / {x['p95_m']:.2f}"
            )
        rows.append(cells)
    n = {g: d["rows"][0][g]["windows"] for g in groups}
    header = ["body heading", *(f"{g} ({n[g]:,})" for g in groups)]
    su = d["setup"]
    return md_table(header, rows, "lrrrr") + (
        f"\n\nSUMO's own traffic on {', '.join(su['scenarios'])} (SUMO seeds "
        f"{', '.join(map(str, su['seeds']))}, {su['seconds']:g} s each after a minute's warm-up); "
        f"every vehicle moving at the window's start, every {su['every_steps'] / 10:g} s, its true "
        f"centres over {su['horizon_steps'] / 10:g} s. Cell: median / 95th percentile over the "
        "windows (their number in the header) of the largest distance over the window between "
        "the body's end under the model and under SUMO's heading (half the length times the "
        f"sine of the heading error), in metres. Long: at least {su['long_m']:g} m; turning: the "
        f"heading changes by more than {su['turn_deg']:g} degrees over the window."
    )


@renderer("env_ab", "env_ab.json")
def env_ab() -> str:
    """``bench/env_ab.py``: the env step cost of a base revision and the tree, interleaved."""
    d = load("env_ab.json")
    rows = [
        [
            r["planner"],
            f"{r['base_ms_per_step']:.3f}",
            f"{r['tree_ms_per_step']:.3f}",
            f"{r['speedup']:.2f}x",
            f"{min(r['base_runs_ms']):.3f}-{max(r['base_runs_ms']):.3f}",
            f"{min(r['tree_runs_ms']):.3f}-{max(r['tree_runs_ms']):.3f}",
        ]
        for r in d["rows"]
    ]
    header = [
        "planner (+ Const-Vel at 2 Hz)",
        f"base `{d['base'][:7]}` (ms/step)",
        f"`{d['tree']}` (ms/step)",
        "speed-up",
        "base, range",
        "tree, range",
    ]
    return md_table(header, rows, "lrrrrr") + (
        f"\n\n{d['scenario']}, {d['steps']:,} env steps (10 Hz decisions) per run from a fixed "
        f"seed, resets included; CPU milliseconds per step, medians over {d['rounds']} rounds "
        "of the two trees in turn, each run in a fresh process."
    )


@renderer("bench_inference", "bench.json")
def bench_inference() -> str:
    """DROGON latency by agent count, Stage 1 shared vs the per-agent loop (bench.json details)."""
    threads = load("bench.json")["details"]["inference"]["threads"]
    rows = []
    for t, runs in sorted(threads.items()):
        for r in runs:
            rows.append(
                [
                    t,
                    str(r["agents"]),
                    num(r["shared_ms"], 1),
                    num(r["per_agent_loop_ms"], 1),
                    f"{r['speedup']:.1f}x",
                ]
            )
    header = ["threads", "agents", "Stage 1 shared (ms)", "per-agent loop (ms)", "speed-up"]
    return md_table(header, rows, "rrrrr")


@renderer("soak_env", "soak_env.json")
def soak_env() -> str:
    """``bench/soak_env.py``: resident memory over many closed-loop episodes."""
    s = load("soak_env.json")
    rows = [
        ("episodes / steps", f"{s['episodes']:,} / {s['steps']:,}"),
        ("wall time", f"{num(s['wall_s'])} s"),
        (
            f"RSS after {s['args']['burn_in']} burn-in episodes -> last",
            f"{s['rss_after_burn_in_mb']:.1f} -> {s['rss_last_mb']:.1f} MiB",
        ),
        ("RSS slope", f"{s['slope_mb_per_100_episodes']:.2f} MiB per 100 episodes"),
    ]
    return md_table(["closed-loop soak", f"`{s['args']['scenario']}`"], rows)


@renderer("soak_generate", "soak_generate.json")
def soak_generate() -> str:
    """``bench/soak_generate.py``: RSS and open files over many generated episodes."""
    s = load("soak_generate.json")
    rows = [
        ("episodes / frames / samples", f"{s['episodes']:,} / {s['frames']:,} / {s['samples']:,}"),
        ("wall time", f"{num(s['wall_s'])} s"),
        (
            "RSS after burn-in -> last",
            f"{s['rss_after_burn_in_mb']:.1f} -> {s['rss_last_mb']:.1f} MiB",
        ),
        ("RSS slope", f"{s['slope_mb_per_100_episodes']:.2f} MiB per 100 episodes"),
        (
            "open file descriptors after burn-in / last",
            f"{s['open_fds_after_burn_in']} / {s['open_fds_last']}",
        ),
    ]
    return md_table(["generation soak", ""], rows)


# ----------------------------------------------------------------------------- DROGON v2

HELDOUT = HELDOUT_FILE
"""``drogon-sim evaluate --json`` of the shipped and the earlier checkpoint on data/heldout30."""


@renderer("heldout_single", HELDOUT)
def heldout_single() -> str:
    """Single-modal table on the held-out test set (24 sampled intersections + 6 presets)."""
    return eval_table(load(HELDOUT), "single")


@renderer("heldout_multi", HELDOUT)
def heldout_multi() -> str:
    """Best-of-20 table on the held-out test set."""
    return eval_table(load(HELDOUT), "multi")


def breakdown(kind: str, horizon: str = "4.0", groups: Sequence[str] | None = None) -> str:
    """ADE / FDE at one horizon per ground-truth group (maneuver, class or zone)."""
    res = load(HELDOUT)
    first = next(iter(res.values()))["by"][kind]
    names = [g for g in (groups or first) if first.get(g, {}).get("num_agents", {}).get(horizon)]
    header = ["method"] + [f"{g} ({first[g]['num_agents'][horizon]:,})" for g in names]
    rows = []
    for label, r in res.items():
        cells = [label]
        for g in names:
            e = r["by"][kind].get(g)
            ok = e and e["ade_m"][horizon] is not None
            cells.append(pair(e["ade_m"][horizon], e["fde_m"][horizon]) if ok else "-")
        rows.append(cells)
    return md_table(header, rows, "l" + "r" * len(names))


@renderer("heldout_maneuver", HELDOUT)
def heldout_maneuver() -> str:
    """ADE / FDE at 4 s by ground-truth maneuver (agents per maneuver in brackets)."""
    return breakdown(
        "maneuver", groups=("straight", "left", "right", "starting", "stopping", "stationary")
    )


@renderer("heldout_hard", HELDOUT)
def heldout_hard() -> str:
    """The hard cases beside the overall figure: turning and starting agents, 4 s."""
    res = load(HELDOUT)
    header = ["method", "all agents", "left turn", "right turn", "starting from a stop"]
    rows = []
    for label, r in res.items():
        cells = [label, pair(r["ade_m"]["4.0"], r["fde_m"]["4.0"])]
        for g in ("left", "right", "starting"):
            e = r["by"]["maneuver"].get(g)
            cells.append(pair(e["ade_m"]["4.0"], e["fde_m"]["4.0"]) if e else "-")
        rows.append(cells)
    return md_table(header, rows, "lrrrr")


@renderer("heldout_class", HELDOUT)
def heldout_class() -> str:
    """ADE / FDE at 4 s by agent class."""
    return breakdown("class")


@renderer("heldout_zone", HELDOUT)
def heldout_zone() -> str:
    """ADE / FDE at 4 s by intention zone label (ego-relative)."""
    return breakdown("zone")


LATENT = "latent_heldout.json"
"""``drogon-sim latent --json`` of each checkpoint, merged: {label: report}."""


@renderer("latent", LATENT)
def latent() -> str:
    """Is the CVAE latent used? KL per dimension and the spread of 20 samples of one intention."""
    rows = []
    for label, r in load(LATENT).items():
        kl = r["kl_per_dim_nats"]
        rows.append(
            [
                label,
                f"{r['kl_total_nats']:.2f}",
                f"{min(kl):.2f} / {max(kl):.2f}",
                f"{r['active_dims']} of {len(kl)}",
                f"{r['spread_m']['2.0']:.2f} / {r['spread_m']['4.0']:.2f}",
                f"{r['best_of_k_gain']['4.0']:.3f}",
            ]
        )
    header = [
        "checkpoint",
        "KL total (nats)",
        "KL per dim min / max",
        "dims > 0.05 nats",
        "spread 2 s / 4 s (m)",
        "Best-20 / single FDE 4 s",
    ]
    return md_table(header, rows, "lrrrrr")


@renderer("interpolation", "heldout_interp_hermite.json", "heldout_interp_linear.json")
def interpolation() -> str:
    """ADE per horizon with the Hermite first segment (shipped) and with straight chords."""
    now, linear = load("heldout_interp_hermite.json"), load("heldout_interp_linear.json")
    rows = []
    for name in ("Const-Vel", "DROGON", "DROGON-Mean-20", "DROGON-Best-20", "DROGON-Prob-20"):
        for label, d in (("Hermite first segment", now), ("straight chords", linear)):
            if name == "Const-Vel" and d is linear:
                continue
            r = d[name]
            rows.append(
                [name, "-" if name == "Const-Vel" else label]
                + [num(r["ade_m"][h], 3) for h in ("1.0", "2.0", "3.0", "4.0")]
            )
    header = ["predictor", "t0 to first point", "ADE 1 s", "ADE 2 s", "ADE 3 s", "ADE 4 s"]
    return md_table(header, rows, "llrrrr") + (
        "\n\n`heldout_interp_hermite.json` and `heldout_interp_linear.json`: the same "
        "`drogon-sim evaluate` command and checkpoint, "
        "after and before the change."
    )


@renderer("training_run", "training_curve.json")
def training_run() -> str:
    """Where the shipped run stands: steps, best validation in-grid FDE@4s against Const-Vel's."""
    rows = []
    for run, c in load("training_curve.json").items():
        val, cv = c["val/fde_m_ingrid"], dict(c["val/cv_fde_m_ingrid"])
        best_step, best = min(val, key=lambda sv: sv[1])
        last_step = max(s for s, _ in c["train/total"])
        rows.append(
            [
                f"`{run}`",
                f"{last_step:,}",
                f"{best_step:,}",
                num(best, 2),
                num(cv[best_step], 2),
                f"{best / cv[best_step]:.2f}x",
                f"{c['train/lr'][-1][1]:.2g}",
            ]
        )
    header = ["run", "steps trained", "best at step", "val FDE@4s (m)", "Const-Vel (m)"]
    header += ["ratio", "lr now"]
    return md_table(header, rows, "lrrrrrr") + (
        "\n\nValidation: single-modal FDE at 4 s of the in-grid agents of the validation split, "
        "Const-Vel on the same agents (`drogon-sim curve RUN --json`)."
    )


@renderer("train_throughput", "bench_train.json")
def train_throughput() -> str:
    """``bench/bench_train.py``: training scenes/s with 1 and 2 torch threads (same run)."""
    b = load("bench_train.json")
    rows = [
        [t, num(r["scenes_per_s"], 2), num(r["agents_per_s"], 1), num(r["step_s"], 3)]
        for t, r in sorted(b["threads"].items())
    ]
    caption = (
        f"\n\n`{b['config']}`, batches of {b['batch_size']} scenes, median of {b['rounds']} "
        f"interleaved rounds of {b['steps_per_round']} steps; fastest: {b['fastest_threads']} thread(s)."
    )
    return md_table(["threads", "scenes/s", "agents/s", "s/step"], rows, "rrrr") + caption


@renderer("inference_decoders", "bench_inference_v2.json", "bench_inference_v1.json")
def inference_decoders() -> str:
    """``bench/bench_inference.py`` on the current and the earlier checkpoint, same machine."""
    rows = []
    for label, f in (
        ("current (offset + anchor)", "bench_inference_v2.json"),
        ("v1 (parabola)", "bench_inference_v1.json"),
    ):
        b = load(f)
        for r in b["rows"]:
            rows.append(
                [
                    label,
                    str(r["agents"]),
                    str(b["threads"]),
                    num(r["shared_ms"], 1),
                    num(r["shared_min_ms"], 1),
                    f"{r['speedup']:.1f}x",
                ]
            )
    header = ["checkpoint", "agents", "threads", "median (ms)", "fastest (ms)", "vs per-agent loop"]
    return md_table(header, rows, "lrrrrr") + f"\n\nK = {b['k']} samples per agent, Prob mode."


@renderer("closed_loop_planners", "closed_loop_planners.json")
def closed_loop_planners() -> str:
    """The reference planners over the three presets (``closed-loop --json``)."""
    rows = suite_rows("closed_loop_planners.json")
    header = ["planner", "predictor", "frames", "episodes", "collision", "at-fault"]
    header += [
        "completed",
        "comfortable",
        "red light",
        "stop sign",
        "blocking",
        "score",
        "driving score",
    ]
    body = []
    for r in rows:
        body.append(
            [
                r["planner"],
                r["predictor"],
                frames_of(r),
                f"{r['episodes']:.0f}",
                pct(r["collision"]),
                pct(r["at_fault_collision"]),
                pct(r["route_completion"]),
                pct(r["comfort"]),
                num(r.get("red_light"), 3),
                num(r.get("stop_sign"), 3),
                num(r.get("junction_blocking"), 3),
                num(r["score"], 3),
                num(r.get("driving_score"), 3),
            ]
        )
    return md_table(header, body, "lll" + "r" * 10) + (
        "\n\nInfractions are counts per episode ([closed_loop_metrics.md](closed_loop_metrics.md))."
    )


@renderer("closed_loop_planners_by_scenario", "closed_loop_planners.json")
def closed_loop_planners_by_scenario() -> str:
    """The reference planners per preset."""
    return suite_table(suite_rows("closed_loop_planners.json", key="by_scenario"), by_scenario=True)


@renderer("bev_gap_open_loop", "bev_gap.json")
def bev_gap_open_loop() -> str:
    """ADE / FDE of the shipped checkpoint per frame source, and the frames' agreement
    (``python bench/bev_gap.py --json``; the same tables as its ``--render``)."""
    if str(ROOT / "bench") not in sys.path:
        sys.path.insert(0, str(ROOT / "bench"))
    from bev_gap import markdown

    res = load("bev_gap.json")
    rows = []
    for src, by_row in res["gap"].items():
        worst = {name: c["worst_abs_rel"] for name, c in by_row.items()}
        rows.append(
            [src]
            + [f"{100 * worst[n]:.1f} %" if n in worst else "-" for n in GAP_ROWS]
            + ["yes" if all(c["within_goal"] for c in by_row.values()) else "no"]
        )
    header = ["frames", *(f"{n} worst" for n in GAP_ROWS), "all within 3 %"]
    summary = md_table(header, rows, "l" + "r" * len(GAP_ROWS) + "l")
    ckpt = (
        f"`{res.get('checkpoint', '-')}` (sha256 `{str(res.get('checkpoint_sha256', ''))[:16]}...`)"
    )
    return (
        f"Checkpoint {ckpt}. Worst relative change of ADE or FDE against dataset-lidar over "
        f"the horizons:\n\n{summary}\n\n" + markdown(res).rstrip("\n")
    )


GAP_ROWS = ("DROGON", "DROGON-Mean-20", "DROGON-Best-20", "DROGON-Prob-20")
"""The rows of the BEV-gap summary."""


@renderer("closed_loop_frames", "closed_loop_suite.json", "closed_loop_drogon_analytic.json")
def closed_loop_frames() -> str:
    """DROGON's suite row with each BEV frame source (the same 200 seeded episodes)."""
    rows = [
        r
        for f in ("closed_loop_suite.json", "closed_loop_drogon_analytic.json")
        for key in ("table", "by_scenario")
        for r in load(f)[key]
        if r["predictor"] == "drogon"
    ]
    rows = [{**r, "scenario": r.get("scenario", "both")} for r in rows]
    return suite_table(rows, by_scenario=True)


BEV_GAP_SUITES = ("bev_gap_closed_loop_lidar.json", "bev_gap_closed_loop_analytic.json")
"""``bench/bev_gap_suite.py --json`` once per frame source (same episodes and seeds)."""


@renderer("bev_gap_closed_loop", *BEV_GAP_SUITES)
def bev_gap_closed_loop() -> str:
    """The DROGON suite row once per frame source: both presets, then each, with 95 % CIs."""
    from envs.plots import wilson_interval

    def ci(rate: float, n: float) -> str:
        lo, hi = wilson_interval(rate * n, int(n))
        return f"{pct(rate)} ({100 * lo:.0f}%-{100 * hi:.0f}%)"

    header = ["frames", "planner + predictor", "scenario", "episodes", "collision (95 % CI)"]
    header += ["at-fault", "progress", "completed (95 % CI)", "time to goal s"]
    header += ["min TTC s (median)", "score"]
    body = []
    for f in BEV_GAP_SUITES:
        d = load(f)
        rows = [{**r, "scenario": "both"} for r in d["table"]] + d["by_scenario"]
        for r in rows:
            n = r["episodes"]
            body.append(
                [
                    d["frames"],
                    f"{r['planner']} + {r['predictor']}",
                    r["scenario"],
                    f"{n:.0f}",
                    ci(r["collision"], n),
                    pct(r["at_fault_collision"]),
                    num(r["route_progress"], 2),
                    ci(r["route_completion"], n),
                    num(r.get("time_to_goal_s"), 1),
                    num(r["min_ttc_s"], 2),
                    num(r["score"], 3),
                ]
            )
    return md_table(header, body, "lll" + "r" * 8)


# ----------------------------------------------------------------------------- filling pages


def pages(root: Path = ROOT) -> list[Path]:
    """The Markdown files that may hold markers, sorted."""
    return sorted({p for pattern in PAGES for p in root.glob(pattern)})


def fill(text: str, where: str = "") -> str:
    """``text`` with every marked block rewritten by its renderer."""

    def replace(m: re.Match) -> str:
        name = m["name"]
        if name not in RENDERERS:
            raise KeyError(
                f"{where}: unknown table {name!r} in a results marker; known: {sorted(RENDERERS)}"
            )
        return m["begin"] + RENDERERS[name]() + m["end"]

    begins = len(re.findall(r"<!-- BEGIN results:", text))
    out, n = MARKER.subn(replace, text)
    if n != begins:
        raise ValueError(f"{where}: {begins} BEGIN results markers but {n} matched END markers")
    return out


def stale(root: Path = ROOT) -> dict[Path, tuple[str, str]]:
    """Pages whose marked blocks differ from a fresh rendering: path -> (now, rendered)."""
    out = {}
    for path in pages(root):
        now = path.read_text()
        new = fill(now, str(path.relative_to(root)))
        if new != now:
            out[path] = (now, new)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument(
        "--check", action="store_true", help="exit 1 (with the diff) if a page is stale"
    )
    ap.add_argument("--list", action="store_true", help="list the registered tables")
    args = ap.parse_args(argv)
    if args.list:
        for r in RENDERERS.values():
            print(f"{r.name:26s} {', '.join(r.sources)}")
        return 0
    changed = stale()
    for path, (now, new) in changed.items():
        rel = str(path.relative_to(ROOT))
        if args.check:
            sys.stdout.writelines(
                difflib.unified_diff(
                    now.splitlines(True), new.splitlines(True), rel, rel + " (rendered)"
                )
            )
        else:
            path.write_text(new)
            print(f"wrote {rel}")
    if args.check and changed:
        print(
            f"\n{len(changed)} page(s) out of date with bench/results; run `make docs`",
            file=sys.stderr,
        )
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
