"""The exported C as code others put in a real-time loop: every input checked, a documented status
per failure with the torques at zeros, nothing left allocated by a failing QP, a harness that reads
its file with checked sizes (issue 38, items 1-3)."""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from softprio_qp import learn
from softprio_qp.compiled.build import compiler, patch_qp
from softprio_qp.export import ExportedController, export_c
from softprio_qp.problem import Problem
from softprio_qp.run_config import Execution, Keep
from softprio_qp.userfiles import read_arrays

# one worker runs the whole module, so its module fixture (four exports, ~2 min) is built once
pytestmark = [pytest.mark.skipif(compiler() is None, reason="no C compiler"), pytest.mark.xdist_group("export-safety")]

OK, QP_FAILED, BAD_INPUT, NOT_FINITE = 0, 1, -1, -3
#: How close a fuzzed status-0 answer is to the Python controller's (relative to 1 + |u|). ghc's
#: QPs at the fuzzer's extreme states are ill-conditioned (cond(H) 5.5e7 where a joint's braking
#: bounds meet): there the CasADi wheel's DAQP and PyPI's daqp 0.11 end 8e-5 apart, Clarabel at
#: 1e-12 gaps agreeing with the latter, the export agreeing with a fresh CasADi solve to 1e-9.
PYTHON_AGREEMENT = {"uf": 1e-6, "qp": 1e-6, "ghc": 1e-4}


@pytest.fixture(scope="module")
def exports(tmp_path_factory):
    """A uf export (jaco-wall), and uf-qp, ghc and hqp ones on DAQP (ur5-via), each from a
    1-generation run."""
    root = tmp_path_factory.mktemp("safety")
    numpy = Execution(backend="numpy")
    learn("jaco-wall", "uf", generations=1, seed=0, execution=numpy, keep=Keep(out=root / "uf"))
    for name, controller in (("qp", "uf-qp"), ("ghc", "ghc"), ("hqp", "hqp")):
        qp = Problem.of("ur5-via", controller, controller_options={"qp_solver": "daqp"})
        learn(qp, generations=1, seed=0, popsize=4, execution=numpy, keep=Keep(out=root / name))
    return {
        name: (
            # ghc: its numpy run's DAQP (the Python package's) and the export's (the CasADi wheel's)
            # differ by 1.1e-8 N.m on its ill-conditioned QPs, with or without a kept workspace
            export_c(root / name, root / f"{name}-c", calls=200, tolerance=1e-6 if name == "ghc" else None),
            read_arrays(root / name / "rollout.npz", "rollout"),
        )
        for name in ("uf", "qp", "ghc", "hqp")
    }


def _state(robot_export, k=100):  # type: ignore[no-untyped-def]
    report, rollout = robot_export
    controller = ExportedController(report.folder)
    from softprio_qp import scenarios

    robot = scenarios.make(report.scenario).robot
    return controller, rollout["t"][k], robot.joint_angles(rollout["q"][k]), rollout["qd"][k], rollout["u"][k]


@pytest.mark.parametrize("name", ["uf", "qp"])
def test_item1_status_zero_only_for_the_controllers_own_torques(exports, name):
    controller, t, q, qd, u_run = _state(exports[name])
    u, status = controller.torques(t, q, qd)
    assert status == OK and np.allclose(u, u_run, atol=1e-9)
    data = controller.step_data(t)
    bad = {
        "NaN in the step data": (t, q, qd, np.where(np.arange(data.size) == data.size - 1, np.nan, data)),
        "inf in the step data": (t, q, qd, np.where(np.arange(data.size) == data.size - 1, np.inf, data)),
        "a step index outside the horizon": (t, q, qd, np.concatenate([[1e6], data[1:]])),
        "a NaN angle": (t, np.where(np.arange(q.size) == 2, np.nan, q), qd, None),
        "a huge finite speed": (t, q, np.full(qd.size, 1e154), None),
        "a speed over the limit": (t, q, np.where(np.arange(qd.size) == 0, 1e3, qd), None),
        "a joint far outside its range": (t, np.where(np.arange(q.size) == 1, 1e9, q), qd, None),
        "an infinite time": (np.inf, q, qd, None),
    }
    for what, (time, angles, speeds, step) in bad.items():
        u, status = controller.torques(time, angles, speeds, data=step)
        assert status == BAD_INPUT, what
        assert np.array_equal(u, np.zeros_like(u)), what  # zeros: no state to compensate gravity at


