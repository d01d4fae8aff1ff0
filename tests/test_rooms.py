"""The package's rooms import in one direction, in the order written in docs/architecture.md.

Every import counts: at the top of a module or inside a function, and the names a
module loads by string (a package's lazy ``_EXPORTS``, the command's verb table,
the benchmark's sections). A room is a subpackage of ``lurebot_sim`` (``physics``,
``runner``, ...), the top-level ``controllers/`` folder, or a top-level module
(``constants``, ``cli``, ...). The modules inside one room may import each other
freely, as long as the module graph itself has no cycle.
"""

from __future__ import annotations

import ast
import importlib
import re
from pathlib import Path

import pytest

import lurebot_sim

ROOT = Path(lurebot_sim.__file__).resolve().parent
CONTROLLERS = ROOT.parent / "controllers"
ARCHITECTURE = ROOT.parent / "docs" / "architecture.md"


def modules() -> dict[str, Path]:
    mods = {}
    for base, pkg in ((ROOT, "lurebot_sim"), (CONTROLLERS, "lurebot_sim.controllers")):
        for f in base.rglob("*.py"):
            if base == ROOT and "_assets" in f.parts:
                continue
            parts = [p for p in f.relative_to(base).with_suffix("").parts if p != "__init__"]
            mods[".".join([pkg, *parts])] = f
    return mods


def _string_tables(module: str, tree: ast.AST) -> dict[str, str]:
    """Names a module loads by string: ``_EXPORTS = {name: module}``, ``VERBS = {verb: (module, help)}``,
    ``SECTIONS = [module]`` (found in the source, read from the imported module)."""
    assigned = {t.id for node in ast.walk(tree) if isinstance(node, (ast.Assign, ast.AnnAssign))
                for t in (node.targets if isinstance(node, ast.Assign) else [node.target]) if isinstance(t, ast.Name)}
    out = {}
    for table in sorted(assigned & {"_EXPORTS", "VERBS", "SECTIONS"}):
        value = getattr(importlib.import_module(module), table)
        if table == "SECTIONS":
            out.update({m: m for m in value})
        elif table == "VERBS":
            out.update({verb: m for verb, (m, _) in value.items()})
        else:
            out.update(value)
    return out


def graph() -> dict[str, set[str]]:
    """Module -> the package's modules it imports (statements anywhere, lazy exports, string tables)."""
    mods = modules()
    known = set(mods)
    trees = {m: ast.parse(p.read_text(), str(p)) for m, p in mods.items()}
    tables = {m: _string_tables(m, t) for m, t in trees.items()}
    lazy = {m: tables[m] for m in trees if mods[m].name == "__init__.py"}
    out = {}
    for name, tree in trees.items():
        package = name if mods[name].name == "__init__.py" else name.rpartition(".")[0]
        deps: set[str] = set(tables[name].values()) if mods[name].name != "__init__.py" else set()
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
                # ``import lurebot_sim`` then ``lurebot_sim.load(...)``: the lazy export's module
                for a in node.names:
                    if a.name in lazy:
                        used = set(re.findall(rf"\b{re.escape(a.asname or a.name)}\.(\w+)", mods[name].read_text()))
                        targets += [lazy[a.name][u] for u in used if u in lazy[a.name]]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                    base = ".".join(anchor + ([base] if base else []))
                targets = []
                for a in node.names:
                    if f"{base}.{a.name}" in known:  # from pkg import submodule
                        targets.append(f"{base}.{a.name}")
                    elif a.name in lazy.get(base, {}):  # from pkg import lazily exported name
                        targets.append(lazy[base][a.name])
                    else:
                        targets.append(base)
            else:
                continue
            deps |= {t for t in targets if t in known}
        # a package's own lazy exports are what its __init__ loads
        deps |= {v for v in lazy.get(name, {}).values() if v in known}
        deps.discard(name)
        out[name] = deps
    return out


