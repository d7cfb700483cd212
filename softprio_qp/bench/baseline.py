"""Regression checks of a benchmark run against a committed baseline (``softprio bench --check``)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from ..errors import ConfigurationError
from .report import DEFAULT_TOLERANCES, BenchResult


@dataclass(frozen=True)
class Difference:
    """One compared quantity of one row."""

    row: str
    quantity: str
    baseline: float
    now: float
    allowed: str
    ok: bool


def check(result: BenchResult, baseline: BenchResult) -> list[Difference]:
    """Compare ``result`` with ``baseline``; every compared quantity, failed ones with ``ok`` False.

    Raises:
        ConfigurationError: When the two are not comparable (other restarts or generations), or
            either was cut short by Ctrl-C.
    """
    if result.interrupted or baseline.interrupted:
        raise ConfigurationError("an interrupted bench is neither checked nor a baseline: run it to the end")
    if (result.restarts, result.generations, result.seed) != (baseline.restarts, baseline.generations, baseline.seed):
        raise ConfigurationError(
            f"baseline ran {baseline.restarts} restarts x {baseline.generations} generations from seed "
            f"{baseline.seed}, this run {result.restarts} x {result.generations} from seed {result.seed}: "
            "not comparable; run with the baseline's settings"
        )
    tol = {**DEFAULT_TOLERANCES, **baseline.tolerances}
    now = {row["key"]: row for row in result.rows}
    diffs = []
    for base in baseline.rows:
        key = base["key"]
        if key in now:
            diffs += _row_differences(key, base, now[key], tol)
        else:
            diffs.append(Difference(key, "row", float("nan"), float("nan"), "present", False))
    return diffs


def _row_differences(key: str, base: dict[str, Any], row: dict[str, Any], tol: dict[str, float]) -> list[Difference]:
    """One row's fitness mean, feasible fraction and (between controllers) step cost ratio
    against the baseline's."""
    fitness_ok = abs(row["fitness_mean"] - base["fitness_mean"]) <= tol["fitness_abs"]
    floor = base["feasible_fraction"] - tol["feasible_drop"]
    diffs = [
        Difference(key, "fitness mean", base["fitness_mean"], row["fitness_mean"], f"+- {tol['fitness_abs']:g}",
                   bool(fitness_ok)),
        Difference(key, "feasible fraction", base["feasible_fraction"], row["feasible_fraction"], f">= {floor:.2f}",
                   bool(row["feasible_fraction"] >= floor - 1e-12)),
    ]  # fmt: skip
    # a cost ratio says something between two controllers; between two entries of one
    # controller (other profiles, other optimisers) it is 1 up to the machine's noise
    other_controller = base.get("step_reference", "") != base.get("controller")
    if other_controller and base["step_ratio"] != 1.0 and not math.isnan(base["step_ratio"]):
        factor = tol["timing_factor"]
        ratio = row["step_ratio"] / base["step_ratio"]
        diffs.append(
            Difference(key, "step cost / reference", base["step_ratio"], row["step_ratio"], f"x/ {factor:g}",
                       bool(1.0 / factor <= ratio <= factor))
        )  # fmt: skip
    return diffs


def diff_table(diffs: Sequence[Difference]) -> str:
    """The comparison as a fixed-width text table, failures marked ``REGRESSION``."""
    header = ("row", "quantity", "baseline", "now", "allowed", "status")
    body = [
        (d.row, d.quantity, f"{d.baseline:.4f}", f"{d.now:.4f}", d.allowed, "ok" if d.ok else "REGRESSION")
        for d in diffs
    ]
    widths = [max(len(str(r[c])) for r in (header, *body)) for c in range(len(header))]
    lines = ["  ".join(str(v).ljust(w) for v, w in zip(r, widths)).rstrip() for r in (header, *body)]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)
