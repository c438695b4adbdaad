"""``drogon-sim closed-loop``: run planners x predictors over seeded scenario episodes."""

from __future__ import annotations

import json
import logging
from pathlib import Path

import click

from envs.bev import DEFAULT_FRAME_SOURCE, FRAME_SOURCES

log = logging.getLogger(__name__)


def _names(value: str, what: str) -> tuple[str, ...]:
    out = tuple(v.strip() for v in value.split(",") if v.strip())
    if not out:
        raise click.UsageError(f"--{what} needs at least one name")
    return out


def _drogon_kwargs(checkpoint: str | None, frames: str | None) -> dict:
    """``SuiteConfig.predictor_kwargs`` of ``--checkpoint`` and ``--frames``."""
    kw = {"checkpoint": checkpoint} if checkpoint else {}
    if frames:
        kw["bev"] = frames
    return {"drogon": kw} if kw else {}


def _env_overrides(env_config: str | None) -> dict:
    """``--env-config``'s JSON object, its keys checked against the env's config before
    any work (``{}`` if not given).

    Raises:
        click.UsageError: not valid JSON, not an object, or an unknown key (named).
    """
    from envs.config import ConfigError, IntersectionConfig

    try:
        env = json.loads(env_config) if env_config else {}
    except json.JSONDecodeError as exc:
        raise click.UsageError(f"--env-config is not valid JSON: {exc}") from None
    if not isinstance(env, dict):
        raise click.UsageError("--env-config must be a JSON object")
    try:
        IntersectionConfig.from_dict(env, where="--env-config")
    except ConfigError as exc:
        raise click.UsageError(str(exc)) from None
    return env


def _per_name_json(text: str | None, option: str, example: str) -> dict[str, dict]:
    """``option``'s JSON: an object of objects (per name, keyword arguments); ``{}`` if
    not given.

    Raises:
        click.UsageError: not valid JSON, or not an object of objects (naming ``option``
            and showing ``example``).
    """
    try:
        given = json.loads(text) if text else {}
    except json.JSONDecodeError as exc:
        raise click.UsageError(f"{option} is not valid JSON: {exc}") from None
    if not isinstance(given, dict) or not all(isinstance(v, dict) for v in given.values()):
        raise click.UsageError(f"{option} must be a JSON object of objects, e.g. '{example}'")
    return given


def _predictor_kwargs(
    predictor_config: str | None, checkpoint: str | None, frames: str | None
) -> dict:
    """``--predictor-config``, ``--checkpoint`` and ``--frames`` ->
    ``SuiteConfig.predictor_kwargs``, each configured predictor built once here so that a
    bad name or keyword fails before any episode."""
    from envs.predictors import ENV_PREDICTORS, make_env_predictor

    given = _per_name_json(
        predictor_config, "--predictor-config", '{"drogon": {"standing": "snap"}}'
    )
    out = {name: dict(kw) for name, kw in given.items()}
    for name, kw in _drogon_kwargs(checkpoint, frames).items():
        out[name] = {**out.get(name, {}), **kw}
    for name in given:
        if name not in ENV_PREDICTORS:
            raise click.UsageError(
                f"--predictor-config: unknown predictor {name!r}; known: {sorted(ENV_PREDICTORS)}"
            )
        try:
            make_env_predictor(name, **out[name])
        except (TypeError, ValueError) as exc:
            raise click.UsageError(f"--predictor-config: {name}: {exc}") from None
    return out


def _planner_kwargs(planner_config: str | None, policy_path: str | None) -> dict:
    """``--planner-config`` and ``--policy`` -> ``SuiteConfig.planner_kwargs``, each
    planner built once here so that a bad name or field fails before any episode."""
    from envs.planners import PLANNERS, make_planner

    given = _per_name_json(planner_config, "--planner-config", '{"prediction": {"max_risk": 0.2}}')
    out = {name: dict(kw) for name, kw in given.items()}
    for name, kw in out.items():
        if name not in PLANNERS:
            raise click.UsageError(
                f"--planner-config: unknown planner {name!r}; known: {sorted(PLANNERS)}"
            )
        if name != "policy":
            try:
                make_planner(name, **kw)
            except (TypeError, ValueError) as exc:
                raise click.UsageError(f"--planner-config: {exc}") from None
    if policy_path:
        out.setdefault("policy", {})["path"] = policy_path
    return out


