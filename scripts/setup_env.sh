#!/usr/bin/env bash
# Set up everything hipose-bop needs on a fresh Debian machine: the system libraries for headless
# EGL rendering (installed only when running as root and missing) and a virtual environment with
# the package and its dependencies. Usage: scripts/setup_env.sh [VENV_DIR]
set -euo pipefail
VENV="${1:-.venv}"
PYTHON="${PYTHON:-python3}"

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
echo "setup: installing hipose-bop and its dependencies into $VENV (first time: a few minutes)"
# setuptools warns on every editable install that a folder named like the package may shadow it (it
# is the package itself here); the message filter drops only that notice, in pip's build subprocess too.
PYTHONWARNINGS="ignore:Editable installation" "$VENV/bin/python" -m pip install -q -e ".[dev]"
# pyrender pins PyOpenGL 3.1.0; 3.1.10 is the version every check of docs/install.md §5 passed with
# (EGL and OSMesa). It must be a separate pip call, or the resolver backtracks pyrender.
# pip then reports the deliberate conflict with pyrender's pin as an "ERROR:" although the install
# succeeded; say what it is in one line instead.
"$VENV/bin/python" -m pip install -q "PyOpenGL==3.1.10" 2>&1 \
  | grep -v -e "pyrender .* requires" -e "dependency resolver does not currently take into account" || true
echo "setup: PyOpenGL 3.1.10 installed over pyrender's pin 3.1.0 on purpose (docs/install.md §5)"
echo "setup: done"
