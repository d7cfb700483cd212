"""``softprio export RUN --c DIR``: a learned run's controller as plain C, checked against the run.

The harness replays every logged state of the run's ``rollout.npz`` (written by the numpy
backend, whatever backend learned) through the exported C and compares the torques; the ctypes
loader is checked the same way and on its error paths. The figures of the README's full runs
(80 generations) are in ``benchmarks/export_c.json``.
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys

import numpy as np
import pytest

from softprio_qp import learn
from softprio_qp.compiled.build import compiler
from softprio_qp.errors import ConfigurationError
from softprio_qp.export import ExportedController, export_c
from softprio_qp.problem import Problem
from softprio_qp.run_config import Execution, Keep
from softprio_qp.userfiles import read_arrays

needs_cc = pytest.mark.skipif(compiler() is None, reason="no C compiler")
# one worker runs the whole module, so its module fixtures (the runs and their exports) are built once
pytestmark = pytest.mark.xdist_group("export")


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Two learned runs (1 generation, numpy backend): jaco-wall with uf, ur5-via with uf-qp on DAQP."""
    root = tmp_path_factory.mktemp("runs")
    learn("jaco-wall", "uf", generations=1, seed=0, execution=Execution(backend="numpy"), keep=Keep(out=root / "uf"))
    options = {"qp_solver": "daqp"}
    learn(
        Problem.of("ur5-via", "uf-qp", controller_options=options),
        generations=1,
        seed=0,
        execution=Execution(backend="numpy"),
        keep=Keep(out=root / "qp"),
    )
    return root


@pytest.fixture(scope="module")
def uf_export(runs, tmp_path_factory):
    """The jaco-wall uf run exported and built once (its harness run over 2000 calls)."""
    if compiler() is None:
        pytest.skip("no C compiler")
    return export_c(runs / "uf", tmp_path_factory.mktemp("uf-export") / "c", calls=2000)


def _copy_of(report, tmp_path):  # type: ignore[no-untyped-def]
    folder = tmp_path / "c"
    shutil.copytree(report.folder, folder)
    return folder


@needs_cc
def test_the_exported_uf_reproduces_every_logged_torque(uf_export):
    report = uf_export
    assert report.passed and not report.with_qp
    assert report.check["states"] == 2000 and report.check["max_abs_error_Nm"] <= 1e-9
    # plain C: the generated step includes only the C library's headers
    includes = set(re.findall(r"#include <([^>]+)>", (report.folder / "softprio_control_graph.c").read_text()))
    assert includes <= {"math.h", "stdio.h", "string.h", "stdlib.h"}, includes
    assert not (report.folder / "daqp").exists()


@needs_cc
def test_a_qp_controller_links_daqp_statically_and_loads_through_ctypes(runs, tmp_path):
    report = export_c(runs / "qp", tmp_path / "c", calls=1000)
    assert report.passed and report.with_qp and report.check["qp_failed"] == 0
    linked = subprocess.run(["ldd", str(report.folder / "harness")], capture_output=True, text=True).stdout
    assert "daqp" not in linked and "casadi" not in linked
    daqp = report.folder / "daqp"
    assert (daqp / "lib" / "libdaqpstat.a").is_file() and (daqp / "NOTICE").is_file()

    controller = ExportedController(report.folder)
    rollout = read_arrays(runs / "qp" / "rollout.npz", "rollout")
    assert controller.nv == 6 and controller.n_steps == 600 and controller.dt == pytest.approx(0.01)
    assert controller.joint_names[0] == "shoulder_pan_joint"
    for k in (0, 123, 599):
        u, status = controller.torques(rollout["t"][k], rollout["q"][k], rollout["qd"][k])
        assert status == 0
        np.testing.assert_allclose(u, rollout["u"][k], rtol=0, atol=1e-9)
    # the data path: the same column gives the same torques, a moved reference other torques
    t, q, qd = rollout["t"][300], rollout["q"][300], rollout["qd"][300]
    data = controller.step_data(t)
    assert data[0] == 300  # the step index
    same, _ = controller.torques(0.0, q, qd, data=data)
    np.testing.assert_array_equal(same, controller.torques(t, q, qd)[0])
    moved = data.copy()
    moved[-1] += 0.05  # the last reference entry
    assert not np.allclose(controller.torques(0.0, q, qd, data=moved)[0], same)
    # before the start and after the horizon: the first and the last step
    assert controller.step_data(-1.0)[0] == 0 and controller.step_data(1e9)[0] == 599
    # bad states are refused, not computed
    assert controller.torques(float("nan"), q, qd)[1] == -1
    assert controller.torques(t, np.full(6, np.nan), qd)[1] == -1
    with pytest.raises(ConfigurationError, match="q must have 6 values"):
        controller.torques(t, q[:3], qd)


