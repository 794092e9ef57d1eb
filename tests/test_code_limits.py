"""Code limits that keep functions readable: none longer than 80 lines.

Numba kernels are exempt (a kernel is one compiled loop nest; splitting it
costs calls in the hot loop), and so is the argparse builder ``cli._parser``
(a flat list of options). Complexity is ruff's rule C901 (pyproject.toml,
``max-complexity = 12``).
"""

from __future__ import annotations

import ast
from collections.abc import Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("lesioncurv", "phantoms")
MAX_LINES = 80
NUMBA_DECORATORS = {"jit", "njit", "vectorize", "guvectorize", "stencil", "cfunc"}
EXEMPT = {("lesioncurv/cli.py", "_parser")}

#: TEMPORARY: functions being split by the surface rewrite now in progress
#: (lesioncurv/surface/). Remove each entry when its function is short again;
#: test_temporary_allowance_is_still_needed fails once it is.
TEMPORARY_ALLOWANCE: set[tuple[str, str]] = set()


def _is_kernel(node: ast.FunctionDef | ast.AsyncFunctionDef) -> bool:
    """True when a decorator is one of numba's (``@njit(...)``, ``@numba.jit``, ...)."""
    for decorator in node.decorator_list:
        target = decorator.func if isinstance(decorator, ast.Call) else decorator
        name = target.attr if isinstance(target, ast.Attribute) else getattr(target, "id", "")
        if name in NUMBA_DECORATORS:
            return True
    return False


def _functions() -> Iterator[tuple[str, str, int, int, bool]]:
    """Yield ``(path, name, first line, length, is kernel)`` of every function."""
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            relative = path.relative_to(ROOT).as_posix()
            tree = ast.parse(path.read_text(encoding="utf-8"), filename=relative)
            for node in ast.walk(tree):
                if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                    assert node.end_lineno is not None
                    length = node.end_lineno - node.lineno + 1
                    yield relative, node.name, node.lineno, length, _is_kernel(node)


def test_no_function_is_longer_than_80_lines() -> None:
    allowed = EXEMPT | TEMPORARY_ALLOWANCE
    long = [
        f"{path}:{line} {name} ({length} lines)"
        for path, name, line, length, kernel in _functions()
        if length > MAX_LINES and not kernel and (path, name) not in allowed
    ]
    assert not long, f"functions over {MAX_LINES} lines (split them): {long}"


def test_temporary_allowance_is_still_needed() -> None:
    lengths = {(path, name): length for path, name, _, length, _ in _functions()}
    stale = [entry for entry in TEMPORARY_ALLOWANCE if lengths.get(entry, 0) <= MAX_LINES]
    assert not stale, f"remove from TEMPORARY_ALLOWANCE (now short or gone): {stale}"


@pytest.mark.parametrize(
    ("source", "kernel"),
    [
        ("@njit(cache=True)\ndef f():\n    pass\n", True),
        ("@numba.jit\ndef f():\n    pass\n", True),
        ("@dataclass\ndef f():\n    pass\n", False),
        ("def f():\n    pass\n", False),
    ],
)
def test_kernel_detection(source: str, kernel: bool) -> None:
    node = ast.parse(source).body[0]
    assert isinstance(node, ast.FunctionDef)
    assert _is_kernel(node) is kernel