def test_item1_the_controller_refuses_null_pointers(exports):
    import ctypes

    controller, t, q, qd, _ = _state(exports["uf"])
    lib = controller._lib
    u = np.ones(controller.nv)
    pointer = controller._pointer
    assert lib.softprio_control(t, None, pointer(qd), pointer(u)) == BAD_INPUT and not u.any()
    assert lib.softprio_control(t, pointer(q), pointer(qd), None) == BAD_INPUT
    assert lib.softprio_control_data(None, pointer(q), pointer(qd), pointer(u)) == BAD_INPUT
    lib.softprio_step_data(t, ctypes.POINTER(ctypes.c_double)())  # a null buffer: nothing written, no crash


def test_item1_the_header_lists_every_status(exports):
    header = (exports["uf"][0].folder / "softprio_controller.h").read_text()
    for name, value in [
        ("OK", 0),
        ("QP_FAILED", 1),
        ("BAD_INPUT", "(-1)"),
        ("NO_MEMORY", "(-2)"),
        ("NOT_FINITE", "(-3)"),
    ]:
        assert f"#define SOFTPRIO_{name} {value}" in header
        assert f"SOFTPRIO_{name}" in header.split("#ifndef")[0]  # and the comment says what it means
    model = (exports["uf"][0].folder / "softprio_model.h").read_text()
    assert "#define SOFTPRIO_MAX_SPEED 50.0" in model and "#define SOFTPRIO_Q_MARGIN 0.5" in model


def _malloc_balance(folder, driver):  # type: ignore[no-untyped-def]
    """Build ``driver`` (C, its main) against the export in ``folder`` with malloc, calloc and free
    wrapped; run it and return what it prints."""
    counting = (
        "#include <stddef.h>\n"
        "void *__real_malloc(size_t); void *__real_calloc(size_t, size_t); void __real_free(void *);\n"
        "long allocated = 0, freed = 0;\n"
        "void *__wrap_malloc(size_t s) { allocated++; return __real_malloc(s); }\n"
        "void *__wrap_calloc(size_t a, size_t b) { allocated++; return __real_calloc(a, b); }\n"
        "void __wrap_free(void *p) { if (p) freed++; __real_free(p); }\n"
    )
    (folder / "driver.c").write_text(counting + driver)
    sources = ["driver.c", "softprio_controller.c", "softprio_tables.c", "softprio_control_graph.c"]
    wrap = ["-Wl,--wrap=malloc", "-Wl,--wrap=calloc", "-Wl,--wrap=free"]
    daqp = ["-Idaqp/include", "daqp/lib/libdaqpstat.a"] if (folder / "daqp").is_dir() else []
    built = subprocess.run(
        [compiler(), "-O1", "-I.", *sources, *daqp, "-o", "driver", "-lm", *wrap],
        cwd=folder,
        capture_output=True,
        text=True,
    )
    assert built.returncode == 0, built.stderr
    ran = subprocess.run(["./driver"], cwd=folder, capture_output=True, text=True, timeout=120)
    assert ran.returncode == 0, ran.stderr
    return ran.stdout.split()


