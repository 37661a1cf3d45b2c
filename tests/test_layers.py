"""The rooms by layer: solver_bridge (numerics) <- recordings, sensors <- twin (processes,
CLI, gap). A lower room never imports a higher one - not even inside a function."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LAYER = {"solver_bridge": 0, "recordings": 1, "sensors": 1, "twin": 2}


def _imports(path: Path) -> list[tuple[int, str]]:
    out = []
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.append((node.lineno, node.module))
    return out


@pytest.mark.parametrize("room", [r for r, level in LAYER.items() if level < max(LAYER.values())])
def test_no_room_imports_a_higher_one(room):
    bad = []
    for path in sorted((ROOT / room).rglob("*.py")):
        for line, module in _imports(path):
            top = module.split(".")[0]
            if top in LAYER and LAYER[top] > LAYER[room]:
                bad.append(f"{path.relative_to(ROOT)}:{line} imports {module}")
    assert not bad, "\n".join(bad)
