#!/usr/bin/env python3
"""The import graph of the ``fahex_sitl`` package, read from its sources with :mod:`ast` (nothing is imported).

Every ``import`` counts: at module level, inside a function (a lazy import) or under ``if TYPE_CHECKING:``. An import
of a package's ``__init__`` is an arrow to that package; the implicit import of a module's parent packages is not.
Prints the circles (strongly connected components of more than one module), the arrows that break the layer order
of :mod:`fahex_sitl.sitl` (its ``LAYERS``) and, with ``--edges``, every arrow with its line::

    python tools/import_graph.py                # circles, layer breaks, a summary
    python tools/import_graph.py --edges        # and every arrow, "a -> b (line, kind)"
    python tools/import_graph.py --packages     # the graph between packages (folders)

Exit status 0 when there is no circle and no layer break, 1 otherwise. ``tests/test_layers.py`` asserts the same.
"""

from __future__ import annotations

import argparse
import ast
import sys
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = "fahex_sitl"


@dataclass(frozen=True)
class Arrow:
    """One import: ``source`` imports ``target`` at ``line``; ``kind`` is "module", "function" or "type_checking"."""

    source: str
    target: str
    line: int
    kind: str


def modules(root: Path = ROOT / PACKAGE) -> dict[str, Path]:
    """Dotted module name → source file, for every ``.py`` file of the package (``__init__`` named by its package)."""
    out = {}
    for path in sorted(root.rglob("*.py")):
        parts = list(path.relative_to(root.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        out[".".join(parts)] = path
    return out


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def _walk(tree: ast.AST):
    """(node, kind) for every import node: "module", "function" (inside a def) or "type_checking"."""
    def visit(node: ast.AST, kind: str):
        for child in ast.iter_child_nodes(node):
            k = kind
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)) and kind == "module":
                k = "function"
            if isinstance(child, ast.If) and _is_type_checking(child.test):
                for sub in child.body:
                    yield from visit_one(sub, "type_checking")
                for sub in child.orelse:
                    yield from visit_one(sub, k)
                continue
            yield from visit_one(child, k)

    def visit_one(node: ast.AST, kind: str):
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            yield node, kind
        k = "function" if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)) and \
            kind == "module" else kind
        yield from visit(node, k)

    yield from visit(tree, "module")


def arrows(mods: dict[str, Path] | None = None) -> list[Arrow]:
    """Every import between two modules of the package."""
    mods = modules() if mods is None else mods
    out = []
    for name, path in mods.items():
        is_pkg = path.name == "__init__.py"
        here = name.split(".") if is_pkg else name.split(".")[:-1]   # the package relative imports start from
        tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
        for node, kind in _walk(tree):
            targets: list[str] = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            else:
                base = here[:len(here) - node.level + 1] if node.level else []
                mod = ".".join(base + ([node.module] if node.module else []))
                for a in node.names:
                    sub = f"{mod}.{a.name}"
                    targets.append(sub if sub in mods else mod)
            for t in targets:
                while t and t not in mods:      # "import a.b.c" of a name below a module: the module
                    t = t.rpartition(".")[0]
                if t and t.split(".")[0] == PACKAGE and t != name:
                    out.append(Arrow(name, t, node.lineno, kind))
    return out


def package_of(mods: dict[str, Path] | None = None) -> dict[str, str]:
    """Module → its room at the package level: the package (folder) it is in; a module directly in ``fahex_sitl/``
    is a room of its own, and a package's ``__init__`` belongs to that package."""
    mods = modules() if mods is None else mods
    out = {}
    for name, path in mods.items():
        if path.name == "__init__.py" or name.count(".") == 1:
            out[name] = name
        else:
            out[name] = name.rpartition(".")[0]
    return out


def graph(arrs: list[Arrow], room: dict[str, str] | None = None) -> dict[str, set[str]]:
    """Adjacency of the arrows between modules, or between the rooms ``room`` maps the modules to."""
    g: dict[str, set[str]] = {}
    for a in arrs:
        s, t = (a.source, a.target) if room is None else (room[a.source], room[a.target])
        g.setdefault(s, set())
        g.setdefault(t, set())
        if s != t:
            g[s].add(t)
    return g


