"""A benchmark's results: one row per entry, the K-S tests, ``table.md``/``table.csv``/``results.json``."""

from __future__ import annotations

import csv
import io
import math
import os
import platform
from collections.abc import Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, cast

import numpy as np

from ..errors import ConfigurationError
from ..records import json_text, jsonable, write_together
from ..userfiles import read_json
from .suites import Entry
from .summary import controller_name, label, summary_markdown

#: Tolerances of :func:`~softprio_qp.bench.baseline.check` when the baseline does not state its own.
DEFAULT_TOLERANCES = {
    "fitness_abs": 0.01,  # |mean fitness now - baseline| over all restarts
    "feasible_drop": 0.0,  # the feasible fraction may not fall by more than this
    "timing_factor": 2.0,  # per-step cost ratio to the reference entry, now / baseline in [1/f, f]
}


def _median(values: Sequence[float]) -> float:
    return float(np.median(values)) if len(values) else float("nan")


def _mean(values: Sequence[float]) -> float:
    return float(np.mean(values)) if len(values) else float("nan")


def _max(values: Sequence[float]) -> float:
    return float(np.max(values)) if len(values) else float("nan")


def _mean_std(values: Sequence[float]) -> tuple[float, float]:
    if not len(values):
        return float("nan"), float("nan")
    arr = np.asarray(values, dtype=float)
    return float(arr.mean()), float(arr.std())


