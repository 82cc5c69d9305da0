#!/usr/bin/env bash
# Set up the environment from the lock file and run the main job on the built-in generated clip.
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/uv.sh
uv run --locked footcontact demo "$@"
