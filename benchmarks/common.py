"""Shared parts of the benchmark scripts (``from benchmarks.common import ...``; the benchmarks run as
modules from the repository root, ``python -m benchmarks.bench_x``, see benchmarks/README.md)."""

from __future__ import annotations

import platform
import re
from importlib.metadata import PackageNotFoundError, requires, version
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
CONSTRAINTS = REPO / "constraints.txt"
_PIN = re.compile(r"^([A-Za-z0-9._-]+)==(\S+)$")
_NAME = re.compile(r"^[A-Za-z0-9._-]+")


def prism_mesh(target_vertices: int = 30000):  # -> trimesh.Trimesh
    """The docs/bop_rules.md §13.1 model: a 16-gon prism (radius 45 mm, height 100 mm) subdivided to about
    ``target_vertices`` vertices."""
    import trimesh

    mesh = trimesh.creation.cylinder(radius=45.0, height=100.0, sections=16)
    while len(mesh.vertices) < target_vertices:
        v, f = trimesh.remesh.subdivide(mesh.vertices, mesh.faces)
        mesh = trimesh.Trimesh(v, f, process=False)
    return mesh


def _installed(name: str) -> str | None:
    try:
        return version(name)
    except PackageNotFoundError:
        return None


def environment() -> dict[str, Any]:
    """The software a benchmark ran on, for its JSON: Python, platform, hipose-bop and its direct runtime
    dependencies with their installed versions, and every package whose installed version is not the one
    constraints.txt pins (empty when the environment is the tested one), so a number that moved can be
    told apart from a dependency that moved."""
    direct = sorted({m.group(0) for r in requires("hipose-bop") or [] if "extra ==" not in r
                     for m in [_NAME.match(r)] if m})
    pins = {m.group(1): m.group(2) for line in (CONSTRAINTS.read_text().splitlines() if CONSTRAINTS.is_file() else [])
            for m in [_PIN.match(line.strip())] if m}
    differs = {name: {"pinned": pinned, "installed": installed} for name, pinned in sorted(pins.items())
               if (installed := _installed(name)) != pinned}
    return {"python": f"{platform.python_implementation()} {platform.python_version()}",
            "platform": platform.platform(), "hipose_bop": _installed("hipose-bop"),
            "packages": {name: _installed(name) for name in direct},
            "differs_from_constraints": differs}
