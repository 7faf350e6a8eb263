#!/usr/bin/env python3
"""Rewrite citations of documents that live outside the repository into citations of ``docs/``.

Older docstrings, comments, configs and docs cite three reference files that were never part of the
repository. Their content, with the same section numbers, is now in ``docs/``:

    hipose.md §X        -> docs/method.md §X
    bop_protocol.md §X  -> docs/bop_rules.md §X   (also the bare ``bop_protocol §X``)
    environment.md §X   -> docs/install.md §X

(also with a ``../shared/specs/`` or ``shared/specs/`` prefix, and ``spec hipose.md`` -> ``docs/method.md``).
Bare forms (``spec §9.2``, ``(§11)``, ``pitfall 5``) cannot be mapped by a rule: :data:`EXPLICIT` lists
each one, per file, with the document its context refers to (read by hand).

Usage (pure stdlib; run from anywhere, ``--root`` defaults to this script's repository):

    python scripts/rewrite_doc_citations.py --dry-run   # print the planned edits, change nothing
    python scripts/rewrite_doc_citations.py --apply     # write them (atomic per file)
    python scripts/rewrite_doc_citations.py --check     # exit 1 and list what still refers outside
                                                        # the repository or cites a missing section

``--dry-run`` and ``--apply`` also verify that every planned ``docs/<file>.md §N`` target heading exists.
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

TEXT_SUFFIXES = {".py", ".md", ".yaml", ".yml", ".toml", ".sh", ".txt", ".cfg", ".ini", ".json"}
TEXT_NAMES = {"Makefile"}
SKIP_DIRS = {".git", ".venv", "__pycache__", "build", "datasets", "results", "runs", ".gl", ".whl"}
# Files that must spell the old names (this script and the test that forbids them).
SELF = {"scripts/rewrite_doc_citations.py", "tests/test_standalone.py"}
# Old name -> document in docs/ (same section numbers).
DOC_OF = {"hipose": "docs/method.md", "bop_protocol": "docs/bop_rules.md", "environment": "docs/install.md"}

# Rule-based rewrites, applied in order after the explicit ones.
RULES: list[tuple[re.Pattern[str], str]] = [
    # ../shared/specs/hipose.md, shared/specs/bop_protocol.md, optionally preceded by "spec ".
    (re.compile(r"(?:\bspecs?\s+)?(?:\.\./)*(?:shared/)?specs/(hipose|bop_protocol|environment)\.md"), r"\1.md"),
    # "spec hipose.md" -> "hipose.md" (the rule below then maps the name); keeps any backticks.
    (re.compile(r"\bspec\s+(?=`{0,2}(?:hipose|bop_protocol|environment)\.md)"), ""),
    (re.compile(r"(?<![\w/.-])hipose\.md\b"), DOC_OF["hipose"]),
    (re.compile(r"(?<![\w/.-])bop_protocol(?:\.md)?(?![\w.-])"), DOC_OF["bop_protocol"]),
    (re.compile(r"(?<![\w/.-])environment\.md\b"), DOC_OF["environment"]),
]

# Bare section references, per file: (old text, new text, occurrences expected). Each was read in
# context; "pitfall N" is docs/method.md §17.N (that section's items are numbered subsections).
EXPLICIT: dict[str, list[tuple[str, str, int]]] = {
    "tests/model/test_convert.py": [
        ("inside the train.py wrapper (§11)", "inside the train.py wrapper (docs/method.md §11)", 1),
    ],
    "tests/train/test_inputs.py": [
        ("padded x1.5 and squared (spec §9.2)", "padded x1.5 and squared (docs/method.md §9.2)", 1),
    ],
    "tests/eval/test_matching.py": [
        ("# The spec's synthetic case:", "# The synthetic case of docs/bop_rules.md §4.4:", 1),
    ],
    "tests/render/test_renderer.py": [
        ("at 600-1500 mm as in the spec's measurement",
         "at 600-1500 mm as in the measurement of docs/bop_rules.md §5.2", 1),
    ],
    "tests/model/conftest.py": [
        ("# Copies of shared/specs/hipose_checkpoint_keys_*.txt live in the repository (tests/data/specs).",
         "# The original network's checkpoint key lists (docs/method.md §6.6) live in tests/data/specs.", 1),
    ],
    "tests/data/specs/README.md": [
        ("copied from the project's shared specs (`shared/specs/hipose_checkpoint_keys_*.txt`), which list\n"
         "them as produced by building the original HiPose code (github.com/lyltc1/HiPose @e945239) on CPU.",
         "as produced by building the original HiPose code (github.com/lyltc1/HiPose @e945239) on CPU\n"
         "(`docs/method.md` §6.6).", 1),
    ],
    "hipose_bop/model/presets.py": [
        ("the checkpoint layouts of §6.6)", "the checkpoint layouts of docs/method.md §6.6)", 1),
        ("(§12, pitfall 10)", "(docs/method.md §12, §17.10)", 1),
        ("§6.3, pitfall 4)", "§6.3, §17.4)", 1),
    ],
    "hipose_bop/model/inputs.py": [
        ("Parity decisions (spec §17)", "Parity decisions (docs/method.md §17)", 1),
        ("original's input names (spec §6.2)", "original's input names (docs/method.md §6.2)", 1),
    ],
    "hipose_bop/model/augment.py": [
        ("the paper uses it (§14.5)", "the paper uses it (docs/method.md §14.5)", 1),
    ],
    "hipose_bop/model/network.py": [
        ("named as in the original (§6.2)", "named as in the original (docs/method.md §6.2)", 1),
        ("(§6.6 key lists)", "(docs/method.md §6.6 key lists)", 1),
        ("(parity, pitfall 5)", "(parity, docs/method.md §17.5)", 1),
    ],
    "hipose_bop/model/convert.py": [
        ("best_score}`` (§11)", "best_score}`` (docs/method.md §11)", 1),
        ("pitfall 5)", "docs/method.md §17.5)", 1),
    ],
    "hipose_bop/metrics/literature.py": [
        ("are named presets (§10.3)", "are named presets (docs/bop_rules.md §10.3)", 1),
    ],
    "hipose_bop/eval/literature.py": [
        ("PoseCNN AUC tables (§10).", "PoseCNN AUC tables (docs/bop_rules.md §10).", 1),
    ],
    "hipose_bop/results.py": [
        ("(HiPose writes seconds per detection, §10.2)", "(HiPose writes seconds per detection, docs/method.md §10.2)",
         1),
    ],
    "hipose_bop/train/dataset.py": [
        ("(spec §9.1-9.4)", "(docs/method.md §9.1-9.4)", 1),
    ],
    "hipose_bop/train/loop.py": [
        ("on the test split, pitfall 9)", "on the test split, docs/method.md §17.9)", 1),
    ],
    "hipose_bop/pipeline/sources.py": [
        ("(HiPose paper §4.2-4.4; `docs/` and", "(HiPose paper §4.2-4.4; `docs/method.md` §14.8 and", 1),
    ],
    "scripts/setup_env.sh": [
        ("every check of environment.md passed with", "every check of docs/install.md §5 passed with", 1),
    ],
}

# What --check reports (kept in step with tests/test_standalone.py).
OUTSIDE = re.compile(
    r"(?<![\w/.-])(?:hipose|bop_protocol|environment)\.md\b|(?<![\w/.-])bop_protocol(?![\w.-])"
    r"|\.\./shared/|(?<![\w.-])shared/specs\b|\bspec §|\bspec's\b"
)
ALLOWED_OUTSIDE = {  # file -> the only outside reference it may contain
    "tests/tables/test_transcription.py": "../shared/",  # the paper's LaTeX; the test skips without it
    "baselines/README.md": "../shared/",  # documents that test
}
_REF = r"(\d+(?:\.\d+)*)"
CITATION = re.compile(
    r"(?<![\w/.-])(docs/[\w-]+\.md)`{0,2}\s*§\s*" + _REF + r"(?:\s*[-–]\s*" + _REF + r")?"
    r"((?:\s*(?:,|/|;|and|or)\s*§\s*\d+(?:\.\d+)*(?:\s*[-–]\s*\d+(?:\.\d+)*)?)*)"
)
_MORE = re.compile(r"§\s*" + _REF + r"(?:\s*[-–]\s*" + _REF + r")?")
def foreign(text: str, start: int) -> bool:
    """True if the ``docs/...`` path at ``start`` is the BOP toolkit's (e.g. its bop_datasets_format.md)."""
    return "bop_toolkit" in text[max(0, start - 16):start]


