"""The floors of ARCHITECTURE.md, checked on the real import statements of the package."""

from __future__ import annotations

import ast
import re
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "hipose_bop"

FLOORS = {
    "atomic": 0, "config_loading": 0, "bounded_read": 0, "file_io": 0, "deprecation": 0,
    "geometry": 1, "dataset_registry": 1, "results": 1, "detections": 1, "cameras": 1, "visibility": 1,
    "render": 2,
    "data": 3, "encoding": 3,
    "metrics": 4, "solvers": 4, "model": 4, "synth": 4,
    "eval": 5, "train": 5, "pipeline": 5, "tables": 5, "visualize": 5,
    "cli": 6,
}
# Same-floor imports that ARCHITECTURE.md allows (importer -> imported).
SAME_FLOOR_ALLOWED = {
    ("file_io", "bounded_read"),  # the readers read bytes under the input size cap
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


# ------------------------------------------------------------------------ no circles inside a package

def _package_modules(root: Path) -> dict[str, Path]:
    """{dotted module name: file} of a package folder (``pkg/__init__.py`` is ``pkg``)."""
    modules = {}
    for path in root.rglob("*.py"):
        parts = list(path.relative_to(root.parent).with_suffix("").parts)
        modules[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return modules


def _module_dependencies(name: str, path: Path, modules: dict[str, Path]) -> set[str]:
    """The package's modules that ``name`` imports: every import statement, module-level or lazy (inside
    a function), absolute or relative; ``from pkg import x`` is module ``pkg.x`` when there is one."""
    package = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = ".".join(package[: len(package) - node.level + 1] + [node.module or ""] if node.level
                            else [node.module or ""]).strip(".")
            targets = [f"{base}.{alias.name}" if f"{base}.{alias.name}" in modules else base for alias in node.names]
        else:
            continue
        for target in targets:
            while target and target not in modules:  # hipose_bop.model.loading.load_x -> the module
                target = target.rpartition(".")[0]
            if target and target != name:
                found.add(target)
    return found


def _import_cycles(root: Path) -> list[list[str]]:
    """Import circles among the modules of one package (``<root>.<domain>``), each as its sorted modules
    (a strongly connected component of the import graph, Tarjan)."""
    modules = _package_modules(root)
    graph = {name: {t for t in _module_dependencies(name, path, modules) if t.split(".")[:2] == name.split(".")[:2]}
             for name, path in modules.items()}
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    cycles: list[list[str]] = []

    def visit(node: str) -> None:
        index[node] = low[node] = len(index)
        stack.append(node)
        for other in graph[node]:
            if other not in index:
                visit(other)
                low[node] = min(low[node], low[other])
            elif other in stack:
                low[node] = min(low[node], index[other])
        if low[node] == index[node]:
            component = [stack.pop()]
            while component[-1] != node:
                component.append(stack.pop())
            if len(component) > 1:
                cycles.append(sorted(component))

    for name in sorted(graph):
        if name not in index:
            visit(name)
    return sorted(cycles)


def test_no_import_circles_inside_a_package() -> None:
    cycles = _import_cycles(PACKAGE)
    assert not cycles, ("modules of one package that import each other (lazy imports count too; move what both "
                        "need into a module below them):\n" + "\n".join(" <-> ".join(c) for c in cycles))


def test_import_circle_scan_finds_a_lazy_circle(tmp_path: Path) -> None:
    pkg = tmp_path / "fakepkg"
    (pkg / "model").mkdir(parents=True)
    for init in (pkg / "__init__.py", pkg / "model" / "__init__.py"):
        init.write_text("")
    (pkg / "model" / "loading.py").write_text("from fakepkg.model.shipped import verify\n")
    (pkg / "model" / "shipped.py").write_text("def build():\n    from . import loading\n")
    (pkg / "model" / "network.py").write_text("import fakepkg.model.shipped\nfrom .shipped import build\n")
    (pkg / "other.py").write_text("from fakepkg.model import network\n")  # another package: not a circle
    assert _import_cycles(pkg) == [["fakepkg.model.loading", "fakepkg.model.shipped"]]
    (pkg / "model" / "shipped.py").write_text("def build():\n    pass\n")
    assert _import_cycles(pkg) == []


# ------------------------------------------------------------------------ the atomic-write rule

ATOMIC_MODULE = PACKAGE / "atomic.py"
# Renames that the scan cannot tell from harmless calls, each with its reason (path -> reason).
RENAME_ALLOWED: dict[str, str] = {}
_RENAMES = {("os", "replace"), ("os", "rename"), ("os", "renames"), ("shutil", "move")}


def _renames(source: str, filename: str = "<src>") -> list[str]:
    """Lines of ``source`` that rename files outside hipose_bop.atomic: ``os.replace``/``os.rename``/
    ``os.renames``/``shutil.move`` (called, passed on or imported by name), ``<path>.rename(...)`` and
    ``<path>.replace(target)`` (one positional argument, no keywords: ``str.replace`` takes two,
    ``dataclasses.replace`` and ``Config.replace`` take keywords)."""
    found = []
    for node in ast.walk(ast.parse(source, filename=filename)):
        if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) \
                and (node.value.id, node.attr) in _RENAMES:
            found.append(f"{node.lineno}: {node.value.id}.{node.attr}")
        elif isinstance(node, ast.ImportFrom) and node.module in ("os", "shutil"):
            found += [f"{node.lineno}: from {node.module} import {a.name}" for a in node.names
                      if (node.module, a.name) in _RENAMES]
        elif isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute):
            is_os = isinstance(node.func.value, ast.Name) and node.func.value.id in ("os", "shutil")
            if node.func.attr == "rename" and not is_os:
                found.append(f"{node.lineno}: .rename(...)")
            elif node.func.attr == "replace" and not is_os and len(node.args) == 1 and not node.keywords:
                found.append(f"{node.lineno}: .replace(<target>)")
    return found


