"""The package's shape: an import graph without circles, modules of one job, a readable loop."""

from __future__ import annotations

import ast
from pathlib import Path

import softprio_qp

PACKAGE = Path(softprio_qp.__file__).parent
MAX_LINES = 500


def _modules() -> dict[str, Path]:
    mods = {}
    for path in PACKAGE.rglob("*.py"):
        name = ".".join(path.relative_to(PACKAGE.parent).with_suffix("").parts)
        mods[name.removesuffix(".__init__")] = path
    return mods


def import_graph() -> dict[str, set[str]]:
    """Module -> the package modules it imports (at any depth of the file, lazy imports too)."""
    mods = _modules()
    graph: dict[str, set[str]] = {m: set() for m in mods}
    for name, path in mods.items():
        package = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom):
                if node.level:
                    base = package[: len(package) - (node.level - 1)]
                    target = ".".join(base + ([node.module] if node.module else []))
                else:
                    target = node.module or ""
                members = [f"{target}.{a.name}" for a in node.names if f"{target}.{a.name}" in mods]
                graph[name].update(t for t in (members or [target]) if t in mods and t != name)
            elif isinstance(node, ast.Import):
                graph[name].update(a.name for a in node.names if a.name in mods and a.name != name)
    return graph


def circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected groups of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            group = []
            while True:
                w = stack.pop()
                group.append(w)
                if w == v:
                    break
            if len(group) > 1:
                found.append(sorted(group))

    for v in graph:
        if v not in index:
            visit(v)
    return found


def test_the_import_graph_has_no_circle():
    graph = import_graph()
    assert "softprio_qp.records" in graph and graph["softprio_qp.records"] == set()  # the ground floor
    assert circles(graph) == []


def test_a_known_circle_is_found():
    assert circles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_no_module_is_over_the_line_limit():
    long = {name: n for name, path in _modules().items() if (n := len(path.read_text().splitlines())) > MAX_LINES}
    assert long == {}


#: The longest a function may be, its signature and docstring included [lines].
MAX_FUNCTION_LINES = 60


def long_functions(source: str, limit: int = MAX_FUNCTION_LINES) -> dict[str, int]:
    """``"name (line k)": length`` of every function (methods and nested ones too) over ``limit``."""
    long = {}
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            if (n := node.end_lineno - node.lineno + 1) > limit:
                long[f"{node.name} (line {node.lineno})"] = n
    return long


def test_no_function_is_over_the_line_limit():
    long = {
        f"{name}.{where}": n
        for name, path in _modules().items()
        for where, n in long_functions(path.read_text()).items()
    }
    assert long == {}


def test_a_long_function_is_found():
    body = "\n".join(f"        x{i} = {i}" for i in range(MAX_FUNCTION_LINES - 1))  # a method of 60 lines fits
    source = f"class A:\n    def fits(self):\n{body}\n\n    def over(self):\n{body}\n        y = 0\n"
    assert long_functions(source) == {"over (line 63)": 61}


def symbolic_signatures_with_any(source: str) -> list[str]:
    """Functions of ``source`` whose signature is symbolic (a name starting ``symbolic``, or a
    ``skin`` argument) and holds ``Any`` in an annotation."""
    found = []
    for node in ast.walk(ast.parse(source)):
        if not isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            continue
        args = [*node.args.posonlyargs, *node.args.args, *node.args.kwonlyargs]
        symbolic = node.name.lstrip("_").startswith("symbolic") or any(a.arg == "skin" for a in args)
        annotations = [a.annotation for a in args if a.annotation is not None]
        annotations += [node.returns] if node.returns is not None else []
        if symbolic and any("Any" in ast.unparse(a) for a in annotations):
            found.append(f"{node.name} (line {node.lineno})")
    return found


def test_no_symbolic_signature_of_a_task_or_controller_holds_any():
    found = {
        name: where
        for name, path in _modules().items()
        if name.startswith(("softprio_qp.tasks", "softprio_qp.controllers"))
        and (where := symbolic_signatures_with_any(path.read_text()))
    }
    assert found == {}
    assert symbolic_signatures_with_any("def symbolic_rows(skin: Any) -> int: ...") == ["symbolic_rows (line 1)"]


def test_mypy_runs_strict_with_no_error_code_disabled():
    import pytest

    tomllib = pytest.importorskip("tomllib")  # Python 3.11+
    config = tomllib.loads((PACKAGE.parent / "pyproject.toml").read_text())["tool"]["mypy"]
    assert config.get("strict") is True
    assert "overrides" not in config and "disable_error_code" not in config


#: What a shipped task may write: its constructor, its error, its Jacobian and a closed-form drift.
TASK_SURFACE = {"__init__", "twin_error", "twin_jacobian", "twin_drift"}


def task_class_members(source: str) -> dict[str, list[str]]:
    """``class name: [members]`` of the task classes in ``source`` (classes with a ``twin_*``
    method or deriving from a task): every function and property their bodies define."""
    found = {}
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.ClassDef):
            members = [n.name for n in node.body if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef))]
            if any(m.startswith("twin_") for m in members) or any("Task" in ast.unparse(b) for b in node.bases):
                found[node.name] = members
    return found


