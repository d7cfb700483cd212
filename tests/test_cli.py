import json
import os
import signal
import subprocess
import sys
import time

import pytest

from softprio_qp.cli import main
from softprio_qp.errors import ConfigurationError


def run(*args, timeout=120):
    return subprocess.run(
        [sys.executable, "-m", "softprio_qp.cli", *args], capture_output=True, text=True, timeout=timeout
    )


def test_list_shows_every_registry(capsys):
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    for name in ("jaco", "jaco-wall", "uf", "cmaes"):
        assert name in out


@pytest.mark.parametrize("command", [[], ["list"], ["evaluate"], ["learn"]])
def test_help_on_every_command(command):
    result = run(*command, "--help")
    assert result.returncode == 0 and "usage: softprio" in result.stdout


def test_evaluate_manual(capsys, tmp_path):
    assert main(["evaluate", "jaco-wall", "--out", str(tmp_path / "r.npz")]) == 0
    out = capsys.readouterr().out
    assert "feasible" in out and "True" in out and "worst margin, collision [m]" in out
    assert (tmp_path / "r.npz").is_file()


@pytest.mark.parametrize(
    "args, message",
    [
        (["evaluate", "jaco-wal"], "unknown scenario 'jaco-wal'. Did you mean 'jaco-wall'?"),
        (["evaluate", "jaco-wall", "--controller", "ufq"], "Valid controllers: ghc, hqp, uf, uf-qp"),
        (["learn", "jaco-wall", "--optimizer", "cma"], "Valid optimizers: casadi-gradient, cmaes"),
        (["evaluate", "jaco-wall", "--params", "missing.json"], "missing.json not found"),
        (["evaluate", "jaco-wall", "--option", "metric=kinetic"], "unknown UF metric 'kinetic'"),
        (["learn", "jaco-wall", "--workers", "0"], "--workers must be >= 1"),
        (
            ["evaluate", "jaco-wall", "--option", "lamm=3"],
            "Its options: adaptive, bias, damping, epsilon, lam, learn_observer_gain, metric",
        ),
        (["evaluate", "jaco-wall", "--option", "lam=abc"], "bad --option for controller 'uf' (lam='abc')"),
        (["evaluate", "jaco-wall", "--option", "adaptive=maybe"], "adaptive must be true or false"),
        (["learn", "jaco-wall", "--seed", "-1"], "seed must be a non-negative integer"),
        (["learn", "jaco-wall", "--popsize", "1"], "a population of at least 2"),
        (["learn", "jaco-wall", "--popsize", "100000000"], "more than a quarter of this machine's"),
        (["learn", "jaco-wall", "--optimizer-option", "smooth_effort"], "--optimizer-option must look like KEY=VALUE"),
        (
            ["learn", "kuka-table", "--optimizer", "casadi-gradient", "--optimizer-option", "smooth_effort=-1"],
            "smooth_effort must be non-negative",
        ),
        (
            ["learn", "kuka-table", "--optimizer", "cmaes-1p1-constrained", "--optimizer-option", "foo=1"],
            "optimizer 'cmaes-1p1-constrained' has no option 'foo'; its options: min_sigma",
        ),
    ],
)
def test_bad_input_is_one_line_and_exit_code_2(args, message):
    result = run(*args)
    assert result.returncode == 2
    assert message in result.stderr
    assert "Traceback" not in result.stderr and len(result.stderr.strip().splitlines()) == 1


def test_a_run_with_a_learned_gain_is_evaluated_with_its_options(tmp_path, capsys):
    """A result.json whose candidate ends with a learned observer gain, under options that learn
    none: one line naming the options the run had; with them, the rollout runs."""
    from softprio_qp import Problem

    options = {"observer_gain": 10.0, "learn_observer_gain": True}
    problem = Problem.of("jaco-wall", "uf", controller_options=options)
    result = tmp_path / "result.json"
    result.write_text(json.dumps({"params": problem.manual().tolist(), "controller_options": options}))
    refused = run("evaluate", "jaco-wall", "--params", str(result))
    assert refused.returncode == 2 and "Traceback" not in refused.stderr
    assert "give --option observer_gain=10.0 --option learn_observer_gain=true" in refused.stderr
    given = ["--option", "observer_gain=10", "--option", "learn_observer_gain=true"]
    assert main(["evaluate", "jaco-wall", "--params", str(result), *given]) == 0
    assert "fitness" in capsys.readouterr().out


