"""Hardening, round three: what an adversary tried and the fuzz tests did not generate.

Each class is fixed at its root (``userfiles`` reads every file a user hands over, ``outputs``
guards every folder and file written, ``RunConfig``/``check_numbers`` checks every number and
option wherever it comes from); each test here is one of the reported cases.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest

from softprio_qp import controllers, learn, robots, rollout, scenarios
from softprio_qp.cli import main
from softprio_qp.errors import ConfigurationError, SoftPrioError
from softprio_qp.fitness import ReachingFitness
from softprio_qp.obstacles import Box, HalfSpace, MovingSphere
from softprio_qp.robots.robot import from_urdf
from softprio_qp.run_config import Execution, Keep
from softprio_qp.userfiles import read_array, read_arrays, read_json

CLI = [sys.executable, "-m", "softprio_qp.cli"]


def run(argv: list[str]) -> tuple[int, str]:
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            code = main(argv)
        except SystemExit as exc:
            code = int(exc.code or 0)
    return code, err.getvalue()


def refused(argv: list[str], match: str) -> None:
    code, err = run(argv)
    assert code == 2 and "Traceback" not in err, (argv, code, err)
    assert match in err, (argv, err)


@pytest.fixture(scope="module")
def checkpointed(tmp_path_factory):
    """A checkpoint of one ur5-via generation (numpy backend) and its run's folder."""
    root = tmp_path_factory.mktemp("ckpt")
    learn(
        "ur5-via",
        generations=1,
        seed=0,
        execution=Execution(backend="numpy"),
        keep=Keep(checkpoint=root / "ck", out=root / "run"),
    )
    return root


def _edited_checkpoint(source: Path, target: Path, edit) -> Path:  # type: ignore[no-untyped-def]
    target.mkdir()
    for name in ("checkpoint.json", "checkpoint.npz"):
        (target / name).write_bytes((source / name).read_bytes())
    data = json.loads((target / "checkpoint.json").read_text())
    edit(data)
    (target / "checkpoint.json").write_text(json.dumps(data))
    return target


# -- readers: structure, size, depth, numeric range, file kind -----------------------------------
def test_every_reader_refuses_what_would_crash_or_hang_it(tmp_path):
    deep = tmp_path / "deep.json"
    deep.write_text("[" * 100_000 + "]" * 100_000)
    digits = tmp_path / "digits.json"
    digits.write_text("9" * 5000)
    fifo = tmp_path / "fifo.json"
    os.mkfifo(fifo)
    zero = tmp_path / "zero.json"
    zero.symlink_to("/dev/zero")
    for path, match in ((deep, "nested too deeply"), (digits, "digits"), (fifo, "not a regular file"),
                        (zero, "not a regular file"), (tmp_path, "is a folder")):  # fmt: skip
        with pytest.raises(ConfigurationError, match=match):
            read_json(path, "file")
    header = io.BytesIO()
    np.lib.format.write_array_header_1_0(header, {"descr": "<f8", "fortran_order": False, "shape": (10**15,)})
    (tmp_path / "bomb.npy").write_bytes(header.getvalue())
    with pytest.raises(ConfigurationError, match="claims 8000000000000000 bytes"):
        read_array(tmp_path / "bomb.npy", "array")
    with zipfile.ZipFile(tmp_path / "bomb.npz", "w", zipfile.ZIP_DEFLATED) as archive:
        archive.writestr("u.npy", header.getvalue())
        archive.writestr("big.npy", b"\0" * (5 * 2**20))  # inflates; the header check comes first
    with pytest.raises(ConfigurationError, match="too large"):
        read_arrays(tmp_path / "bomb.npz", "rollout")


