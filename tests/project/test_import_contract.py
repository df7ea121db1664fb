"""The import contract: the packages form layers, each importing only the ones below it
(``ridge_cli -> ridge_studies -> ridge_cosim -> fmu_ridge -> models -> ridge_plots -> dem_core``; the
figures, ridge_plots, just above the engine, so that every layer draws with them), and no
modules import each other in a cycle, imports inside functions included (they hide the real graph but are
edges all the same). Read from the source with ast, nothing imported."""
from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]   # tests/project/ is two folders down
#: lowest first; a module may import its own layer and the ones before it
LAYERS = ("dem_core", "ridge_plots", "models", "fmu_ridge", "ridge_cosim", "ridge_studies", "ridge_cli")
#: data packages any layer may read (scene files, their paths)
#: import name -> folder (pyproject package-dir)
DATA_PACKAGES = {"ridge_scenes": "scenes"}
#: inside dem_core, lowest first: the engine, files, rubble pieces and keel geometry, scene
#: configuration, ridge making, the punch test (a structure run over all of them)
DEM_CORE_LAYERS = ("engine", "io", "rubble", "config", "ridge", "punch")
#: top-level import names the design card gives; every other one is prefixed
CARD_NAMES = {"dem_core", "models", "fmu_ridge"}


def _modules() -> dict[str, Path]:
    found = {}
    for package, folder in [(p, p) for p in LAYERS] + list(DATA_PACKAGES.items()):
        for path in sorted((ROOT / folder).rglob("*.py")):
            parts = (package,) + path.relative_to(ROOT / folder).with_suffix("").parts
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
    assert "dem_core.engine.simulation" in graph and "ridge_cli.main" in graph
    upward = sorted((a, b) for a, edges in graph.items() for b in edges
                    if _layer(a) is not None and _layer(b) is not None and _layer(b) > _layer(a))
    assert upward == [], f"imports up the layers {' -> '.join(LAYERS)}: {upward}"
    # the data packages import no code layer
    assert not [(a, b) for a, edges in graph.items() for b in edges
                if a.split(".")[0] in DATA_PACKAGES and _layer(b) is not None]


def test_no_import_cycle():
    cycles = [sorted(c) for c in _cycles(import_graph())]
    assert cycles == [], f"import cycles: {cycles}"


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
    """Tests share code through tests/support/ (imported as tests.support.<module>) and
    tests/conftest.py fixtures, never by importing another test module (its fixtures and tests
    would be collected twice): neither ``import tests.x.test_y`` nor ``from tests.x import
    test_y``, in any folder of tests/."""
    offenders, scanned = [], 0
    for path in sorted((ROOT / "tests").rglob("*.py")):
        scanned += path.name.startswith("test_") and path.parent != ROOT / "tests"
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                names = [node.module or ""] + [f"{node.module}.{a.name}" for a in node.names]
            else:
                continue
            for name in names:
                if name.split(".")[-1].startswith("test_"):
                    offenders.append(f"{path.relative_to(ROOT)}: {name}")
    assert scanned > 40             # the test modules in the package folders were read
    assert offenders == []


def _dem_core_layer(module: str) -> int | None:
    parts = module.split(".")
    if parts[0] != "dem_core" or len(parts) < 2:
        return None
    return DEM_CORE_LAYERS.index(parts[1])


def test_dem_core_subpackages_import_only_downwards():
    graph = import_graph()
    assert {m.split(".")[1] for m in graph if m.startswith("dem_core.")} == set(DEM_CORE_LAYERS)
    upward = sorted((a, b) for a, edges in graph.items() for b in edges
                    if _dem_core_layer(a) is not None and _dem_core_layer(b) is not None
                    and _dem_core_layer(b) > _dem_core_layer(a))
    assert upward == [], f"imports up dem_core's layers {' -> '.join(DEM_CORE_LAYERS)}: {upward}"


def test_installed_packages_are_the_folders_and_no_name_is_generic():
    """pyproject's package list is every package folder, and each top-level name is the design
    card's or prefixed ridge_ (a generic name such as `cosim` would clash in a user's site)."""
    try:
        import tomllib
    except ModuleNotFoundError:  # Python 3.10
        import tomli as tomllib
    setup = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    folders = {**{p: p for p in LAYERS}, **setup["package-dir"]}
    found = set()
    for name, folder in folders.items():
        for init in (ROOT / folder).rglob("__init__.py"):
            found.add(".".join((name,) + init.parent.relative_to(ROOT / folder).parts))
    assert sorted(setup["packages"]) == sorted(found)
    tops = {p.split(".")[0] for p in setup["packages"]}
    assert {t for t in tops if t not in CARD_NAMES and not t.startswith("ridge_")} == set()
