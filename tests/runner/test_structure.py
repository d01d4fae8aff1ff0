"""The package's import graph has no cycle, and no room loads another through importlib (the CLI's verb table aside)."""

from __future__ import annotations

import ast
from pathlib import Path

import lurebot_sim

ROOT = Path(lurebot_sim.__file__).resolve().parent
CONTROLLERS = ROOT.parent / "controllers"


def _modules() -> dict[str, Path]:
    mods = {}
    for base, pkg in ((ROOT, "lurebot_sim"), (CONTROLLERS, "lurebot_sim.controllers")):
        for f in base.rglob("*.py"):
            if base == ROOT and "_assets" in f.parts:
                continue
            rel = f.relative_to(base).with_suffix("")
            parts = [p for p in rel.parts if p != "__init__"]
            mods[".".join([pkg, *parts])] = f
    return mods


def _imports(path: Path, name: str, known: set[str]) -> set[str]:
    """Modules of the package that ``path`` imports, anywhere in it (top level or inside functions)."""
    tree = ast.parse(path.read_text(), str(path))
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(anchor + ([base] if base else []))
            # `from pkg import sub` imports the submodule pkg.sub when there is one
            targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in known else base for a in node.names]
        else:
            continue
        out |= {t for t in targets if t in known}
    out.discard(name)
    return out


def _graph():
    mods = _modules()
    known = set(mods)
    return {m: _imports(p, m, known) for m, p in mods.items()}


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One cycle of ``graph`` (a list of modules, first == last), or None: depth-first search with colours."""
    colour: dict[str, int] = {}
    stack: list[str] = []

    def visit(m):
        colour[m] = 1
        stack.append(m)
        for n in sorted(graph.get(m, ())):
            if colour.get(n) == 1:
                return stack[stack.index(n):] + [n]
            if n not in colour:
                found = visit(n)
                if found:
                    return found
        stack.pop()
        colour[m] = 2
        return None

    for m in sorted(graph):
        if m not in colour:
            found = visit(m)
            if found:
                return found
    return None


def test_the_cycle_finder_finds_a_cycle():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": set()}) is None


def test_the_package_imports_in_one_direction():
    graph = _graph()
    assert "lurebot_sim.runner.episodes" in graph and "lurebot_sim.controllers.pid" in graph
    # Package __init__ files re-export their own submodules; a submodule importing its package's
    # __init__ back is the cycle that counts, so parents are kept in the graph.
    cycle = find_cycle(graph)
    assert cycle is None, "import cycle: " + " -> ".join(cycle)


def test_the_runner_imports_downwards():
    g = _graph()
    assert "lurebot_sim.runner.closed_loop" in g["lurebot_sim.runner.conditions"]
    assert "lurebot_sim.runner.conditions" in g["lurebot_sim.runner.episodes"]
    for low in ("lurebot_sim.runner.closed_loop",):
        assert not g[low] & {"lurebot_sim.runner.episodes", "lurebot_sim.runner.conditions",
                             "lurebot_sim.runner.config", "lurebot_sim.runner"}, low


def test_no_importlib_in_the_runner_and_the_rooms_it_drives():
    """Dependencies are plain imports a reader can follow; the CLI's lazy verb table is the one place for importlib."""
    places = [ROOT / "runner", ROOT / "task", ROOT / "physics", CONTROLLERS,
              ROOT / "perception" / "pipeline.py", ROOT / "perception" / "wrapper.py"]
    files = [f for p in places for f in ([p] if p.is_file() else p.rglob("*.py"))]
    bad = [str(f) for f in files if "importlib" in f.read_text()]
    assert not bad, bad
