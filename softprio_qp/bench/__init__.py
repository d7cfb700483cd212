"""Controller-vs-controller benchmarks: suites of learning runs, their table, and regression checks.

A :class:`Suite` is a list of :class:`Entry` (scenario x controller x optimiser x initialisation);
:func:`run` learns every entry ``restarts`` times (seeds ``seed .. seed + restarts - 1``), times
one control step of each entry's controller in the same process, runs the two-sample
Kolmogorov-Smirnov test between the entries of each scenario, and returns a
:class:`BenchResult` that writes ``table.md``, ``table.csv`` and ``results.json``.

:func:`check` compares a result with a committed baseline (a ``results.json``, optionally with a
``tolerances`` block): every baseline row must be there, its mean fitness within
``fitness_abs``, its feasible fraction not lower, and its per-step cost *relative to the
scenario's reference entry measured in the same run* within a factor ``timing_factor`` — raw
microseconds differ between machines, ratios much less. Cost ratios are compared only between
different controllers (an entry of the reference's own controller has a ratio of 1 up to noise).
"""

from .baseline import Difference, check, diff_table
from .report import DEFAULT_TOLERANCES, BenchResult
from .runner import replay_simulators, run, step_cost_us
from .suites import Entry, Suite, get_suite, load_suite, suite_names

__all__ = [
    "DEFAULT_TOLERANCES",
    "BenchResult",
    "Difference",
    "Entry",
    "Suite",
    "check",
    "diff_table",
    "get_suite",
    "load_suite",
    "replay_simulators",
    "run",
    "step_cost_us",
    "suite_names",
]