@dataclass
class BenchResult:
    """The runs of a suite, one row per entry, and the K-S tests between entries."""

    suite: str
    restarts: int
    generations: int
    seed: int
    rows: list[dict[str, Any]]
    ks: list[dict[str, Any]]
    wall_time_s: float
    machine: dict[str, Any]
    tolerances: dict[str, float] = field(default_factory=lambda: dict(DEFAULT_TOLERANCES))
    interrupted: bool = False  # Ctrl-C cut the suite: its rows count only the complete runs

    def to_dict(self) -> dict[str, Any]:
        """Content of ``results.json``: every field, non-finite numbers as ``null``."""
        return cast("dict[str, Any]", jsonable({f.name: getattr(self, f.name) for f in fields(self)}))

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> BenchResult:
        """Inverse of :meth:`to_dict` (``null`` numbers come back as NaN)."""

        def nan(value: Any) -> Any:
            if value is None:
                return float("nan")
            if isinstance(value, int) and not isinstance(value, bool):
                try:  # a number the checks compare as a float
                    return float(value)
                except OverflowError:
                    raise ValueError(f"a row holds too large a number ({str(value)[:20]}...)") from None
            return value

        if not isinstance(data["rows"], list):
            raise TypeError("'rows' must be a list")
        rows = [{k: (nan(v) if k in _NUMERIC else v) for k, v in row.items()} for row in data["rows"]]
        for i, row in enumerate(rows):  # what a check reads of every row
            for key in ("key", "scenario", "controller"):
                if not isinstance(row.get(key), str):
                    raise ValueError(f"row {i} has no {key!r}")
            for key in ("fitness_mean", "feasible_fraction", "step_ratio"):
                if isinstance(row.get(key), bool) or not isinstance(row.get(key), (int, float)):
                    raise ValueError(f"row {i} ({row['key']}) has no number {key!r}")

        def whole(key: str, default: Any = None) -> int:
            value = data.get(key, default)
            if isinstance(value, bool) or not isinstance(value, int):
                raise ValueError(f"{key!r} must be a whole number, got {str(value)[:40]}")
            return value

        if not isinstance(data.get("suite"), str):
            raise ValueError("'suite' must be a name")
        tolerances = data.get("tolerances", {})
        if not isinstance(tolerances, dict) or not all(
            isinstance(v, (int, float)) and not isinstance(v, bool) and abs(v) < 1e300 for v in tolerances.values()
        ):
            raise ValueError("'tolerances' must map names to numbers")
        return cls(
            data["suite"],
            whole("restarts"),
            whole("generations"),
            whole("seed", 0),
            rows,
            list(data.get("ks", [])),
            float(data.get("wall_time_s", 0.0)),
            dict(data.get("machine", {})),
            {**DEFAULT_TOLERANCES, **tolerances},
            bool(data.get("interrupted", False)),
        )

    @classmethod
    def load(cls, path: str | Path) -> BenchResult:
        """Read a ``results.json`` (or a baseline in that format), or the one in a bench folder."""
        path = Path(path)
        if path.is_dir():
            path = path / "results.json"
        if not path.is_file():
            raise ConfigurationError(f"no bench results at {path}")
        data = read_json(path, "softprio bench results file")
        try:
            return cls.from_dict(data)
        except (KeyError, TypeError, ValueError, AttributeError, OverflowError) as exc:
            raise ConfigurationError(f"{path} is not a softprio bench results file: {exc}") from None

    def markdown(self) -> str:
        """The tables as Markdown: one per mission (its rows, its K-S tests), then, for more
        than one mission, the summary (:mod:`~softprio_qp.bench.summary`)."""
        counts = sorted({row["restarts"] for row in self.rows})
        runs = f"{self.restarts} restarts" if counts in ([], [self.restarts]) else "restarts as in the tables"
        lines = [
            f"softprio bench {self.suite}: {runs} x {self.generations} generations, "
            f"{self.wall_time_s:.0f} s on {self.machine.get('cpus', '?')} cores"
            + (" — INTERRUPTED: the rows count only the runs that completed" if self.interrupted else ""),
        ]
        missions = list(dict.fromkeys(row["scenario"] for row in self.rows))
        for mission in missions:
            if len(missions) > 1:
                lines += ["", f"### {mission}"]
            lines += ["", *self._mission_table(mission)]
        if len(missions) > 1:
            lines += ["", "### summary", "", summary_markdown(self.rows, self.ks).rstrip("\n")]
        return "\n".join(lines) + "\n"

    def _mission_table(self, mission: str) -> list[str]:
        rows = [row for row in self.rows if row["scenario"] == mission]
        mujoco = any(not math.isnan(row.get("mujoco_reached_fraction", float("nan"))) for row in rows)
        standing = any(not math.isnan(row.get("fell_fraction", float("nan"))) for row in rows)
        columns = _COLUMNS + (_MUJOCO_COLUMNS if mujoco else ()) + (_STANDING_COLUMNS if standing else ())
        lines = [
            "| " + " | ".join(columns) + " |",
            "|" + "|".join("---" if c in _TEXT_COLUMNS else "---:" for c in columns) + "|",
        ]
        lines += ["| " + " | ".join(_cells(row, mujoco, standing)) + " |" for row in rows]
        tests = [t for t in self.ks if t["scenario"] == mission]
        if tests:
            lines += ["", "| scenario | a | b | K-S statistic | p-value |", "|---|---|---|---:|---:|"]
            for test in tests:
                cells = (test["scenario"], test["a"], test["b"], f"{test['statistic']:.3f}", f"{test['p_value']:.3g}")
                lines.append("| " + " | ".join(cells) + " |")
        return lines

    def csv(self) -> str:
        """One line per row, raw numbers."""
        buffer = io.StringIO()
        fields = [k for k in self.rows[0] if k != "runs"] if self.rows else []
        writer = csv.DictWriter(buffer, fieldnames=fields, extrasaction="ignore", lineterminator="\n")
        writer.writeheader()
        for row in self.rows:
            writer.writerow(row)
        return buffer.getvalue()

    def save(self, out: str | Path) -> Path:
        """Write ``table.md``, ``table.csv`` and ``results.json`` into ``out``, together: each whole,
        through a temporary file, and none replaced until all are written."""
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        write_together({
            out / "table.md": self.markdown().encode(),
            out / "table.csv": self.csv().encode(),
            out / "results.json": json_text(self.to_dict()).encode(),
        })  # fmt: skip
        return out