@click.command("closed-loop")
@click.option(
    "--planner",
    "planners",
    default="idm,prediction",
    show_default=True,
    help="Planner name(s), comma-separated: idm, prediction, policy.",
)
@click.option(
    "--predictor",
    "predictors",
    default="const-vel",
    show_default=True,
    help="Predictor name(s), comma-separated: none, const-vel, oracle, drogon.",
)
@click.option(
    "--scenarios",
    default="urban-4way-signal",
    show_default=True,
    help="Comma-separated presets, random:SEED specs or scenario folders.",
)
@click.option(
    "--episodes",
    default=10,
    show_default=True,
    type=click.IntRange(1),
    help="Episodes per scenario.",
)
@click.option(
    "--seed",
    default=0,
    show_default=True,
    type=int,
    help="Suite seed (episode seeds derive from it).",
)
@click.option(
    "--workers",
    default=1,
    show_default=True,
    type=click.IntRange(1),
    help="Processes (one SUMO each).",
)
@click.option("--backend", type=click.Choice(["local", "ray"]), default="local", show_default=True)
@click.option(
    "--ray-address", default=None, help="Address of a running Ray cluster (default: start one)."
)
@click.option(
    "--replan-hz",
    default=2.0,
    show_default=True,
    type=float,
    help="Predictions per simulated second.",
)
@click.option(
    "--samples", "num_samples", default=6, show_default=True, type=click.IntRange(1), help="K."
)
@click.option(
    "--horizon-steps",
    default=40,
    show_default=True,
    type=click.IntRange(1, 100),
    help="T at 10 Hz.",
)
@click.option(
    "--checkpoint", default=None, help="DROGON checkpoint (default: checkpoints/drogon-small)."
)
@click.option(
    "--frames",
    "frame_source",
    default=None,
    type=click.Choice(FRAME_SOURCES),
    help=f"BEV frame source of DROGON's input (default: {DEFAULT_FRAME_SOURCE}, what it "
    "is trained on).",
)
@click.option(
    "--policy",
    "policy_path",
    default=None,
    help="Saved stable-baselines3 model for --planner policy.",
)
@click.option(
    "--env-config",
    default=None,
    help="JSON object of env config overrides, e.g. '{\"time_limit_s\": 40}'.",
)
@click.option(
    "--planner-config",
    default=None,
    help="JSON object: per planner name, parameter overrides by field name, e.g. "
    '\'{"prediction": {"max_risk": 0.2}}\' (envs.planners.PredictionPlannerParams, IdmParams).',
)
@click.option(
    "--predictor-config",
    default=None,
    help="JSON object: per predictor name, builder keyword arguments, e.g. "
    '\'{"drogon": {"standing": "snap"}}\' (envs.drogon_adapter.DrogonEnvPredictor).',
)
@click.option(
    "--json",
    "json_path",
    default=None,
    type=click.Path(dir_okay=False),
    help="Write all results here.",
)
@click.option(
    "--update",
    is_flag=True,
    help="With --json FILE that exists: replace only the (planner, predictor) pairs run "
    "now and keep the others (the settings must match).",
)
@click.option(
    "--video",
    "video_dir",
    default=None,
    type=click.Path(file_okay=False),
    help="Write episode videos here.",
)
@click.option(
    "--video-episodes",
    default=1,
    show_default=True,
    type=click.IntRange(0),
    help="Videos per pair.",
)
@click.option(
    "--egos",
    default=1,
    show_default=True,
    type=click.IntRange(1, 8),
    help="Egos on the road at once, each driven by its own copy of the planner "
    "(one row per ego; predictors none or const-vel).",
)
@click.option("--by-scenario", is_flag=True, help="Also print the table per scenario.")
@click.option(
    "--plot",
    "plot_path",
    default=None,
    type=click.Path(dir_okay=False),
    help="Draw collision rate (95 % CI), completion and score per pair into this PNG.",
)
def closed_loop(
    planners,
    predictors,
    scenarios,
    episodes,
    seed,
    workers,
    backend,
    ray_address,
    replan_hz,
    num_samples,
    horizon_steps,
    checkpoint,
    frame_source,
    policy_path,
    env_config,
    planner_config,
    predictor_config,
    json_path,
    update,
    video_dir,
    video_episodes,
    egos,
    by_scenario,
    plot_path,
) -> None:
    """Run a closed-loop suite and print the planners x predictors table (Markdown)."""
    from envs.config import ConfigError
    from envs.scenario_source import ScenarioNotFound
    from envs.suite import (
        SuiteConfig,
        SuiteError,
        markdown_table,
        merge_results,
        run_suite,
        write_json,
    )

    if update and not json_path:
        raise click.UsageError("--update needs --json FILE (the results to update)")
    previous = None
    if update and Path(json_path).exists():
        try:
            previous = json.loads(Path(json_path).read_text())
        except json.JSONDecodeError as exc:
            raise click.UsageError(f"--update: {json_path} is not valid JSON: {exc}") from None
    env = _env_overrides(env_config)
    try:
        planner_kwargs = _planner_kwargs(planner_config, policy_path)
        cfg = SuiteConfig(
            planners=_names(planners, "planner"),
            predictors=_names(predictors, "predictor"),
            scenarios=_names(scenarios, "scenarios"),
            episodes=episodes,
            seed=seed,
            replan_hz=replan_hz,
            num_samples=num_samples,
            horizon_steps=horizon_steps,
            env=env,
            predictor_kwargs=_predictor_kwargs(predictor_config, checkpoint, frame_source),
            planner_kwargs=planner_kwargs,
            video_dir=video_dir,
            video_episodes=video_episodes,
            egos=egos,
        )
    except (SuiteError, ConfigError) as exc:
        raise click.UsageError(str(exc)) from None
    from tqdm import tqdm

    bar = tqdm(total=0, desc="closed-loop", unit="ep")

    def progress(done: int, total: int) -> None:
        bar.total = total
        bar.update(1)

    try:
        result = run_suite(
            cfg, workers=workers, backend=backend, ray_address=ray_address, progress=progress
        )
    except (ScenarioNotFound, FileNotFoundError, SuiteError, KeyError, ValueError) as exc:
        raise click.ClickException(str(exc).strip("'\"")) from None
    finally:
        bar.close()
    if previous is not None:
        try:
            result = merge_results(previous, result)
        except SuiteError as exc:  # keep this run's results: they may have taken hours
            kept = write_json(result, Path(json_path).with_suffix(".not-merged.json"))
            raise click.ClickException(
                f"--update: {exc}; {json_path} is left as it was, this run's results are in {kept}"
            ) from None
    click.echo(markdown_table(result["table"]))
    if by_scenario:
        click.echo("")
        click.echo(markdown_table(result["by_scenario"], by_scenario=True))
    if plot_path:
        from envs.plots import plot_suite

        click.echo(f"plot: {plot_suite(result['table'], plot_path)}")
    if json_path:
        click.echo(f"results: {write_json(result, json_path)}")
    else:
        click.echo(
            json.dumps(
                {"table": result["table"], "wall_s": result["wall_s"]}, indent=1, default=str
            )
        )


