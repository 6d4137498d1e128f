"""The ``graspbench objects check`` table: every object of a set checked in simulation."""

from __future__ import annotations

import statistics

from tqdm import tqdm

from graspbench.assets.check import CheckResult, check_object
from graspbench.sim.objectsets import object_set

HEADER = (
    f"{'name':28s} {'extents (cm)':>18s} {'mass g':>7s} {'parts':>5s} "
    f"{'rests':>5s} {'fits':>4s} {'grasp':>9s} {'antipodal':>9s}"
)


def format_row(result: CheckResult) -> str:
    """One table line of a check result."""
    extents = " x ".join(f"{100 * e:.1f}" for e in result.extents)
    grasp = f"yes ({result.attempts})" if result.grasp_found else "NO"
    return (
        f"{result.name:28s} {extents:>18s} {1000 * result.mass:7.0f} {result.convex_parts:5d} "
        f"{'yes' if result.rests else 'NO':>5s} {'yes' if result.fits else 'NO':>4s} "
        f"{grasp:>9s} {result.antipodal_fraction:9.2f}"
    )


def check_report(set_name: str, seed: int = 0) -> int:
    """Check every object of a set, print the table and a summary; 1 if any object fails."""
    specs = object_set(set_name)
    print(HEADER)
    results = []
    for spec in tqdm(specs, desc=f"checking {set_name}", unit="object", leave=False, disable=None):
        result = check_object(spec, seed=seed)
        results.append(result)
        tqdm.write(format_row(result))
    failed = [r.name for r in results if not r.passed]
    fractions = [r.antipodal_fraction for r in results]
    print(
        f"{len(results) - len(failed)}/{len(results)} objects passed; antipodal fraction "
        f"mean {statistics.fmean(fractions):.2f}, min {min(fractions):.2f}, "
        f"max {max(fractions):.2f}"
    )
    if failed:
        print(f"failed: {', '.join(failed)}")
        return 1
    return 0
