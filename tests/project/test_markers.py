"""The marker tables of tests/conftest.py name only modules and tests that exist (read with ast,
so a renamed or moved test fails here instead of silently losing its marker), every marker used
is registered, and the tables mark the tests they name."""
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


class _Item:
    """What the collection hook reads of a pytest item: its file, its function's name, and
    the markers it is given."""

    def __init__(self, path, originalname):
        self.path, self.originalname, self.markers = path, originalname, set()

    def add_marker(self, marker):
        self.markers.add(marker.name)


def test_the_hook_marks_the_tests_the_tables_name():
    """The collection hook matches each item's path under tests/ against the tables' keys: a
    module's markers reach its tests, ``slow`` a named test, neither a test elsewhere (nor one
    outside tests/, which the hook passes over)."""
    items = [_Item(TESTS / module, "test_any") for module in conftest.MODULE_MARKERS]
    slow = [_Item(TESTS / entry.split("::")[0], entry.split("::")[1])
            for entry in conftest.SLOW_TESTS]
    other = _Item(TESTS / "project" / "test_markers.py", "test_the_markers_select_tests")
    outside = _Item(TESTS.parent / "examples" / "test_elsewhere.py", "test_any")
    conftest.pytest_collection_modifyitems(None, items + slow + [other, outside])
    for item, markers in zip(items, conftest.MODULE_MARKERS.values()):
        assert item.markers == set(markers), item.path
    assert all("slow" in item.markers for item in slow)
    assert other.markers == set() and outside.markers == set()