@click.command("explain")
@click.option("--scenario", default="urban-4way-signal", show_default=True,
              help="One preset, random:SEED spec or scenario folder.")  # fmt: skip
@click.option("--episode", required=True, type=click.IntRange(0),
              help="The episode of the suite (0-based), as closed-loop numbers them.")  # fmt: skip
@click.option("--seed", default=0, show_default=True, type=int, help="Suite seed.")
@click.option(
    "--predictor",
    default="const-vel",
    show_default=True,
    help="One predictor: const-vel, oracle, drogon (or one registered).",
)
@click.option("--replan-hz", default=2.0, show_default=True, type=float)
@click.option(
    "--samples", "num_samples", default=6, show_default=True, type=click.IntRange(1), help="K."
)
@click.option("--horizon-steps", default=40, show_default=True, type=click.IntRange(1, 100))
@click.option("--checkpoint", default=None, help="DROGON checkpoint (as closed-loop).")
@click.option("--frames", "frame_source", default=None, type=click.Choice(FRAME_SOURCES))
@click.option("--env-config", default=None, help="As closed-loop.")
@click.option("--planner-config", default=None, help="As closed-loop (the prediction planner).")
@click.option("--predictor-config", default=None, help="As closed-loop.")
@click.option(
    "--all", "show_all", is_flag=True, help="Print every decision, not only the held ones."
)
@click.option("--json", "json_path", default=None, type=click.Path(dir_okay=False),
              help="Write the episode's row and every decision here.")  # fmt: skip
