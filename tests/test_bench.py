"""The benchmark runner: suites, the table files, the K-S test and the regression check."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
from scipy.stats import ks_2samp

from softprio_qp import bench
from softprio_qp.bench import baseline, report
from softprio_qp.bench.suites import STANDARD_FEWER
from softprio_qp.cli import main
from softprio_qp.errors import ConfigurationError


def _tiny_suite(path, **options):
    """kuka-table, uf learned from the manual profile and the manual profile itself (numpy)."""
    entry = {"scenario": "kuka-table", "controller": "uf", "optimizer": "cmaes", "init": "manual", "sigma0": 0.1}
    if options:
        entry["controller_options"] = options
    suite = {
        "name": "tiny",
        "restarts": 2,
        "generations": 2,
        "entries": [entry, {"scenario": "kuka-table", "controller": "uf", "optimizer": "none"}],
    }
    path.write_text(json.dumps(suite))
    return str(path)


def test_unknown_suite_lists_the_valid_ones():
    with pytest.raises(ConfigurationError, match="paper-jaco, paper-kuka"):
        bench.get_suite("paper-jacco")


def test_builtin_suites_follow_the_paper():
    jaco = bench.get_suite("paper-jaco")
    assert {(e.optimizer, e.init) for e in jaco.entries} == {
        ("none", "manual"),
        ("cmaes", "random"),
        ("cmaes", "manual"),
    }
    assert all(e.sigma0 == 0.5 for e in jaco.entries)
    assert (jaco.restarts, jaco.generations) == (100, 100)
    kuka = bench.get_suite("paper-kuka")
    assert [(e.scenario, e.controller) for e in kuka.entries] == [
        ("kuka-table-paper", "uf"),
        ("kuka-table-paper", "ghc"),
    ]
    assert all(e.sigma0 == 0.1 and e.init == "random" for e in kuka.entries)
    assert (kuka.restarts, kuka.generations) == (20, 80)
    controllers = bench.get_suite("controllers")
    assert {e.controller for e in controllers.entries} >= {"uf", "uf-qp", "ghc"}
    assert {e.scenario for e in controllers.entries} >= {"jaco-wall", "kuka-table"}


def test_run_writes_table_files_and_ks(tmp_path):
    suite = bench.load_suite(_tiny_suite(tmp_path / "suite.json"))
    seen = []
    result = bench.run(
        suite, backend="numpy", out=tmp_path / "out", progress=lambda d, t, e, r: seen.append((d, t)), timing_repeats=1
    )
    assert seen[-1] == (3, 3)  # two restarts of the learned entry, one evaluation of the manual one
    learned, manual = result.rows
    assert learned["restarts"] == 2 and manual["restarts"] == 1
    fitness = [r["fitness"] for r in learned["runs"]]
    assert learned["fitness_mean"] == pytest.approx(np.mean(fitness))
    assert learned["fitness_std"] == pytest.approx(np.std(fitness))
    assert learned["feasible_fraction"] == 1.0
    assert learned["collision_free_fraction"] == 1.0 and manual["collision_free_fraction"] == 1.0
    # learning from the manual profile never ends below it (the start is a candidate)
    assert min(fitness) >= manual["fitness_mean"]
    assert learned["step_us"] > 0 and learned["step_ratio"] == 1.0
    assert [r["seed"] for r in learned["runs"]] == [0, 1]
    assert len(learned["runs"][0]["curve"]) == 2  # best so far per generation
    # the K-S test needs two samples of >= 2 runs: none here (the manual entry is one run)
    assert result.ks == []
    out = tmp_path / "out"
    table = (out / "table.md").read_text()
    assert "kuka-table | uf | cmaes | manual | 2 |" in table
    rows = list(csv.DictReader((out / "table.csv").open()))
    assert [r["key"] for r in rows] == ["kuka-table/uf/cmaes/manual", "kuka-table/uf/none/manual"]
    again = bench.BenchResult.load(out / "results.json")
    assert again.rows[0]["fitness_mean"] == learned["fitness_mean"]
    assert (out / "kuka-table-uf-cmaes-manual" / "seed1" / "result.json").is_file()


def test_ks_matches_scipy_on_the_rows():
    rows = [
        {"scenario": "s", "controller": "a", "optimizer": "cmaes", "init": "random", "restarts": 4,
         "runs": [{"fitness": f} for f in (-0.1, -0.2, -0.15, -1.0)]},
        {"scenario": "s", "controller": "b", "optimizer": "cmaes", "init": "random", "restarts": 3,
         "runs": [{"fitness": f} for f in (-0.3, -0.25, -1.0)]},
        {"scenario": "t", "controller": "a", "optimizer": "cmaes", "init": "random", "restarts": 2,
         "runs": [{"fitness": f} for f in (-0.3, -0.2)]},
    ]  # fmt: skip
    (test,) = report._ks_tests(rows)  # only the pair within scenario "s"
    expected = ks_2samp([-0.1, -0.2, -0.15, -1.0], [-0.3, -0.25, -1.0])
    assert test["p_value"] == pytest.approx(expected.pvalue)
    assert test["statistic"] == pytest.approx(expected.statistic)


def test_check_passes_unchanged_and_fails_with_a_changed_gain(tmp_path, capsys):
    suite = _tiny_suite(tmp_path / "suite.json")
    baseline = tmp_path / "baseline.json"
    common = ["--backend", "numpy", "--quiet", "--no-replay"]
    assert main(["bench", suite, "--out", str(tmp_path / "a"), "--save-baseline", str(baseline), *common]) == 0
    capsys.readouterr()
    # unchanged: the seeded runs repeat, the check passes
    assert main(["bench", suite, "--out", str(tmp_path / "b"), "--check", str(baseline), *common]) == 0
    assert "no regression" in capsys.readouterr().out
    # the controller's regularisation gain changed: the fitness moves and the check says where
    changed = _tiny_suite(tmp_path / "changed.json", lam=1.0)
    assert main(["bench", changed, "--out", str(tmp_path / "c"), "--check", str(baseline), *common]) == 1
    captured = capsys.readouterr()
    assert "regression" in captured.err
    failing = [line for line in captured.out.splitlines() if line.endswith("REGRESSION")]
    assert any(line.startswith("kuka-table/uf/cmaes/manual ") and "fitness mean" in line for line in failing)
    # the manual profile's fitness did not change (lam was changed on the learned entry only)
    assert not any(line.startswith("kuka-table/uf/none/manual ") and "fitness" in line for line in failing)
    assert "baseline" in captured.out and "allowed" in captured.out


def test_check_refuses_other_settings_and_flags_missing_rows(tmp_path):
    suite = bench.load_suite(_tiny_suite(tmp_path / "suite.json"))
    result = bench.run(suite, generations=1, restarts=1, backend="numpy", timing_repeats=1)
    base = bench.BenchResult.from_dict(json.loads(json.dumps(result.to_dict())))
    assert all(d.ok for d in baseline.check(result, base))
    base.rows.append(dict(base.rows[0], key="kuka-table/ghc/cmaes/random"))
    missing = [d for d in baseline.check(result, base) if not d.ok]
    assert [(d.row, d.quantity) for d in missing] == [("kuka-table/ghc/cmaes/random", "row")]
    base.generations = 5
    with pytest.raises(ConfigurationError, match="not comparable"):
        baseline.check(result, base)


def test_timing_ratio_outside_the_factor_is_a_regression():
    row = {
        "key": "s/ghc/cmaes/random",
        "controller": "ghc",
        "step_reference": "uf",
        "fitness_mean": -0.2,
        "feasible_fraction": 1.0,
        "step_ratio": 4.0,
    }
    base = bench.BenchResult("x", 1, 1, 0, [row], [], 0.0, {})
    slower = bench.BenchResult("x", 1, 1, 0, [dict(row, step_ratio=9.0)], [], 0.0, {})
    similar = bench.BenchResult("x", 1, 1, 0, [dict(row, step_ratio=5.0)], [], 0.0, {})
    assert not all(d.ok for d in baseline.check(slower, base))
    assert all(d.ok for d in baseline.check(similar, base))
    # an entry of the reference's own controller: its ratio is noise and is not compared
    same = dict(row, key="s/uf/cmaes/manual", controller="uf", step_ratio=1.3)
    noisy = bench.BenchResult("x", 1, 1, 0, [dict(same, step_ratio=3.9)], [], 0.0, {})
    base_same = bench.BenchResult("x", 1, 1, 0, [same], [], 0.0, {})
    assert [d.quantity for d in baseline.check(noisy, base_same)] == ["fitness mean", "feasible fraction"]


def test_an_interrupted_bench_is_marked_and_counts_only_complete_runs(tmp_path):
    import json
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "bench"
    process = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "softprio_qp.cli",
            "bench",
            "ci",
            "--restarts",
            "4",
            "--generations",
            "20",
            "--workers",
            "2",
            "--quiet",
            "--out",
            str(out),
        ],  # fmt: skip
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    deadline = time.monotonic() + 180.0
    while not list(out.glob("*/seed*/result.json")) and time.monotonic() < deadline:
        assert process.poll() is None, process.communicate()[1]
        time.sleep(0.1)
    process.send_signal(signal.SIGINT)
    _, stderr = process.communicate(timeout=120)
    assert process.returncode == 130, stderr
    content = json.loads((out / "results.json").read_text())
    assert content["interrupted"] is True
    total = sum(len(row["runs"]) for row in content["rows"])
    assert 1 <= total < 3 * 4  # the queued runs never started
    for row in content["rows"]:
        complete = [r for r in row["runs"] if not r["interrupted"]]
        assert row["restarts"] == len(complete) and row["interrupted_runs"] == len(row["runs"]) - len(complete)
    with pytest.raises(ConfigurationError, match="interrupted bench"):
        baseline.check(bench.BenchResult.load(out), bench.BenchResult.load(out))


def test_an_option_that_does_not_apply_to_an_entry_says_which(tmp_path):
    with pytest.raises(ConfigurationError, match="do not apply to entry kuka-table/ghc/cmaes/manual.*Options of 'ghc'"):
        bench.run("ci", controller_options={"lam": 10}, out=tmp_path)
    assert not any(tmp_path.iterdir())  # refused before any run


def test_bench_restarts_run_on_a_dask_scheduler():
    pytest.importorskip("distributed")
    from distributed import LocalCluster

    from softprio_qp.bench.suites import Entry, Suite

    suite = Suite("tiny", "two restarts of kuka-table uf", (Entry("kuka-table", "uf", "cmaes", "manual", 0.1),), 2, 2)
    local = bench.run(suite, workers=1, replay=False, timing_repeats=1)
    with LocalCluster(n_workers=2, threads_per_worker=1, host="127.0.0.1", dashboard_address=None) as cluster:
        remote = bench.run(suite, scheduler=cluster.scheduler_address, replay=False, timing_repeats=1)
    assert [r["fitness"] for r in remote.rows[0]["runs"]] == [r["fitness"] for r in local.rows[0]["runs"]]
    assert [r["params"] for r in remote.rows[0]["runs"]] == [r["params"] for r in local.rows[0]["runs"]]


def test_per_step_costs_are_the_fastest_of_interleaved_rounds():
    """A load burst slows one round of every entry alike, and only ever adds time: the costs are
    each entry's fastest round, measured round-robin, so their ratios survive a busy machine."""
    from softprio_qp.bench.runner import step_costs_us

    calls: list[str] = []

    def timer(name: str, values: list[float]):
        samples = iter(values)

        def once() -> float:
            calls.append(name)
            return next(samples)

        return once

    # round 2 ran while the machine was busy (3x slower for both entries)
    costs = step_costs_us([timer("uf", [10.0, 30.0, 10.5]), timer("ghc", [25.0, 75.0, 24.0])], rounds=3)
    assert costs == [10.0, 24.0]
    assert calls == ["uf", "ghc"] * 3  # interleaved: one of each per round


