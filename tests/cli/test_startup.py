"""`hipose-bop --help` stays fast: building the parser loads none of the heavy libraries (every command
imports what it runs inside its own function)."""

from __future__ import annotations

import json
import subprocess
import sys

HEAVY = ("numpy", "torch", "pandas", "scipy", "trimesh", "open3d", "OpenGL", "cv2", "matplotlib", "pycocotools")


def test_building_the_parser_loads_no_heavy_library() -> None:
    code = ("import json, sys; import hipose_bop.cli as cli; cli.build_parser(); "
            f"print(json.dumps(sorted(m for m in {HEAVY!r} if m in sys.modules)))")
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True).stdout
    assert json.loads(out) == []
