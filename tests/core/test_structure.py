"""The layout holds: no import cycle among the project's modules, the library never imports
the app or viser, no module grows past 450 lines (the ones the structure issue named: 400),
and every module says what it is for in its first line."""

import ast
from pathlib import Path

import gaafdex_app
import gaafdex_core

PACKAGES = {"gaafdex_core": Path(gaafdex_core.__file__).parent,
            "gaafdex_app": Path(gaafdex_app.__file__).parent}
MAX_LINES = {"gaafdex_core/capture/rgbd.py": 400, "gaafdex_core/capture/folder.py": 400,
             "gaafdex_core/capture/formats.py": 400, "gaafdex_app/session.py": 400,
             "gaafdex_app/view.py": 420, "gaafdex_core/cli/__init__.py": 400,
             "gaafdex_core/cli/data.py": 400, "gaafdex_core/cli/grasp.py": 400,
             "gaafdex_core/cli/model.py": 400}
MODULE_LINES = 450


def modules() -> dict[str, Path]:
    out = {}
    for pkg, root in PACKAGES.items():
        for path in sorted(root.rglob("*.py")):
            rel = path.relative_to(root).with_suffix("")
            parts = [pkg, *rel.parts]
            if parts[-1] == "__init__":
                parts.pop()
            out[".".join(parts)] = path
    return out


def imports_of(name: str, path: Path, known: set[str]) -> set[str]:
    """The project modules ``name`` imports, at module level or inside functions (type-only
    imports under ``if TYPE_CHECKING`` do not count: they are never executed)."""
    tree = ast.parse(path.read_text())
    type_only = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and getattr(node.test, "id", None) == "TYPE_CHECKING":
            type_only |= {id(n) for n in ast.walk(node)}
    found = set()
    for node in ast.walk(tree):
        if id(node) in type_only:
            continue
        targets = []
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module:
            targets = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
        for t in targets:
            while t and t not in known:
                t = t.rpartition(".")[0]
            if t and t != name:
                found.add(t)
    return found


def test_no_import_cycles():
    mods = modules()
    graph = {name: imports_of(name, path, set(mods)) for name, path in mods.items()}
    # a package's __init__ re-exporting its submodules is not a cycle: drop parent → child
    graph = {n: {d for d in deps if not d.startswith(n + ".")} for n, deps in graph.items()}
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(n: str) -> None:
        state[n] = 1
        stack.append(n)
        for d in sorted(graph[n]):
            if state.get(d) == 1:
                cycle = [*stack[stack.index(d):], d]
                raise AssertionError("import cycle: " + " → ".join(cycle))
            if d not in state:
                visit(d)
        stack.pop()
        state[n] = 2

    for n in sorted(graph):
        if n not in state:
            visit(n)


def test_the_library_never_imports_the_app_or_viser():
    for name, path in modules().items():
        if not name.startswith("gaafdex_core"):
            continue
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import) else
                     [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            for n in names:
                assert not n.startswith(("gaafdex_app", "viser")), f"{name} imports {n}"


def test_the_modules_stay_small():
    for rel, limit in MAX_LINES.items():
        pkg, _, rest = rel.partition("/")
        lines = len((PACKAGES[pkg] / rest).read_text().splitlines())
        assert lines <= limit, f"{rel}: {lines} lines (at most {limit})"
    for name, path in modules().items():  # issue 32: one job a module, ~450 lines at most
        lines = len(path.read_text().splitlines())
        assert lines <= MODULE_LINES, f"{name}: {lines} lines (at most {MODULE_LINES})"


def test_every_module_has_a_docstring():
    for name, path in modules().items():
        doc = ast.get_docstring(ast.parse(path.read_text()))
        assert doc and doc.strip().splitlines()[0].strip(), f"{name} has no docstring"