_NUMERIC = (
    "fitness_mean",
    "fitness_std",
    "feasible_fitness_mean",
    "feasible_fitness_std",
    "feasible_fraction",
    "collision_free_fraction",
    "wall_time_mean_s",
    "wall_time_std_s",
    "step_us",
    "step_ratio",
    "rollouts_mean",
    "final_distance_median_m",
    "pybullet_feasible_fraction",
    "pybullet_path_rms_max_m",
    "reached_fraction",
    "pybullet_reached_fraction",
    "mujoco_feasible_fraction",
    "mujoco_reached_fraction",
    "mujoco_path_rms_max_m",
    "fell_fraction",
    "mujoco_fell_fraction",
)

_TEXT_COLUMNS = ("scenario", "controller", "optimizer", "init")
_COLUMNS = (
    "scenario",
    "controller",
    "optimizer",
    "init",
    "restarts",
    "fitness (feasible runs)",
    "fitness (all runs)",
    "feasible",
    "collision-free",
    "reached",
    "reached in pybullet",
    "final miss [cm]",
    "pybullet feasible",
    "pybullet path RMS [mm]",
    "wall time [s]",
    "us per step",
    "step cost / reference",
    "rollouts",
)
#: The columns of a bench that also replayed in MuJoCo (``--replay-sims pybullet,mujoco``).
_MUJOCO_COLUMNS = ("reached in MuJoCo", "MuJoCo path RMS [mm]")
#: On a mission with contacts: the runs that fell (Pinocchio's reason ``fall``; in MuJoCo, a sole
#: moved more than 1 cm or the base 5 cm from its planned height).
_STANDING_COLUMNS = ("fell", "fell in MuJoCo")


def plus_minus(mean: float, std: float) -> str:
    """``mean +- std`` to 4 decimals, or ``-`` when there is nothing to average (NaN)."""
    return "-" if math.isnan(mean) else f"{mean:.4f} +- {std:.4f}"


def _percent(value: float) -> str:
    return "-" if math.isnan(value) else f"{value:.0%}"


def _scaled(value: float, factor: float, digits: int) -> str:
    return "-" if value is None or math.isnan(value) else f"{value * factor:.{digits}f}"


def _cells(row: dict[str, Any], mujoco: bool = False, standing: bool = False) -> list[str]:
    extra = []
    if mujoco:
        extra = [
            _percent(row.get("mujoco_reached_fraction", float("nan"))),
            _scaled(row.get("mujoco_path_rms_max_m", float("nan")), 1000.0, 2),
        ]
    if standing:
        extra += [_percent(row.get(key, float("nan"))) for key in ("fell_fraction", "mujoco_fell_fraction")]
    return [
        row["scenario"],
        controller_name(row),
        row["optimizer"],
        row["init"],
        str(row["restarts"]),
        plus_minus(row["feasible_fitness_mean"], row["feasible_fitness_std"]),
        plus_minus(row["fitness_mean"], row["fitness_std"]),
        _percent(row["feasible_fraction"]),
        _percent(row.get("collision_free_fraction", float("nan"))),
        _percent(row.get("reached_fraction", float("nan"))),
        _percent(row.get("pybullet_reached_fraction", float("nan"))),
        _scaled(row.get("final_distance_median_m", float("nan")), 100.0, 1),
        _percent(row.get("pybullet_feasible_fraction", float("nan"))),
        _scaled(row.get("pybullet_path_rms_max_m", float("nan")), 1000.0, 2),
        f"{row['wall_time_mean_s']:.1f} +- {row['wall_time_std_s']:.1f}",
        "-" if math.isnan(row["step_us"]) else f"{row['step_us']:.1f}",
        "-" if math.isnan(row["step_ratio"]) else f"{row['step_ratio']:.2f}",
        f"{row['rollouts_mean']:.0f}",
        *extra,
    ]


def _machine() -> dict[str, Any]:
    return {
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpus": os.cpu_count(),
        "python": platform.python_version(),
    }