def test_every_shipped_task_writes_only_its_error_jacobian_and_drift():
    from softprio_qp import tasks
    from softprio_qp.tasks import Task

    shipped = [c for c in vars(tasks).values() if isinstance(c, type) and issubclass(c, Task) and c is not Task]
    assert len(shipped) >= 8  # position, orientation, pose, gaze, joint, posture, repeller, twin
    extra = {}
    for name, path in _modules().items():
        if name.startswith("softprio_qp.tasks.") and not name.endswith(".base"):
            for cls, members in task_class_members(path.read_text()).items():
                if set(members) - TASK_SURFACE:
                    extra[f"{name}.{cls}"] = sorted(set(members) - TASK_SURFACE)
    assert extra == {}
    # the reader finds a class that writes more
    source = "class T(Task):\n    def twin_error(self, k, x): ...\n    def jacobian(self, k): ...\n"
    assert task_class_members(source) == {"T": ["twin_error", "jacobian"]}


def package_graph(graph: dict[str, set[str]]) -> dict[str, set[str]]:
    """The import graph of the package's floors: a subpackage (``softprio_qp.controllers``) or a
    top-level module is one node."""

    def floor(module: str) -> str:
        return ".".join(module.split(".")[:2])

    floors: dict[str, set[str]] = {}
    for module, targets in graph.items():
        floors.setdefault(floor(module), set()).update(floor(t) for t in targets if floor(t) != floor(module))
    return floors


def test_no_import_runs_back_up_the_house():
    # compiled/ reads what it needs of a controller through control_law's protocol and the
    # controllers record their QPs on symbolic_qp: neither package imports the other back
    floors = package_graph(import_graph())
    assert circles(floors) == []
    assert "softprio_qp.compiled" not in floors["softprio_qp.controllers"]
    assert "softprio_qp.controllers" not in floors["softprio_qp.compiled"]
    # the check finds a circle between two packages
    assert circles(package_graph({"p.a.x": {"p.b.y"}, "p.b.y": {"p.a.z"}, "p.a.z": set()})) == [["p.a", "p.b"]]


#: The modules that turn a user's names (a scenario and a controller) into a Problem: the
#: command line, the short calls of learn and rollout, and the public functions that read a
#: user's file or suite (bench entries, replay, plots, export, checkpoints) or check a user's part.
ENTRY_POINTS = {
    "softprio_qp.cli", "softprio_qp.cli_learn", "softprio_qp.cli_contexts", "softprio_qp.cli_figures",
    "softprio_qp.cli_export", "softprio_qp.cli_support", "softprio_qp.learn", "softprio_qp.rollout",
    "softprio_qp.bench.runner", "softprio_qp.bench.suites", "softprio_qp.replay", "softprio_qp.plots",
    "softprio_qp.export", "softprio_qp.checkpoint", "softprio_qp.testing", "softprio_qp.problem",
    "softprio_qp.policy",
}  # fmt: skip


def problem_builders(source: str) -> list[int]:
    """Lines of ``source`` that call ``Problem.of`` or ``problem_of``."""
    lines = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Call):
            f = node.func
            if (isinstance(f, ast.Attribute) and f.attr == "of" and getattr(f.value, "id", "") == "Problem") or (
                isinstance(f, ast.Name) and f.id == "problem_of"
            ):
                lines.append(node.lineno)
    return lines


def test_a_problem_is_built_only_at_the_public_entry_points():
    found = {name: lines for name, path in _modules().items() if (lines := problem_builders(path.read_text()))}
    assert set(found) - ENTRY_POINTS == set()
    assert problem_builders("x = Problem.of(s, 'uf')\ny = problem_of(s, c, None)\n") == [1, 2]


def test_no_engine_or_evaluator_accepts_a_scenario_and_a_controller():
    import inspect

    import pytest

    from softprio_qp import errors, scenarios
    from softprio_qp.compiled.control import ControlGraph
    from softprio_qp.compiled.rollout import CasadiRollout
    from softprio_qp.evaluation import CandidateEvaluator, evaluate_contexts
    from softprio_qp.rollout import RolloutEngine

    doors = (RolloutEngine, CasadiRollout, ControlGraph, CandidateEvaluator, evaluate_contexts)
    for door in doors:
        parameters = list(inspect.signature(door).parameters)
        assert parameters[0] == "problem" and not {"scenario", "controller"} & set(parameters), door
    scenario = scenarios.make("kuka-table")
    for door in doors:
        with pytest.raises(errors.ConfigurationError, match=r"takes a Problem.*Problem\.of\(scenario, controller\)"):
            door(scenario) if door is not evaluate_contexts else door(scenario, None)


def test_learn_takes_at_most_eight_parameters():
    import inspect

    from softprio_qp import learn

    assert len(inspect.signature(learn).parameters) <= 8
