"""The package's layers, checked on the import graph drawn from the source (CONTRIBUTING.md has the diagram).

Every ``import`` of a project module counts, at module level and inside functions alike (a function-level
import hides a circle from Python, not from the design). A module may import its own layer or one below:

    base (errors, resources, config_utils, outputs, argtypes, ray_runtime, ray_watchdog, mlflow_tracking)
      -> physics -> env -> policies | evaluation -> experiments | measure | learned_filter -> tune | tracking
      -> cli (cli, config_cli, and each package's cli_commands: its subcommands' argparse wiring)

and no module-level circle may exist, nor a circle between packages (two sibling packages, e.g. ``tune``
and ``tracking``, may not import each other both ways). KNOWN_VIOLATIONS lists what the code does today
and may only shrink: the test fails on a violation that is not listed, and on a listed one that no longer
occurs (delete its line then).
"""

from __future__ import annotations

import ast
import functools
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "rllib_depoint"

# the layer of each top-level module or sub-package of rllib_depoint ("" is the package's __init__)
LAYERS = {
    "": 0, "errors": 0, "resources": 0, "config_utils": 0, "outputs": 0, "argtypes": 0, "ray_runtime": 0,
    "ray_watchdog": 0, "mlflow_tracking": 0,
    "physics": 1,
    "env": 2,
    "policies": 3, "evaluation": 3,
    # applications of the library: run folders (experiments), recorded flights (measure), learned filters
    "experiments": 4, "measure": 4, "learned_filter": 4,
    "tune": 5, "tracking": 5,
    "cli": 6, "config_cli": 6,
}

# Imports that break the rule today (importer -> imported, both rllib_depoint modules), each with why it
# is still here. Remove an entry when its import goes (the test says so); the lists may never grow.
KNOWN_VIOLATIONS: set[tuple[str, str]] = set()  # none left (issue 23)

# Module circles found today (the sorted modules of one strongly connected component), each with why.
KNOWN_CYCLES: set[tuple[str, ...]] = set()  # none left (issue 23)


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(PKG).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for p in sorted(PKG.rglob("*.py"))}


def _resolve(name: str, modules: dict[str, Path]) -> str | None:
    """The project module an absolute dotted name refers to (the longest module prefix), None if outside."""
    parts = name.split(".")
    if parts[0] != "rllib_depoint":
        return None
    parts = parts[1:]
    while parts and ".".join(parts) not in modules:
        parts.pop()
    return ".".join(parts)


@functools.cache
def import_graph() -> dict[str, set[str]]:
    """module -> the project modules it imports (names relative to rllib_depoint; "" is its __init__)."""
    modules = _modules()
    graph: dict[str, set[str]] = {m: set() for m in modules}
    for mod, path in modules.items():
        package = mod.split(".") if path.name == "__init__.py" else mod.split(".")[:-1]
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            targets: list[str] = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = ["rllib_depoint", *package[:len(package) - (node.level - 1)]]
                    origin = ".".join(base + ([node.module] if node.module else []))
                else:
                    origin = node.module or ""
                # ``from pkg import name``: the submodule pkg.name when there is one, else pkg itself
                for alias in node.names:
                    sub = _resolve(f"{origin}.{alias.name}", modules)
                    whole = _resolve(origin, modules)
                    targets.append(f"{origin}.{alias.name}" if sub is not None and sub != whole else origin)
            for target in targets:
                resolved = _resolve(target, modules)
                if resolved is not None and resolved != mod:
                    graph[mod].add(resolved)
    return graph


def unit_of(module: str) -> str:
    """The top-level module or package a module belongs to; a package's ``cli_commands`` (its subcommands'
    argparse wiring) belongs to the CLI."""
    return "cli" if module.split(".")[-1] == "cli_commands" else module.split(".")[0]


def layer_of(module: str) -> int:
    top = unit_of(module)
    assert top in LAYERS, (f"rllib_depoint.{top} has no layer: add it to LAYERS in tests/test_layers.py and "
                           f"to the diagram in CONTRIBUTING.md")
    return LAYERS[top]


def upward_imports(graph: dict[str, set[str]]) -> set[tuple[str, str]]:
    return {(a, b) for a, targets in graph.items() for b in targets if layer_of(b) > layer_of(a)}