def test_the_output_folder_is_checked_before_any_work(runs, tmp_path):
    busy = tmp_path / "busy"
    busy.mkdir()
    (busy / "notes.txt").write_text("mine")
    with pytest.raises(ConfigurationError, match="holds other files"):
        export_c(runs / "uf", busy)
    assert (busy / "notes.txt").read_text() == "mine"
    (tmp_path / "file").write_text("")
    with pytest.raises(ConfigurationError, match="is a file"):
        export_c(runs / "uf", tmp_path / "file")
    with pytest.raises(ConfigurationError, match="holds no learning run"):
        export_c(tmp_path, tmp_path / "c")
    export_c(runs / "uf", tmp_path / "c", build=False)
    with pytest.raises(ConfigurationError, match="already holds an export"):
        export_c(runs / "uf", tmp_path / "c", build=False)
    export_c(runs / "uf", tmp_path / "c", build=False, overwrite=True)
    with pytest.raises(ConfigurationError, match="calls must be"):
        export_c(runs / "uf", tmp_path / "d", calls=0)


def test_a_broken_rollout_is_refused_with_its_reason(runs, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(runs / "uf", run)
    arrays = read_arrays(run / "rollout.npz", "rollout")
    arrays["u"] = arrays["u"][:, :3]
    np.savez(run / "rollout.npz", **arrays)
    with pytest.raises(ConfigurationError, match="'u' must be"):
        export_c(run, tmp_path / "c", build=False)


@needs_cc
def test_the_command_writes_builds_and_checks(runs, tmp_path):
    argv = [sys.executable, "-m", "softprio_qp.cli", "export", str(runs / "uf"), "--c", str(tmp_path / "c")]
    result = subprocess.run([*argv, "--calls", "100"], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert "largest torque difference" in result.stdout and "per call over 100 calls" in result.stdout
    again = subprocess.run(argv, capture_output=True, text=True)
    assert again.returncode == 2 and "already holds an export" in again.stderr
    # the Makefile builds the same thing with make alone, when make is installed
    if shutil.which("make"):
        made = subprocess.run(["make", "-s", "clean", "check"], cwd=tmp_path / "c", capture_output=True, text=True)
        assert made.returncode == 0, made.stderr
        assert '"states": 2000' in made.stdout


@needs_cc
@pytest.mark.parametrize("name", ["uf", "qp"])
def test_the_export_matches_the_python_controller_at_random_states(runs, tmp_path, name):
    # softprio export RUN --c DIR --check-random N: away from the run's own path too
    argv = [sys.executable, "-m", "softprio_qp.cli", "export", str(runs / name), "--c", str(tmp_path / "c")]
    result = subprocess.run([*argv, "--calls", "100", "--check-random", "200"], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    line = next(x for x in result.stdout.splitlines() if x.startswith("random states: 200"))
    assert float(re.search(r"largest torque difference (\S+) N.m", line).group(1)) <= 1e-9
    from softprio_qp.export_check import check_random_states

    check = check_random_states(tmp_path / "c", runs / name, 200, 1e-9)
    assert check.passed and sum(check.statuses.values()) == 200
    if name == "qp":  # random states bind the QP's bounds: both branches were compared
        assert check.statuses.get("0", 0) > 0 or check.statuses.get("1", 0) > 0
    # a wrong answer is caught: the same run with its profile shifted is not this export
    shifted = tmp_path / "shifted"
    shutil.copytree(runs / name, shifted)
    record = json.loads((shifted / "result.json").read_text())
    record["params"] = [p + 1.0 for p in record["params"]]
    (shifted / "result.json").write_text(json.dumps(record))
    wrong = check_random_states(tmp_path / "c", shifted, 50, 1e-9)
    assert not wrong.passed and wrong.max_abs_error_Nm > 1e-3
    # and another robot's run is refused, naming the joints
    other = runs / ("qp" if name == "uf" else "uf")
    with pytest.raises(ConfigurationError, match="export of joints"):
        check_random_states(tmp_path / "c", other, 10, 1e-9)


@needs_cc
def test_the_loop_of_the_docs_builds_and_keeps_its_period(uf_export, tmp_path):
    from .conftest import ROOT

    [loop] = re.findall(r"```c\n(.*?)```", (ROOT / "docs" / "export.md").read_text(), re.DOTALL)
    folder = _copy_of(uf_export, tmp_path)
    (folder / "loop.c").write_text(loop)
    sources = ["loop.c", "softprio_controller.c", "softprio_tables.c", "softprio_control_graph.c"]
    built = subprocess.run(
        [compiler(), "-O2", "-I.", *sources, "-o", "loop", "-lm"], cwd=folder, capture_output=True, text=True
    )
    assert built.returncode == 0, built.stderr
    ran = subprocess.run(["./loop"], cwd=folder, capture_output=True, text=True, timeout=120)
    assert ran.returncode == 0 and ran.stdout.startswith("10000 periods"), ran.stdout + ran.stderr
    assert re.fullmatch(r"10000 periods, \d+ overran\n", ran.stdout)


@needs_cc
def test_the_closed_form_export_allocates_nothing_per_call(uf_export, tmp_path):
    folder = _copy_of(uf_export, tmp_path)
    (folder / "count.c").write_text(
        '#include <stdio.h>\n#include <stddef.h>\n#include "softprio_controller.h"\n'
        "void *__real_malloc(size_t); void *__real_calloc(size_t, size_t);\nlong n = 0;\n"
        "void *__wrap_malloc(size_t s) { n++; return __real_malloc(s); }\n"
        "void *__wrap_calloc(size_t a, size_t b) { n++; return __real_calloc(a, b); }\n"
        "int main(void) { double q[SOFTPRIO_NV] = {0}, qd[SOFTPRIO_NV] = {0}, u[SOFTPRIO_NV]; long before;\n"
        "  softprio_init(); before = n;\n"
        "  for (int k = 0; k < 100; ++k) softprio_control(k * 0.01, q, qd, u);\n"
        '  printf("%ld\\n", n - before); return 0; }\n'
    )
    sources = ["count.c", "softprio_controller.c", "softprio_tables.c", "softprio_control_graph.c"]
    wrap = ["-Wl,--wrap=malloc", "-Wl,--wrap=calloc"]
    built = subprocess.run(
        [compiler(), "-O2", "-I.", *sources, "-o", "count", "-lm", *wrap], cwd=folder, capture_output=True
    )
    assert built.returncode == 0, built.stderr
    counted = subprocess.run(["./count"], cwd=folder, capture_output=True, text=True, timeout=60)
    assert counted.stdout.strip() == "0"


def test_a_run_on_an_iterative_qp_solver_is_checked_to_its_tolerance(tmp_path):
    learn(
        "ur5-via", "uf-qp", generations=1, seed=0, execution=Execution(backend="numpy"), keep=Keep(out=tmp_path / "run")
    )  # ProxSuite
    report = export_c(tmp_path / "run", tmp_path / "c", build=False)
    assert report.tolerance == 1e-6 and "proxsuite" in report.notes[0]
    exact = export_c(tmp_path / "run", tmp_path / "d", build=False, tolerance=1e-9)
    assert exact.tolerance == 1e-9 and not exact.notes


@pytest.fixture(scope="module")
def observer_run(tmp_path_factory):
    """A jaco-wall uf-qp run (1 generation, numpy backend, DAQP) with the disturbance observer,
    on bodies 20 % lighter so that its estimate is not zero."""
    import dataclasses

    from softprio_qp import scenarios
    from softprio_qp.plant import Plant

    scenario = scenarios.make("jaco-wall")
    scenario = dataclasses.replace(scenario, plant=Plant.of(scenario.robot, mass_scale=0.8))
    folder = tmp_path_factory.mktemp("observer") / "run"
    options = {"qp_solver": "daqp", "observer_gain": 20.0}
    problem = Problem.of(scenario, "uf-qp", controller_options=options)
    learn(problem, generations=1, seed=0, execution=Execution(backend="numpy"), keep=Keep(out=folder))
    return folder


@needs_cc
def test_a_controller_with_the_observer_exports_its_carried_state(observer_run, tmp_path):
    """The harness replays the run's states in order from softprio_init: the observer's state
    carried in the C reproduces every logged torque; a call after softprio_reset() is a first
    step (the Policy's torques at random states); a refused call leaves the state as it was."""
    report = export_c(observer_run, tmp_path / "c", calls=200)
    assert report.check["max_abs_error_Nm"] <= 1e-9 and report.check["qp_failed"] == 0
    header = (tmp_path / "c" / "softprio_model.h").read_text()
    assert re.search(r"#define SOFTPRIO_N_CARRIED (\d+)", header).group(1) == str(6 + 36 + 6 + 1)
    from softprio_qp.export_check import check_random_states

    check = check_random_states(tmp_path / "c", observer_run, 100, 1e-9)
    assert check.passed, check
    # in order, the carried state makes the torques differ from a first step's
    from softprio_qp import scenarios
    from softprio_qp.symbolic import theta_of

    arrays = dict(read_arrays(observer_run / "rollout.npz", "rollout"))
    robot = scenarios.make("jaco-wall").robot
    arrays["q"] = np.array([theta_of(robot, q) for q in arrays["q"]])  # the C's joint angles
    exported = ExportedController(tmp_path / "c")
    exported.reset()
    sent = [exported.torques(t, q, qd)[0] for t, q, qd in zip(arrays["t"][:50], arrays["q"][:50], arrays["qd"][:50])]
    np.testing.assert_allclose(sent, arrays["u"][:50], atol=1e-9)
    exported.reset()
    first = exported.torques(arrays["t"][49], arrays["q"][49], arrays["qd"][49])[0]
    assert np.abs(first - arrays["u"][49]).max() > 1e-3  # the estimate is not zero there
    # a refused call (a NaN speed) does not move the state: the next call is what it would be
    exported.reset()
    for t, q, qd in zip(arrays["t"][:10], arrays["q"][:10], arrays["qd"][:10]):
        assert exported.torques(t, q, qd)[1] == 0
        assert exported.torques(t, q, np.full(6, np.nan))[1] == -1
    u10 = exported.torques(arrays["t"][10], arrays["q"][10], arrays["qd"][10])[0]
    np.testing.assert_allclose(u10, arrays["u"][10], atol=1e-9)


@needs_cc
def test_the_observer_export_allocates_nothing_per_call(observer_run, tmp_path):
    from .test_export_safety import _malloc_balance

    report = export_c(observer_run, tmp_path / "c", calls=10)
    driver = (
        '#include <stdio.h>\n#include "softprio_controller.h"\n'
        "int main(void) { double q[SOFTPRIO_NQ], qd[SOFTPRIO_NV], u[SOFTPRIO_NV]; long before, ok = 0;\n"
        "  if (softprio_init() != 0) return 1; before = allocated;\n"
        "  for (int i = 0; i < SOFTPRIO_NQ; ++i) q[i] = softprio_q_start[i];\n"
        "  for (int k = 0; k < SOFTPRIO_N_STEPS; ++k) { for (int i = 0; i < SOFTPRIO_NV; ++i) qd[i] = 0.01 * (k % 7);\n"
        "    ok += softprio_control(k * SOFTPRIO_DT, q, qd, u) >= 0; }\n"
        '  printf("%ld %ld\\n", ok, allocated - before); softprio_release(); return 0; }\n'
    )
    ok, allocations = (int(v) for v in _malloc_balance(report.folder, driver))
    assert ok > 0 and allocations == 0


@needs_cc
def test_a_kept_workspace_refactors_a_diagonal_hessian(tmp_path):
    """jaco-wall's hqp: a level whose Hessian is diagonal at its first solve is kept by DAQP as
    1/sqrt(H_ii) alone, which this DAQP's update cannot refactor. Before the kept workspace
    recomputed it, later solves used the first Hessian: the export ended 3.4 N.m from the run's
    torques. Now the logged torques agree to 1e-9 with no allocation per call."""
    from .test_export_safety import _malloc_balance

    run = tmp_path / "run"
    learn("jaco-wall", "hqp", generations=1, seed=0, execution=Execution(backend="numpy"), keep=Keep(out=run))
    report = export_c(run, tmp_path / "c", calls=10)
    assert report.check["max_abs_error_Nm"] <= 1e-9, report.check
    driver = (
        '#include <stdio.h>\n#include "softprio_controller.h"\nextern long softprio_resetups;\n'
        "int main(void) { double q[SOFTPRIO_NQ], qd[SOFTPRIO_NV], u[SOFTPRIO_NV]; long before;\n"
        "  if (softprio_init() != 0) return 1; before = allocated;\n"
        "  for (int i = 0; i < SOFTPRIO_NQ; ++i) q[i] = softprio_q_start[i];\n"
        "  for (int i = 0; i < SOFTPRIO_NV; ++i) qd[i] = 0.0;\n"
        "  for (int k = 0; k < SOFTPRIO_N_STEPS; ++k) softprio_control(k * SOFTPRIO_DT, q, qd, u);\n"
        '  printf("%ld %ld\\n", allocated - before, softprio_resetups); softprio_release(); return 0; }\n'
    )
    allocations, resetups = (int(v) for v in _malloc_balance(report.folder, driver))
    assert allocations == 0 and resetups == 0
