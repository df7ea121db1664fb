"""Function size limits (issue 30): outside tests/, no function is longer than MAX_LINES lines
or takes more than MAX_PARAMETERS parameters (self/cls not counted, *args and **kwargs one each).
Read from the source with ast, nothing imported. The known exceptions are listed by qualified
name with the reason they remain; an exception that no longer violates fails too, so the list
only shrinks."""
from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]   # tests/project/ is two folders down
MAX_LINES = 120
MAX_PARAMETERS = 12
#: top-level folders not scanned: the tests themselves, build and packaging output
SKIP_DIRS = {"tests", "build", "dist", "ice_ridge_dem.egg-info"}

#: "path::qualified.name" -> why it still violates (the lead folds these next, issue 30)
KNOWN_EXCEPTIONS: dict[str, str] = {}


def _sources():
    for path in sorted(ROOT.rglob("*.py")):
        rel = path.relative_to(ROOT)
        if rel.parts[0] in SKIP_DIRS or any(p.startswith(".") for p in rel.parts):
            continue
        yield rel.as_posix(), path


def _functions(tree):
    """(qualified name, node) of every function, methods and nested functions included."""
    stack = [("", node) for node in tree.body]
    while stack:
        prefix, node = stack.pop()
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            name = prefix + node.name
            yield name, node
            stack.extend((name + ".", child) for child in node.body)
        elif isinstance(node, ast.ClassDef):
            stack.extend((prefix + node.name + ".", child) for child in node.body)
        else:
            for child in ast.iter_child_nodes(node):
                if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                    stack.append((prefix, child))


def _parameter_count(node) -> int:
    args = node.args
    names = [a.arg for a in args.posonlyargs + args.args]
    if names and names[0] in ("self", "cls"):
        names = names[1:]
    return (len(names) + len(args.kwonlyargs) + (args.vararg is not None)
            + (args.kwarg is not None))


def violations() -> dict[str, str]:
    found = {}
    for rel, path in _sources():
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        for name, node in _functions(tree):
            lines = node.end_lineno - node.lineno + 1
            params = _parameter_count(node)
            why = []
            if lines > MAX_LINES:
                why.append(f"{lines} lines > {MAX_LINES}")
            if params > MAX_PARAMETERS:
                why.append(f"{params} parameters > {MAX_PARAMETERS}")
            if why:
                found[f"{rel}::{name}"] = ", ".join(why)
    return found


def test_no_new_long_or_wide_function():
    new = {k: v for k, v in violations().items() if k not in KNOWN_EXCEPTIONS}
    assert not new, "functions over the size limits (split them, or pass a bundle):\n" + \
        "\n".join(f"  {k}: {v}" for k, v in sorted(new.items()))


def test_known_exceptions_still_violate():
    fixed = sorted(set(KNOWN_EXCEPTIONS) - set(violations()))
    assert not fixed, ("within the limits now: remove from KNOWN_EXCEPTIONS:\n  "
                       + "\n  ".join(fixed))
