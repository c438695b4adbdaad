"""Real-data readers: ETH/UCY, HID/H3D, INTERACTION -> :class:`sim.sample.SceneSample`.

Every reader returns a lazy ``Sequence[SceneSample]`` built on the same
conventions as the synthetic dataset (``sim.windows``, ``sim.bev``), and
:func:`load_source` opens any of them from a ``"kind:path"`` spec.

Submodules are imported on first use of a name, so ``import drogon.data`` is cheap.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS: dict[str, str] = {
    # registry
    "load_source": "drogon.data.sources",
    "parse_source": "drogon.data.sources",
    "register_source": "drogon.data.sources",
    "SOURCES": "drogon.data.sources",
    "UnknownSourceError": "drogon.data.sources",
    # errors
    "DataFormatError": "drogon.data.errors",
    "DataNotFoundError": "drogon.data.errors",
    # ETH/UCY
    "ETHUCY_SCENES": "drogon.data.ethucy",
    "EthUcyConfig": "drogon.data.ethucy",
    "EthUcyScenes": "drogon.data.ethucy",
    "load_ethucy": "drogon.data.ethucy",
    "read_ethucy_file": "drogon.data.ethucy",
    "grid_goal_label": "drogon.data.goals",
    "grid_goal_from_displacement": "drogon.data.goals",
    "grid_goal_centres": "drogon.data.goals",
    "evaluate_ethucy": "drogon.data.protocol",
    "evaluate_samples": "drogon.data.protocol",
    "const_vel_predict": "drogon.data.protocol",
    "const_vel_xy": "drogon.data.protocol",
    "min_ade_fde": "drogon.data.protocol",
    "format_table": "drogon.data.protocol",
    # HID/H3D
    "H3DConfig": "drogon.data.h3d_samples",
    "load_h3d": "drogon.data.h3d_samples",
    "h3d_report": "drogon.data.h3d_samples",
    "read_scenario": "drogon.data.h3d",
    "labels_from_tracks": "drogon.data.h3d_export",
    "write_scenario": "drogon.data.h3d_export",
    "write_frame": "drogon.data.h3d_export",
    # INTERACTION
    "InteractionConfig": "drogon.data.interaction",
    "load_interaction": "drogon.data.interaction",
    "read_lanelet_map": "drogon.data.lanelet",
    # zones
    "derive_zones": "drogon.data.junction",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'drogon.data' has no attribute {name!r}")
    return getattr(importlib.import_module(module), name)