def test_the_standard_suite_is_every_mission_by_every_controller_from_both_starts():
    standard = bench.get_suite("standard")
    missions = {e.scenario for e in standard.entries}
    standing = {"talos-table", "icub-stand"}
    assert missions == {"jaco-wall", "kuka-table", "icub-table", "panda-shelf", "ur5-via", "iiwa-ball"} | standing
    for mission in missions:
        mine = [e for e in standard.entries if e.scenario == mission]
        assert {e.controller for e in mine} == {"uf", "uf-qp", "ghc", "hqp"}
        for controller in ("uf", "hqp"):
            random, manual = STANDARD_FEWER.get((mission, controller), (10, 5))
            seeds = sorted((e.init, e.restarts) for e in mine if e.controller == controller)
            if mission in standing and controller == "uf":  # no manual profile on two feet
                assert seeds == [("random", random)]
            else:
                assert seeds == [("manual", manual), ("random", random)]
    assert STANDARD_FEWER[("icub-table", "hqp")] == (1, 1)  # the few cells that cost minutes per learn
    assert standard.generations == 80
    assert {(e.init, e.optimizer) for e in standard.entries} == {("random", "cmaes-constrained"), ("manual", "cmaes")}
    ci = bench.get_suite("standard-ci")
    assert ci.generations <= 5 and all(e.restarts == 1 and e.init == "manual" for e in ci.entries)