def test_numbers_out_of_range_are_one_line_errors(tmp_path, checkpointed):
    # 1e400 is written as Infinity, which is not JSON (a strict read refuses it before any check)
    huge_int = _edited_checkpoint(checkpointed / "ck", tmp_path / "a", lambda d: d["config"].update(seed=1e400))
    refused(["learn", "--resume", str(huge_int), "--quiet", "--out", str(tmp_path / "o1")], "Infinity is not JSON")
    (huge_int / "checkpoint.json").write_text((huge_int / "checkpoint.json").read_text().replace("Infinity", "1e400"))
    refused(
        ["learn", "--resume", str(huge_int), "--quiet", "--out", str(tmp_path / "o3")], "1e400 is not a finite number"
    )
    huge_float = tmp_path / "b"
    _edited_checkpoint(checkpointed / "ck", huge_float, lambda d: None)
    text = (huge_float / "checkpoint.json").read_text().replace('"sigma0": ', '"sigma0": ' + "9" * 400 + ', "x": ')
    (huge_float / "checkpoint.json").write_text(text)
    refused(["learn", "--resume", str(huge_float), "--quiet", "--out", str(tmp_path / "o2")], "too large a number")


def test_a_suite_that_is_a_fifo_or_a_device_is_refused_at_once(tmp_path):
    fifo = tmp_path / "suite.json"
    os.mkfifo(fifo)
    start = time.perf_counter()
    refused(["bench", str(fifo), "--out", str(tmp_path / "b")], "not a regular file")
    assert time.perf_counter() - start < 10.0
    zero = tmp_path / "zero.json"
    zero.symlink_to("/dev/zero")
    refused(["bench", str(zero), "--out", str(tmp_path / "b")], "not a regular file")


# -- nothing written outside the folder asked for -------------------------------------------------
def test_a_checkpoints_out_is_data_not_a_place_to_write(tmp_path, checkpointed):
    root = _edited_checkpoint(checkpointed / "ck", tmp_path / "root", lambda d: d.update(out="/"))
    refused(["learn", "--resume", str(root), "--quiet"], "holds other files")
    assert not Path("/result.json").exists()
    other = tmp_path / "other-run"
    other.mkdir()
    (other / "result.json").write_text("{}")
    theirs = _edited_checkpoint(checkpointed / "ck", tmp_path / "theirs", lambda d: d.update(out=str(other)))
    refused(["learn", "--resume", str(theirs), "--quiet"], "already holds a run")
    assert (other / "result.json").read_text() == "{}"
    with pytest.raises(ConfigurationError, match="the checkpoint's out"):
        learn(keep=Keep(resume=theirs))


def test_a_resumed_run_may_replace_its_own_result(tmp_path):
    folder = tmp_path / "run"
    learn("ur5-via", generations=1, execution=Execution(backend="numpy"), keep=Keep(checkpoint=folder, out=folder))
    recorded = json.loads((folder / "result.json").read_text())
    assert recorded["checkpoint"] == str(folder.resolve())
    # the checkpoint records where it writes as an absolute path: a resume from elsewhere writes there
    assert json.loads((folder / "checkpoint.json").read_text())["out"] == str(folder.resolve())
    code, err = run(["learn", "--resume", str(folder), "--quiet", "--generations", "1"])  # its own value
    assert code == 0, err


def test_bench_entries_and_suite_names_are_checked_as_data(tmp_path):
    entry = {"scenario": "ur5-via", "controller": "uf", "init": "manual"}
    twins = {"entries": [dict(entry, sigma0=0.5), dict(entry, sigma0=1.0)]}
    cases = [
        (twins, "share the key"),
        ({"name": "../../../x", "entries": [entry]}, "not a path"),
        ({"entries": []}, "has no entries"),
        ({"entries": [dict(entry, sigma0="abc")]}, "'sigma0' must be a positive number"),
        ({"entries": [dict(entry, controller_options="lam=3")]}, "'controller_options' must be an object"),
        ({"entries": [entry], "restarts": 1e400}, "Infinity is not JSON"),
    ]
    for k, (suite, match) in enumerate(cases):
        path = tmp_path / f"suite{k}.json"
        path.write_text(json.dumps(suite))
        refused(["bench", str(path), "--out", str(tmp_path / f"b{k}")], match)
    labelled = {"entries": [dict(entry, sigma0=0.5), dict(entry, sigma0=1.0, label="wide")]}
    (tmp_path / "ok.json").write_text(json.dumps(labelled))
    from softprio_qp import bench

    assert [e.key for e in bench.get_suite(str(tmp_path / "ok.json")).entries][1].endswith("/wide")


