"""The repository stands alone: no text file cites a document that lives outside it, and every
``docs/<file>.md §N`` citation points at a heading that exists.

Rule (allow-list):
- nothing may cite the three external reference files (the method, BOP-protocol and environment notes
  whose content, with the same section numbers, is now ``docs/method.md``, ``docs/bop_rules.md`` and
  ``docs/install.md``), the bare ``bop_protocol`` form, ``shared/specs``, ``../shared/``, or a bare
  ``spec §N`` / ``spec's`` reference;
- the paper's LaTeX cannot be redistributed, so ``tests/tables/test_transcription.py`` (which skips,
  with a reason, when it is absent) and ``baselines/README.md`` (which documents that test) may name
  ``../shared/`` (the paper folder next to the checkout);
- fixture provenance files (``tests/fixtures/ORIGIN.md``, ``tests/fixtures/**/PROVENANCE.md``) may name the
  ``../shared/`` path a fixture was copied from, but cite nothing else outside;
- this test must spell the forbidden names and is exempt.

The old forms were rewritten once (the one-off ``scripts/rewrite_doc_citations.py`` of 0.1.0, since
deleted); this test keeps them out. A new citation is written by hand as ``docs/<file>.md §N``.
"""

from __future__ import annotations

import os
import re
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
TEXT_SUFFIXES = {".py", ".md", ".yaml", ".yml", ".toml", ".sh", ".txt", ".cfg", ".ini", ".json"}
TEXT_NAMES = {"Makefile"}
SKIP_DIRS = {".git", ".venv", "__pycache__", "build", "datasets", "results", "runs", ".gl", ".whl"}
EXEMPT = {"tests/test_standalone.py"}
PAPER_DIR = "../shared/"

OUTSIDE = re.compile(
    r"(?<![\w/.-])(?:hipose|bop_protocol|environment)\.md\b|(?<![\w/.-])bop_protocol(?![\w.-])"
    r"|\.\./shared/|(?<![\w.-])shared/specs\b|\bspec §|\bspec's\b"
)

# A citation: ``docs/<file>.md §N`` (backticks allowed around the path), optionally a range ``§a-b``
# and a list of further sections (``, §c``, ``/ §d``, ``and §e``); each section must be a heading.
_REF = r"(\d+(?:\.\d+)*)"
CITATION = re.compile(
    r"(?<![\w/.-])(docs/[\w-]+\.md)`{0,2}\s*§\s*" + _REF + r"(?:\s*[-–]\s*" + _REF + r")?"
    r"((?:\s*(?:,|/|;|and|or)\s*§\s*\d+(?:\.\d+)*(?:\s*[-–]\s*\d+(?:\.\d+)*)?)*)"
)
_MORE = re.compile(r"§\s*" + _REF + r"(?:\s*[-–]\s*" + _REF + r")?")
HEADING = re.compile(r"^#{1,6}\s+(\d+(?:\.\d+)*)\.?\s", re.MULTILINE)


def foreign(text: str, start: int) -> bool:
    """True if the ``docs/...`` path at ``start`` is the BOP toolkit's (e.g. its bop_datasets_format.md)."""
    return "bop_toolkit" in text[max(0, start - 16):start]


DOC_MENTION = re.compile(r"(?<![\w/.-])(docs/[\w-]+\.md)")


def _allowed(rel: str, match: str) -> bool:
    if match != PAPER_DIR:
        return False
    provenance = rel == "tests/fixtures/ORIGIN.md" or (rel.startswith("tests/fixtures/")
                                                       and rel.endswith("/PROVENANCE.md"))
    return provenance or rel in {"tests/tables/test_transcription.py", "baselines/README.md"}


def repo_text_files() -> list[str]:
    """Tracked and untracked-but-not-ignored text files (git), else a filtered walk of the tree."""
    try:
        out = subprocess.run(["git", "-C", str(REPO), "ls-files", "-co", "--exclude-standard", "-z"],
                             check=True, capture_output=True, timeout=60).stdout.decode()
        names = [n for n in out.split("\0") if n]
    except (OSError, subprocess.SubprocessError):
        names = []
        for dirpath, dirnames, filenames in os.walk(REPO):
            dirnames[:] = [d for d in dirnames if d not in SKIP_DIRS and not d.endswith(".egg-info")]
            names += [os.path.relpath(os.path.join(dirpath, f), REPO) for f in filenames]
    return sorted(n for n in names if (Path(n).suffix in TEXT_SUFFIXES or Path(n).name in TEXT_NAMES)
                  and (REPO / n).is_file())