def test_a_pool_starts_the_runs_on_contacts_first_then_the_largest_robots_keeping_each_runs_entry():
    from softprio_qp.bench.runner import _heaviest_first

    entries = [bench.Entry("kuka-table"), bench.Entry("icub-table"), bench.Entry("talos-table"), bench.Entry("ur5-via")]
    jobs = [(i, (entries[i], seed)) for i in range(len(entries)) for seed in (0, 1)]
    ordered = _heaviest_first(jobs, entries)
    assert sorted(ordered) == sorted(jobs)  # the same jobs, each still booked to its entry
    assert [entries[i].scenario for i, _ in ordered[::2]] == ["talos-table", "icub-table", "kuka-table", "ur5-via"]
    assert [args[1] for _, args in ordered[:2]] == [0, 1]  # an entry's seeds in their order


def test_entries_run_their_own_restarts_unless_the_run_says_otherwise(tmp_path):
    suite = bench.Suite(
        "own",
        "two entries with their own seed counts",
        (
            bench.Entry("kuka-table", "uf", "cmaes", "manual", 0.1, restarts=2),
            bench.Entry("kuka-table", "uf", "cmaes", "random", 0.1, restarts=1),
        ),
        restarts=5,
        generations=1,
    )
    result = bench.run(suite, backend="numpy", replay=False, timing_repeats=1)
    assert [row["restarts"] for row in result.rows] == [2, 1]
    assert "restarts as in the tables" in result.markdown()
    again = bench.run(suite, restarts=1, backend="numpy", replay=False, timing_repeats=1)
    assert [row["restarts"] for row in again.rows] == [1, 1]
    with pytest.raises(ConfigurationError, match="its missions: kuka-table"):
        bench.run(suite, missions=["ur5-via"], replay=False)
    with pytest.raises(ConfigurationError, match="'restarts' must be a whole number"):  # refused when built
        bench.Entry("kuka-table", restarts=0)


