"""Hardening round four (issue 38), items 4-11: concurrent writers, one check per option whatever
its route, bounds on every number, no dangling symlink followed, children that die with their
parent, strict JSON, the Python API's own errors, and the smaller ones. Items 1-3 (the exported
C) are in tests/test_export_safety.py."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from softprio_qp import Problem, learn, scenarios
from softprio_qp.compiled.build import compiler
from softprio_qp.errors import ConfigurationError, SoftPrioError
from softprio_qp.outputs import FolderLock
from softprio_qp.run_config import Execution, Keep, Search


def cli(*args: str, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "softprio_qp.cli", *args], capture_output=True, text=True, timeout=timeout
    )


@pytest.fixture(scope="module")
def run_folder(tmp_path_factory):  # type: ignore[no-untyped-def]
    """A 1-generation uf run of jaco-wall (numpy backend)."""
    out = tmp_path_factory.mktemp("round4") / "run"
    learn("jaco-wall", "uf", generations=1, seed=0, execution=Execution(backend="numpy"), keep=Keep(out=out))
    return out


# -- item 4: two writers to one folder --------------------------------------------------------------
def test_item4_a_second_writer_to_a_held_folder_is_refused_with_the_holders_pid(tmp_path, run_folder):
    target = tmp_path / "busy"
    with FolderLock(target):
        for args in (
            ["learn", "kuka-table", "--generations", "1", "--out", str(target), "--quiet"],
            ["bench", "ci", "--generations", "1", "--restarts", "1", "--out", str(target), "--quiet", "--no-replay"],
            ["export", str(run_folder), "--c", str(target), "--no-build"],
        ):
            done = cli(*args)
            assert done.returncode == 2, (args, done.stderr)
            assert f"is being written by another softprio run (PID {os.getpid()})" in done.stderr, done.stderr
    assert not target.exists() or not any(target.iterdir())  # nothing written by the refused runs
    with FolderLock(target):  # released: the next writer takes it
        pass


def test_item4_two_learns_started_together_into_one_folder_one_wins_nothing_is_lost(tmp_path):
    out = tmp_path / "shared"
    args = [sys.executable, "-m", "softprio_qp.cli", "learn", "kuka-table", "--generations", "150", "--quiet"]
    first = subprocess.Popen([*args, "--seed", "0", "--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    lock = tmp_path / ".shared.softprio-lock"
    deadline = time.time() + 120
    while not lock.exists() and time.time() < deadline and first.poll() is None:
        time.sleep(0.05)
    second = cli("learn", "kuka-table", "--generations", "150", "--quiet", "--seed", "1", "--out", str(out))
    first.communicate(timeout=600)
    assert first.returncode == 0 and second.returncode == 2
    # refused by the lock while the first runs (or, had it ended, by its result): never both written
    assert f"(PID {first.pid})" in second.stderr or "already holds a run" in second.stderr
    result = json.loads((out / "result.json").read_text())
    assert result["seed"] == 0 and result["generations"] == 150  # the winner's run, whole
    assert not lock.exists()


# -- item 5: one validator per option, whatever the route ------------------------------------------
@pytest.mark.parametrize(
    "option, message",
    [
        ("popsize=-3", "optimizer option 'popsize' is the run's own: give it as --popsize"),
        ("popsize=1e9", "optimizer option 'popsize' is the run's own: give it as --popsize"),
        ("seed=4", "optimizer option 'seed' is the run's own: give it as --seed"),
    ],
)
def test_item5_an_option_of_the_run_given_as_an_optimizer_option_is_refused(option, message):
    done = cli("learn", "kuka-table", "--generations", "1", "--optimizer-option", option)
    assert done.returncode == 2 and message in done.stderr and "Traceback" not in done.stderr
    with pytest.raises(ConfigurationError, match=message.split(":")[0]):
        key, value = option.split("=")
        learn("kuka-table", generations=1, optimizer_options={key: float(value)})


def test_item5_the_same_check_on_every_route():
    # a flag and the Python API give the same message, naming the range
    done = cli("learn", "kuka-table", "--sigma0", "1e308")
    assert done.returncode == 2 and "sigma0 (the initial exploration) must be a number in [1e-12, 1000]" in done.stderr
    for sigma0 in (1e308, 2.225073858507e-311):  # the second a subnormal, which overflowed CMA-ES's 1/sigma mid-run
        with pytest.raises(
            ConfigurationError, match=r"sigma0 \(the initial exploration\) must be a number in \[1e-12, 1000\]"
        ):
            learn("kuka-table", sigma0=sigma0)
    for options in ({"damping": float("inf")}, {"damping": "inf"}, {"damping": -1.0}):
        with pytest.raises(ConfigurationError, match=r"damping must be a number in \[0, 1e\+12\]"):
            Problem.of("kuka-table", "uf", controller_options=options)
    done = cli("evaluate", "kuka-table", "--option", "damping=inf")
    assert done.returncode == 2 and "damping must be a number in [0, 1e+12], got 'inf'" in done.stderr


# -- item 6: replay's substeps bounded --------------------------------------------------------------
def test_item6_replay_refuses_a_billion_substeps_at_once(run_folder):
    start = time.perf_counter()
    done = cli("replay", str(run_folder), "--substeps", "1000000000")
    assert done.returncode == 2 and "substeps must be a whole number in [1, 10000]" in done.stderr
    assert time.perf_counter() - start < 60  # refused before any episode


# -- item 7: a dangling symlink is not followed -----------------------------------------------------
def test_item7_a_dangling_symlink_as_the_export_folder_is_refused(tmp_path, run_folder):
    target = tmp_path / "nowhere" / "deep"
    link = tmp_path / "c"
    link.symlink_to(target)
    done = cli("export", str(run_folder), "--c", str(link), "--no-build")
    assert done.returncode == 2 and "is a symbolic link to" in done.stderr and "which does not exist" in done.stderr
    assert not target.exists() and not target.parent.exists()
    out_link = tmp_path / "out"
    out_link.symlink_to(tmp_path / "gone")
    with pytest.raises(ConfigurationError, match="symbolic link"):
        learn("kuka-table", generations=1, keep=Keep(out=out_link))


# -- item 8: children die with their parent; an interrupted export says so --------------------------
def _children_named(name: str) -> list[int]:
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                if (entry / "comm").read_text().strip() == name:
                    found.append(int(entry.name))
            except OSError:
                continue
    return found


@pytest.mark.skipif(compiler() is None or not sys.platform.startswith("linux"), reason="needs a C compiler and Linux")
def test_item8_kill_9_of_export_takes_its_harness_with_it(tmp_path, run_folder):
    before = set(_children_named("harness"))
    export = subprocess.Popen(
        [sys.executable, "-m", "softprio_qp.cli", "export", str(run_folder), "--c", str(tmp_path / "c"), "--calls",
         "100000000"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    deadline, harness = time.time() + 240, []
    while time.time() < deadline and not harness:
        harness = sorted(set(_children_named("harness")) - before)
        time.sleep(0.1)
    assert harness, "the harness never started"
    export.send_signal(signal.SIGKILL)
    export.wait(timeout=30)
    deadline = time.time() + 10
    while time.time() < deadline and set(harness) & set(_children_named("harness")):
        time.sleep(0.1)
    assert not set(harness) & set(_children_named("harness"))  # it died with its parent


@pytest.mark.skipif(compiler() is None, reason="needs a C compiler")
def test_item8_an_interrupted_export_is_marked_and_says_so(tmp_path, run_folder):
    folder = tmp_path / "c"
    cli("export", str(run_folder), "--c", str(folder), "--no-build")
    manifest = json.loads((folder / "export.json").read_text())
    assert manifest["state"] == "sources"
    manifest["state"] = "written"  # what an export cut short between its sources and its check leaves
    (folder / "export.json").write_text(json.dumps(manifest))
    done = cli("export", str(run_folder), "--c", str(folder), "--no-build")
    assert done.returncode == 2 and "holds an interrupted export (its build or check did not finish)" in done.stderr
    assert cli("export", str(run_folder), "--c", str(folder), "--no-build", "--overwrite").returncode == 0


# -- item 9: strict JSON in and out ----------------------------------------------------------------
def test_item9_infinity_in_a_result_is_refused_and_every_json_written_is_strict(tmp_path, run_folder):
    tampered = tmp_path / "run"
    shutil.copytree(run_folder, tampered)
    text = (tampered / "result.json").read_text()
    data = json.loads(text)
    data["controller_options"]["damping"] = 1.0
    (tampered / "result.json").write_text(json.dumps(data).replace('"damping": 1.0', '"damping": Infinity'))
    done = cli("export", str(tampered), "--c", str(tmp_path / "c"), "--no-build")
    assert done.returncode == 2 and "Infinity is not JSON" in done.stderr
    assert not (tmp_path / "c").exists()
    for name in ("NaN", "-Infinity"):
        (tampered / "result.json").write_text(text.replace('"seed": 0', f'"seed": {name}'))
        assert "is not JSON" in cli("replay", str(tampered), "--sim", "mujoco").stderr

    # what the project writes parses as strict JSON
    def refuse(constant: str) -> None:
        raise AssertionError(f"a file the project wrote holds {constant}")

    for path in run_folder.glob("*.json"):
        json.loads(path.read_text(), parse_constant=refuse)


# -- item 10: the Python API raises the project's errors --------------------------------------------
def test_item10_the_python_api_raises_the_projects_own_errors():
    from softprio_qp.plant import Plant
    from softprio_qp.randomisation import dynamics_space

    kuka = scenarios.make("kuka-table")
    space = kuka.dynamics
    cases = [
        (lambda: space.variant(kuka, np.zeros(2)), "needs 12 entries"),
        (lambda: space.variant(kuka, np.full(space.dim, np.nan)), "outside"),
        (lambda: dynamics_space(kuka.robot, held_out_seed=-1), r"held_out_seed must be a whole number in \[0"),
        (lambda: dynamics_space(kuka.robot, n_held_out=10**12), r"n_held_out must be a whole number in \[1, 1e\+06\]"),
        (lambda: Plant.of(kuka.robot, mass_scale="abc"), "mass_scale must be a number or one per joint"),
    ]
    for call, message in cases:
        with pytest.raises(SoftPrioError, match=message):
            call()


# -- item 11: the smaller ones ----------------------------------------------------------------------
def test_item11_a_suite_with_a_key_given_twice_is_refused(tmp_path):
    from softprio_qp.bench.suites import load_suite

    entry = '{"scenario": "kuka-table", "controller": "uf", "optimizer": "cmaes", "init": "manual"}'
    (tmp_path / "suite.json").write_text(f'{{"name": "s", "restarts": 1, "restarts": 2, "entries": [{entry}]}}')
    with pytest.raises(ConfigurationError, match="the key 'restarts' appears more than once"):
        load_suite(tmp_path / "suite.json")


def test_item11_the_duplicate_label_message_fits_the_entries(tmp_path):
    from softprio_qp.bench.suites import load_suite

    entry = '{"scenario": "kuka-table", "controller": "uf", "optimizer": "cmaes", "init": "manual", "label": "a"}'
    (tmp_path / "suite.json").write_text(f'{{"name": "s", "restarts": 1, "entries": [{entry}, {entry}]}}')
    with pytest.raises(ConfigurationError, match="give them different labels"):
        load_suite(tmp_path / "suite.json")
    plain = entry.replace(', "label": "a"', "")
    (tmp_path / "suite.json").write_text(f'{{"name": "s", "restarts": 1, "entries": [{plain}, {plain}]}}')
    with pytest.raises(ConfigurationError, match="give one a 'label'"):
        load_suite(tmp_path / "suite.json")


def test_item11_a_full_disk_while_checkpointing_costs_the_checkpoint_not_the_run(tmp_path, monkeypatch, capsys):
    from softprio_qp import checkpoint as ck
    from softprio_qp import records

    short = scenarios.make("kuka-table").with_horizon(0.3)
    real = records.write_together
    calls = {"n": 0}

    def full_from_the_second(files):  # type: ignore[no-untyped-def]
        calls["n"] += 1
        if calls["n"] >= 2:
            raise OSError(28, "No space left on device")
        real(files)

    monkeypatch.setattr(ck, "write_together", full_from_the_second)
    out, folder = tmp_path / "out", tmp_path / "ck"
    result = learn(
        short, generations=3, popsize=4, execution=Execution(backend="numpy"), keep=Keep(out=out, checkpoint=folder)
    )
    assert result.generations == 3 and (out / "result.json").is_file()  # the run went on, its result written
    assert "checkpoint of generation 2 not written" in capsys.readouterr().err
    assert ck.load_checkpoint(folder).done == 1  # the last pair written, whole


# -- the public API, random arguments: only the project's errors -------------------------------------
ANYTHING = st.one_of(
    st.none(), st.booleans(), st.integers(-10**12, 10**12), st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=8), st.lists(st.floats(allow_nan=True), max_size=4),
    st.dictionaries(st.text(max_size=4), st.integers(), max_size=2),
)  # fmt: skip
ENTRY_POINTS = ["problem-scenario", "problem-controller", "problem-options", "rollout-params", "plant", "dynamics"]


def _a_long_valid_run(field: str, value: object) -> bool:
    """A count the run accepts and that would make it long (a legitimate run, not an error path:
    a property test cannot afford a thousand generations, or a million candidates, per example)."""
    from softprio_qp.errors import ConfigurationError
    from softprio_qp.run_config import MAX_GENERATIONS, check_memory

    if not isinstance(value, int) or isinstance(value, bool):
        return False
    if field == "generations":
        return 3 < value <= MAX_GENERATIONS
    if field != "popsize" or value <= 8:
        return False
    try:
        check_memory(value, 5)  # what the run refuses up front is an error path: keep it
    except ConfigurationError:
        return False
    return True


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    field=st.sampled_from(["generations", "popsize", "sigma0", "seed", "init", "optimizer", "optimizer_options"]),
    value=ANYTHING,
)
def test_learn_with_any_search_value_raises_only_the_projects_errors(field, value):
    assume(not _a_long_valid_run(field, value))
    short = scenarios.make("kuka-table").with_horizon(0.1)
    search = Search(generations=1, popsize=2)
    try:
        learn(short, search=search.but(**{field: value}), execution=Execution(backend="numpy"))
    except SoftPrioError:
        pass


@settings(max_examples=80, deadline=None)
@given(
    which=st.sampled_from([*ENTRY_POINTS, "scenario"]),
    value=ANYTHING,
)  # fmt: skip
def test_the_public_entry_points_with_any_argument_raise_only_the_projects_errors(which, value):
    from softprio_qp import Scenario, rollout
    from softprio_qp.plant import Plant
    from softprio_qp.randomisation import dynamics_space

    kuka = scenarios.make("kuka-table")
    calls = {
        "problem-scenario": lambda: Problem.of(value, "uf"),
        "problem-controller": lambda: Problem.of(kuka, value),
        "problem-options": lambda: Problem.of(kuka, "uf", controller_options=value),
        "rollout-params": lambda: rollout(kuka.with_horizon(0.05), "uf", value),
        "plant": lambda: Plant.of(kuka.robot, mass_scale=value),
        "dynamics": lambda: dynamics_space(kuka.robot, mass=value),
        "scenario": lambda: Scenario(
            name="x", robot=kuka.robot, tasks=kuka.tasks, q0=value, fitness=kuka.fitness, end_effector=kuka.end_effector
        ),
    }
    try:
        calls[which]()
    except SoftPrioError:
        pass


def test_a_popsize_of_hundreds_of_digits_is_refused_not_overflowed():
    """Found by tests/test_fuzz.py in a resumed checkpoint: the memory check divided the bytes a
    300-digit population needs into a float, which overflowed (a traceback, not an error)."""
    from softprio_qp.run_config import check_memory

    with pytest.raises(ConfigurationError, match=r"popsize 888888888888\.\.\. \(300 digits\) needs about"):
        check_memory(int("8" * 300), 20)
