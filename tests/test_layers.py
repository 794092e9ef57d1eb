"""The stages import only what docs/architecture.md says they do (read → surface → … → cli).

The table "What each imports today" in docs/architecture.md is the contract; this
test reads it and every ``import lesioncurv.…`` / ``from lesioncurv… import`` in
the package (module level and inside functions), so a new dependency between
stages fails here until the page says why.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "lesioncurv"
#: The bottom layer: every stage may import these, and they import no stage.
BOTTOM = {"errors", "options", "mesh", "kernel_cache", "_version"}


def _documented() -> dict[str, set[str]]:
    """Return module -> the lesioncurv modules the architecture table lets it import."""
    text = (ROOT / "docs" / "architecture.md").read_text(encoding="utf-8")
    table = text[text.index("| module | imports | why |") :].split("\n\n", 1)[0]
    allowed = {}
    for line in table.splitlines()[2:]:
        cells = [cell.strip() for cell in line.strip("|").split("|")]
        module = cells[0].strip("`").rstrip("/").removesuffix(".py")
        # "each stage inside its sub-command": the command line may import anything
        anything = cells[1].startswith("each stage")
        allowed[module] = {"*"} if anything else set(re.findall(r"`([a-z_]+)`", cells[1]))
    return allowed


def _imports(module: str, *, module_level_only: bool = False) -> set[str]:
    """Return the top-level lesioncurv modules that ``module``'s files import."""
    path = PACKAGE / module
    files = sorted(path.rglob("*.py")) if path.is_dir() else [path.with_suffix(".py")]
    found = set()
    for file in files:
        tree = ast.parse(file.read_text(encoding="utf-8"))
        for node in tree.body if module_level_only else ast.walk(tree):
            names = []
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            for name in names:
                parts = name.split(".")
                if parts[0] == "lesioncurv" and len(parts) > 1:
                    found.add(parts[1])
    return found - {module} - BOTTOM


DOCUMENTED = _documented()


def test_the_table_lists_the_stages():
    assert {"read", "surface", "curvature", "descriptors", "rows", "batch", "cli"} <= set(
        DOCUMENTED
    )


@pytest.mark.parametrize("module", sorted(m for m in DOCUMENTED if DOCUMENTED[m] != {"*"}))
def test_a_stage_imports_only_what_the_architecture_page_says(module):
    undocumented = _imports(module) - DOCUMENTED[module]
    assert not undocumented, f"{module} imports {sorted(undocumented)}: say why in the table"


@pytest.mark.parametrize("module", sorted(BOTTOM - {"_version"}))
def test_the_bottom_layer_imports_no_stage(module):
    assert not _imports(module), module


def test_the_command_line_imports_its_stages_inside_the_sub_commands():
    # what the table says of cli.py: `lesioncurv --help` imports no stage
    assert DOCUMENTED["cli"] == {"*"}
    assert not _imports("cli", module_level_only=True)