def test_nan_parameters_file_is_refused(tmp_path):
    params = tmp_path / "p.json"
    params.write_text(json.dumps([float("nan")] * 15).replace("NaN", "NaN"))
    result = run("evaluate", "jaco-wall", "--params", str(params))
    assert result.returncode == 2 and "must be finite" in result.stderr and "Traceback" not in result.stderr
    params.write_text(json.dumps([0.0] * 4))
    result = run("evaluate", "jaco-wall", "--params", str(params))
    assert result.returncode == 2 and "15 values" in result.stderr


def test_learn_writes_results_and_evaluate_reads_them(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["learn", "jaco-wall", "--generations", "1", "--popsize", "3", "--out", str(out), "--quiet"]) == 0
    printed = capsys.readouterr().out
    assert "learned" in printed and "manual" in printed
    content = json.loads((out / "result.json").read_text())
    assert content["generations"] == 1 and content["evaluations"] == 4
    assert main(["evaluate", "jaco-wall", "--params", str(out / "result.json")]) == 0


@pytest.mark.parametrize(
    "signals, code",
    [((signal.SIGINT,), 130), ((signal.SIGTERM,), 143), ((signal.SIGINT, signal.SIGINT), 130)],
    ids=["ctrl-c", "sigterm", "double-ctrl-c"],
)
def test_an_interrupted_learn_writes_the_best_so_far(tmp_path, signals, code):
    out = tmp_path / "interrupted"
    process = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "softprio_qp.cli",
            "learn",
            "jaco-wall",
            "--generations",
            "500",
            "--out",
            str(out),
            "--checkpoint",
            str(tmp_path / "checkpoint"),
            "--quiet",
        ],
        # a shell's background job inherits SIGINT ignored: give the child the default back
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    # interrupt once learning is under way (a first generation checkpointed), however long
    # imports and the first compilation take on this machine
    deadline = time.monotonic() + 180.0
    while not (tmp_path / "checkpoint" / "checkpoint.json").exists() and time.monotonic() < deadline:
        assert process.poll() is None, process.communicate()[1]
        time.sleep(0.2)
    time.sleep(0.5)
    for signum in signals:  # a second one right behind the first, while the result is written
        process.send_signal(signum)
        time.sleep(0.05)
    stdout, stderr = process.communicate(timeout=60)
    assert process.returncode == code, stderr
    content = json.loads((out / "result.json").read_text())
    assert content["interrupted"] is True and content["evaluations"] >= 1
    assert "interrupted" in stdout
    assert os.path.isfile(out / "rollout.npz")


def test_option_values_parse_as_a_user_means_them():
    from argparse import Namespace

    from softprio_qp.cli_support import controller_options

    given = ["adaptive=no", "joint_limits=Off", "lam=1000", "lam_list=[1, 2]", "metric=M^-1", "dt=null"]
    assert controller_options(Namespace(option=given)) == {
        "adaptive": False,
        "joint_limits": False,
        "lam": 1000,
        "lam_list": [1, 2],
        "metric": "M^-1",
        "dt": None,
    }


def test_learn_starts_at_random_when_the_controller_has_no_manual_profile(tmp_path, monkeypatch, capsys):
    # a jaco-wall with uf's manual profile only: uf-qp learns from a seeded random start, and says so
    from softprio_qp.scenarios import REGISTRY
    from softprio_qp.scenarios import make as make_scenario

    def uf_only():
        scenario = make_scenario("jaco-wall")
        scenario.manual_params = {"uf": scenario.manual_for("uf")}
        return scenario

    monkeypatch.setitem(REGISTRY._factories, "jaco-wall-uf-only", uf_only)
    code = main(["learn", "jaco-wall-uf-only", "--controller", "uf-qp", "--generations", "1", "--out", str(tmp_path)])
    assert code == 0
    assert "no manual profile for uf-qp" in capsys.readouterr().out
    assert json.loads((tmp_path / "result.json").read_text())["init"] == "random"