def test_renames_only_in_the_atomic_module() -> None:
    violations = []
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = str(path.relative_to(PACKAGE.parent))
        if path == ATOMIC_MODULE or rel in RENAME_ALLOWED:
            continue
        violations += [f"{rel}:{hit}" for hit in _renames(path.read_text(), rel)]
    assert not violations, ("renames outside hipose_bop/atomic.py (use atomic_write / atomic_path / atomic_folder / "
                            "swap_in_folder / move_into_place):\n" + "\n".join(violations))


def test_rename_scan_catches_every_spelling() -> None:
    bad = ("import os, shutil\nfrom os import replace\nos.replace(a, b)\nos.rename(a, b)\nshutil.move(a, b)\n"
           "Path(a).rename(b)\ntmp.replace(final)\nf = os.replace\n")
    assert sorted(int(hit.split(":")[0]) for hit in _renames(bad)) == [2, 3, 4, 5, 6, 7, 8]
    fine = 'import dataclasses\ns.replace("a", "b")\ndataclasses.replace(c, x=1)\nc.replace(**kw)\n'
    assert _renames(fine) == []


# ------------------------------------------------------------------------ ARCHITECTURE.md agrees

def _drawn_floors(text: str) -> dict[str, int]:
    """The floor diagram of ARCHITECTURE.md (the first ``` block): lines ``<floor>  <name>[/]  ...``
    and, under a floor, ``   <name>[/]  ...``."""
    block = text.split("```")[1]
    floors: dict[str, int] = {}
    floor = None
    for line in block.splitlines():
        match = re.match(r"^([0-9]| )  ([a-z_]+)/?\s", line)
        if match:
            floor = int(match.group(1)) if match.group(1) != " " else floor
            assert floor is not None, f"ARCHITECTURE.md: {line!r} comes before any floor number"
            floors[match.group(2)] = floor
    return floors


