"""Every public definition of the package has a docstring (issue 12: shapes, frames and units belong there).

Public: a module-level function or class, or a method / property of a public class, whose name has no leading
underscore, in a module whose path has no private (``_x``) part. Overloads and property setters are exempt."""

from __future__ import annotations

import ast
from pathlib import Path

import hipad_data

PACKAGE = Path(hipad_data.__file__).parent


def _public_definitions(tree: ast.Module) -> list[tuple[int, str, bool]]:
    out: list[tuple[int, str, bool]] = []

    def exempt(n: ast.FunctionDef | ast.AsyncFunctionDef) -> bool:
        for d in n.decorator_list:
            if isinstance(d, ast.Attribute) and d.attr in ("setter", "deleter"):
                return True
            if isinstance(d, ast.Name) and d.id == "overload":
                return True
        return False

    def visit(body: list[ast.stmt], prefix: str) -> None:
        for n in body:
            if not isinstance(n, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef) or n.name.startswith("_"):
                continue
            if not isinstance(n, ast.ClassDef) and exempt(n):
                continue
            out.append((n.lineno, prefix + n.name, ast.get_docstring(n) is not None))
            if isinstance(n, ast.ClassDef):
                visit(n.body, prefix + n.name + ".")

    visit(tree.body, "")
    return out


def _public_modules() -> list[Path]:
    mods = []
    for p in sorted(PACKAGE.rglob("*.py")):
        parts = p.relative_to(PACKAGE).with_suffix("").parts
        if not any(x.startswith("_") and x != "__init__" for x in parts):
            mods.append(p)
    return mods


def test_every_public_definition_has_a_docstring() -> None:
    missing, total = [], 0
    for path in _public_modules():
        tree = ast.parse(path.read_text(encoding="utf-8"))
        if ast.get_docstring(tree) is None and path.stat().st_size > 0:
            missing.append(f"{path.relative_to(PACKAGE.parent)}: module docstring")
        for line, name, has_doc in _public_definitions(tree):
            total += 1
            if not has_doc:
                missing.append(f"{path.relative_to(PACKAGE.parent)}:{line}: {name}")
    assert total > 300  # the walk really sees the package
    assert not missing, "public definitions without a docstring:\n" + "\n".join(missing)


def test_the_check_can_fail() -> None:
    tree = ast.parse("def f():\n    return 1\n\nclass A:\n    '''doc'''\n    def g(self):\n        pass\n"
                     "    def _h(self):\n        pass\n")
    assert [(n, d) for _, n, d in _public_definitions(tree)] == [("f", False), ("A", True), ("A.g", False)]
