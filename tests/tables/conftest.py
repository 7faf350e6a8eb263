"""The helper modules beside this file (the paper-LaTeX reader and the transcription check, which only
the tests use) are put on sys.path under unique names because the project runs pytest with
--import-mode=importlib (test folders are not packages)."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
