#!/usr/bin/env bash
# Rewrite constraints.txt, the versions `make install` pins (docs/install.md §2.1): resolve the version
# ranges of pyproject.toml afresh in a new virtual environment (scripts/setup_env.sh with CONSTRAINTS=
# empty, so PyOpenGL keeps its deliberate pin) and write that environment's `pip freeze`.
# Usage: scripts/refresh_constraints.sh [--from VENV]   (`make lock`; LOCK_OUT=FILE writes FILE instead)
#   --from VENV   freeze an existing environment instead of building one (e.g. the .venv the suite just
#                 passed in); nothing is installed.
# Run the test suite with the new pins before committing them (`make test`; the install stamp depends
# on constraints.txt, so it reinstalls first).
set -euo pipefail
REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
OUT="${LOCK_OUT:-$REPO/constraints.txt}"  # LOCK_OUT: write elsewhere (a dry run)
PYTHON="${PYTHON:-python3}"

work="" tmp=""
cleanup() { rm -rf ${work:+"$work"} ${tmp:+"$tmp"}; }
trap cleanup EXIT
if [ "${1:-}" = "--from" ]; then
  venv="${2:?--from needs a virtual environment folder}"
else
  work="$(mktemp -d)"
  venv="$work/venv"
  echo "lock: resolving the ranges of pyproject.toml in a fresh environment ($venv)"
  PYTHON="$PYTHON" CONSTRAINTS="" bash "$REPO/scripts/setup_env.sh" "$venv"
fi

freeze="$("$venv/bin/python" -m pip freeze --exclude-editable)"
# The install must stay reproducible from this file alone: no local paths, VCS URLs or editables.
if grep -v -E '^[A-Za-z0-9._-]+==[^ ]+$' <<<"$freeze" | grep -q .; then
  echo "lock: error: $venv holds packages that are not plain name==version pins:" >&2
  grep -v -E '^[A-Za-z0-9._-]+==[^ ]+$' <<<"$freeze" >&2
  exit 1
fi
if ! grep -qx 'PyOpenGL==3.1.10' <<<"$freeze"; then
  echo "lock: error: $venv does not have PyOpenGL==3.1.10 (docs/install.md §5.2); not writing $OUT" >&2
  exit 1
fi
python_facts="$("$venv/bin/python" -c 'import platform, sys; print("%d.%d (%s %s, %s %s)" % (*sys.version_info[:2],
platform.python_implementation(), platform.python_version(), platform.system(), platform.machine()))')"

tmp="$(mktemp "$OUT.XXXXXX")"
{
  echo "# Exact versions of every package the test suite passed with: the pip constraints file of"
  echo "# scripts/setup_env.sh (\`make install\`). Written by scripts/refresh_constraints.sh (\`make lock\`),"
  echo "# not by hand; docs/install.md §2.1."
  echo "# python: $python_facts"
  echo "# PyOpenGL==3.1.10 overrides pyrender's PyOpenGL==3.1.0 pin on purpose: setup_env.sh installs it in a"
  echo "# second pip call (docs/install.md §5.2)."
  echo "$freeze"
} >"$tmp"
chmod 0644 "$tmp"  # mktemp made it private
mv "$tmp" "$OUT"
echo "lock: wrote $OUT ($(grep -vc '^#' "$OUT") packages)"