HEADING = re.compile(r"^#{1,6}\s+(\d+(?:\.\d+)*)\.?\s", re.MULTILINE)


@dataclass(frozen=True)
class Edit:
    """One planned replacement in one file (line = 1-based line of the old text)."""

    path: str
    line: int
    old: str
    new: str


def repo_files(root: Path) -> list[str]:
    """Tracked and untracked-but-not-ignored text files, relative to ``root`` (git, else a walk)."""
    try:
        out = subprocess.run(["git", "-C", str(root), "ls-files", "-co", "--exclude-standard", "-z"],
                             check=True, capture_output=True).stdout.decode()
        names = [n for n in out.split("\0") if n]
    except (OSError, subprocess.CalledProcessError):
        names = []
        for dirpath, dirnames, filenames in os.walk(root):
            dirnames[:] = [d for d in dirnames if d not in SKIP_DIRS and not d.endswith(".egg-info")]
            names += [os.path.relpath(os.path.join(dirpath, f), root) for f in filenames]
    return sorted(n for n in names if (Path(n).suffix in TEXT_SUFFIXES or Path(n).name in TEXT_NAMES)
                  and (root / n).is_file())


def read_text(path: Path) -> str | None:
    try:
        return path.read_text(encoding="utf-8")
    except (UnicodeDecodeError, OSError):
        return None


