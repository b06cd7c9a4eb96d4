"""No import cycles inside compiler/: every import, at module level or deferred inside a function,
read from the source (imports under `if TYPE_CHECKING:` never run and are left out)."""
from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
# Cycles of other slices, each through a deferred import, known on main (Dec 2026): the test fails
# on any other cycle, and on one of these once it is gone (delete it here then).
KNOWN = {
    frozenset({"compiler.robot.emulator", "compiler.robot.emulator_servers"}),
    frozenset({"compiler.listen.loudness", "compiler.listen.render"}),
}


def _modules() -> dict[str, Path]:
    out = {}
    for p in sorted((ROOT / "compiler").rglob("*.py")):
        parts = list(p.relative_to(ROOT).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        out[".".join(parts)] = p
    return out


def _runtime_nodes(tree: ast.AST):
    """Every node except the bodies of `if TYPE_CHECKING:` blocks."""
    stack = [tree]
    while stack:
        node = stack.pop()
        yield node
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and "TYPE_CHECKING" in ast.unparse(child.test):
                stack.extend(child.orelse)
            else:
                stack.append(child)


def _imports(name: str, path: Path, modules: dict[str, Path]) -> set[str]:
    """The compiler modules `name` imports (`from pkg import submodule` names the submodule)."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found: set[str] = set()
    for node in _runtime_nodes(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package.split(".")[:len(package.split(".")) - node.level + 1]
                base = ".".join(up + ([node.module] if node.module else []))
            subs = [f"{base}.{a.name}" for a in node.names if f"{base}.{a.name}" in modules]
            found.update(subs if len(subs) == len(node.names) else subs + [base])
    out = set()
    for target in found:
        while target and target not in modules:
            target = target.rpartition(".")[0]
        if target and target != name:
            out.add(target)
    return out


def _cycles(graph: dict[str, set[str]]) -> list[frozenset[str]]:
    """The strongly connected components of more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out = []
    for root in graph:
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            v, it = work[-1]
            w = next(it, None)
            if w is not None:
                if w not in index:
                    index[w] = low[w] = len(index)
                    stack.append(w)
                    on_stack.add(w)
                    work.append((w, iter(sorted(graph[w]))))
                elif w in on_stack:
                    low[v] = min(low[v], index[w])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                comp = set()
                while True:
                    w = stack.pop()
                    on_stack.discard(w)
                    comp.add(w)
                    if w == v:
                        break
                if len(comp) > 1:
                    out.append(frozenset(comp))
    return out


def test_the_cycle_finder_finds_a_cycle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [frozenset("abc")]
    assert _cycles({"a": {"b"}, "b": set()}) == []


def test_the_import_reader_sees_deferred_imports_and_skips_type_checking_ones():
    modules = _modules()
    planning = _imports("compiler.planning", modules["compiler.planning"], modules)
    assert "compiler.batch_planning" in planning and "compiler.plans" in planning
    # batch_planning names the Planner only for type checkers
    assert "compiler.planning" not in _imports("compiler.batch_planning", modules["compiler.batch_planning"], modules)
    # a deferred import in a function counts (emulator imports its servers inside a method)
    assert "compiler.robot.emulator_servers" in _imports("compiler.robot.emulator",
                                                         modules["compiler.robot.emulator"], modules)


def test_no_import_cycles_inside_compiler():
    modules = _modules()
    graph = {m: _imports(m, p, modules) for m, p in modules.items()}
    found = set(_cycles(graph))
    assert found - KNOWN == set(), f"import cycles: {[sorted(c) for c in found - KNOWN]}"
    assert KNOWN - found == set(), f"gone (delete from KNOWN): {[sorted(c) for c in KNOWN - found]}"
