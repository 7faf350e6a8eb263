#!/usr/bin/env bash
# Set up everything hipose-bop needs on a fresh Debian machine: the system libraries for headless
# EGL rendering (installed only when running as root and missing) and a virtual environment with
# the package and its dependencies at the versions of constraints.txt (docs/install.md §2.1).
# Usage: scripts/setup_env.sh [VENV_DIR]
#   PYTHON=python3.11      interpreter the virtual environment is made with (default python3)
#   CONSTRAINTS=FILE       pip constraints file (default: constraints.txt of this repository);
#   CONSTRAINTS=           empty: the version ranges of pyproject.toml only (what `make lock` resolves)
set -euo pipefail
VENV="${1:-.venv}"
PYTHON="${PYTHON:-python3}"
REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
CONSTRAINTS="${CONSTRAINTS-$REPO/constraints.txt}"
# The one deliberate override of a dependency's pin (docs/install.md §5.2); constraints.txt must agree.
PYOPENGL_PIN="PyOpenGL==3.1.10"

# libusb: open3d imports it at load time; the EGL set: headless rendering (docs/install.md §5).
apt_packages=(libegl1 libegl-mesa0 libgl1-mesa-dri libgl1 libgbm1 libusb-1.0-0)
missing=()
if command -v dpkg-query >/dev/null 2>&1; then
  for pkg in "${apt_packages[@]}"; do
    dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" || missing+=("$pkg")
  done
fi
if [ "${#missing[@]}" -gt 0 ]; then
  if [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null 2>&1; then
    echo "setup: installing system packages: ${missing[*]}"
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${missing[@]}"
  else
    echo "setup: warning: missing system packages ${missing[*]} (not root: install them for headless rendering)" >&2
  fi
fi

if [ ! -x "$VENV/bin/python" ]; then
  echo "setup: creating virtual environment $VENV"
  "$PYTHON" -m venv "$VENV"
fi
"$VENV/bin/python" -m pip install -q --upgrade pip

# The constraints pin every package to the version the test suite passed with. They were resolved for
# one Python minor version (their "# python:" line); another one may lack those wheels, so it gets the
# ranges of pyproject.toml instead, with a warning. PyOpenGL's pin is left out of the main install
# (pyrender's own pin 3.1.0 would make it unsatisfiable) and applied by the second pip call below.
pip_constraints=()
if [ -n "$CONSTRAINTS" ]; then
  if [ ! -f "$CONSTRAINTS" ]; then
    echo "setup: error: constraints file $CONSTRAINTS not found (CONSTRAINTS= installs from the ranges of pyproject.toml)" >&2
    exit 1
  fi
  locked_python="$(sed -n 's/^# python: \([0-9][0-9.]*\).*/\1/p' "$CONSTRAINTS" | head -n 1)"
  venv_python="$("$VENV/bin/python" -c 'import sys; print("%d.%d" % sys.version_info[:2])')"
  locked_opengl="$(grep -i '^pyopengl==' "$CONSTRAINTS" || true)"
  if [ -n "$locked_opengl" ] && [ "${locked_opengl,,}" != "${PYOPENGL_PIN,,}" ]; then
    echo "setup: error: $CONSTRAINTS pins $locked_opengl but this script installs $PYOPENGL_PIN (docs/install.md §5.2)" >&2
    exit 1
  fi
  if [ -n "$locked_python" ] && [ "$locked_python" != "$venv_python" ]; then
    echo "setup: warning: $CONSTRAINTS was resolved for Python $locked_python, $VENV has Python $venv_python:" \
      "installing from the version ranges of pyproject.toml (PYTHON=python$locked_python gives the tested versions)" >&2
  else
    main_constraints="$(mktemp)"
    trap 'rm -f "$main_constraints"' EXIT
    grep -iv '^pyopengl==' "$CONSTRAINTS" >"$main_constraints"
    pip_constraints=(-c "$main_constraints")
    echo "setup: versions pinned by $CONSTRAINTS"
  fi
fi

echo "setup: installing hipose-bop and its dependencies into $VENV (first time: a few minutes)"
# setuptools warns on every editable install that a folder named like the package may shadow it (it
# is the package itself here); the message filter drops only that notice, in pip's build subprocess too.
PYTHONWARNINGS="ignore:Editable installation" "$VENV/bin/python" -m pip install -q \
  ${pip_constraints[@]+"${pip_constraints[@]}"} -e "$REPO[dev]"
# pyrender pins PyOpenGL 3.1.0; 3.1.10 is the version every check of docs/install.md §5 passed with
# (EGL and OSMesa); a newer one breaks the renderer's glClipControl path. It must be a separate pip call,
# or the resolver backtracks pyrender.
# pip then reports the deliberate conflict with pyrender's pin as an "ERROR:" although the install
# succeeded; say what it is in one line instead.
"$VENV/bin/python" -m pip install -q "$PYOPENGL_PIN" 2>&1 \
  | grep -v -e "pyrender .* requires" -e "dependency resolver does not currently take into account" || true
echo "setup: $PYOPENGL_PIN installed over pyrender's pin 3.1.0 on purpose (docs/install.md §5)"
echo "setup: done"
