"""The code's shape (issue 13): modules a newcomer can read.

No module of the product over ~500 lines, no function over ~80 (the issue's "Done when").
Counted with ``ast`` over controllers/, asv_interface/, gcs/ and vehicle_sim/; tests and
benchmarks are held to the function limit only.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PRODUCT = ("controllers", "asv_interface", "gcs", "vehicle_sim")
MAX_MODULE_LINES = 500
MAX_FUNCTION_LINES = 80


def _files(dirs: tuple[str, ...]) -> list[Path]:
    return sorted(p for d in dirs for p in (ROOT / d).rglob("*.py"))


def _long_functions(path: Path) -> list[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            n = (node.end_lineno or node.lineno) - node.lineno + 1
            if n > MAX_FUNCTION_LINES:
                out.append(f"{path.relative_to(ROOT)}:{node.lineno} {node.name} ({n} lines)")
    return out


def test_no_product_module_is_over_500_lines() -> None:
    long = [f"{p.relative_to(ROOT)} ({n} lines)" for p in _files(PRODUCT)
            if (n := len(p.read_text(encoding="utf-8").splitlines())) > MAX_MODULE_LINES]
    assert not long, "split these modules: " + ", ".join(long)


@pytest.mark.parametrize("dirs", [PRODUCT, ("bench", "tests")])
def test_no_function_is_over_80_lines(dirs: tuple[str, ...]) -> None:
    long = [f for p in _files(dirs) for f in _long_functions(p)]
    assert not long, "split these functions: " + "; ".join(long)