@pytest.mark.parametrize("name", ["uf", "qp", "ghc", "hqp"])
def test_item2_no_call_after_init_allocates(exports, tmp_path, name):
    # every step of the horizon at rest in the middle of the ranges, and at the ends of the ranges
    # at 90 % of the speed limit: not one malloc or calloc after softprio_init()
    report, _ = exports[name]
    assert report.passed
    folder = tmp_path / "c"
    shutil.copytree(report.folder, folder)
    driver = (
        '#include <stdio.h>\n#include "softprio_controller.h"\n'
        "int main(void) { double q[SOFTPRIO_NV], qd[SOFTPRIO_NV], u[SOFTPRIO_NV]; long before, calls = 0, ok = 0;\n"
        "  if (softprio_init() != 0) return 1; before = allocated;\n"
        "  for (int k = 0; k < SOFTPRIO_N_STEPS; ++k) for (int c = 0; c < 3; ++c) {\n"
        "    for (int i = 0; i < SOFTPRIO_NV; ++i) {\n"
        "      double lo = softprio_q_lower[i], hi = softprio_q_upper[i];\n"
        "      q[i] = c == 0 ? 0.5 * (lo + hi) : c == 1 ? lo : hi; if (q[i] > 1e5 || q[i] < -1e5) q[i] = 0;\n"
        "      qd[i] = c == 0 ? 0.0 : (c == 1 ? 1.0 : -1.0) * 0.9 * SOFTPRIO_MAX_SPEED; }\n"
        "    ok += softprio_control(k * SOFTPRIO_DT, q, qd, u) >= 0; calls++; }\n"
        '  printf("%ld %ld %ld\\n", calls, ok, allocated - before); softprio_release(); return 0; }\n'
    )
    calls, ok, allocations = (int(v) for v in _malloc_balance(folder, driver))
    assert calls == ok and allocations == 0


def test_item2_a_failing_qp_setup_leaves_nothing_allocated(exports, tmp_path):
    # the generated step called directly (no input check) with speeds that overflow DAQP's setup:
    # every failed setup frees what it allocated
    folder = tmp_path / "c"
    shutil.copytree(exports["qp"][0].folder, folder)
    driver = (
        '#include <stdio.h>\n#include "softprio_controller.h"\n#include "softprio_control_graph.h"\n'
        "extern const double softprio_table[SOFTPRIO_N_STEPS][SOFTPRIO_N_DATA];\n"
        "extern const double softprio_priority_parameters[]; extern const double softprio_parameters[];\n"
        "static casadi_real w[softprio_control_graph_SZ_W]; static casadi_int iw[softprio_control_graph_SZ_IW + 1];\n"
        "int main(void) { double x[2 * SOFTPRIO_NV] = {0}, u[SOFTPRIO_NV], failed = 0;\n"
        "  long before, calls = 0, fails = 0;\n"
        "  const double *arg[softprio_control_graph_SZ_ARG + 1]; double *res[softprio_control_graph_SZ_RES + 1];\n"
        "  int mem; softprio_control_graph_incref(); mem = softprio_control_graph_checkout();\n"
        "  for (int i = SOFTPRIO_NV; i < 2 * SOFTPRIO_NV; ++i) x[i] = 1e12;\n"
        "  arg[0] = x; arg[1] = softprio_table[10];\n"
        "  arg[2] = softprio_priority_parameters; arg[3] = softprio_parameters;\n"
        "  res[0] = u; res[1] = &failed; before = allocated - freed;\n"
        "  for (int k = 0; k < 2000; ++k) {\n"
        "    fails += softprio_control_graph(arg, res, iw, w, mem) != 0 || failed != 0; calls++; }\n"
        '  printf("%ld %ld %ld\\n", calls, fails, allocated - freed - before); return 0; }\n'
    )
    calls, fails, outstanding = (int(v) for v in _malloc_balance(folder, driver))
    assert calls == 2000 and fails == 2000  # each call's QP setup failed ...
    assert outstanding == 0  # ... and left nothing behind (944 bytes a call before)


def test_item2_the_qp_patch_frees_a_failed_setup():
    generated = (
        "if (!d_qp.success) {\n    return -1;\n  }\n"
        "  flag = setup_daqp(&d->daqp,&d->work,&(d->res.setup_time));\n  if (flag<0) return 1;\n"
        "int casadi_f1_checkout(void) {\nvoid casadi_f1_release(int mem) {\n"
    )
    patched = patch_qp(generated)
    assert "free_daqp_ldp(&d->work); free_daqp_workspace(&d->work); return 1; }" in patched


def _harness(folder, *args):  # type: ignore[no-untyped-def]
    return subprocess.run(["./harness", *args], cwd=folder, capture_output=True, text=True, timeout=60)


