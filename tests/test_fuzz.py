"""Hostile and careless input to every command that reads a file or an option: generated files
(random bytes, JSON of every shape), option strings, and valid files with one value replaced
by a hostile one (structure, size, depth, numeric range, type) at any key. Whatever the input,
the command ends with an exit code of the documented set, prints no traceback, takes no more
than :data:`HANG_S`, and writes nothing outside the folders it was given.

``SOFTPRIO_FUZZ_EXAMPLES=500 pytest tests/test_fuzz.py`` runs the sweep at 500 examples per
generator (the suite's default is small, for its time budget)."""

from __future__ import annotations

import contextlib
import io
import json
import os
import time
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from softprio_qp.cli import main
from softprio_qp.run_config import Execution, Keep

EXIT_CODES = {0, 1, 2}
KEYS = ["params", "scenario", "controller", "controller_options", "rows", "entries", "format", "config", "suite"]

json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=6),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.sampled_from(KEYS), inner, max_size=4),
    max_leaves=12,
)
file_bytes = st.one_of(st.binary(max_size=300), json_values.map(lambda v: json.dumps(v).encode()))
EXAMPLES = int(os.environ.get("SOFTPRIO_FUZZ_EXAMPLES", "60"))
FAST = settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
#: The structured generators run real work when the mutation happens to be valid: fewer by default.
STRUCTURED = settings(
    max_examples=max(1, EXAMPLES // 6), deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
#: No command may take longer on any input [s].
HANG_S = 10.0


def run(argv: list[str]) -> tuple[int, str]:
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            code = main(argv)
        except SystemExit as exc:  # argparse's own usage errors
            code = int(exc.code or 0)
    return code, err.getvalue()


def files_below(folder: Path) -> set[Path]:
    return {p for p in folder.rglob("*") if p.is_file()}


@pytest.fixture()
def workdir(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    return tmp_path


def _check(argv: list[str], workdir: Path, allowed: Path | None = None, hang: float = HANG_S) -> None:
    before = files_below(workdir)
    start = time.perf_counter()
    code, err = run(argv)
    assert time.perf_counter() - start < hang, (argv, "took too long")
    assert code in EXIT_CODES, (argv, code, err)
    assert "Traceback" not in err, err
    new = {p for p in files_below(workdir) - before if allowed is None or allowed not in p.parents}
    assert new == set(), new


def _folder(folder: Path, files: dict[str, bytes]) -> Path:
    folder.mkdir(exist_ok=True)
    for name, data in files.items():
        (folder / name).write_bytes(data)
    return folder


@FAST
@given(data=file_bytes, suffix=st.sampled_from([".json", ".npy"]))
def test_evaluate_with_any_params_file(workdir, data, suffix):
    path = workdir / f"params{suffix}"
    path.write_bytes(data)
    _check(["evaluate", "kuka-table", "--params", str(path)], workdir)


@FAST
@given(result=file_bytes, rollout=file_bytes)
def test_plot_and_replay_of_any_run_folder(workdir, result, rollout):
    folder = _folder(workdir / "run", {"result.json": result, "rollout.npz": rollout})
    _check(["plot", str(folder), "--out", str(workdir / "figures")], workdir, allowed=workdir / "figures")
    _check(["replay", str(folder)], workdir)


@FAST
@given(content=file_bytes, arrays=file_bytes)
def test_resume_from_any_checkpoint(workdir, content, arrays):
    folder = _folder(workdir / "checkpoint", {"checkpoint.json": content, "checkpoint.npz": arrays})
    _check(["learn", "--resume", str(folder), "--quiet", "--out", str(workdir / "out")], workdir, workdir / "out")


@FAST
@given(suite=file_bytes, baseline=file_bytes)
def test_bench_with_any_suite_or_baseline_file(workdir, suite, baseline):
    (workdir / "suite.json").write_bytes(suite)
    (workdir / "baseline.json").write_bytes(baseline)
    out = workdir / "bench"
    _check(["bench", str(workdir / "suite.json"), "--generations", "0", "--quiet", "--out", str(out)], workdir, out)
    _check(["bench", "ci", "--check", str(workdir / "baseline.json"), "--quiet", "--out", str(out)], workdir, out)


@FAST
@given(key=st.text(max_size=12), value=st.text(max_size=12))
def test_evaluate_with_any_controller_option(workdir, key, value):
    _check(["evaluate", "kuka-table", "--controller", "uf-qp", "--option", f"{key}={value}"], workdir)


# -- valid files with one hostile value: every key of every reader -------------------------------
HOSTILE = st.one_of(
    json_values.map(json.dumps),
    st.integers(min_value=-(10**600), max_value=10**600).map(str),  # past the float range, past 4300 digits
    st.sampled_from(["1e400", "-1e400", "NaN", "Infinity", '"9**9**9"', '"../../../x"', '"/"', '""', "1e9", "-2"]),
    st.integers(min_value=30, max_value=3000).map(lambda d: "[" * d + "]" * d),  # nesting
    st.integers(min_value=1, max_value=200_000).map(lambda n: json.dumps("x" * n)),  # size
)


#: Keys whose valid values only make a run longer (generations, population, contexts).
LONG_RUN_KEYS = ("generations", "popsize", "k")


def _whole_number(text: str) -> bool:
    """A number a long but valid run could have (the caps: 1e6 generations, 1e4 contexts)."""
    try:
        value = json.loads(text)
    except (ValueError, RecursionError):  # deep nesting: not a number
        return False
    return isinstance(value, int) and not isinstance(value, bool) and 0 <= value <= 1_000_000


def _paths(value: Any, prefix: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    """Every key path of a JSON document (its lists' first items only)."""
    paths = [prefix] if prefix else []
    if isinstance(value, dict):
        for k, v in value.items():
            paths += _paths(v, (*prefix, k))
    elif isinstance(value, list) and value:
        paths += _paths(value[0], (*prefix, 0))
    return paths


def _mutated(document: Any, path: tuple[Any, ...], hostile: str) -> bytes:
    """``document`` with the value at ``path`` replaced by the JSON text ``hostile``."""
    copy = json.loads(json.dumps(document))
    node = copy
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = "__HOSTILE__"
    return json.dumps(copy).replace('"__HOSTILE__"', hostile, 1).encode()


@pytest.fixture(scope="module")
def documents(tmp_path_factory):
    """Valid files of every reader: a (finished) checkpoint, its run, a suite and its baseline."""
    from softprio_qp import learn

    root = tmp_path_factory.mktemp("documents")
    learn(
        "ur5-via",
        generations=1,
        popsize=4,
        execution=Execution(backend="numpy"),
        keep=Keep(checkpoint=root / "ck", out=root / "run"),
    )
    suite = {
        "name": "fuzz",
        "restarts": 1,
        "generations": 0,
        "entries": [{"scenario": "ur5-via", "controller": "uf", "optimizer": "none", "init": "manual", "sigma0": 0.5}],
    }
    (root / "suite.json").write_text(json.dumps(suite))
    argv = ["bench", str(root / "suite.json"), "--backend", "numpy", "--no-replay", "--quiet", "--out", str(root / "b")]
    assert run([*argv, "--save-baseline", str(root / "baseline.json")])[0] == 0
    return root


def _document(documents: Path, name: str) -> Any:
    return json.loads((documents / name).read_text())


@STRUCTURED
@given(data=st.data(), hostile=HOSTILE)
def test_a_checkpoint_with_any_hostile_value(workdir, documents, data, hostile):
    record = _document(documents, "ck/checkpoint.json")
    path = data.draw(st.sampled_from(_paths(record)))
    # a valid larger budget is a longer run, not a hang: those values are not hostile
    assume(not (path[-1] in LONG_RUN_KEYS and _whole_number(hostile)))
    folder = _folder(workdir / "ck", {"checkpoint.json": _mutated(record, path, hostile)})
    (folder / "checkpoint.npz").write_bytes((documents / "ck" / "checkpoint.npz").read_bytes())
    _check(["learn", "--resume", str(folder), "--quiet", "--out", str(workdir / "out")], workdir, workdir / "out")


@STRUCTURED
@given(data=st.data(), hostile=HOSTILE, which=st.sampled_from(["suite", "baseline"]))
def test_a_suite_or_baseline_with_any_hostile_value(workdir, documents, data, hostile, which):
    suite, baseline = _document(documents, "suite.json"), _document(documents, "baseline.json")
    target = suite if which == "suite" else baseline
    path = data.draw(st.sampled_from(_paths(target)))
    (workdir / "suite.json").write_bytes(
        _mutated(suite, path, hostile) if which == "suite" else json.dumps(suite).encode()
    )
    (workdir / "baseline.json").write_bytes(
        _mutated(baseline, path, hostile) if which == "baseline" else json.dumps(baseline).encode()
    )
    out = workdir / "bench"
    argv = ["bench", str(workdir / "suite.json"), "--backend", "numpy", "--no-replay", "--quiet", "--out", str(out)]
    _check([*argv, "--check", str(workdir / "baseline.json")], workdir, out)


@STRUCTURED
@given(data=st.data(), hostile=HOSTILE)
def test_a_result_with_any_hostile_value(workdir, documents, data, hostile):
    record = _document(documents, "run/result.json")
    path = data.draw(st.sampled_from(_paths(record)))
    mutated = _mutated(record, path, hostile)
    folder = _folder(workdir / "run", {"result.json": mutated})
    (folder / "rollout.npz").write_bytes((documents / "run" / "rollout.npz").read_bytes())
    _check(["evaluate", "ur5-via", "--params", str(folder / "result.json")], workdir)
    _check(["export", str(folder), "--c", str(workdir / "c"), "--no-build"], workdir, workdir / "c")
