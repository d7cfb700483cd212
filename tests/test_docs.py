"""Every code block of the README and of the documentation runs as written, so neither can drift.

* ``console`` blocks: every ``$ command`` runs and exits 0 (README first, then Getting started,
  then the other pages), the commands that share a run folder in one scratch folder, in their
  order (so ``plot runs/j`` finds the run ``learn`` wrote), each other command in its own,
  with the sizes the pages call long reduced (``--generations``, ``--restarts``, ``--contexts``);
* ``python`` blocks: each is a whole script and runs, in the same kind of folder;
* the command synopsis (``docs/cli.md``): every option it lists is in that command's ``--help``;
* the ``toml`` block names the entry-point group the registries scan; the README's quick start
  is the project's own test command; the architecture sketch names classes that exist;
* (``.ci/run`` builds the documentation with warnings as errors.)
"""

from __future__ import annotations

import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from .conftest import ROOT

PAGES = [ROOT / "README.md", ROOT / "docs" / "getting-started.md"]
PAGES += [p for p in sorted((ROOT / "docs").rglob("*.md")) if p not in PAGES and "_build" not in p.parts]
BLOCK = re.compile(r"```(\w*)\n(.*?)```", re.DOTALL)
#: Long runs, made short: (pattern, replacement) on each command.
REDUCED = [
    (r"--generations \d+", "--generations 2"),
    (r"--restarts \d+", "--restarts 1"),
    (r"--workers \d+", "--workers 1"),
    (r"--contexts \d+", "--contexts 2"),
]


def _blocks(language: str) -> list[tuple[Path, str]]:
    return [(page, body) for page in PAGES for lang, body in BLOCK.findall(page.read_text()) if lang == language]


def _commands() -> list[str]:
    commands: list[str] = []
    for _, body in _blocks("console"):
        for line in body.splitlines():
            if line.startswith("$ "):
                command = line[2:].split("  #")[0].strip()
                if command not in commands:
                    commands.append(command)
    return commands


def _reduced(command: str) -> str:
    command = re.sub(r"^time\s+", "", command)  # `time CMD > /dev/null`: the command itself
    command = re.sub(r"\s*>\s*\S+$", "", command)
    for pattern, replacement in REDUCED:
        command = re.sub(pattern, replacement, command)
    if command.startswith("softprio bench") and "--restarts" not in command:
        command += " --restarts 1 --generations 2"
    if command.startswith("softprio bench") and "--no-replay" not in command and "--replay-sims" not in command:
        command += " --no-replay"  # the pybullet replay has tests of its own
    if re.match(r"softprio bench standard(\s|$)", command) and "--missions" not in command:
        # one of its six missions, not replayed (the others compile 20 more libraries)
        command += " --missions ur5-via --no-replay"
    if command.startswith("softprio learn") and "--generations" not in command:
        command += " --generations 2"
    return command


def _scratch(tmp_path: Path) -> Path:
    """A folder with what the pages' commands and scripts read by relative paths."""
    work = tmp_path / "work"
    work.mkdir()
    shutil.copytree(ROOT / "examples", work / "examples")
    (work / "benchmarks").mkdir()
    shutil.copytree(ROOT / "benchmarks" / "baselines", work / "benchmarks" / "baselines")
    return work


def test_the_pages_have_the_blocks_this_file_checks():
    assert len(_commands()) >= 12
    assert len(_blocks("python")) >= 6 and _blocks("bash") and _blocks("toml")


def _command_groups() -> list[list[str]]:
    """The pages' commands, in their order, grouped by the run folder they share (``runs/j``:
    the ``learn`` that writes it, then the ``plot``, ``replay`` and ``export`` that read it); a
    command of no run folder is a group of its own. Each group runs in a scratch folder of its
    own, so the groups can run apart (and on several test workers)."""
    groups: dict[str, list[str]] = {}
    for k, command in enumerate(_commands()):
        folder = re.search(r"\bruns/([\w.-]+)", command)
        groups.setdefault(folder.group(1) if folder else f"#{k}", []).append(command)
    return list(groups.values())


