# Sourced by the scripts: a pinned uv, installed with pip when missing, called through Python so
# that no PATH or pyenv shim set-up is needed.
UV_VERSION=0.13.15
if ! python3.11 -m uv --version 2>/dev/null | grep -q "^uv $UV_VERSION"; then
    python3.11 -m pip install --quiet --disable-pip-version-check "uv==$UV_VERSION"
fi
uv() { python3.11 -m uv "$@"; }
