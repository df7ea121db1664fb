"""The marker tables of tests/conftest.py name only modules and tests that exist (read with ast,
so a renamed or moved test fails here instead of silently losing its marker), and every marker
used is registered."""
import ast

from tests import conftest

TESTS = conftest.TESTS_DIR


def _functions(module: str) -> set[str]:
    tree = ast.parse((TESTS / module).read_text(encoding="utf-8"))
    return {n.name for n in tree.body if isinstance(n, ast.FunctionDef)}


def test_every_marked_module_and_slow_test_exists():
    for module, markers in conftest.MODULE_MARKERS.items():
        assert (TESTS / module).is_file(), module
        assert set(markers) <= set(conftest.MARKERS), (module, markers)
    for entry in conftest.SLOW_TESTS:
        module, name = entry.split("::")
        assert name in _functions(module), entry


def test_the_markers_select_tests(pytestconfig):
    registered = "\n".join(pytestconfig.getini("markers"))
    for name in conftest.MARKERS:
        assert f"{name}:" in registered