def test_item3_the_harness_reads_its_file_with_checked_sizes(exports, tmp_path):
    folder = tmp_path / "c"
    shutil.copytree(exports["uf"][0].folder, folder)
    lines = (folder / "states.txt").read_text().splitlines()
    nv = int(lines[0].split()[1])
    assert _harness(folder, "states.txt", "1e-9", "10").returncode == 0
    # a count whose size wraps around: refused before it sizes anything
    for count in ("2305843009213693953", "-1", "0", "99999999999999999999"):
        (folder / "crafted.txt").write_text(f"{count} {nv}\n" + "\n".join(lines[1:3]) + "\n")
        crafted = _harness(folder, "crafted.txt", "1e-9", "10")
        assert crafted.returncode == 2 and "cannot read crafted.txt" in crafted.stderr, count
    # a run cut to one logged state is refused, not "verified"
    (folder / "cut.txt").write_text(f"1 {nv}\n{lines[1]}\n")
    cut = _harness(folder, "cut.txt", "1e-9", "10")
    assert cut.returncode == 2 and f"the count {len(lines) - 1}" in cut.stderr
    assert _harness(folder, "cut.txt", "1e-9", "10", "1").returncode == 0  # unless one state is what is asked
    # a file shorter than its count, and bad arguments
    (folder / "short.txt").write_text(f"{len(lines) - 1} {nv}\n" + "\n".join(lines[1:4]) + "\n")
    assert _harness(folder, "short.txt").returncode == 2
    for args in (
        ["states.txt", "abc"],
        ["states.txt", "-1"],
        ["states.txt", "1e-9", "0"],
        ["states.txt", "1e-9", "1e12"],
    ):
        assert _harness(folder, *args).returncode == 2, args


FUZZ_DRIVER = Path(__file__).parent / "fuzz_export.c"


def _fuzz(report, tmp_path, calls, seed=1):  # type: ignore[no-untyped-def]
    """Build tests/fuzz_export.c beside a copy of the export, under ASan and UBSan with malloc
    wrapped, and run it: its counts and the pinned status-0 answers."""
    from softprio_qp import scenarios

    folder = tmp_path / "fuzz"
    shutil.copytree(report.folder, folder)
    shutil.copyfile(FUZZ_DRIVER, folder / "fuzz.c")
    effort = ",".join(repr(float(e)) for e in scenarios.make(report.scenario).robot.effort_limit)
    sanitize = ["-fsanitize=address,undefined", "-fno-sanitize-recover=all", "-fno-omit-frame-pointer", "-g"]
    wrap = ["-Wl,--wrap=malloc", "-Wl,--wrap=calloc"]
    daqp = ["-Idaqp/include", "daqp/lib/libdaqpstat.a"] if (folder / "daqp").is_dir() else []
    sources = ["fuzz.c", "softprio_controller.c", "softprio_tables.c", "softprio_control_graph.c"]
    built = subprocess.run(
        [compiler(), "-O1", *sanitize, f"-DEFFORT={effort}", "-I.", *sources, *daqp, "-o", "fuzz", "-lm", *wrap],
        cwd=folder, capture_output=True, text=True,
    )  # fmt: skip
    if built.returncode != 0 and "asan" in built.stderr.lower():
        pytest.skip(f"no sanitizer runtime: {built.stderr[-200:]}")
    assert built.returncode == 0, built.stderr
    env = {**os.environ, "ASAN_OPTIONS": "halt_on_error=1:detect_leaks=1", "UBSAN_OPTIONS": "halt_on_error=1"}
    ran = subprocess.run(
        ["./fuzz", str(calls), str(seed), "pinned.txt"],
        cwd=folder,
        capture_output=True,
        text=True,
        timeout=3600,
        env=env,
    )
    assert ran.returncode == 0 and "runtime error" not in ran.stderr and "Sanitizer" not in ran.stderr, ran.stderr[
        -2000:
    ]
    counts = [int(v) for v in ran.stdout.split()]
    pinned = np.loadtxt(folder / "pinned.txt", ndmin=2) if (folder / "pinned.txt").stat().st_size else np.zeros((0, 1))
    return dict(zip(["calls", "ok", "qp_failed", "bad_input", "no_memory", "not_finite", "other", "broken", "pinned",
                     "allocations"], counts)), pinned  # fmt: skip