def _summarise(entry: Entry, all_runs: list[dict[str, Any]], step_us: float) -> dict[str, Any]:
    """The row of an entry; a run cut by Ctrl-C (``interrupted``) is listed, never counted."""
    runs = [r for r in all_runs if not r.get("interrupted", False)]
    fitness = [r["fitness"] for r in runs]
    feasible = [r["fitness"] for r in runs if r["feasible"]]
    walls = [r["wall_time_s"] for r in runs]
    fm, fs = _mean_std(fitness)
    gm, gs = _mean_std(feasible)
    wm, ws = _mean_std(walls)
    return {
        "key": entry.key,
        "scenario": entry.scenario,
        "controller": entry.controller,
        "label": entry.label,
        "optimizer": entry.optimizer,
        "init": "manual" if entry.optimizer == "none" else entry.init,
        "sigma0": entry.sigma0,
        "controller_options": dict(entry.controller_options),
        "restarts": len(runs),
        "fitness_mean": fm,
        "fitness_std": fs,
        "feasible_fitness_mean": gm,
        "feasible_fitness_std": gs,
        "feasible_fraction": float(np.mean([r["feasible"] for r in runs])) if runs else float("nan"),
        "collision_free_fraction": (
            float(np.mean([r.get("collision_free", np.nan) for r in runs])) if runs else float("nan")
        ),
        # median over the feasible runs: how far from the goal a usable profile ends
        "final_distance_median_m": _median(
            [r["final_distance_m"] for r in runs if r["feasible"] and "final_distance_m" in r]
        ),
        "pybullet_feasible_fraction": _mean([r["pybullet_feasible"] for r in runs if "pybullet_feasible" in r]),
        # the mission's success test (feasible, the end effector within its tolerance at the end)
        "reached_fraction": _mean([r["reached"] for r in runs if "reached" in r]),
        "pybullet_reached_fraction": _mean([r["pybullet_reached"] for r in runs if "pybullet_reached" in r]),
        # over the runs feasible in Pinocchio (a colliding one is pushed away by pybullet's contacts)
        "pybullet_path_rms_max_m": _max(
            [r["pybullet_path_rms_m"] for r in runs if r["feasible"] and "pybullet_path_rms_m" in r]
        ),
        **_mujoco_columns(runs),
        "wall_time_mean_s": wm,
        "wall_time_std_s": ws,
        "step_us": step_us,
        "step_ratio": float("nan"),
        "rollouts_mean": float(np.mean([r["evaluations"] for r in runs])) if runs else float("nan"),
        "backend": all_runs[0]["backend"] if all_runs else "-",
        "interrupted_runs": len(all_runs) - len(runs),
        "runs": all_runs,
    }


def _mujoco_columns(runs: list[dict[str, Any]]) -> dict[str, float]:
    """The MuJoCo replay's fractions and path gap of an entry's runs (NaN without a MuJoCo replay),
    and on contacts the share of runs that fell in Pinocchio and in MuJoCo (NaN elsewhere)."""
    return {
        "fell_fraction": _mean([r["fell"] for r in runs if "fell" in r]),
        "mujoco_fell_fraction": _mean([r["mujoco_fell"] for r in runs if "mujoco_fell" in r]),
        "mujoco_feasible_fraction": _mean([r["mujoco_feasible"] for r in runs if "mujoco_feasible" in r]),
        "mujoco_reached_fraction": _mean([r["mujoco_reached"] for r in runs if "mujoco_reached" in r]),
        "mujoco_path_rms_max_m": _max(
            [r["mujoco_path_rms_m"] for r in runs if r["feasible"] and "mujoco_path_rms_m" in r]
        ),
    }


def _ks_tests(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    from scipy.stats import ks_2samp

    tests = []
    for i, a in enumerate(rows):
        for b in rows[i + 1 :]:
            if a["scenario"] != b["scenario"] or a["restarts"] < 2 or b["restarts"] < 2:
                continue
            fa = [r["fitness"] for r in a["runs"] if not r.get("interrupted", False)]
            fb = [r["fitness"] for r in b["runs"] if not r.get("interrupted", False)]
            if len(fa) < 2 or len(fb) < 2:
                continue
            res = ks_2samp(fa, fb)
            tests.append(
                {
                    "scenario": a["scenario"],
                    "a": label(a),
                    "b": label(b),
                    "statistic": float(res.statistic),
                    "p_value": float(res.pvalue),
                }
            )
    return tests