def cycles(graph: dict[str, set[str]]) -> set[tuple[str, ...]]:
    """The strongly connected components with more than one node (Tarjan's algorithm, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: set[tuple[str, ...]] = set()
    counter = 0
    for start in sorted(graph):
        if start in index:
            continue
        work = [(start, iter(sorted(graph[start])))]
        index[start] = low[start] = counter
        counter += 1
        stack.append(start)
        on_stack.add(start)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = counter
                    counter += 1
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(graph.get(child, ())))))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                component = []
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    component.append(member)
                    if member == node:
                        break
                if len(component) > 1:
                    found.add(tuple(sorted(component)))
    return found


def package_graph(graph: dict[str, set[str]], ignore: set[tuple[str, str]] = frozenset()) -> dict[str, set[str]]:
    """Top-level module or package -> those it imports (imports within one package left out)."""
    out: dict[str, set[str]] = {}
    for a, targets in graph.items():
        top = unit_of(a)
        out.setdefault(top, set()).update(
            unit_of(b) for b in targets if unit_of(b) != top and (a, b) not in ignore)
    return out


def test_the_graph_sees_module_level_and_function_level_imports():
    graph = import_graph()
    assert "physics.tolerances" in graph["physics.lattice_models"]  # at module level
    assert "physics.dish_kernels" in graph["physics.lattice_models"]  # inside a function (numba compiles on use)
    assert "experiments.train" in graph["cli"]  # inside cmd_train / cmd_demo
    assert "evaluation.seeds" in graph["experiments.select"]  # ``from ..evaluation import seeds``
    assert "" not in graph["experiments.select"]
    assert all(not m.startswith("rllib_depoint") for m in graph)


def test_no_import_runs_up_a_layer():
    found = upward_imports(import_graph())
    new = sorted(found - KNOWN_VIOLATIONS)
    gone = sorted(KNOWN_VIOLATIONS - found)
    assert not new, "imports from a lower layer to a higher one (see CONTRIBUTING.md):\n" + "\n".join(
        f"  rllib_depoint.{a} imports rllib_depoint.{b}" for a, b in new)
    assert not gone, "KNOWN_VIOLATIONS entries that no longer occur (delete them):\n" + "\n".join(
        f"  {a} -> {b}" for a, b in gone)


def test_no_import_circles():
    graph = import_graph()
    found = cycles(graph)
    assert not sorted(found - KNOWN_CYCLES), "import circles:\n" + "\n".join(
        "  " + " <-> ".join(c) for c in sorted(found - KNOWN_CYCLES))
    assert not sorted(KNOWN_CYCLES - found), f"KNOWN_CYCLES entries that no longer occur: {KNOWN_CYCLES - found}"
    # packages: apart from the known upward imports, no two import each other (siblings included)
    packages = cycles(package_graph(graph, ignore=KNOWN_VIOLATIONS))
    assert not packages, f"packages that import each other: {sorted(packages)}"


def test_the_checker_finds_what_it_is_for():
    graph = {"physics.a": {"env.b"}, "env.b": {"physics.a"}, "physics.c": set()}
    assert upward_imports(graph) == {("physics.a", "env.b")}
    assert cycles(graph) == {("env.b", "physics.a")}
    assert cycles({"a": {"b"}, "b": {"c"}, "c": set()}) == set()
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == {("a", "b", "c")}
    assert cycles(package_graph({"tune.x": {"tracking.y"}, "tracking.y": {"tune.z"}, "tune.z": set()})) == {
        ("tracking", "tune")}


# ------------------------------------------------------------------ imports at module top (issue 23, item 1)
# An import of a project module sits at the top of its module unless it must wait for its first use: it
# would pull a heavy optional dependency (torch, RLlib/Ray, MLflow, matplotlib, numba, ...) into a module or
# command that must not pay for it, or a test stubs the name where it is defined. Such an import says why in
# a ``# lazy: <reason>`` comment on its own lines or in the 3 lines above it; one comment above a block of
# consecutive imports covers the block.
LAZY_MARK = "# lazy:"


def _is_project_import(node: ast.AST) -> bool:
    if isinstance(node, ast.ImportFrom):
        return node.level > 0 or (node.module or "").split(".")[0] == "rllib_depoint"
    return isinstance(node, ast.Import) and any(a.name.split(".")[0] == "rllib_depoint" for a in node.names)


def unmarked_lazy_imports(source: str) -> list[int]:
    """The lines of the function-level (not module top-level) project imports in ``source`` that have no
    ``# lazy: <reason>`` comment on their own lines, in the 3 lines above, or above their block."""
    tree = ast.parse(source)
    lines = source.splitlines()
    top = set(map(id, tree.body))
    block_start: dict[int, int] = {}  # id(import) -> first line of its run of consecutive imports
    for node in ast.walk(tree):
        for field in ("body", "orelse", "finalbody", "handlers"):
            body = getattr(node, field, None)
            if not isinstance(body, list):
                continue
            start = None
            prev_end = None
            for stmt in body:
                if isinstance(stmt, (ast.Import, ast.ImportFrom)):
                    start = start if start is not None and stmt.lineno == prev_end + 1 else stmt.lineno
                    block_start[id(stmt)] = start
                    prev_end = stmt.end_lineno
                else:
                    start = prev_end = None

    def has_reason(line: str) -> bool:
        at = line.find(LAZY_MARK)
        return at >= 0 and len(line[at + len(LAZY_MARK):].strip()) >= 10

    missing = []
    for node in ast.walk(tree):
        if not _is_project_import(node) or id(node) in top:
            continue
        first = block_start.get(id(node), node.lineno)
        window = lines[max(0, first - 4):first - 1] + lines[node.lineno - 1:node.end_lineno]
        if not any(has_reason(line) for line in window):
            missing.append(node.lineno)
    return sorted(missing)


def test_function_level_project_imports_say_why_they_are_lazy():
    missing = [f"  rllib_depoint/{path.relative_to(PKG)}:{line}" for path in sorted(PKG.rglob("*.py"))
               for line in unmarked_lazy_imports(path.read_text())]
    assert not missing, ("imports of project modules inside a function without a '# lazy: <reason>' comment "
                         "(move them to the module top, or say which heavy dependency they defer):\n"
                         + "\n".join(missing))


def test_the_lazy_import_checker_finds_what_it_is_for():
    source = '''
from .a import top


def f():
    from .b import unmarked
    import os
    # lazy: pulls torch; config validate must not pay for it
    from .c import marked
    from .d import covered_by_the_block
    from rllib_depoint.e import also_covered
    x = 1
    from .f import after_code  # lazy: the same, said on its own line
    from .g import bare  # lazy:
    import rllib_depoint.h
'''
    assert unmarked_lazy_imports(source) == [6, 14, 15]


#: the longest a source file of the package may be (issue 23: a file past it mixes concerns; split it along its
#: seams, as env/schema.py -> env/aut_schema.py)
MAX_LINES = 400


def test_no_source_file_is_longer_than_the_cap():
    long = {str(p.relative_to(ROOT)): n for p in sorted(PKG.rglob("*.py"))
            if (n := len(p.read_text().splitlines())) > MAX_LINES}
    assert not long, f"source files over {MAX_LINES} lines: {long}"
