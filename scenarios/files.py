"""The set of files a built scenario consists of (the hand-off to ``sim``)."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

MANIFEST = "scenario.json"


@dataclass(frozen=True)
class ScenarioFiles:
    """Paths of one built scenario folder.

    Attributes:
        root: the folder.
        name: scenario name (preset name, ``random-NNNN``, or imported net stem).
        net: SUMO ``.net.xml``.
        routes: SUMO ``.rou.xml`` (vehicle types, flows/vehicles, persons).
        sumocfg: SUMO ``.sumocfg`` referencing net and routes.
        zones: ``zones.json`` (see ``scenarios.zones``).
        static_scene: ``static_scene.json`` (see ``scenarios.scene``).
        spec: ``spec.json``, the frozen spec that produced it (None for imports
            that had no spec).
        junction_id: id of the junction of interest in the net.
    """

    root: Path
    name: str
    net: Path
    routes: Path
    sumocfg: Path
    zones: Path
    static_scene: Path
    spec: Path | None
    junction_id: str

    def to_json(self) -> dict:
        rel = lambda p: None if p is None else str(Path(p).relative_to(self.root))  # noqa: E731
        return {
            "name": self.name,
            "net": rel(self.net),
            "routes": rel(self.routes),
            "sumocfg": rel(self.sumocfg),
            "zones": rel(self.zones),
            "static_scene": rel(self.static_scene),
            "spec": rel(self.spec),
            "junction_id": self.junction_id,
        }

    def write_manifest(self) -> Path:
        path = self.root / MANIFEST
        path.write_text(json.dumps(self.to_json(), indent=2))
        return path

    @staticmethod
    def load(root: str | Path) -> ScenarioFiles:
        """Load a built scenario folder.

        Raises:
            FileNotFoundError: ``root`` has no ``scenario.json`` or a listed file is missing.
            ValueError: a listed path escapes ``root``.
        """
        root = Path(root).resolve()
        manifest = root / MANIFEST
        if not manifest.is_file():
            raise FileNotFoundError(
                f"{root} is not a scenario folder: no {MANIFEST} (build one with "
                "`drogon-sim scenario build` or `drogon-sim scenario import`)"
            )
        d = json.loads(manifest.read_text())

        def path(key: str, required: bool = True) -> Path | None:
            v = d.get(key)
            if v is None:
                if required:
                    raise ValueError(f"{manifest}: missing key {key!r}")
                return None
            p = (root / v).resolve()
            if root not in p.parents and p != root:
                raise ValueError(f"{manifest}: {key}={v!r} escapes the scenario folder")
            if not p.exists():
                raise FileNotFoundError(f"{manifest}: {key} file {p} does not exist")
            return p

        return ScenarioFiles(
            root=root,
            name=str(d["name"]),
            net=path("net"),
            routes=path("routes"),
            sumocfg=path("sumocfg"),
            zones=path("zones"),
            static_scene=path("static_scene"),
            spec=path("spec", required=False),
            junction_id=str(d["junction_id"]),
        )