def _read(rel: str) -> str | None:
    try:
        return (REPO / rel).read_text(encoding="utf-8")
    except (UnicodeDecodeError, OSError):
        return None


def outside_references(rel: str, text: str) -> list[str]:
    """'path:line: match' for every reference to a file outside the repository not allowed in ``rel``."""
    return [f"{rel}:{text.count(chr(10), 0, m.start()) + 1}: {m.group(0)!r}"
            for m in OUTSIDE.finditer(text) if not _allowed(rel, m.group(0))]


def citations(text: str) -> list[tuple[int, str, str]]:
    """(line, doc, section) for every ``docs/<file>.md §N``; lists (``§a, §b``) and ranges expanded."""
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


def headings(doc: str) -> set[str] | None:
    text = _read(doc)
    return None if text is None else set(HEADING.findall(text))


@pytest.fixture(scope="module")
def files() -> dict[str, str]:
    texts = {rel: _read(rel) for rel in repo_text_files()}
    return {rel: text for rel, text in texts.items() if text is not None}


def test_no_reference_outside_the_repository(files: dict[str, str]) -> None:
    bad = [hit for rel, text in files.items() if rel not in EXEMPT for hit in outside_references(rel, text)]
    assert not bad, (f"{len(bad)} reference(s) to files outside the repository (cite docs/<file>.md §N "
                     "instead):\n" + "\n".join(bad[:40]))


def test_docs_citations_point_at_existing_headings(files: dict[str, str]) -> None:
    cache: dict[str, set[str] | None] = {}
    bad = []
    for rel, text in files.items():
        for line, doc, sec in citations(text):
            if doc not in cache:
                cache[doc] = headings(doc)
            if cache[doc] is None:
                bad.append(f"{rel}:{line}: {doc} does not exist")
            elif sec not in cache[doc]:
                bad.append(f"{rel}:{line}: {doc} has no heading §{sec}")
    assert not bad, "\n".join(bad[:40])


def test_mentioned_docs_exist_and_are_indexed(files: dict[str, str]) -> None:
    mentioned = {m.group(1) for rel, text in files.items() if rel not in EXEMPT
                 for m in DOC_MENTION.finditer(text) if not foreign(text, m.start())}
    missing = sorted(doc for doc in mentioned if not (REPO / doc).is_file())
    assert not missing, f"cited but absent: {missing}"
    index = _read("docs/README.md") or ""
    unlisted = sorted(p.name for p in (REPO / "docs").glob("*.md") if p.name != "README.md" and p.name not in index)
    assert not unlisted, f"docs/README.md does not list {unlisted}"


# The checks above must be able to fail: the patterns themselves.
@pytest.mark.parametrize("text, flagged", [
    ("see hipose.md §4.3", True),
    ("(`bop_protocol.md` §5.2)", True),
    ("bop_protocol §10.2: sort", True),
    ("details in environment.md", True),
    ("read ../shared/specs/hipose.md", True),
    ("copied from shared/specs/x.txt", True),
    ("kept (spec §9.2)", True),
    ("as in the spec's measurement", True),
    ("see docs/method.md §4.3 and docs/install.md §5", False),
    ("tests/fixtures/specs/hipose_checkpoint_keys_convnext_base.txt", False),
    ("HiPose paper §3.2 and /shared/datasets", False),
])
def test_outside_pattern(text: str, flagged: bool) -> None:
    assert bool(outside_references("hipose_bop/x.py", text)) is flagged


def test_paper_folder_allowed_only_where_stated() -> None:
    text = "reads ../shared/paper/hipose_cvpr2024.tex"
    assert not outside_references("tests/tables/test_transcription.py", text)
    assert not outside_references("tests/fixtures/oracle/bop19/PROVENANCE.md", text)
    assert outside_references("hipose_bop/tables/transcription.py", text)
    assert outside_references("tests/fixtures/ORIGIN.md", "see hipose.md §9.5")


def test_citation_parser_expands_lists_and_ranges() -> None:
    text = "x (`docs/method.md` §9.1-9.4, §17.5 / §6)\ny docs/bop_rules.md §2, pitfall 4"
    assert citations(text) == [(1, "docs/method.md", "9.1"), (1, "docs/method.md", "9.4"),
                               (1, "docs/method.md", "17.5"), (1, "docs/method.md", "6"),
                               (2, "docs/bop_rules.md", "2")]
    assert citations("bop_toolkit ``docs/bop_datasets_format.md`` §3") == []
    assert "4.3" in (headings("docs/method.md") or set())
    assert "17.15" in (headings("docs/method.md") or set())

