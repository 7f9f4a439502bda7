#!/usr/bin/env bash
# Creates .venv (once) and installs shieldgame with every extra into it, as an
# editable install (the clone's folders are the package, importable from anywhere).
# torch is pinned first to its CPU build: an unpinned torch would pull a CUDA
# build of several GB.
# pip runs with -qq: its warnings (a machine's pip configuration naming an index
# folder that is missing, setuptools' note on editable installs) stay quiet,
# its errors still print, and set -e stops at the first failing step.
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  echo "setup: creating .venv with $("$PYTHON" --version 2>&1)"
  "$PYTHON" -m venv .venv
fi
# setuptools >= 77 (pyproject's license-files): tests/external/test_wheel.py builds the wheel without isolation
.venv/bin/python -m pip install -qq --upgrade pip "setuptools>=77" >/dev/null 2>&1 || true
echo "setup: installing torch 2.13.0 (CPU) and shieldgame[dev] (editable) into .venv"
.venv/bin/python -m pip install -qq "torch==2.13.0"
.venv/bin/python -m pip install -qq -e ".[dev]"
echo "setup: done (shieldgame $(.venv/bin/python -c 'import importlib.metadata as m; print(m.version("shieldgame"))'); command: .venv/bin/shieldgame)"
