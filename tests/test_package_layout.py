"""The package's layout as the code is read: no import circle among its modules' top-level imports, and no
compiled function of more than 12 parameters (what travels together is one tuple)."""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "quadcopter_env"
MAX_COMPILED_PARAMETERS = 12


def _modules() -> dict[str, ast.Module]:
    out = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        out[name] = ast.parse(path.read_text(), filename=str(path))
    return out


def _top_level_imports(name: str, tree: ast.Module, modules: set[str]) -> set[str]:
    """The package's modules that ``name`` imports when it is imported (imports inside functions are not; the
    package imports absolutely)."""
    found = set()
    for node in tree.body:
        if isinstance(node, ast.Import):
            found |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            for alias in node.names:
                submodule = f"{node.module}.{alias.name}"
                found.add(submodule if submodule in modules else node.module)
    return {m for m in found if m in modules and m != name}


def test_no_import_circle_among_the_packages_modules():
    trees = _modules()
    graph = {name: _top_level_imports(name, tree, set(trees)) for name, tree in trees.items()}
    done: set[str] = set()

    def visit(name: str, path: tuple[str, ...]) -> None:
        if name in path:
            raise AssertionError("import circle: " + " -> ".join([*path[path.index(name) :], name]))
        if name in done:
            return
        for other in sorted(graph[name]):
            visit(other, (*path, name))
        done.add(name)

    for name in sorted(graph):
        visit(name, ())


def test_no_compiled_function_takes_more_than_twelve_parameters():
    compiled = []
    for name, tree in _modules().items():
        for node in ast.walk(tree):
            if isinstance(node, ast.FunctionDef) and any(
                "njit" in ast.unparse(d) or "_kernel(" in ast.unparse(d) for d in node.decorator_list
            ):
                compiled.append((len(node.args.args) + len(node.args.kwonlyargs), f"{name}.{node.name}"))
    assert len(compiled) > 50  # the scan finds the compiled functions
    too_many = [(n, where) for n, where in compiled if n > MAX_COMPILED_PARAMETERS]
    assert not too_many, too_many