def room(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "lurebot_sim"


def room_graph(g: dict[str, set[str]]) -> dict[str, dict[str, list[tuple[str, str]]]]:
    """Room -> room it imports -> the (module, module) imports that make the edge."""
    out: dict[str, dict[str, list]] = {}
    for m, deps in g.items():
        out.setdefault(room(m), {})
        for d in deps:
            if room(d) != room(m):
                out[room(m)].setdefault(room(d), []).append((m, d))
    return out


def find_cycle(g: dict[str, set[str]] | dict[str, dict]) -> list[str] | None:
    """One cycle of ``g`` (first == last), or None: depth-first search with colours."""
    colour: dict[str, int] = {}
    stack: list[str] = []

    def visit(m):
        colour[m] = 1
        stack.append(m)
        for n in sorted(g.get(m, ())):
            if colour.get(n) == 1:
                return stack[stack.index(n):] + [n]
            if n not in colour:
                found = visit(n)
                if found:
                    return found
        stack.pop()
        colour[m] = 2
        return None

    for m in sorted(g):
        if m not in colour:
            found = visit(m)
            if found:
                return found
    return None


def documented_order() -> list[str]:
    """The room order of docs/architecture.md: the ``room order`` block, lowest room first."""
    text = ARCHITECTURE.read_text()
    block = re.search(r"<!-- room order -->\n```\n(.*?)```", text, re.S)
    assert block, f"{ARCHITECTURE} has no room order block (<!-- room order --> then a fenced list)"
    return [w for line in block.group(1).splitlines() for w in re.findall(r"[\w]+", line.split("#")[0])]


def test_the_cycle_finder_finds_a_cycle():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": set()}) is None


def test_the_graph_counts_imports_in_functions_lazy_names_and_tables():
    g = graph()
    assert "lurebot_sim.runner.closed_loop" in g["lurebot_sim.runner.conditions"]
    # `import lurebot_sim` then `lurebot_sim.load(...)` is an import of the task
    assert "lurebot_sim.task" in g["lurebot_sim.calibration.physics_checks"]
    # the verb table and the benchmark sections are imports of the verbs' and sections' modules
    assert "lurebot_sim.runner.run_cli" in g["lurebot_sim.cli"]
    assert "lurebot_sim.task.bench" in g["lurebot_sim.bench"]


def test_no_module_cycle():
    cycle = find_cycle(graph())
    assert cycle is None, "import cycle: " + " -> ".join(cycle)


def upward_imports(rooms: dict[str, dict[str, list]], order: list[str]) -> list[str]:
    """The room imports that do not go down ``order`` (lowest first), each with one import that makes it."""
    rank = {r: i for i, r in enumerate(order)}
    return sorted(f"{a} -> {b} ({edges[0][0]} imports {edges[0][1]})" for a, out in rooms.items()
                  for b, edges in out.items() if rank[b] >= rank[a])


def test_rooms_import_downwards_in_the_documented_order():
    order = documented_order()
    assert len(set(order)) == len(order), f"a room is listed twice in {ARCHITECTURE}: {order}"
    rooms = room_graph(graph())
    missing = sorted(set(rooms) - set(order))
    assert not missing, f"rooms missing from the room order of {ARCHITECTURE}: {missing}"
    stale = sorted(set(order) - set(rooms))
    assert not stale, f"rooms in the room order of {ARCHITECTURE} that the package does not have: {stale}"
    upward = upward_imports(rooms, order)
    assert not upward, "imports that go up the room order:\n" + "\n".join(upward)
    assert find_cycle({r: set(out) for r, out in rooms.items()}) is None


def test_the_order_check_can_fail():
    """The same check refuses the documented order with the runner and the physics swapped."""
    rooms = room_graph(graph())
    order = documented_order()
    i, j = order.index("runner"), order.index("physics")
    order[i], order[j] = order[j], order[i]
    assert any(u.startswith("runner -> physics") for u in upward_imports(rooms, order))


def test_the_runner_imports_downwards():
    g = graph()
    assert "lurebot_sim.runner.conditions" in g["lurebot_sim.runner.episodes"]
    assert not g["lurebot_sim.runner.closed_loop"] & {
        "lurebot_sim.runner.episodes", "lurebot_sim.runner.conditions", "lurebot_sim.runner.config", "lurebot_sim.runner"}


@pytest.mark.parametrize("place", ["runner", "task", "physics", "controllers", "calibration"])
def test_no_importlib_in_the_rooms_the_runner_drives(place):
    """Dependencies are plain imports a reader can follow; the verb table, the benchmark sections and
    the lazy exports (all counted above) are the places that load by name."""
    base = CONTROLLERS if place == "controllers" else ROOT / place
    bad = [str(f) for f in base.rglob("*.py") if "importlib" in f.read_text()]
    assert not bad, bad