def test_a_manual_profile_of_the_wrong_length_is_an_error_naming_both_lengths(tmp_path, capsys):
    # kuka-table's ghc manual profile is for its one pair priority (5 logits); the ranking
    # parametrisation takes two level profiles (10)
    from softprio_qp.scenarios import make as make_scenario

    scenario = make_scenario("kuka-table")
    with pytest.raises(ConfigurationError, match=r"has 5 parameters, but the controller as configured takes 10"):
        scenario.manual_for("ghc", 10)
    assert scenario.manual_for("no-such-controller", 7) is None  # no manual profile at all: a random start
    # --init auto (the default) under options the manual profile is not for: refused, not a silent random start
    argv = ["learn", "kuka-table", "--controller", "ghc", "--option", "pairs=ranking", "--generations", "1"]
    code = main([*argv, "--out", str(tmp_path / "a")])
    out = capsys.readouterr()
    assert code != 0 and "has 5 parameters, but the controller as configured takes 10" in out.out + out.err
    # a random start under those options runs, with no manual profile to score
    assert main([*argv, "--init", "random", "--backend", "numpy", "--out", str(tmp_path / "b")]) == 0
    assert json.loads((tmp_path / "b" / "result.json").read_text())["manual_fitness"] is None


def test_work_is_refused_before_it_starts_on_a_bad_output_or_resume(tmp_path):
    (tmp_path / "file").write_text("x")
    code, err = _run_main(["learn", "kuka-table", "--generations", "0", "--out", str(tmp_path / "file")])
    assert code == 2 and "is a file" in err
    run_dir = tmp_path / "run"
    assert _run_main(["learn", "kuka-table", "--generations", "0", "--quiet", "--out", str(run_dir)])[0] == 0
    code, err = _run_main(["learn", "kuka-table", "--generations", "0", "--quiet", "--out", str(run_dir)])
    assert code == 2 and "--overwrite" in err
    assert (
        _run_main(["learn", "kuka-table", "--generations", "0", "--quiet", "--overwrite", "--out", str(run_dir)])[0]
        == 0
    )
    ck = tmp_path / "ck"
    argv = ["learn", "ur5-via", "--generations", "1", "--popsize", "2", "--backend", "numpy", "--quiet"]
    assert _run_main([*argv, "--checkpoint", str(ck), "--out", str(tmp_path / "r")])[0] == 0
    code, err = _run_main(["learn", "--resume", str(ck), "--generations", "5", "--seed", "3"])
    assert code == 2 and "--generations, --seed cannot be changed" in err
    code, err = _run_main(["learn", "--resume", str(ck), "--optimizer-option", "tolfun=1e-3"])
    assert code == 2 and "--optimizer-option cannot be changed" in err
    code, err = _run_main(["learn", "--resume", str(run_dir), "--generations", "5"])
    assert code == 2 and "no checkpoint to resume" in err
    code, err = _run_main(["bench", "ci", "--check", str(tmp_path / "file"), "--out", str(tmp_path / "b")])
    assert code == 2 and "not a readable softprio bench results file" in err and not (tmp_path / "b").exists()


def _run_main(argv):
    import contextlib
    import io

    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = main(argv)
    return code, err.getvalue()


def test_help_and_argument_errors_import_nothing_heavy():
    # `softprio --help` answers without NumPy, Pinocchio, CasADi or pybullet (its time is in the
    # README; a unit test only checks what it loads)
    code = (
        "import sys\n"
        "from softprio_qp.cli import main\n"
        "for argv in (['--help'], ['learn', '--help'], ['learn', '--bogus']):\n"
        "    try:\n"
        "        main(argv)\n"
        "    except SystemExit:\n"
        "        pass\n"
        "heavy = [m for m in ('numpy', 'pinocchio', 'casadi', 'pybullet', 'scipy', 'rich') if m in sys.modules]\n"
        "print('HEAVY', heavy)\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert "HEAVY []" in result.stdout, result.stdout + result.stderr


def test_learn_with_a_dask_executor_runs_compiled_and_matches_serial(tmp_path, capsys):
    pytest.importorskip("distributed")
    common = ["learn", "jaco-wall", "--generations", "3", "--quiet", "--backend", "casadi"]
    assert main([*common, "--out", str(tmp_path / "serial")]) == 0
    assert main([*common, "--executor", "dask", "--workers", "2", "--out", str(tmp_path / "dask")]) == 0
    out = capsys.readouterr().out
    assert "casadi (dask)" in out  # the summary names what evaluated the candidates
    serial = json.loads((tmp_path / "serial" / "result.json").read_text())
    dask = json.loads((tmp_path / "dask" / "result.json").read_text())
    assert dask["backend"] == "casadi" and dask["executor"] == "dask" and serial["executor"] == "threads"
    assert dask["params"] == serial["params"] and dask["history"][-1]["best"] == serial["history"][-1]["best"]
