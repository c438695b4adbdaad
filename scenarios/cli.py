"""``drogon-sim scenario ...``: list, build, sample, preview and import scenarios."""

from __future__ import annotations

import time
from pathlib import Path

import click

from scenarios.spec import SpecError

_USER_ERRORS = (
    SpecError,
    ValueError,
    FileNotFoundError,
    FileExistsError,
    NotADirectoryError,
    KeyError,
)


def _fail(e: BaseException) -> click.ClickException:
    msg = e.args[0] if isinstance(e, KeyError) and e.args else str(e)
    return click.ClickException(str(msg))


@click.group()
def scenario() -> None:
    """Build SUMO intersection scenarios with known destination zones."""


@scenario.command("list")
def list_cmd() -> None:
    """List the scenario presets."""
    from scenarios.presets import get_preset, preset_description, preset_names

    rows = []
    for n in preset_names():
        s = get_preset(n)
        rows.append((n, len(s.arms), s.control.kind, preset_description(n)))
    w = max(len(r[0]) for r in rows)
    click.echo(f"{'name':<{w}}  arms  control            description")
    for n, arms, ctrl, desc in rows:
        click.echo(f"{n:<{w}}  {arms:>4}  {ctrl:<18} {desc}")


@scenario.command("build")
@click.argument("name")
@click.option(
    "--out", "out_dir", required=True, type=click.Path(path_type=Path), help="Output folder."
)
@click.option("--seed", type=int, default=None, help="Replace the preset's seed.")
@click.option("--overwrite", is_flag=True, help="Replace a non-empty output folder.")
@click.option(
    "--spec", "spec_json", is_flag=True, help="NAME is a spec.json file instead of a preset."
)
def build_cmd(name: str, out_dir: Path, seed: int | None, overwrite: bool, spec_json: bool) -> None:
    """Build preset NAME (or a spec.json with --spec) into --out."""
    import dataclasses
    import json

    from scenarios.build import BuildError, build
    from scenarios.presets import get_preset
    from scenarios.spec import ScenarioSpec

    t0 = time.perf_counter()
    try:
        if spec_json:
            p = Path(name)
            if not p.is_file():
                raise FileNotFoundError(f"spec file {p} does not exist")
            try:
                d = json.loads(p.read_text())
            except json.JSONDecodeError as e:
                raise ValueError(f"{p} is not valid JSON: {e}") from None
            spec = ScenarioSpec.from_dict(d, where=str(p))
            if seed is not None:
                spec = dataclasses.replace(spec, seed=seed)
        else:
            spec = get_preset(name, seed)
        files = build(spec, out_dir, overwrite=overwrite)
    except (*_USER_ERRORS, BuildError) as e:
        raise _fail(e) from None
    click.echo(f"built {files.name} in {time.perf_counter() - t0:.2f} s -> {files.root}")


@scenario.command("random")
@click.option("--count", type=click.IntRange(min=1), required=True, help="Number of sampled specs.")
@click.option(
    "--out", "out_dir", required=True, type=click.Path(path_type=Path), help="Output folder."
)
@click.option("--seed", type=int, required=True, help="Sampler seed.")
@click.option("--overwrite", is_flag=True, help="Replace existing scenario folders.")
def random_cmd(count: int, out_dir: Path, seed: int, overwrite: bool) -> None:
    """Sample COUNT specs and build them into OUT/random-0000, ... (or report why not)."""
    from tqdm import tqdm

    from scenarios.build import BuildError, build
    from scenarios.sampler import sample_specs_with_rejects

    specs, rejected = sample_specs_with_rejects(count, seed)
    reasons = {r.index: f"rejected (spec): {r.reason}" for r in rejected}
    times: list[float] = []
    rows = []
    for i, spec in enumerate(tqdm(specs, desc="building", unit="scenario", leave=False)):
        name = f"random-{i:04d}"
        if spec is None:
            rows.append((name, reasons[i], None))
            continue
        t0 = time.perf_counter()
        try:
            build(spec, out_dir / name, overwrite=overwrite)
        except (BuildError, FileExistsError, SpecError) as e:
            rows.append((name, f"rejected ({type(e).__name__}): {e}", None))
            continue
        dt = time.perf_counter() - t0
        times.append(dt)
        rows.append((name, f"built: {len(spec.arms)} arms, {spec.control.kind}", dt))
    for name, status, dt in rows:
        dt_str = "-" if dt is None else f"{dt:.2f} s"
        click.echo(f"{name}  {dt_str:>8}  {status}")
    n_ok = len(times)
    mean = sum(times) / n_ok if n_ok else float("nan")
    click.echo(f"{n_ok} built, {count - n_ok} rejected; build time per scenario: mean {mean:.2f} s")


@scenario.command("preview")
@click.argument("scenario_dir", type=click.Path(path_type=Path))
@click.option("--png", "png", required=True, type=click.Path(path_type=Path), help="Output PNG.")
@click.option(
    "--zoom", type=float, default=None, help="Show only this half-size (m) around the junction."
)
def preview_cmd(scenario_dir: Path, png: Path, zoom: float | None) -> None:
    """Draw a built scenario folder to a PNG."""
    from scenarios.files import ScenarioFiles
    from scenarios.preview import preview

    try:
        files = ScenarioFiles.load(scenario_dir)
        out = preview(files, png, half_extent_m=zoom)
    except _USER_ERRORS as e:
        raise _fail(e) from None
    click.echo(f"wrote {out}")


@scenario.command("import")
@click.argument("net", type=click.Path(path_type=Path))
@click.option("--out", "out_dir", type=click.Path(path_type=Path), help="Output folder.")
@click.option("--junction", default="auto", show_default=True, help="Junction id or 'auto'.")
@click.option("--list", "list_only", is_flag=True, help="Only list junctions with 3+ arms.")
@click.option("--seed", type=int, default=0, show_default=True, help="SUMO seed.")
@click.option("--overwrite", is_flag=True, help="Replace a non-empty output folder.")
def import_cmd(
    net: Path, out_dir: Path | None, junction: str, list_only: bool, seed: int, overwrite: bool
) -> None:
    """Import a SUMO .net.xml around one junction (zones, demand, static scene)."""
    from scenarios.importer import import_net, list_junctions
    from scenarios.netgeom import read_net

    try:
        if list_only:
            cands = list_junctions(read_net(net))
            if not cands:
                raise click.ClickException(f"{net}: no junction has 3 or more road arms")
            for c in cands:
                click.echo(c.describe())
            return
        if out_dir is None:
            raise click.UsageError("--out is required unless --list is given")
        t0 = time.perf_counter()
        files = import_net(net, out_dir, junction=junction, seed=seed, overwrite=overwrite)
    except _USER_ERRORS as e:
        raise _fail(e) from None
    click.echo(
        f"imported {files.name} around junction {files.junction_id} in "
        f"{time.perf_counter() - t0:.2f} s -> {files.root}"
    )
