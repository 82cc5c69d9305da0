#!/usr/bin/env bash
# The environments tests/test_extension_install.py installs the extension into: bpy with only what
# its own wheel needs (numpy, requests, ...) plus pytest, and nothing the extension bundles (no
# Pinocchio, OSQP or SciPy), like a stock Blender. One per Blender version the extension supports.
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/uv.sh
UV_PROJECT_ENVIRONMENT=.venv-bare uv sync --locked --no-install-project --only-group blender50 --only-group dev
UV_PROJECT_ENVIRONMENT=.venv-bare-blender42 uv sync --locked --no-install-project --only-group blender42 --only-group dev