def headings(root: Path, doc: str) -> set[str] | None:
    """Section numbers of ``docs/<file>.md`` (None if the file is missing)."""
    text = read_text(root / doc)
    return None if text is None else set(HEADING.findall(text))


def citations(text: str) -> list[tuple[int, str, str]]:
    """(line, doc, section) for every ``docs/<file>.md §N`` (lists and ranges expanded)."""
    out = []
    for m in CITATION.finditer(text):
        if foreign(text, m.start()):
            continue
        line = text.count("\n", 0, m.start()) + 1
        refs = [m.group(2)] + ([m.group(3)] if m.group(3) else [])
        for more in _MORE.finditer(m.group(4) or ""):
            refs += [r for r in more.groups() if r]
        out += [(line, m.group(1), r) for r in refs]
    return out


def plan_file(rel: str, text: str) -> tuple[str, list[Edit], list[str]]:
    """New text, the edits, and problems (explicit entries not found as expected)."""
    edits: list[Edit] = []
    problems: list[str] = []
    for old, new, count in EXPLICIT.get(rel, []):
        found = text.count(old)
        if found == 0 and new in text:
            continue  # already applied
        if found != count:
            problems.append(f"{rel}: explicit entry found {found} time(s), expected {count}: {old!r}")
            if found == 0:
                continue
        line = text.count("\n", 0, text.index(old)) + 1
        edits.append(Edit(rel, line, old, new))
        text = text.replace(old, new)
    for pattern, repl in RULES:
        for m in pattern.finditer(text):
            edits.append(Edit(rel, text.count("\n", 0, m.start()) + 1, m.group(0), m.expand(repl)))
        text = pattern.sub(repl, text)
    return text, edits, problems


def write_atomic(path: Path, text: str) -> None:
    """Write ``text`` next to ``path`` and rename over it, keeping the mode."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="") as handle:
            handle.write(text)
        os.chmod(tmp, path.stat().st_mode & 0o7777)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def missing_targets(root: Path, items: Iterable[tuple[str, int, str, str]]) -> list[str]:
    """Citations (path, line, doc, section) whose doc or heading does not exist."""
    cache: dict[str, set[str] | None] = {}
    out = []
    for path, line, doc, sec in items:
        if doc not in cache:
            cache[doc] = headings(root, doc)
        if cache[doc] is None:
            out.append(f"{path}:{line}: {doc} does not exist")
        elif sec not in cache[doc]:
            out.append(f"{path}:{line}: {doc} has no section §{sec}")
    return out


def check(root: Path) -> list[str]:
    """Every remaining outside reference and every citation of a missing docs/ section."""
    problems = []
    cites = []
    for rel in repo_files(root):
        text = read_text(root / rel)
        if text is None or rel in SELF:
            continue
        for m in OUTSIDE.finditer(text):
            if ALLOWED_OUTSIDE.get(rel) == m.group(0):
                continue
            line = text.count("\n", 0, m.start()) + 1
            problems.append(f"{rel}:{line}: refers outside the repository: {m.group(0)!r}")
        cites += [(rel, line, doc, sec) for line, doc, sec in citations(text)]
    return problems + missing_targets(root, cites)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    mode = parser.add_mutually_exclusive_group(required=True)
    mode.add_argument("--dry-run", action="store_true", help="print the planned edits, change nothing")
    mode.add_argument("--apply", action="store_true", help="write the planned edits")
    mode.add_argument("--check", action="store_true", help="exit 1 if anything still refers outside the repo")
    parser.add_argument("--root", type=Path, default=Path(__file__).resolve().parents[1], help="repository root")
    args = parser.parse_args(argv)
    root: Path = args.root.resolve()

    if args.check:
        problems = check(root)
        print("\n".join(problems) if problems else "ok: no reference outside the repository")
        return 1 if problems else 0

    all_edits: list[Edit] = []
    problems: list[str] = []
    new_texts: dict[str, str] = {}
    for rel in repo_files(root):
        text = read_text(root / rel)
        if text is None or rel in SELF:
            continue
        new, edits, probs = plan_file(rel, text)
        problems += probs
        if new != text:
            new_texts[rel] = new
            all_edits += edits
    for e in all_edits:
        print(f"{e.path}:{e.line}: {e.old!r} -> {e.new!r}")
    targets = [(rel, line, doc, sec) for rel, new in new_texts.items() for line, doc, sec in citations(new)]
    problems += missing_targets(root, targets)
    print(f"{len(all_edits)} edit(s) in {len(new_texts)} file(s); {len(targets)} citation(s) in those files checked")
    for p in problems:
        print(f"problem: {p}", file=sys.stderr)
    if args.apply:
        for rel, new in new_texts.items():
            write_atomic(root / rel, new)
        print(f"applied to {len(new_texts)} file(s)")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
