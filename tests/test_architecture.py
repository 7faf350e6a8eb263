"""The floors of ARCHITECTURE.md, checked on the real import statements of the package."""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "hipose_bop"

FLOORS = {
    "atomic": 0,
    "geometry": 1, "results": 1, "detections": 1,
    "render": 2,
    "data": 3, "encoding": 3,
    "metrics": 4, "solvers": 4, "model": 4,
    "eval": 5, "train": 5, "pipeline": 5, "tables": 5, "visualize": 5,
    "cli": 6,
}
# Same-floor imports that ARCHITECTURE.md allows (importer -> imported).
SAME_FLOOR_ALLOWED = {
    ("encoding", "data"),  # encoding a dataset reads it through the BOP reader
    ("solvers", "metrics"),  # compare-solvers scores with ADD(-S)
    ("pipeline", "eval"),  # a run ends with the BOP evaluation
    ("pipeline", "train"),  # the demo trains its model
    ("pipeline", "tables"),  # the demo prints its tables
    ("visualize", "eval"),  # pictures reuse the evaluation's error tables
}


def _domain(module: str) -> str | None:
    parts = module.split(".")
    if parts[0] != "hipose_bop" or len(parts) < 2:
        return None
    return parts[1]


def _imports(path: Path) -> list[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.append(node.module)
            found += [f"{node.module}.{alias.name}" for alias in node.names if node.module == "hipose_bop"]
    return found


def test_every_domain_has_a_floor() -> None:
    domains = {p.stem if p.is_file() else p.name for p in PACKAGE.iterdir()
               if (p.suffix == ".py" or (p.is_dir() and (p / "__init__.py").exists())) and not p.name.startswith("_")}
    domains -= {"configs", "assets"}
    assert domains <= set(FLOORS), f"modules without a floor in ARCHITECTURE.md: {sorted(domains - set(FLOORS))}"


def test_imports_only_point_down() -> None:
    violations = []
    for path in PACKAGE.rglob("*.py"):
        rel = path.relative_to(PACKAGE.parent).with_suffix("")
        importer = _domain(".".join(rel.parts))
        if importer is None or importer not in FLOORS:
            continue
        for module in _imports(path):
            imported = _domain(module)
            if imported is None or imported == importer or imported not in FLOORS:
                continue
            up = FLOORS[imported] > FLOORS[importer]
            sideways = FLOORS[imported] == FLOORS[importer] and (importer, imported) not in SAME_FLOOR_ALLOWED
            if up or sideways:
                violations.append(f"{path.relative_to(PACKAGE.parent)} imports {module}")
    assert not violations, "imports that break the floors:\n" + "\n".join(sorted(set(violations)))