def test_evaluate_does_not_replace_a_runs_rollout(tmp_path, checkpointed):
    target = checkpointed / "run" / "rollout.npz"
    before = target.read_bytes()
    refused(["evaluate", "ur5-via", "--out", str(target)], "exists: pass --overwrite")
    assert target.read_bytes() == before


def test_every_output_is_checked_before_the_work(tmp_path, checkpointed):
    a_file = tmp_path / "file"
    a_file.write_text("")
    start = time.perf_counter()
    refused(["learn", "ur5-via", "--checkpoint", str(a_file), "--out", str(tmp_path / "o")], "is a file")
    refused(["learn", "ur5-via", "--checkpoint", str(a_file / "sub"), "--out", str(tmp_path / "o")], "is a file")
    with pytest.raises(ConfigurationError, match="is a file"):
        learn("ur5-via", generations=1, keep=Keep(out=a_file))
    refused(["bench", "ci", "--save-baseline", str(a_file / "b.json"), "--out", str(tmp_path / "b")], "is a file")
    refused(["replay", str(checkpointed / "run"), "--html", str(tmp_path)], "is a folder")
    assert time.perf_counter() - start < 30.0  # refused at once, not after a run


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_a_read_only_folder_is_refused_before_the_run(tmp_path):
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        refused(["learn", "ur5-via", "--checkpoint", str(locked / "ck")], "cannot be written")
        refused(["bench", "ci", "--save-baseline", str(locked / "b.json"), "--out", str(tmp_path / "b")], "cannot")
    finally:
        locked.chmod(0o700)