def circles(g: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one node (Tarjan), each sorted, largest first."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []
    counter = [0]

    def strong(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(g.get(v, ())):
            if w not in index:
                strong(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    sys.setrecursionlimit(max(sys.getrecursionlimit(), 10_000))
    for v in sorted(g):
        if v not in index:
            strong(v)
    return sorted(out, key=lambda c: (-len(c), c))


def reaches(g: dict[str, set[str]]) -> dict[str, set[str]]:
    """Transitive closure: every node each node imports, directly or not."""
    out: dict[str, set[str]] = {}
    for v in g:
        seen: set[str] = set()
        todo = list(g[v])
        while todo:
            w = todo.pop()
            if w not in seen:
                seen.add(w)
                todo.extend(g.get(w, ()))
        out[v] = seen
    return out


def heights(g: dict[str, set[str]]) -> dict[str, int]:
    """Each node's floor: 0 for a node importing nothing of the package, else one more than the highest floor below
    it; the nodes of a circle share one floor (the graph of the circles, each taken as one node)."""
    comp: dict[str, int] = {}
    for i, c in enumerate(circles(g)):
        for v in c:
            comp[v] = i
    n = len(set(comp.values()))
    for v in sorted(g):
        if v not in comp:
            comp[v] = n
            n += 1
    below: dict[int, set[int]] = {}
    for v, ws in g.items():
        below.setdefault(comp[v], set()).update(comp[w] for w in ws if comp[w] != comp[v])
    memo: dict[int, int] = {}

    def h(c: int) -> int:
        if c not in memo:
            memo[c] = max((h(d) + 1 for d in below.get(c, ())), default=0)
        return memo[c]

    return {v: h(comp[v]) for v in g}


def layer_breaks(arrs: list[Arrow], layers: list[list[str]]) -> list[tuple[Arrow, str]]:
    """Arrows that break ``layers``: rooms from highest to lowest, each a list of module prefixes; a module may
    import its own room or any lower one, never a higher one. Modules outside every room are not checked."""
    def rank(mod: str) -> int | None:
        best = None
        for i, room in enumerate(layers):
            for prefix in room:
                if mod == prefix or mod.startswith(prefix + "."):
                    if best is None or len(prefix) > best[1]:
                        best = (i, len(prefix))
        return None if best is None else best[0]

    out = []
    for a in arrs:
        rs, rt = rank(a.source), rank(a.target)
        if rs is not None and rt is not None and rt < rs:
            out.append((a, f"{layers[rs]} imports the higher room {layers[rt]}"))
    return out


def sitl_layers() -> list[list[str]]:
    """``fahex_sitl.sitl.LAYERS`` read from its source (highest room first), or [] when it declares none."""
    path = ROOT / PACKAGE / "sitl" / "__init__.py"
    tree = ast.parse(path.read_text(encoding="utf-8"))
    for node in tree.body:
        target = node.targets[0] if isinstance(node, ast.Assign) else getattr(node, "target", None)
        if isinstance(target, ast.Name) and target.id == "LAYERS":
            value = ast.literal_eval(node.value)
            return [[f"{PACKAGE}.sitl.{m}" if m else f"{PACKAGE}.sitl" for m in room] for room in value]
    return []


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--edges", action="store_true", help="print every arrow")
    p.add_argument("--packages", action="store_true", help="the graph between packages (folders)")
    args = p.parse_args(argv)
    arrs = arrows()
    g = graph(arrs, package_of() if args.packages else None)
    if args.edges:
        for a in sorted(set(arrs), key=lambda a: (a.source, a.target, a.line)):
            if not args.packages:
                print(f"{a.source} -> {a.target} (line {a.line}, {a.kind})")
        if args.packages:
            for s in sorted(g):
                print(f"{s} -> {', '.join(sorted(g[s])) or '-'}")
    circ = circles(g)
    for c in circ:
        print(f"circle of {len(c)}: {' '.join(c)}")
    breaks = [] if args.packages else layer_breaks(arrs, sitl_layers())
    for a, why in breaks:
        print(f"layer break: {a.source} -> {a.target} (line {a.line}, {a.kind}): {why}")
    print(f"{len(g)} {'packages' if args.packages else 'modules'}, {sum(len(v) for v in g.values())} arrows, "
          f"{len(circ)} circles ({sum(len(c) for c in circ)} {'packages' if args.packages else 'modules'} in them), "
          f"{len(breaks)} layer breaks")
    return 1 if circ or breaks else 0


if __name__ == "__main__":
    sys.exit(main())