def test_architecture_md_draws_the_floor_map() -> None:
    drawn = _drawn_floors((PACKAGE.parent / "ARCHITECTURE.md").read_text())
    assert drawn == FLOORS, (f"ARCHITECTURE.md and FLOORS disagree: only drawn {sorted(set(drawn) - set(FLOORS))}, "
                             f"only in FLOORS {sorted(set(FLOORS) - set(drawn))}, floors differ for "
                             f"{sorted(k for k in set(drawn) & set(FLOORS) if drawn[k] != FLOORS[k])}")


# ------------------------------------------------------------------------ one home for dataset facts

REGISTRY_MODULE = PACKAGE / "dataset_registry.py"
# Files that may name registry datasets in a literal table, with the reason (path -> reason).
DATASET_TABLES_ALLOWED = {
    "hipose_bop/pipeline/sources.py": "the HiPose release's detection files per dataset (facts of the release, "
                                      "not of the datasets)",
}


def _dataset_fact_violations(path: Path, source: str) -> list[str]:
    """Dataset facts written outside the registry: a comparison with a registry dataset's name (a special
    case such as ``name == "tless"``), a literal table keyed by two or more dataset names, or a literal
    list of four or more ids equal to a registry entry's object or symmetric ids."""
    from hipose_bop.dataset_registry import REGISTRY

    names = set(REGISTRY)
    id_lists = {tuple(ids) for e in REGISTRY.values() for ids in (e.obj_ids, e.symmetric_obj_ids) if len(ids) >= 4}
    rel = path.relative_to(PACKAGE.parent).as_posix() if path.is_absolute() else str(path)
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Compare):
            for comparator in node.comparators:
                values = comparator.elts if isinstance(comparator, (ast.Tuple, ast.List, ast.Set)) else [comparator]
                if any(isinstance(v, ast.Constant) and v.value in names for v in values):
                    found.append(f"{rel}:{node.lineno}: compares with a dataset name (ask the registry entry)")
        elif isinstance(node, ast.Dict) and rel not in DATASET_TABLES_ALLOWED:
            keys = [k.value for k in node.keys if isinstance(k, ast.Constant)]
            if sum(k in names for k in keys) >= 2:
                found.append(f"{rel}:{node.lineno}: a table keyed by dataset names (a registry field)")
        elif isinstance(node, (ast.Tuple, ast.List)) and len(node.elts) >= 4 and all(
                isinstance(x, ast.Constant) and type(x.value) is int for x in node.elts):
            if tuple(x.value for x in node.elts) in id_lists:  # type: ignore[attr-defined]
                found.append(f"{rel}:{node.lineno}: a dataset's object ids (read them from the registry)")
    return found


def test_dataset_facts_live_only_in_the_registry() -> None:
    violations = []
    for path in sorted(PACKAGE.rglob("*.py")):
        if path != REGISTRY_MODULE:
            violations += _dataset_fact_violations(path, path.read_text())
    assert not violations, "dataset facts outside hipose_bop/dataset_registry.py:\n" + "\n".join(violations)


def test_dataset_fact_scan_catches_each_kind() -> None:
    cases = {
        'if ds.name == "handal":\n    ext = ".jpg"\n': "compares with a dataset name",
        'x = dataset in ("lmo", "ycbv")\n': "compares with a dataset name",
        'VSD = {"itodd": 5, "lmo": 15}\n': "a table keyed by dataset names",
        "SYM = (1, 13, 14, 16, 18, 19, 20, 21)\n": "a dataset's object ids",
    }
    for source, kind in cases.items():
        found = _dataset_fact_violations(Path("hipose_bop/fake.py"), source)
        assert len(found) == 1 and kind in found[0], (source, found)
    assert _dataset_fact_violations(Path("hipose_bop/fake.py"), 'name = "lmo"\nids = (1, 2)\n') == []