# -- signals and dead parents ---------------------------------------------------------------------
def _start_learn(out: Path, *extra: str) -> subprocess.Popen:  # type: ignore[type-arg]
    argv = [*CLI, "learn", "ur5-via", "--generations", "500", "--backend", "numpy", "--quiet", "--out", str(out)]
    return subprocess.Popen([*argv, *extra], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def _wait_for(condition, process, seconds: float = 120.0) -> None:  # type: ignore[no-untyped-def]
    """Poll ``condition()`` until it holds (the run is where the test wants it)."""
    deadline = time.monotonic() + seconds
    while not condition():
        assert process.poll() is None, process.stderr.read()
        assert time.monotonic() < deadline, "the run never got there"
        time.sleep(0.2)


def test_sighup_ends_a_run_with_its_best_result(tmp_path):
    process = _start_learn(tmp_path / "run", "--checkpoint", str(tmp_path / "ck"))
    _wait_for(lambda: (tmp_path / "ck" / "checkpoint.json").is_file(), process)  # a generation done
    process.send_signal(signal.SIGHUP)
    assert process.wait(timeout=60) == 129
    assert (tmp_path / "run" / "result.json").is_file() and (tmp_path / "run" / "rollout.npz").is_file()


def _children(pid: int) -> list[int]:
    out = subprocess.run(["ps", "-o", "pid=", "--ppid", str(pid)], capture_output=True, text=True).stdout
    return [int(p) for p in out.split()]


def test_pool_workers_end_when_their_parent_is_killed(tmp_path):
    process = _start_learn(tmp_path / "run", "--workers", "2")
    _wait_for(lambda: len(_children(process.pid)) >= 2, process)
    time.sleep(1.0)  # the workers started (imports done)
    workers = _children(process.pid)
    assert workers, "no pool workers"
    process.kill()
    process.wait(timeout=10)
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline and any(Path(f"/proc/{w}").exists() for w in workers):
        time.sleep(0.2)
    alive = [w for w in workers if Path(f"/proc/{w}").exists() and "zombie" not in _state(w)]
    assert not alive, alive


def _state(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/status").read_text().split("State:")[1].split("\n")[0].lower()
    except (OSError, IndexError):
        return "gone"


def test_a_closed_stdout_pipe_and_an_ascii_terminal_do_not_end_the_run(tmp_path):
    out = tmp_path / "résultat-ü"  # a name the ascii terminal cannot show
    command = f"{' '.join(CLI)} learn ur5-via --generations 2 --backend numpy --out '{out}' | head -1"
    env = {**os.environ, "PYTHONIOENCODING": "ascii"}
    result = subprocess.run(
        ["bash", "-o", "pipefail", "-c", command], capture_output=True, text=True, env=env, timeout=120
    )
    assert result.returncode == 0 and "Traceback" not in result.stderr, result.stderr
    assert (out / "result.json").is_file() and (out / "rollout.npz").is_file()


# -- checkpoints are data: never evaluated, checked like the command line -------------------------
@pytest.mark.parametrize(
    "edit, match",
    [
        (lambda d: d["config"].update(optimizer_options={"popsize": "9**9**9"}), "text is never evaluated"),
        (lambda d: d["config"].update(popsize=10**9), "popsize 1000000000 needs"),
        (lambda d: d.update(manual_fitness="abc"), "'manual_fitness' must be a number"),
        (lambda d: d["config"].update(sigma0=float("inf")), "Infinity is not JSON"),
    ],
    ids=["text option", "huge popsize", "manual fitness", "sigma0 inf"],
)
def test_a_checkpoint_value_is_checked_before_it_is_used(tmp_path, checkpointed, edit, match):
    folder = _edited_checkpoint(checkpointed / "ck", tmp_path / "ck", edit)
    start = time.perf_counter()
    refused(["learn", "--resume", str(folder), "--quiet", "--out", str(tmp_path / "out")], match)
    assert time.perf_counter() - start < 30.0


# -- nothing silently wrong, nothing silently ignored ---------------------------------------------
def test_options_that_do_not_apply_or_are_out_of_range_are_refused():
    refused(["learn", "ur5-via", "--contexts", "-2"], "from 1 to 10000")
    refused(["learn", "ur5-via", "--contexts", "0"], "from 1 to 10000")
    refused(["learn", "ur5-via", "--contexts", "1000000000"], "from 1 to 10000")
    refused(["learn", "ur5-via", "--aggregate", "worst"], "give --contexts K")
    refused(["learn", "ur5-via", "--cvar-level", "0.5"], "give --contexts K")
    refused(["learn", "ur5-via", "--scheduler", "tcp://127.0.0.1:1"], "--executor dask only")
    for address in ("tcp://", ":::", "/etc/passwd"):
        refused(["learn", "ur5-via", "--executor", "dask", "--scheduler", address], "not a Dask scheduler address")
    refused(["bench", "ci", "--scheduler", ":::", "--out", "b"], "not a Dask scheduler address")
    refused(["learn", "ur5-via", "--sigma0", "inf"], "sigma0 (the initial exploration)")


def test_non_finite_geometry_and_scales_are_refused():
    with pytest.raises(SoftPrioError, match="center must be finite"):
        Box([np.nan, 0, 0], [0.1, 0.1, 0.1])
    with pytest.raises(SoftPrioError, match="offset must be finite"):
        HalfSpace([0, 0, 1], np.nan)
    with pytest.raises(SoftPrioError, match="start and end must be finite"):
        MovingSphere([0, 0, np.nan], [0, 0, 0], 0.1, 0.0, 1.0)
    with pytest.raises(SoftPrioError, match="goal must be finite"):
        ReachingFitness(goal=[np.nan, 0, 0], eps_max=1.0, u_max=1.0)
    with pytest.raises(SoftPrioError, match="positive and finite"):
        ReachingFitness(goal=[0, 0, 0], eps_max=np.inf, u_max=1.0)


def test_the_api_refuses_what_it_would_ignore_or_crash_on():
    s = scenarios.make("ur5-via")
    calls = {
        "robots.load(['jaco'])": lambda: robots.load(["jaco"]),
        "make('uf', lam='x')": lambda: controllers.make("uf", lam="x"),
        "make('ghc', bogus=1)": lambda: controllers.make("ghc", bogus=1),
        "for_scenario(S, 'uf', [1])": lambda: controllers.for_scenario(s, "uf", [1]),
        "rollout(5)": lambda: rollout(5),
        "rollout(S, 5)": lambda: rollout(s, 5),
        "learn(generations='2')": lambda: learn(s, generations="2"),
        "learn(generations=1.5)": lambda: learn(s, generations=1.5),
        "learn(workers='two')": lambda: learn(s, execution=Execution(workers="two")),
        "learn(optimizer=None)": lambda: learn(s, optimizer=None),
        "learn(contexts=True)": lambda: learn(s, contexts=True),
        "learn(executor=5)": lambda: learn(s, generations=0, execution=Execution(executor=5)),
        "obstacles=[None]": lambda: scenarios.Scenario(**{**_fields(s), "obstacles": [None]}),
        "from_urdf(missing)": lambda: from_urdf("/nonexistent/robot.urdf"),
        "with_horizon(inf)": lambda: s.with_horizon(float("inf")),  # both found by the fuzz sweep
        "make('uf', lam=10**400)": lambda: controllers.make("uf", lam=10**400),
        "make('uf', name='')": lambda: controllers.make("uf", name=""),
    }
    for name, call in calls.items():
        with pytest.raises(SoftPrioError):
            call()
        try:
            call()
        except SoftPrioError as exc:
            assert "\n" not in str(exc).strip(), name


def _fields(s):  # type: ignore[no-untyped-def]
    import dataclasses

    return {f.name: getattr(s, f.name) for f in dataclasses.fields(s) if f.init}


def test_a_compiler_that_fails_or_writes_junk_falls_back_to_numpy(tmp_path):
    junk = tmp_path / "cc"
    junk.write_text('#!/bin/sh\nwhile [ $# -gt 0 ]; do [ "$1" = "-o" ] && out="$2"; shift; done\necho junk > "$out"\n')
    junk.chmod(0o755)
    for cc in (str(junk), "/bin/false"):
        env = {**os.environ, "CC": cc, "SOFTPRIO_CACHE": str(tmp_path / f"cache-{Path(cc).name}")}
        out = tmp_path / f"run-{Path(cc).name}"
        argv = [*CLI, "learn", "ur5-via", "--generations", "1", "--quiet", "--out", str(out)]
        result = subprocess.run(argv, capture_output=True, text=True, env=env, timeout=300)
        assert result.returncode == 0, result.stderr
        assert json.loads((out / "result.json").read_text())["backend"] == "numpy"


# -- messages that say what was wrong -------------------------------------------------------------
def test_messages_name_the_real_problem(tmp_path, checkpointed):
    listed = tmp_path / "list"
    listed.mkdir()
    (listed / "result.json").write_text("[1, 2]")
    (listed / "rollout.npz").write_bytes((checkpointed / "run" / "rollout.npz").read_bytes())
    refused(["plot", str(listed)], "must hold a JSON object")
    refused(["replay", str(listed)], "must hold a JSON object")
    refused(["evaluate", "ur5-via", "--params", str(tmp_path)], "is a folder")
    fifo = tmp_path / "params.json"
    os.mkfifo(fifo)
    refused(["evaluate", "ur5-via", "--params", str(fifo)], "not a regular file")


def test_plot_refuses_malformed_history_and_arrays(tmp_path, checkpointed):
    source = checkpointed / "run"
    result = json.loads((source / "result.json").read_text())
    arrays = dict(np.load(source / "rollout.npz"))
    cases = [
        (dict(result, history=[1, 2]), arrays, "'history' must be a list of objects"),
        (result, dict(arrays, t=np.zeros(0)), "'t' must be a 1-D array"),
        (result, dict(arrays, q=arrays["q"][:5]), "'q' must be (states, k)"),
        (result, dict(arrays, end_effector=arrays["end_effector"][:, :2]), "'end_effector' must be"),
    ]
    for k, (record, data, match) in enumerate(cases):
        folder = tmp_path / f"run{k}"
        folder.mkdir()
        (folder / "result.json").write_text(json.dumps(record))
        np.savez(folder / "rollout.npz", **data)
        refused(["plot", str(folder)], match)


def test_a_baseline_row_with_a_huge_number_is_refused(tmp_path):  # found by the fuzz sweep
    from softprio_qp import bench

    row = {"key": "k/uf/cmaes/manual", "scenario": "k", "controller": "uf", "fitness_mean": 10**400,
           "feasible_fraction": 1.0, "step_ratio": 1.0}  # fmt: skip
    path = tmp_path / "baseline.json"
    path.write_text(json.dumps({"suite": "ci", "restarts": 1, "generations": 1, "rows": [row]}))
    with pytest.raises(ConfigurationError, match="too large a number"):
        bench.BenchResult.load(path)
