"""Package layout: the layers import only downward, no module uses another's private
names, there are no import cycles, and modules stay under the size limit.

The layers are the top-level subpackages of ``jaxdem``, from the bottom up::

    engine   the spec, params, state, laws, walls, neighbour lists, the step, the run loop
    scene    the schema, scene files, channel geometry, build and pour
    observe  flows, statistics, segregation (numpy on the engine's records)
    output   JSON, trajectories, checkpoints, animation, plots, progress
    studies  the micro-sorter job, sweeps, the critical-frequency search
    verify   analytic references and the validation cases
    cli      the command line

Read from the source with ``ast`` (nothing is imported): an import inside a function
counts as much as one at module level."""

from __future__ import annotations

import ast
from pathlib import Path

PKG = Path(__file__).resolve().parents[1] / "jaxdem"
MAX_LINES = 400

# What each layer may import besides itself.  "" is the package root (the public API);
# ``version`` (the one source of ``__version__``) imports nothing and any layer may read it.
ALLOWED = {
    "": {"engine", "version"},
    "version": set(),
    "engine": set(),
    "scene": {"engine"},
    "observe": {"engine"},
    "output": {"engine", "scene", "observe"},
    "studies": {"engine", "scene", "observe", "output"},
    "verify": {"engine", "scene", "observe", "output"},
    "cli": {"", "version", "engine", "scene", "observe", "output", "studies", "verify"},
    "__main__": {"cli"},
}


def _modules():
    """{dotted name relative to jaxdem ('' for the package itself): path}."""
    out = {}
    for path in sorted(PKG.rglob("*.py")):
        parts = list(path.relative_to(PKG).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


def _resolve(name, path, node):
    """The absolute module (relative to jaxdem, '' for the root) that an ImportFrom names,
    or None when it is not a jaxdem import."""
    is_pkg = path.name == "__init__.py"
    package = [p for p in (name.split(".") if is_pkg else name.split(".")[:-1]) if p]
    if node.level:
        up = package[:len(package) - (node.level - 1)] if node.level > 1 else package
        return ".".join(up + ([node.module] if node.module else []))
    if node.module == "jaxdem":
        return ""
    if (node.module or "").startswith("jaxdem."):
        return node.module[len("jaxdem."):]
    return None


def _imports(name, path, modules):
    """(modules imported, [(module, private name)] used) by module ``name``, anywhere in its source."""
    found, private = set(), []
    aliases = {}  # local name -> jaxdem module it is bound to

    def add(base, names=()):
        # ``from base import x`` imports the module base.x if there is one, else names from base
        for x, asname in names:
            sub = f"{base}.{x}" if base else x
            if sub in modules:
                found.add(sub)
                aliases[asname or x] = sub
            elif base in modules:
                found.add(base)
                if x.startswith("_") and not x.startswith("__"):
                    private.append((base, x))
        if not names and base in modules:
            found.add(base)

    tree = ast.parse(path.read_text(), str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                if a.name == "jaxdem" or a.name.startswith("jaxdem."):
                    mod = a.name[len("jaxdem."):] if "." in a.name else ""
                    add(mod)
                    if a.asname:
                        aliases[a.asname] = mod
                    elif mod == "":
                        aliases["jaxdem"] = ""
        elif isinstance(node, ast.ImportFrom):
            base = _resolve(name, path, node)
            if base is not None:
                add(base, [(a.name, a.asname) for a in node.names])
    for node in ast.walk(tree):
        if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id in aliases
                and node.attr.startswith("_") and not node.attr.startswith("__")):
            private.append((aliases[node.value.id], node.attr))
    found.discard(name)
    return found, private


def _graph():
    modules = _modules()
    return {m: _imports(m, p, modules)[0] for m, p in modules.items()}


def _private_uses():
    modules = _modules()
    out = []
    for m, p in modules.items():
        for base, x in _imports(m, p, modules)[1]:
            if base != m:
                out.append(f"jaxdem.{m} uses {x} of jaxdem.{base}")
    return sorted(out)


def _layer(m):
    return m.split(".")[0]


def _violations(graph):
    """Imports that go up or sideways: [(module, imported module)]."""
    bad = []
    for m, deps in graph.items():
        for d in deps:
            lm, ld = _layer(m), _layer(d)
            if lm != ld and ld != "version" and ld not in ALLOWED.get(lm, set()):
                bad.append((m, d))
    return sorted(bad)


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


def test_the_import_graph_is_read():
    """The parser sees the imports it is meant to (or the checks below prove nothing)."""
    g = _graph()
    assert {"engine.pairs", "engine.wall_pass", "engine.exits", "engine.neighbors", "engine.guard",
            "engine.state"} <= g["engine.step"]
    assert "engine.contact.table" in g["engine.pairs"] and "engine.contact.geometry" in g["engine.wall_pass"]
    assert {"engine.step", "engine.energy"} <= g["engine.run"]
    assert "scene.build" in g["studies.sorter"]
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": set()}) == ["a", "b", "c", "a"]


def test_the_layer_check_can_fail():
    """An upward import (a scene module using a study) and a sideways one are caught."""
    assert _violations({"scene.channel": {"studies.critical.search"}}) == [("scene.channel", "studies.critical.search")]
    assert _violations({"observe.flows": {"output.io"}}) == [("observe.flows", "output.io")]
    assert _violations({"engine.step": {"scene.geometry"}}) == [("engine.step", "scene.geometry")]
    assert _violations({"studies.sorter": {"scene.build", "engine.run"}}) == []


def test_every_module_is_in_a_layer():
    unplaced = sorted(m for m in _graph() if _layer(m) not in ALLOWED)
    assert not unplaced, f"modules in no layer (add their layer to ALLOWED in tests/test_layout.py): {unplaced}"


def test_layers_import_only_downward():
    bad = _violations(_graph())
    assert not bad, "imports against the layers (see ALLOWED): " + "; ".join(f"jaxdem.{a} -> jaxdem.{b}" for a, b in bad)


def test_no_import_cycles():
    c = _cycle(_graph())
    assert c is None, "import cycle among jaxdem modules: " + " -> ".join(c)


def test_no_module_uses_another_modules_private_names():
    uses = _private_uses()
    assert not uses, "private names used across modules (make them public or move them): " + "; ".join(uses)


def test_the_private_name_check_can_fail(tmp_path, monkeypatch):
    (tmp_path / "__init__.py").write_text("")
    (tmp_path / "a.py").write_text("def _x():\n    pass\n")
    (tmp_path / "b.py").write_text("from jaxdem.a import _x\nfrom jaxdem import a as aa\naa._y()\n")
    monkeypatch.setattr(__import__(__name__), "PKG", tmp_path)
    assert _private_uses() == ["jaxdem.b uses _x of jaxdem.a", "jaxdem.b uses _y of jaxdem.a"]


def test_modules_stay_under_the_size_limit():
    over = {}
    for path in PKG.rglob("*.py"):
        n = len(path.read_text().splitlines())
        if n > MAX_LINES:
            over[path.relative_to(PKG).as_posix()] = n
    assert not over, f"modules over {MAX_LINES} lines (split them by job): {over}"
