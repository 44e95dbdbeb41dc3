#!/usr/bin/env bash
# Create .venv and install skylane with its extras. PyTorch first, pinned to the CPU build that lies on this kind of
# machine's disk: a plain `torch` requirement would pull a multi-GB CUDA build. Elsewhere, set SKYLANE_TORCH to the
# requirement (and PIP_INDEX_URL / PIP_EXTRA_INDEX_URL to a CPU wheel index) you want.
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON=${PYTHON:-python3}
EXTRAS=${SKYLANE_EXTRAS:-dev,docs,reference,ray,sb3,marl}
TORCH=${SKYLANE_TORCH:-torch==2.13.0}
if [ ! -x .venv/bin/python ]; then
  "$PYTHON" -m venv .venv
fi
.venv/bin/python -m pip install --quiet --upgrade pip
if ! .venv/bin/python -c "import torch" 2>/dev/null; then
  .venv/bin/python -m pip install --quiet "$TORCH" || .venv/bin/python -m pip install --quiet torch
fi
CONSTRAINTS=${SKYLANE_CONSTRAINTS-constraints.txt}  # set SKYLANE_CONSTRAINTS= (empty) for the newest versions
if [ -z "$CONSTRAINTS" ] || ! .venv/bin/python -m pip install --quiet -c "$CONSTRAINTS" -e ".[${EXTRAS}]"; then
  [ -n "$CONSTRAINTS" ] && echo "setup: the versions pinned in $CONSTRAINTS do not install here;" \
    "installing the newest ones pyproject.toml allows" >&2
  .venv/bin/python -m pip install --quiet -e ".[${EXTRAS}]"
fi
.venv/bin/python -c "import skylane, torch; print(f'skylane {skylane.__version__} ready (torch {torch.__version__})')"
