"""The import contract: the packages form layers, each importing only the ones below it
(``ridge_cli -> studies -> cosim -> fmu_ridge -> models -> ridge_plots -> dem_core``; the
figures, ridge_plots, just above the engine, so that every layer draws with them), and no
modules import each other in a cycle, imports inside functions included (they hide the real graph but are
edges all the same). Read from the source with ast, nothing imported."""
from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: lowest first; a module may import its own layer and the ones before it
LAYERS = ("dem_core", "ridge_plots", "models", "fmu_ridge", "cosim", "studies", "ridge_cli")
#: data packages any layer may read (scene files, their paths)
DATA_PACKAGES = ("scenes",)
#: the cycles not yet folded (issue 30): each an import inside a function closing a loop;
#: a new cycle, or a bigger one, fails the test
KNOWN_CYCLES = {
    # hull.scene_hull chooses the mesh hull (hull_mesh imports hull); hull_mesh reads the
    # hydrostatics' clipping and cache folder, which imports hull
    frozenset({"models.hull", "models.hull_mesh", "models.hydrostatics"}),
    # run_ship dispatches to the OSP backend, which takes ship_run's network description
    frozenset({"cosim.osp", "cosim.ship_run"}),
}


def _modules() -> dict[str, Path]:
    found = {}
    for package in LAYERS + DATA_PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            parts = path.relative_to(ROOT).with_suffix("").parts
            if parts[-1] == "__init__":
                parts = parts[:-1]
            found[".".join(parts)] = path
    return found


def _resolve(name: str, modules) -> str | None:
    while name and name not in modules:
        name = name.rpartition(".")[0]
    return name or None


def import_graph() -> dict[str, set[str]]:
    """{module: the project modules it imports}, at any nesting (functions, try blocks)."""
    modules = _modules()
    graph = {}
    for name, path in modules.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        edges = set()
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                targets = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = package.split(".")[:len(package.split(".")) - node.level + 1]
                    base = ".".join(base + ([node.module] if node.module else []))
                else:
                    base = node.module or ""
                # "from pkg import sub" imports the submodule; "from mod import name" the module
                targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in modules else base
                           for a in node.names]
            else:
                continue
            for target in targets:
                resolved = _resolve(target, modules)
                if resolved is not None and resolved != name:
                    edges.add(resolved)
        graph[name] = edges
    return graph


def _cycles(graph) -> list[frozenset]:
    """The strongly connected components with more than one module (Tarjan, iterative)."""
    index, low, on_stack, stack, found = {}, {}, set(), [], []
    counter = 0
    for root in graph:
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on_stack.add(root)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = counter
                    counter += 1
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(graph[child]))))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                component = set()
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    component.add(member)
                    if member == node:
                        break
                if len(component) > 1:
                    found.append(frozenset(component))
    return found


def _layer(module: str) -> int | None:
    top = module.split(".")[0]
    return LAYERS.index(top) if top in LAYERS else None


def test_no_package_imports_a_layer_above_it():
    graph = import_graph()
    assert "dem_core.simulation" in graph and "ridge_cli.main" in graph
    upward = sorted((a, b) for a, edges in graph.items() for b in edges
                    if _layer(a) is not None and _layer(b) is not None and _layer(b) > _layer(a))
    assert upward == [], f"imports up the layers {' -> '.join(LAYERS)}: {upward}"
    # the data packages import no code layer
    assert not [(a, b) for a, edges in graph.items() for b in edges
                if a.split(".")[0] in DATA_PACKAGES and _layer(b) is not None]


def test_no_new_import_cycle():
    cycles = _cycles(import_graph())
    new = [sorted(c) for c in cycles if c not in KNOWN_CYCLES]
    assert new == [], f"import cycles: {new}"


def test_the_checker_finds_an_arrow_up_and_a_cycle():
    """The checks themselves, on a made-up graph: an engine module importing the CLI, and two
    modules importing each other (one of them inside a function)."""
    graph = {"dem_core.a": {"ridge_cli.b"}, "ridge_cli.b": {"dem_core.a"}, "models.c": set()}
    assert _cycles(graph) == [frozenset({"dem_core.a", "ridge_cli.b"})]
    assert _layer("dem_core.a") < _layer("ridge_cli.b")
    source = "def f():\n    from ridge_cli.main import CliError\n"
    imports = [n for n in ast.walk(ast.parse(source)) if isinstance(n, ast.ImportFrom)]
    assert [n.module for n in imports] == ["ridge_cli.main"]


def test_no_test_module_imports_another():
    """Tests share code through tests/bodies.py, tests/scene_blocks.py and conftest.py fixtures,
    never by importing another test module (its fixtures and tests would be collected twice)."""
    offenders = []
    for path in sorted((ROOT / "tests").glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                     else [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            for name in names:
                if name.split(".")[-1].startswith("test_"):
                    offenders.append(f"{path.name}: {name}")
    assert offenders == []