def _row(mission, controller, init, outcomes):
    """A result row of ``(fitness, reached)`` runs."""
    runs = [{"fitness": f, "feasible": f > -1.0, "reached": r, "pybullet_reached": r} for f, r in outcomes]
    key = f"{mission}/{controller}/cmaes/{init}"
    return {"key": key, "scenario": mission, "controller": controller, "optimizer": "cmaes", "init": init, "runs": runs}


def test_the_summary_ranks_by_missions_accomplished_then_fitness():
    from softprio_qp.bench.summary import pairwise_p_values, standings, summary_markdown

    rows = [
        _row("m", "uf", "random", [(-0.1, True), (-1.0, False)]),
        _row("m", "uf", "manual", [(-0.1, True)]),
        _row("m", "ghc", "random", [(-0.05, True), (-0.06, True)]),
        _row("m", "hqp", "random", [(-0.2, True), (-0.3, True)]),
    ]
    ranked = standings(rows)["m"]
    # ghc and hqp accomplished 2/2, uf 2/3; between the first two the fitness decides
    assert [s.controller for s in ranked] == ["ghc", "hqp", "uf"]
    assert ranked[2].by_init == {"random": (1, 2), "manual": (1, 1)} and ranked[2].reached == 2
    ks = [
        {"scenario": "m", "a": "uf (cmaes, random)", "b": "ghc (cmaes, random)", "statistic": 1.0, "p_value": 0.3},
        {"scenario": "m", "a": "uf (cmaes, manual)", "b": "hqp (cmaes, random)", "statistic": 1.0, "p_value": 0.9},
    ]
    assert pairwise_p_values(rows, ks, "m") == {"uf vs ghc (random)": 0.3}  # like with like only
    table = summary_markdown(rows, ks)
    assert "| m | ghc 2/2 (random 2/2), -0.0550 | hqp 2/2 (random 2/2), -0.2500 |" in table
    assert "| mission | uf vs ghc |" in table and "| m | 0.3 |" in table
    # a run reached in Pinocchio but not in its pybullet replay did not accomplish the mission
    rows[2]["runs"][0]["pybullet_reached"] = False
    assert standings(rows)["m"][0].controller == "hqp"


