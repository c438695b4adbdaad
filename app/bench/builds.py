"""Build N sampled scenario specs and report what built, what was rejected, and how fast.

Usage::

    python -m app.bench.builds --count 200 --seed 0 [--out DIR] [--keep]

(``python bench/bench_scenarios.py`` is the same.)

Prints a Markdown table: built / rejected counts with reasons, and the build
time per scenario (mean, median, p95, max) overall and by control kind.
"""

from __future__ import annotations

import argparse
import collections
import logging
import shutil
import statistics
import tempfile
import time
from pathlib import Path

from tqdm import tqdm

from scenarios.build import BuildError, build
from scenarios.sampler import sample_specs_with_rejects
from scenarios.scene import StaticScene


def _stats(xs: list[float]) -> str:
    if not xs:
        return "- | - | - | -"
    s = sorted(xs)
    p95 = s[min(len(s) - 1, int(round(0.95 * (len(s) - 1))))]
    return f"{statistics.mean(s):.3f} | {statistics.median(s):.3f} | {p95:.3f} | {s[-1]:.3f}"


def measure_builds(
    count: int = 200, seed: int = 0, out: Path | None = None, progress: bool = True
) -> dict:
    """Sample ``count`` specs with ``seed`` and build each one.

    Args:
        count: specs to sample.
        seed: sampler seed.
        out: build here and keep the folders (default: a temp folder, removed).
        progress: show a tqdm bar.

    Returns:
        ``count``, ``seed``, ``sample_s`` (sampling all specs), ``built`` (count),
        ``build_s`` (seconds per built scenario, in build order), ``reasons``
        (rejection reason -> count; ``build: ...`` ones are netconvert/build failures),
        ``by_kind`` / ``by_arms`` (build seconds by control kind / arm count),
        ``patches`` / ``objects`` (static-scene sizes per built scenario).
    """
    root = out or Path(tempfile.mkdtemp(prefix="bench-scenarios-"))
    t_sample = time.perf_counter()
    specs, rejected = sample_specs_with_rejects(count, seed)
    t_sample = time.perf_counter() - t_sample
    reasons: collections.Counter[str] = collections.Counter()
    for r in rejected:
        reasons["spec: " + r.reason] += 1
    times: list[float] = []
    by_kind: dict[str, list[float]] = collections.defaultdict(list)
    by_arms: dict[int, list[float]] = collections.defaultdict(list)
    patches, objects = [], []
    todo = [s for s in specs if s is not None]
    for spec in tqdm(todo, desc="building", unit="scenario", disable=not progress):
        t0 = time.perf_counter()
        try:
            files = build(spec, root / spec.name, overwrite=True)
        except BuildError as e:
            reasons[f"build: {str(e)[:80]}"] += 1
            continue
        dt = time.perf_counter() - t0
        times.append(dt)
        by_kind[spec.control.kind].append(dt)
        by_arms[len(spec.arms)].append(dt)
        scene = StaticScene.load(files.static_scene)
        patches.append(len(scene.ground))
        objects.append(len(scene.objects))
    if out is None:
        shutil.rmtree(root, ignore_errors=True)
    return {
        "count": count,
        "seed": seed,
        "sample_s": t_sample,
        "built": len(times),
        "build_s": times,
        "reasons": dict(reasons),
        "by_kind": dict(by_kind),
        "by_arms": dict(by_arms),
        "patches": patches,
        "objects": objects,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--count", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=None, help="Build here (default: a temp folder).")
    ap.add_argument("--keep", action="store_true", help="Keep the built folders.")
    args = ap.parse_args()
    logging.basicConfig(level=logging.WARNING)

    out = args.out or Path(tempfile.mkdtemp(prefix="bench-scenarios-"))
    m = measure_builds(args.count, args.seed, out)
    if not args.keep and args.out is None:
        shutil.rmtree(out, ignore_errors=True)
    times, by_kind, by_arms = m["build_s"], m["by_kind"], m["by_arms"]
    patches, objects = m["patches"], m["objects"]
    reasons = collections.Counter(m["reasons"])
    t_sample = m["sample_s"]

    n_rej = args.count - len(times)
    print(f"### Scenario sampler + build, {args.count} specs, seed {args.seed}\n")
    print("| outcome | count |\n|---|---|")
    print(f"| built | {len(times)} |")
    print(f"| rejected | {n_rej} |")
    for why, c in reasons.most_common():
        print(f"| rejected: {why} | {c} |")
    print(f"\nSampling all {args.count} specs: {t_sample:.3f} s.\n")
    print(
        "| build time per scenario (s) | n | mean | median | p95 | max |\n|---|---|---|---|---|---|"
    )
    print(f"| all | {len(times)} | {_stats(times)} |")
    for k in sorted(by_kind):
        print(f"| {k} | {len(by_kind[k])} | {_stats(by_kind[k])} |")
    for k in sorted(by_arms):
        print(f"| {k} arms | {len(by_arms[k])} | {_stats(by_arms[k])} |")
    if patches:
        print(
            f"\nStatic scene size: ground patches mean {statistics.mean(patches):.0f} "
            f"(max {max(patches)}), objects mean {statistics.mean(objects):.0f} (max {max(objects)})."
        )


if __name__ == "__main__":
    main()