@pytest.mark.parametrize("group", _command_groups(), ids=lambda group: group[0][:60])
def test_every_console_command_runs(tmp_path, group):
    work = _scratch(tmp_path)
    for command in group:
        argv = shlex.split(_reduced(command))
        if argv[0] == "softprio":
            argv = [sys.executable, "-m", "softprio_qp.cli", *argv[1:]]
        elif argv[0] == "python":
            argv = [sys.executable, *argv[1:]]
        result = subprocess.run(argv, cwd=work, capture_output=True, text=True, timeout=600)
        assert result.returncode == 0, f"{command}\n{result.stdout[-2000:]}\n{result.stderr[-2000:]}"
    if any("runs/j " in command or command.endswith("runs/j") for command in group):
        assert (work / "runs" / "j" / "replay.html").is_file() and (work / "runs" / "j" / "summary.png").is_file()


@pytest.mark.parametrize(
    "page, source", _blocks("python"), ids=[f"{p.relative_to(ROOT)}-{k}" for k, (p, _) in enumerate(_blocks("python"))]
)
def test_every_python_block_runs_as_a_script(tmp_path, page, source):
    work = _scratch(tmp_path)
    script = work / "block.py"
    script.write_text(source)
    result = subprocess.run([sys.executable, str(script)], cwd=work, capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, f"{page}:\n{source[:400]}\n{result.stderr[-3000:]}"
    if page.name == "getting-started.md":  # the API tour: the reduced suite did not regress
        assert "[]" in result.stdout.splitlines()
        assert (work / "runs" / "j" / "result.json").is_file() and (work / "runs" / "j" / "replay.gif").is_file()


def test_the_command_synopsis_matches_every_help():
    [synopsis] = [body for _, body in _blocks("text") if body.startswith("softprio list")]
    from softprio_qp.cli import build_parser

    parser = build_parser()
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    command = None
    for line in synopsis.splitlines():
        words = line.split("#")[0].split()
        if words and words[0] == "softprio":
            command = words[1]
            assert command in sub.choices, line
        options = set(re.findall(r"--[a-z0-9-]+", line.split("#")[0]))
        known = {o for action in sub.choices[command]._actions for o in action.option_strings}
        assert options <= known, (command, options - known)


def test_the_entry_point_blocks_name_the_scanned_groups():
    from softprio_qp.controllers import REGISTRY as controllers
    from softprio_qp.optimizers.base import REGISTRY as optimizers
    from softprio_qp.robots import REGISTRY as robots
    from softprio_qp.scenarios.registry import REGISTRY as scenarios

    groups = {r.entry_point_group for r in (controllers, scenarios, optimizers, robots)}
    blocks = _blocks("toml")
    named = {m for _, toml in blocks for m in re.findall(r'\[project\.entry-points\."([^"]+)"\]', toml)}
    assert len(blocks) >= 2 and named and named <= groups, (named, groups)
    assert {controllers.entry_point_group, scenarios.entry_point_group} <= named


def test_the_quick_start_commands_are_the_projects_own():
    bash = [body for page, body in _blocks("bash") if page.name == "README.md"][0]
    assert 'pip install -e ".[dev]" && pytest' in bash  # the test command CI runs (.ci/run)
    assert "python -m pytest -q" in (ROOT / ".ci" / "run").read_text()
    assert "softprio learn jaco-wall" in bash
    helped = subprocess.run([sys.executable, "-m", "softprio_qp.cli", "learn", "--help"], capture_output=True)
    assert helped.returncode == 0


def test_the_readme_is_a_front_door():
    lines = (ROOT / "README.md").read_text().splitlines()
    assert len(lines) <= 300
    linked = set(re.findall(r"\]\((docs/[^)#]+)", "\n".join(lines)))
    assert linked and all((ROOT / target).is_file() for target in linked), linked


def test_the_architecture_sketch_names_classes_that_exist():
    import ast

    text = (ROOT / "docs" / "architecture.md").read_text()
    block = re.compile(r"```\n(.*?)```", re.DOTALL).search(text)
    assert block is not None
    defined = set()
    for path in (ROOT / "softprio_qp").rglob("*.py"):
        tree = ast.parse(path.read_text())
        defined |= {node.name for node in ast.walk(tree) if isinstance(node, (ast.ClassDef, ast.FunctionDef))}
    prose = {"CasADi", "DAQP", "Dask", "Pinocchio", "PNGs", "PD", "Jacobian"}
    named = set(re.findall(r"\b[A-Z][a-z]+[A-Z][A-Za-z]*\b|\b[A-Z][a-z]{3,}\b", block.group(1)))
    unknown = sorted(name for name in named - prose if name not in defined)
    assert not unknown, unknown
