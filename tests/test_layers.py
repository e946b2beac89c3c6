"""The rig package is layered: every import points down (docs/internals.md, "Layers").

errors, protocol -> io/ -> sim/ -> report/ -> run/ -> replay, driver_model, cli,
pytest_plugin, ci. A module may import its own layer and the ones below, never one above,
and the imports inside a layer form no cycle. Function-local imports count too: moving
an upward import into a function hides it from Python's import order, not from here.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / "rig" / "pivotrig"
LAYERS = {"errors": 0, "protocol": 0, "timing": 0, "_generated": 0, "io": 1, "sim": 2, "report": 3,
          "run": 4, "replay": 5, "driver_model": 5, "cli": 5, "pytest_plugin": 5,
          "ci": 5, "replay_suite": 5}


def _modules() -> dict[str, Path]:
    out = {}
    for p in sorted(PACKAGE.rglob("*.py")):
        rel = p.relative_to(PACKAGE.parent).with_suffix("")
        if "_generated" in rel.parts:
            continue
        name = ".".join(rel.parts).removesuffix(".__init__")
        out[name] = p
    return out


def _imports(path: Path, module: str) -> set[str]:
    """pivotrig modules the file imports (anywhere in it), as dotted names."""
    tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
    pkg = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names if a.name.startswith("pivotrig"))
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg.split(".")
                base = base[:len(base) - node.level + 1]
                name = ".".join(base + ([node.module] if node.module else []))
            else:
                name = node.module or ""
            if name.startswith("pivotrig"):
                found.add(name)
                found.update(f"{name}.{a.name}" for a in node.names)  # submodules by name
    return found


def _layer(module: str) -> int | None:
    parts = module.split(".")
    return LAYERS.get(parts[1]) if len(parts) > 1 else None


def _graph() -> dict[str, set[str]]:
    mods = _modules()
    return {m: {i for i in _imports(p, m) if i in mods and i != m} for m, p in mods.items()}


def test_every_module_has_a_layer():
    unplaced = [m for m in _modules() if m != "pivotrig" and _layer(m) is None]
    assert not unplaced, f"modules outside the layer table: {unplaced}"


def test_no_import_points_up():
    upward = [f"{m} (layer {_layer(m)}) imports {i} (layer {_layer(i)})"
              for m, deps in _graph().items() for i in sorted(deps)
              if m != "pivotrig" and _layer(i) is not None and _layer(i) > _layer(m)]
    assert not upward, "\n".join(upward)


def test_no_import_cycle():
    graph = _graph()
    state: dict[str, int] = {}
    stack: list[str] = []
    cycles: list[str] = []

    def visit(m: str) -> None:
        state[m] = 1
        stack.append(m)
        for d in sorted(graph[m]):
            if state.get(d) == 1:
                cycles.append(" -> ".join(stack[stack.index(d):] + [d]))
            elif d not in state:
                visit(d)
        stack.pop()
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m)
    assert not cycles, "\n".join(cycles)


def _unexplained_local_imports(path: Path) -> list[str]:
    """Function-local import blocks with no comment on their first line or the line
    before it (the comment says why the import waits: start-up time)."""
    src = path.read_text(encoding="utf-8")
    lines = src.split("\n")
    out = []
    for fn in ast.walk(ast.parse(src, str(path))):
        if not isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
            continue
        for node in ast.walk(fn):
            if not isinstance(node, (ast.Import, ast.ImportFrom)):
                continue
            first = node.lineno - 1
            while first > 0 and (lines[first - 1].strip().startswith(("import ", "from "))
                                 or (not lines[first - 1].strip() and first > 1 and lines[
                                     first - 2].strip().startswith(("import ", "from ")))):
                first -= 1  # the start of this block of imports (isort groups included)
            if "#" not in lines[first] and not lines[first - 1].strip().startswith("#"):
                out.append(f"{path.name}:{node.lineno}: {lines[node.lineno - 1].strip()}")
    return out


def test_function_local_imports_say_why():
    bare = [x for p in _modules().values() for x in _unexplained_local_imports(p)]
    assert not bare, "function-local imports without a reason:\n" + "\n".join(bare)


@pytest.mark.parametrize("source,expected", [
    ("from pivotrig.run.lockstep import LockstepRun\n", {"pivotrig.run.lockstep"}),
    ("def f():\n    from pivotrig.replay import replay\n", {"pivotrig.replay"}),
    ("from ..report import evaluate\n", {"pivotrig.report", "pivotrig.report.evaluate"}),
])
def test_the_checker_sees_imports(tmp_path, source, expected):
    """The checks above would pass vacuously if imports went unseen."""
    f = tmp_path / "x.py"
    f.write_text(source)
    assert expected <= _imports(f, "pivotrig.io.x")


def test_the_checker_sees_a_bare_local_import(tmp_path):
    f = tmp_path / "x.py"
    f.write_text("def f():\n    import json\n    import os\n\n\n"
                 "def g():\n    # start-up\n    import json\n    import os\n")
    assert _unexplained_local_imports(f) == ["x.py:2: import json", "x.py:3: import os"]
