"""Where an env's scenario folder comes from: a preset, a sampled spec or a folder.

Presets and sampled specs are built once into a cache folder (one sub-folder per
name and spec hash); concurrent builders (vector-env workers) build into their own
temporary folder and the first finished one is kept.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import shutil
import tempfile
from pathlib import Path

from scenarios.files import MANIFEST, ScenarioFiles

log = logging.getLogger(__name__)

CACHE_ENV = "DROGON_SIM_CACHE"
"""Environment variable overriding the scenario cache folder."""


class ScenarioNotFound(ValueError):
    """A scenario string names no preset, no ``random:SEED`` and no scenario folder."""


def default_cache_dir() -> Path:
    env = os.environ.get(CACHE_ENV)
    return Path(env) if env else Path.home() / ".cache" / "drogon-sim" / "scenarios"


def _preset_spec(name: str):
    from scenarios import presets

    get = getattr(presets, "get", None) or presets.get_preset
    return get(name)


def _preset_names() -> list[str]:
    from scenarios import presets

    return list(presets.preset_names())


def scenario_spec(scenario: str):
    """The :class:`scenarios.spec.ScenarioSpec` a preset name or ``random:SEED`` names.

    Raises:
        ScenarioNotFound: neither a preset nor ``random:SEED``.
    """
    if scenario.startswith("random:"):
        from scenarios.sampler import sample_specs

        try:
            seed = int(scenario.split(":", 1)[1])
        except ValueError:
            raise ScenarioNotFound(
                f"bad scenario {scenario!r}: expected random:SEED (an integer)"
            ) from None
        return sample_specs(1, seed, prefix=f"random-{seed}")[0]
    try:
        return _preset_spec(scenario)
    except KeyError:
        raise ScenarioNotFound(
            f"unknown scenario {scenario!r}: expected a preset {_preset_names()}, random:SEED, "
            "or a scenario folder (with scenario.json)"
        ) from None


def resolve_scenario(scenario: str, cache_dir: str | Path | None = None) -> ScenarioFiles:
    """The built scenario folder for ``scenario`` (building it into the cache if needed).

    Args:
        scenario: preset name, ``random:SEED`` or a folder holding ``scenario.json``.
        cache_dir: cache root (default :func:`default_cache_dir`).

    Raises:
        ScenarioNotFound: the string names nothing known.
        FileNotFoundError: a folder without ``scenario.json``.
    """
    p = Path(scenario).expanduser()
    if p.is_dir():
        return ScenarioFiles.load(p)
    if os.sep in scenario and not p.exists():
        raise FileNotFoundError(f"scenario folder {p} does not exist")
    spec = scenario_spec(scenario)
    digest = hashlib.sha1(json.dumps(spec.to_dict(), sort_keys=True).encode()).hexdigest()[:10]
    root = Path(cache_dir) if cache_dir else default_cache_dir()
    dst = root / f"{spec.name}-{digest}"
    if (dst / MANIFEST).is_file():
        return ScenarioFiles.load(dst)
    from scenarios.build import build

    root.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{spec.name}-", dir=root))
    try:
        build(spec, tmp / "s", overwrite=True)
        try:
            os.replace(tmp / "s", dst)
        except OSError:  # another process finished first: keep its folder
            if not (dst / MANIFEST).is_file():
                raise
        log.info("built scenario %s into %s", spec.name, dst)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return ScenarioFiles.load(dst)


def demand_end_s(sumocfg: Path) -> float:
    """The ``<end>`` time of a ``.sumocfg`` (where the scenario's demand stops), or 3600 s."""
    import xml.etree.ElementTree as ET

    try:
        el = ET.parse(sumocfg).getroot().find("./time/end")
        return float(el.attrib["value"]) if el is not None else 3600.0
    except (ET.ParseError, KeyError, ValueError):
        return 3600.0