def test_a_bench_replays_in_the_simulators_it_is_told_and_refuses_others(tmp_path):
    from softprio_qp.bench import replay_simulators

    assert replay_simulators(True) == ("pybullet",) and replay_simulators(False) == ()
    assert replay_simulators(["mujoco", "pybullet", "mujoco"]) == ("mujoco", "pybullet")
    with pytest.raises(ConfigurationError, match="replay simulator"):
        replay_simulators(["gazebo"])
    args = ["bench", "ci", "--missions", "kuka-table", "--restarts", "1", "--generations", "1", "--quiet"]
    assert main([*args, "--no-replay", "--replay-sims", "mujoco", "--out", str(tmp_path / "a")]) == 2
    assert main([*args, "--replay-sims", "pybullet,gazebo", "--out", str(tmp_path / "b")]) == 2
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()  # refused before any run
    suite = bench.Suite("one", "", [bench.Entry("kuka-table", "uf", "none", "manual")], 1, 1)
    result = bench.run(suite, replay=["pybullet", "mujoco"], timing_repeats=1)
    [row] = result.rows
    assert row["mujoco_reached_fraction"] == row["pybullet_reached_fraction"]  # both replays at 4 substeps
    assert 0.0 < row["mujoco_path_rms_max_m"] < 5e-3 and "reached in MuJoCo" in result.markdown()
    assert "reached in MuJoCo" not in bench.run(suite, timing_repeats=1).markdown()


def _suite_schema_validator():
    import jsonschema

    schema = json.loads(bench.suites.SCHEMA.read_text())
    jsonschema.Draft202012Validator.check_schema(schema)
    return jsonschema.Draft202012Validator(schema)


