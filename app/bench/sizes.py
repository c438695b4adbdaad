"""How much each benchmark of :mod:`app.bench.registry` measures: full and quick sizes."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class BenchSizes:
    """How much every benchmark measures.

    Attributes:
        name: ``"full"`` or ``"quick"`` (written into the table's header).
        record_presets: presets whose recording rate is measured.
        record_seconds: recorded simulated seconds per repeat.
        record_warmup_s: simulated warm-up before recording.
        record_repeats: repeats per preset (median taken).
        hid_count: scenarios of the HID-scale generation run.
        hid_workers: its worker processes.
        lidar_frames: frames per LiDAR repeat (also the analytic comparison's frames).
        lidar_repeats: LiDAR repeats (median taken).
        lidar_window: frames per analytic rasterizer set-up.
        inference_agents: agent counts timed with the first thread count (the table shows
            the largest; further thread counts time only the largest).
        inference_repeats: timed runs of the shared path (the loop gets a quarter, >= 3).
        inference_threads: torch thread counts timed, one row each.
        env_seconds: wall seconds per env measurement.
        env_repeats: interleaved rounds (median taken).
        env_ceiling: also time the SUMO runner alone (the ceiling).
        drogon_seconds: wall seconds per DROGON-in-the-loop measurement.
        drogon_repeats: its rounds (median taken).
        drogon_threads: torch thread counts of the DROGON-in-the-loop runs, one row each.
        scenario_count: sampled scenario specs built.
        ethucy_windows: train windows read per scene for the reader timing.
    """

    name: str
    record_presets: tuple[str, ...]
    record_seconds: float
    record_warmup_s: float
    record_repeats: int
    hid_count: int
    hid_workers: int
    lidar_frames: int
    lidar_repeats: int
    lidar_window: int
    inference_agents: tuple[int, ...]
    inference_repeats: int
    inference_threads: tuple[int, ...]
    env_seconds: float
    env_repeats: int
    env_ceiling: bool
    drogon_seconds: float
    drogon_repeats: int
    drogon_threads: tuple[int, ...]
    scenario_count: int
    ethucy_windows: int


FULL = BenchSizes(
    name="full",
    record_presets=("urban-4way-signal", "arterial-4way", "residential-4way-stop"),
    record_seconds=120.0,
    record_warmup_s=30.0,
    record_repeats=3,
    hid_count=213,
    hid_workers=2,
    lidar_frames=40,
    lidar_repeats=5,
    lidar_window=10,
    inference_agents=(1, 4, 8, 16),
    inference_repeats=20,
    inference_threads=(1, 2),
    env_seconds=8.0,
    env_repeats=3,
    env_ceiling=True,
    drogon_seconds=12.0,
    drogon_repeats=3,
    drogon_threads=(1, 2),
    scenario_count=100,
    ethucy_windows=200,
)
"""The sizes behind the README's figures (about 6-8 minutes on 2 cores)."""

QUICK = BenchSizes(
    name="quick",
    record_presets=("residential-4way-stop",),
    record_seconds=10.0,
    record_warmup_s=5.0,
    record_repeats=1,
    hid_count=4,
    hid_workers=2,
    lidar_frames=4,
    lidar_repeats=1,
    lidar_window=4,
    inference_agents=(16,),
    inference_repeats=2,
    inference_threads=(1,),
    env_seconds=1.0,
    env_repeats=1,
    env_ceiling=False,
    drogon_seconds=2.0,
    drogon_repeats=1,
    drogon_threads=(1,),
    scenario_count=3,
    ethucy_windows=5,
)
"""Tiny sizes for a smoke test (the whole run well under a minute); figures are not
representative."""
