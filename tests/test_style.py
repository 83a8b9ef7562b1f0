"""The code passes the project's linter, formatter and type checker (ruff and mypy, configured in
pyproject.toml)."""

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).parent.parent


@pytest.mark.parametrize("args", [["check"], ["format", "--check"]])
def test_ruff(args):
    res = subprocess.run(
        [sys.executable, "-m", "ruff", *args, "jaxcreep", "tests", "benchmarks"],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert res.returncode == 0, res.stdout + res.stderr


def test_mypy():
    """The package type-checks (its annotations, ``py.typed``, are what users' checkers see)."""
    res = subprocess.run(
        [sys.executable, "-m", "mypy", "--no-incremental"],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert res.returncode == 0, res.stdout + res.stderr


def test_no_function_needs_a_scroll():
    """No function in jaxcreep/ is longer than 80 lines (docstring included)."""
    import ast

    long = []
    for path in sorted((ROOT / "jaxcreep").rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                lines = node.end_lineno - node.lineno + 1
                if lines > 80:
                    long.append(f"{path.relative_to(ROOT)}:{node.lineno} {node.name} ({lines})")
    assert not long, long


def test_no_type_ignore():
    """mypy checks every line of jaxcreep/: none is excused from it."""
    found = [
        f"{path.relative_to(ROOT)}:{k}"
        for path in sorted((ROOT / "jaxcreep").rglob("*.py"))
        for k, line in enumerate(path.read_text().splitlines(), 1)
        if "type: ignore" in line
    ]
    assert not found, found


#: Parameter names that in jaxcreep always hold one settings or state object (a scene, a
#: solver, a NamedTuple of parameters, coordinates or neighbors, a dict of settings):
#: they do not count against a signature's length.
OBJECTS = set(
    "scene solver settings setup params packing state nb frame context info x aux x0 aux0 "
    "fire system feedback moves slope base sweep_kwargs".split()
)


def test_signatures_a_reader_can_hold():
    """No function in jaxcreep/ takes more than 7 parameters besides settings and state
    objects (:data:`OBJECTS`)."""
    import ast

    long = []
    for path in sorted((ROOT / "jaxcreep").rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                a = node.args
                names = [x.arg for x in a.posonlyargs + a.args + a.kwonlyargs]
                names += [x.arg for x in (a.vararg, a.kwarg) if x is not None]
                loose = [n for n in names if n not in OBJECTS | {"self", "cls"}]
                if len(loose) > 7:
                    long.append(f"{path.relative_to(ROOT)}:{node.lineno} {node.name}: {loose}")
    assert not long, long


#: The floors of jaxcreep/, from the ground up: a module imports only from its own floor
#: or below (docs/how-it-works.md, "Layers"). The scene's physics sits above the disks and
#: boxes and below the solvers; the drivers above the solvers; the applications on top.
FLOORS = (
    ("base", "_version _cache _checks status boxes schedules paper native native.terms"),
    ("model", "disks relax hessian io plots"),
    ("interface", "scene"),
    ("physics", "physics physics.homogeneous physics.layered"),
    (
        "solvers",
        "overdamped slow_shift solver solvers solvers.fire solvers.overdamped solvers.slow_shift",
    ),
    ("drivers", "protocol settings batch runner sweep preparations"),
    ("applications", "options scenes scenes.* sensitivity sensitivity.* cli export"),
)


def _import_graph():
    """{module: modules of jaxcreep it imports anywhere in its text}, names relative to
    the package (``jaxcreep/__init__.py``'s lazy names are not imports)."""
    import ast

    package = ROOT / "jaxcreep"
    files = {}
    for path in package.rglob("*.py"):
        parts = path.relative_to(package).with_suffix("").parts
        files[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    graph = {}
    for name, path in files.items():
        here = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
        found = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.level:
                base = here[: len(here) - node.level + 1] if node.level > 1 else here
                target = ".".join([*base, *([node.module] if node.module else [])])
                for alias in node.names:
                    full = f"{target}.{alias.name}".strip(".")
                    found.add(full if full in files else target)
            elif isinstance(node, ast.ImportFrom) and (node.module or "").startswith("jaxcreep"):
                found.add(node.module.removeprefix("jaxcreep").strip("."))
        graph[name] = {t for t in found if t in files and t != name}
    return graph


def _floor(module):
    for k, (_, names) in enumerate(FLOORS):
        for pattern in names.split():
            if module == pattern or (pattern.endswith(".*") and module.startswith(pattern[:-1])):
                return k
    raise AssertionError(f"jaxcreep/{module} is on no floor of FLOORS: give it one")


def test_imports_follow_the_floors():
    """No import runs up a floor, and no module imports itself through others (a circle)."""
    graph = _import_graph()
    up = [
        f"{a} ({FLOORS[_floor(a)][0]}) imports {b} ({FLOORS[_floor(b)][0]})"
        for a, targets in sorted(graph.items())
        if a
        for b in sorted(targets)
        if _floor(b) > _floor(a)
    ]
    assert not up, up
    seen, done = [], set()

    def visit(m):
        if m in seen:
            raise AssertionError("circle: " + " -> ".join([*seen[seen.index(m) :], m]))
        if m in done:
            return
        seen.append(m)
        for t in sorted(graph[m]):
            visit(t)
        seen.pop()
        done.add(m)

    for m in sorted(graph):
        visit(m)
