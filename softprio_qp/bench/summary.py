"""A benchmark's verdict per mission: its controllers ranked, and the K-S p-values between them.

A controller's standing on a mission counts every learned run it had there, from random and from
manual starts: first how many accomplished the mission (the scenario's success test, reached and
feasible), then the mean final fitness. The pairwise two-sample Kolmogorov-Smirnov tests compare
the final fitness of the controllers' runs from the same kind of start (random, else manual).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass(frozen=True)
class Standing:
    """One controller on one mission, over its learned runs."""

    controller: str
    reached: int  # runs that accomplished the mission
    runs: int
    by_init: dict[str, tuple[int, int]]  # init -> (reached, runs)
    fitness_mean: float

    @property
    def reached_fraction(self) -> float:
        return self.reached / self.runs if self.runs else float("nan")

    def cell(self) -> str:
        """``hqp 15/15 (random 10/10, manual 5/5), -0.0559``."""
        parts = ", ".join(f"{init} {r}/{n}" for init, (r, n) in self.by_init.items())
        return f"{self.controller} {self.reached}/{self.runs} ({parts}), {self.fitness_mean:.4f}"


def controller_name(row: dict[str, Any]) -> str:
    """A row's controller as the tables show it: ``uf``, or ``uf [lam300]`` for an entry with a
    label (two entries of one controller told apart)."""
    tag = row.get("label")
    return f"{row['controller']} [{tag}]" if tag else str(row["controller"])


def label(row: dict[str, Any]) -> str:
    """An entry's name in the K-S tables: ``uf (cmaes, random)``."""
    return f"{controller_name(row)} ({row['optimizer']}, {row['init']})"


def accomplished(run: dict[str, Any]) -> bool:
    """Whether a run accomplished its mission: reached (and feasible) in Pinocchio, and in its
    pybullet replay when it had one (a mission on contacts: its MuJoCo replay, standing)."""
    replayed = run.get("pybullet_reached", run.get("mujoco_reached", True) if "fell" in run else True)
    return bool(run.get("reached")) and bool(replayed)


def _runs(row: dict[str, Any]) -> list[dict[str, Any]]:
    return [r for r in row.get("runs", []) if not r.get("interrupted", False)]


def standings(rows: list[dict[str, Any]]) -> dict[str, list[Standing]]:
    """Per mission, its controllers' learned runs (an entry that evaluates the manual profile
    once is no learned run), best first: most runs accomplished, then highest mean fitness."""
    out: dict[str, list[Standing]] = {}
    for mission in dict.fromkeys(r["scenario"] for r in rows):
        learned = [r for r in rows if r["scenario"] == mission and r["optimizer"] != "none"]
        table = []
        for controller in dict.fromkeys(controller_name(r) for r in learned):
            mine = [r for r in learned if controller_name(r) == controller]
            by_init = {r["init"]: (sum(map(accomplished, _runs(r))), len(_runs(r))) for r in mine}
            fitness = [x["fitness"] for r in mine for x in _runs(r)]
            reached, runs = sum(v[0] for v in by_init.values()), sum(v[1] for v in by_init.values())
            mean = float(np.mean(fitness)) if fitness else float("nan")
            table.append(Standing(controller, reached, runs, by_init, mean))
        table.sort(key=lambda s: (-(s.reached_fraction if s.runs else -1.0), -_or_low(s.fitness_mean)))
        out[mission] = table
    return out


def _or_low(value: float) -> float:
    return -math.inf if math.isnan(value) else value


def pairwise_p_values(rows: list[dict[str, Any]], ks: list[dict[str, Any]], mission: str) -> dict[str, float]:
    """K-S p-value per controller pair ``"a vs b"`` on ``mission``, between their runs from random
    starts (from manual starts where a pair has no random ones)."""
    labels = {  # learned entries only: an evaluation of the manual profile has init "manual" too
        (controller_name(r), r["init"]): label(r) for r in rows if r["scenario"] == mission and r["optimizer"] != "none"
    }
    tests = {(t["a"], t["b"]): t["p_value"] for t in ks if t["scenario"] == mission}
    controllers = list(dict.fromkeys(c for c, _ in labels))
    out: dict[str, float] = {}
    for i, a in enumerate(controllers):
        for b in controllers[i + 1 :]:
            for init in ("random", "manual"):
                la, lb = labels.get((a, init)), labels.get((b, init))
                p = tests.get((la, lb), tests.get((lb, la))) if la and lb else None
                if p is not None:
                    out[f"{a} vs {b} ({init})"] = p
                    break
    return out


def _p_cell(p: float, from_manual: bool) -> str:
    return f"{p:.3g}" + (" (manual)" if from_manual else "")


def summary_markdown(rows: list[dict[str, Any]], ks: list[dict[str, Any]]) -> str:
    """The summary tables: controllers ranked per mission, then the pairwise p-values."""
    ranked = standings(rows)
    width = max((len(v) for v in ranked.values()), default=0)
    lines = [
        "Ranking per mission (runs that accomplished it — reached and feasible — then mean final fitness):",
        "",
        "| mission | " + " | ".join(f"#{k + 1}" for k in range(width)) + " |",
        "|---|" + "---|" * width,
    ]
    for mission, table in ranked.items():
        cells = [s.cell() for s in table] + [""] * (width - len(table))
        lines.append(f"| {mission} | " + " | ".join(cells) + " |")
    tests = {mission: pairwise_p_values(rows, ks, mission) for mission in ranked}
    pairs = list(dict.fromkeys(pair.rsplit(" (", 1)[0] for found in tests.values() for pair in found))
    if not pairs:
        return "\n".join(lines) + "\n"
    lines += ["", "Pairwise two-sample K-S tests of the final fitness, runs from random starts (p-values):", ""]
    lines += ["| mission | " + " | ".join(pairs) + " |", "|---|" + "---:|" * len(pairs)]
    for mission, found in tests.items():
        by_pair = {pair.rsplit(" (", 1)[0]: (p, pair.endswith("(manual)")) for pair, p in found.items()}
        cells = [_p_cell(*by_pair[q]) if q in by_pair else "-" for q in pairs]
        lines.append(f"| {mission} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
