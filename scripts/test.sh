#!/usr/bin/env bash
# Set up every environment from the lock file and run the whole test suite.
# Needs only python3.11 with pip on the machine. Exit status: 0 all passed, non-zero otherwise.
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/uv.sh

# Main environment: Blender 5.0 (bpy 5.0.1), Pinocchio, OSQP, scipy, pytest, ruff.
uv sync --locked
# Blender 4.2 LTS, for the legacy (pre-slot) action API.
UV_PROJECT_ENVIRONMENT=.venv-blender42 uv sync --locked --no-default-groups --group dev --group report --group blender42
# Blender alone (no Pinocchio, OSQP, scipy): where the built extension is installed and must bring them.
bash scripts/sync_bare_env.sh

# The bpy wheels' own WHEEL files carry a cp39 tag, so `uv run` would reinstall bpy on every call
# (and race with itself when tests start subprocesses): sync once above, then run without syncing.
export UV_NO_SYNC=1
uv run ruff check .
uv run ruff format --check .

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

run_pytest uv run pytest
run_pytest env UV_PROJECT_ENVIRONMENT=.venv-blender42 \
    uv run --no-default-groups --group dev --group report --group blender42 pytest -m blender_api
