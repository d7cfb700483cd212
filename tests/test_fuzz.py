"""Hostile and careless input to every command that reads a file or an option: generated files
(random bytes, JSON of every shape) and option strings. Whatever the input, the command ends
with an exit code of the documented set, prints no traceback, and writes nothing outside the
folders it was given."""

from __future__ import annotations

import contextlib
import io
import json
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from softprio_qp.cli import main

EXIT_CODES = {0, 1, 2}
KEYS = ["params", "scenario", "controller", "controller_options", "rows", "entries", "format", "config", "suite"]

json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=6),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.sampled_from(KEYS), inner, max_size=4),
    max_leaves=12,
)
file_bytes = st.one_of(st.binary(max_size=300), json_values.map(lambda v: json.dumps(v).encode()))
FAST = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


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


def _check(argv: list[str], workdir: Path, allowed: Path | None = None) -> None:
    before = files_below(workdir)
    code, err = run(argv)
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