def explain(
    scenario,
    episode,
    seed,
    predictor,
    replan_hz,
    num_samples,
    horizon_steps,
    checkpoint,
    frame_source,
    env_config,
    planner_config,
    predictor_config,
    show_all,
    json_path,
) -> None:
    """Replay one closed-loop episode of the prediction-aware planner and print why it was
    held back: at each decision where it commanded less than IDM allowed, the agents whose
    predicted samples made the profile it wanted risky, and with how much weight.

    The episode is the one ``closed-loop`` runs with the same ``--seed``, ``--scenarios``
    and settings (``--episode`` counts from 0 per scenario).
    """
    from envs.config import ConfigError
    from envs.explain import explain_episode, format_decision
    from envs.scenario_source import ScenarioNotFound
    from envs.suite import SuiteConfig, SuiteError
    from scenarios.atomic import atomic_write_text

    env = _env_overrides(env_config)
    try:
        planner_kwargs = _planner_kwargs(planner_config, None)
        unknown = sorted(set(planner_kwargs) - {"prediction"})
        if unknown:
            raise click.UsageError(f"--planner-config: explain runs the prediction planner only, "
                                   f"not {unknown}")  # fmt: skip
        cfg = SuiteConfig(
            planners=("prediction",),
            predictors=(predictor,),
            scenarios=(scenario,),
            episodes=episode + 1,
            seed=seed,
            replan_hz=replan_hz,
            num_samples=num_samples,
            horizon_steps=horizon_steps,
            env=env,
            predictor_kwargs=_predictor_kwargs(predictor_config, checkpoint, frame_source),
            planner_kwargs=planner_kwargs,
        )
    except (SuiteError, ConfigError) as exc:
        raise click.UsageError(str(exc)) from None
    try:
        out = explain_episode(cfg, scenario, episode)
    except (ScenarioNotFound, FileNotFoundError, SuiteError, KeyError, ValueError) as exc:
        raise click.ClickException(str(exc).strip("'\"")) from None
    held = [d for d in out["decisions"] if d["held"]]
    for d in out["decisions"] if show_all else held:
        click.echo(format_decision(d))
    row = out["row"]
    click.echo(
        f"{row['scenario']} episode {row['episode']} (seed {row['seed']}), {predictor}: "
        f"{row['termination'] or 'running'} after {row.get('sim_s', 0):.1f} s; held back at "
        f"{len(held)} of {len(out['decisions'])} decisions"
    )
    if json_path:
        p = Path(json_path)
        p.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(p, json.dumps(out, indent=1, default=str))
        click.echo(f"wrote {p}")


@click.command("compare")
@click.argument("results", nargs=-1, type=click.Path(dir_okay=False))
@click.option(
    "--a",
    "arm_a",
    required=True,
    metavar="PLANNER:PREDICTOR[@FILE,...]",
    help="The reference arm, e.g. prediction:const-vel.",
)
@click.option(
    "--b",
    "arm_b",
    required=True,
    metavar="PLANNER:PREDICTOR[@FILE,...]",
    help="The arm compared with it, e.g. prediction:drogon or "
    "prediction:drogon@snap.json (rows from that file only).",
)
@click.option(
    "--metrics",
    default=None,
    help="Comma-separated metrics [default: collision, at-fault, completion, comfort, "
    "progress, time to goal, score, driving score].",
)
@click.option(
    "--resamples",
    default=10_000,
    show_default=True,
    type=click.IntRange(100),
    help="Bootstrap and randomization draws.",
)
@click.option("--seed", default=0, show_default=True, type=int, help="Seed of the resampling.")
@click.option("--by-scenario", is_flag=True, help="Also compare per scenario.")
@click.option("--by-seed", is_flag=True, help="Also compare per suite seed.")
@click.option(
    "--plot",
    "plot_path",
    default=None,
    type=click.Path(dir_okay=False),
    help="Write the differences with their intervals as a PNG.",
)
@click.option(
    "--json",
    "json_path",
    default=None,
    type=click.Path(dir_okay=False),
    help="Write the comparison here.",
)
def compare(
    results, arm_a, arm_b, metrics, resamples, seed, by_scenario, by_seed, plot_path, json_path
):
    """Compare two planner/predictor arms of closed-loop suite RESULTS episode by episode.

    Episodes pair by scenario, episode seed and number, so suites of several seeds pool
    and only the driving differs within a pair. Per metric: both means, B - A with a 95 %
    stratified bootstrap interval, and a p-value (exact McNemar for 0/1 metrics such as
    collision and completion, a sign-flip randomization test otherwise).
    """
    from envs.compare import Arm, CompareError, markdown, plot_compare
    from envs.compare import compare as run_compare
    from scenarios.atomic import atomic_write_text

    try:
        a, b = Arm.parse(arm_a), Arm.parse(arm_b)
        names = _names(metrics, "metrics") if metrics is not None else None
        out = run_compare(a, b, results, metrics=names, resamples=resamples, seed=seed,
                          by_scenario=by_scenario, by_seed=by_seed)  # fmt: skip
    except CompareError as exc:
        raise click.UsageError(str(exc)) from None
    click.echo(f"A = {out['a']}, B = {out['b']}: {out['pairs']} paired episodes "
               f"({', '.join(out['scenarios'])}; suite seeds {out['suite_seeds']})")  # fmt: skip
    if out["only_in_a"] or out["only_in_b"]:
        click.echo(f"unpaired (left out): {out['only_in_a']} of A, {out['only_in_b']} of B")
    click.echo(markdown(out))
    for s, m in out.get("by_scenario", {}).items():
        click.echo(f"\n{s}\n{markdown(out, m)}")
    for s, m in out.get("by_seed", {}).items():
        click.echo(f"\nsuite seed {s}\n{markdown(out, m)}")
    if plot_path:
        click.echo(f"plot: {plot_compare(out, plot_path)}")
    if json_path:
        p = Path(json_path)
        p.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(p, json.dumps(out, indent=1))
        click.echo(f"wrote {p}")