def _check_fuzz(exports, tmp_path, name, calls):  # type: ignore[no-untyped-def]
    from softprio_qp.policy import Policy

    report, _ = exports[name]
    counts, pinned = _fuzz(report, tmp_path, calls)
    print(name, counts)
    assert counts["calls"] == calls and counts["other"] == 0 and counts["no_memory"] == 0
    assert counts["broken"] == 0  # zeros on every refusal, finite torques on every answer
    assert counts["allocations"] == 0
    # answered and refused inputs were both reached (a QP controller fails most random states: no
    # torque within its limits brakes a joint in time from them)
    assert counts["ok"] > calls // 50 and counts["ok"] + counts["qp_failed"] > calls // 5
    assert counts["bad_input"] > calls // 5
    # a status-0 answer at an effort limit is the generated step's with a fresh DAQP setup (what
    # the kept workspace must give), and one the Python controller gives too
    from softprio_qp.compiled.control import ControlGraph

    policy = Policy.from_run(Path(report.folder).parent / name)
    nv = policy.robot.nv
    graph = ControlGraph(policy.problem)
    fresh = graph.control_function()[0]
    for row in pinned:
        t, q, qd, u = row[0], row[1 : 1 + nv], row[1 + nv : 1 + 2 * nv], row[1 + 2 * nv :]
        step = graph.data[:, policy.step(t)]
        again = np.asarray(fresh(np.r_[q, qd], step, policy.params, graph.param_values)[0]).ravel()
        np.testing.assert_allclose(u, again, rtol=0, atol=1e-9 * (1 + np.abs(u).max()))
        np.testing.assert_allclose(u, policy(t, q, qd), rtol=0, atol=PYTHON_AGREEMENT[name] * (1 + np.abs(u).max()))


@pytest.mark.parametrize("name", ["uf", "qp", "ghc"])
def test_random_and_extreme_inputs_under_the_sanitizers(exports, tmp_path, name):
    _check_fuzz(exports, tmp_path, name, 20_000)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["uf", "qp", "ghc"])
def test_a_million_random_and_extreme_inputs_under_the_sanitizers(exports, tmp_path, name):
    _check_fuzz(exports, tmp_path, name, 1_000_000)


def test_item2_the_kept_workspace_holds_a_qps_equality_rows(tmp_path):
    """DAQP's workspace kept between solves (the export's) solves a QP with an equality row as a
    fresh setup does, every call: this DAQP's update of a kept workspace copies the rows' sense
    but activates nothing, which left the equality out of every solve after the first (the
    unconstrained optimum came back)."""
    import casadi as ca

    from softprio_qp.compiled.build import build_library
    from softprio_qp.symbolic_qp import RecordedQP

    n, m = 4, 3
    record = RecordedQP([ca.SX(n, n), ca.SX(n, 1), ca.SX(m, n)], ca.SX.sym("x", n), ca.SX.sym("failed"))
    shapes = [(n, n), (n, 1), (m, n), (m, 1), (m, 1), (n, 1), (n, 1)]
    flat = ca.MX.sym("qp", sum(r * c for r, c in shapes))
    parts, start = [], 0
    for rows, cols in shapes:
        parts.append(ca.reshape(flat[start : start + rows * cols], rows, cols))
        start += rows * cols
    x, failed = record.solve_mx(parts, 0)
    function = ca.Function("kept", [flat], [x, failed])
    H, g = 2.0 * np.eye(n), np.array([1.0, -2.0, 0.5, 0.3])
    C = np.array([[1.0, 1.0, 0.0, 0.0], [0.0, 1.0, 1.0, 0.0], [1.0, 0.0, 0.0, 1.0]])
    low, up = np.array([0.2, -1.0, -1.0]), np.array([0.2, 1.0, 1.0])  # the first row an equation
    data = np.concatenate([H.ravel("F"), g, C.ravel("F"), low, up, -np.ones(n), np.ones(n)])
    answers = {}
    for kept in (False, True):
        library, _, _ = build_library([function], f"kept{int(kept)}", tmp_path, "-O1", True, persistent=kept)
        step = ca.external("kept", str(library))
        answers[kept] = [np.asarray(step(data)[0]).ravel() for _ in range(3)]
        assert all(float(step(data)[1]) == 0.0 for _ in range(2))
    for solution in answers[True]:
        np.testing.assert_allclose(solution, answers[False][0], atol=1e-12)
        assert solution[0] + solution[1] == pytest.approx(0.2, abs=1e-12)
