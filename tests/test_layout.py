"""Package layout: no import cycles, the engine independent of the scene/CLI layers,
and modules under the size limit of the developers' guide (~400 lines, one job each).

Read from the source with ``ast`` (nothing is imported): an import inside a function
counts as much as one at module level."""

from __future__ import annotations

import ast
from pathlib import Path

PKG = Path(__file__).resolve().parents[1] / "jaxdem"
MAX_LINES = 400

# the engine: the step, its parts and the run loop.  It may import only itself.
ENGINE = {"spec", "state", "pytree", "contact", "contact.geometry", "contact.table", "contact.normal",
          "contact.damping", "contact.tangential", "walls", "neighbors", "pairs", "wall_lists", "wall_pass",
          "guard", "frame", "energy", "step", "exits", "run", "geometry", "_xla", "analytic",
          "analytic.closed_forms", "analytic.impact", "_jaxmd", "zigzag", "cadence", "reorder"}
# the scene, sweep and command-line layers, built on the engine
SCENE = {"config", "sorter", "sweep", "critical", "cli", "cache", "checkpoint", "observe", "flowstats", "io", "progress", "__main__",
         "trajectory", "animate", "verify", "geometry_plot", "segregation"}

# Modules over MAX_LINES that are still being rewritten; empty this set as they are
# done.  Every module not listed here must stay within MAX_LINES.
PENDING: set = set()


def _modules():
    """{dotted name relative to jaxdem ('' for the package itself): path}."""
    out = {}
    for path in sorted(PKG.rglob("*.py")):
        parts = list(path.relative_to(PKG).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


def _imports(name, path, modules):
    """The jaxdem modules that module ``name`` imports anywhere in its source."""
    is_pkg = path.name == "__init__.py"
    package = name.split(".") if is_pkg else name.split(".")[:-1]
    package = [p for p in package if p]
    found = set()

    def add(base, names=()):
        # ``from base import x`` imports the module base.x if there is one, else base
        for x in names:
            sub = f"{base}.{x}" if base else x
            if sub in modules:
                found.add(sub)
            elif base in modules:
                found.add(base)
        if not names and base in modules:
            found.add(base)

    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            for a in node.names:
                if a.name == "jaxdem" or a.name.startswith("jaxdem."):
                    add(a.name[len("jaxdem."):] if "." in a.name else "")
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                up = package[:len(package) - (node.level - 1)] if node.level > 1 else package
                base = ".".join(up + ([node.module] if node.module else []))
            elif node.module == "jaxdem" or (node.module or "").startswith("jaxdem."):
                base = node.module[len("jaxdem."):] if "." in node.module else ""
            else:
                continue
            add(base, [a.name for a in node.names])
    found.discard(name)
    return found


def _graph():
    modules = _modules()
    return {m: _imports(m, p, modules) for m, p in modules.items()}


def _cycle(graph):
    """One import cycle as a list of modules, or None."""
    state = {}
    stack = []

    def visit(m):
        state[m] = "open"
        stack.append(m)
        for n in sorted(graph[m]):
            if state.get(n) == "open":
                return stack[stack.index(n):] + [n]
            if n not in state:
                c = visit(n)
                if c:
                    return c
        stack.pop()
        state[m] = "done"
        return None

    for m in sorted(graph):
        if m not in state:
            c = visit(m)
            if c:
                return c
    return None


def _reach(graph, m):
    seen, todo = set(), [m]
    while todo:
        for n in graph[todo.pop()]:
            if n not in seen:
                seen.add(n)
                todo.append(n)
    return seen


def test_the_import_graph_is_read():
    """The parser sees the imports it is meant to (or the checks below prove nothing)."""
    g = _graph()
    assert {"pairs", "wall_pass", "exits", "neighbors", "guard", "state"} <= g["step"]
    assert "contact.table" in g["pairs"] and "contact.geometry" in g["wall_pass"]
    assert {"step", "energy"} <= g["run"]
    assert "" in g["sorter.pour"]  # function-level ``import jaxdem as jd``
    assert {"contact.geometry", "contact.table"} <= g["contact"]
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": set()}) == ["a", "b", "c", "a"]


def test_no_import_cycles():
    c = _cycle(_graph())
    assert c is None, "import cycle among jaxdem modules: " + " -> ".join(c)


def test_engine_imports_only_the_engine():
    g = _graph()
    assert not ENGINE & SCENE
    missing = {m for m in ENGINE | SCENE if m not in g}
    # every module has a layer: the engine, or one of the scene layer's modules and packages
    unplaced = {m for m in g if m and m not in ENGINE and m.split(".")[0] not in SCENE}
    assert not unplaced, f"modules in no layer (add them to ENGINE or SCENE in tests/test_layout.py): {sorted(unplaced)}"
    assert not missing, f"modules named in tests/test_layout.py but not in jaxdem/: {sorted(missing)}"
    for m in sorted(ENGINE):
        outside = {n for n in _reach(g, m) if n and n not in ENGINE}
        assert not outside, (f"engine module jaxdem.{m} imports (perhaps through others) {sorted(outside)}: the "
                             "engine must not depend on the scene/CLI layers; move the shared piece into the "
                             "engine, or list a new engine module in ENGINE")


def test_modules_stay_under_the_size_limit():
    over = {}
    for path in PKG.rglob("*.py"):
        rel = path.relative_to(PKG).as_posix()
        n = len(path.read_text().splitlines())
        if n > MAX_LINES and rel not in PENDING:
            over[rel] = n
    assert not over, f"modules over {MAX_LINES} lines (split them by job): {over}"


def test_the_command_line_is_the_top_layer():
    """Nothing in the library imports the CLI (only ``python -m jaxdem`` does): a library
    function never depends on argument parsing, and a worker process never on the CLI."""
    g = _graph()
    users = {m for m, deps in g.items() if any(d == "cli" or d.startswith("cli.") for d in deps)
             and m != "__main__" and m.split(".")[0] != "cli"}
    assert not users, f"library modules that import jaxdem.cli: {sorted(users)}"