def test_the_sample_suite_and_every_built_in_suite_meet_the_shipped_schema(tmp_path):
    from dataclasses import asdict, fields

    from .conftest import ROOT

    validator = _suite_schema_validator()
    sample = json.loads((ROOT / "examples" / "suite.json").read_text())
    validator.validate(sample)
    assert len(bench.load_suite(ROOT / "examples" / "suite.json").entries) == 5
    for name in bench.suites.suite_names():
        suite = bench.get_suite(name)
        data = {"name": suite.name, "description": suite.description, "restarts": suite.restarts,
                "generations": suite.generations, "entries": [asdict(e) for e in suite.entries]}  # fmt: skip
        validator.validate(json.loads(json.dumps(data)))
    schema = validator.schema
    assert set(schema["$defs"]["entry"]["properties"]) == {f.name for f in fields(bench.Entry)}
    assert set(schema["properties"]) == set(bench.suites.SUITE_KEYS)


@pytest.mark.parametrize(
    "change",
    [
        {"init": "warm"},
        {"sigma0": -1},
        {"sigma0": True},
        {"restarts": 0},
        {"label": "a/b"},
        {"controller_options": "lam=3"},
        {"seed": 3},
        {"scenario": ""},
    ],
    ids=lambda c: next(iter(c)),
)
def test_the_schema_refuses_what_load_suite_refuses(tmp_path, change):
    validator = _suite_schema_validator()
    entry = {"scenario": "jaco-wall", "controller": "uf", **change}
    for data in ({"entries": [entry]}, {"entries": [{"scenario": "jaco-wall"}], "seeds": 3}):
        path = tmp_path / "suite.json"
        path.write_text(json.dumps(data))
        assert not validator.is_valid(data)
        with pytest.raises(ConfigurationError):
            bench.load_suite(path)


def test_a_labelled_entry_is_its_own_row_and_an_evaluation_hides_no_pair():
    from softprio_qp.bench.summary import controller_name, pairwise_p_values, standings

    def row(controller, optimizer="cmaes", label=None, fitness=-0.1):
        runs = [{"fitness": fitness, "reached": True, "feasible": True}]
        return {"scenario": "m", "controller": controller, "optimizer": optimizer, "init": "manual",
                "label": label, "runs": runs}  # fmt: skip

    rows = [
        row("uf"),
        row("uf", "none", fitness=-0.3),
        row("uf-qp", fitness=-0.2),
        row("uf", label="lam300", fitness=-0.05),
    ]
    assert controller_name(rows[3]) == "uf [lam300]" and controller_name(rows[0]) == "uf"
    assert [s.controller for s in standings(rows)["m"]] == ["uf [lam300]", "uf", "uf-qp"]
    ks = [{"scenario": "m", "a": "uf (cmaes, manual)", "b": "uf-qp (cmaes, manual)", "p_value": 0.1}]
    assert pairwise_p_values(rows, ks, "m") == {"uf vs uf-qp (manual)": 0.1}


def test_a_mission_on_contacts_replays_on_mujocos_floor_and_counts_falls(tmp_path):
    suite = tmp_path / "stand.json"
    suite.write_text(json.dumps({"name": "stand", "restarts": 1, "generations": 1, "entries": [
        {"scenario": "talos-table", "controller": "hqp", "optimizer": "none"},
    ]}))  # fmt: skip
    result = bench.run(bench.load_suite(suite), backend="numpy", out=tmp_path / "out", timing_repeats=1)
    [row] = result.rows
    run = row["runs"][0]
    assert "pybullet_reached" not in run and run["mujoco_reached"] and not run["mujoco_fell"] and not run["fell"]
    assert row["fell_fraction"] == 0.0 and row["mujoco_fell_fraction"] == 0.0 and row["mujoco_reached_fraction"] == 1.0
    table = (tmp_path / "out" / "table.md").read_text()
    assert "| fell | fell in MuJoCo |" in table and "reached in MuJoCo" in table
