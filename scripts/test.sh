#!/usr/bin/env bash
# Set up every environment from the lock file and run the whole test suite.
# Needs only python3.11 with pip on the machine. Exit status: 0 all passed, non-zero otherwise.
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/uv.sh

# Main environment: Blender 5.0 (bpy 5.0.1), Pinocchio, OSQP, scipy, pytest, ruff.
uv sync --locked
# Blender 4.2 LTS, for the legacy (pre-slot) action API.
UV_PROJECT_ENVIRONMENT=.venv-blender42 uv sync --locked --no-default-groups --group dev --group blender42

uv run --locked ruff check .
uv run --locked ruff format --check .

run_pytest() {
    # pytest exits 5 when it collected no test: that is a broken suite, not a pass.
    local status=0
    "$@" || status=$?
    if [ "$status" -eq 5 ]; then
        echo "error: pytest collected no tests: $*" >&2
        return 1
    fi
    return "$status"
}

run_pytest uv run --locked pytest
run_pytest env UV_PROJECT_ENVIRONMENT=.venv-blender42 \
    uv run --locked --no-default-groups --group dev --group blender42 pytest -m blender_api
