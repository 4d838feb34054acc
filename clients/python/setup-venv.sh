#!/usr/bin/env bash
# The virtual environment the Python clients run in: iceoryx2's official Python binding at the
# version of the iceoryx2 crate the pipeline links (from Cargo.lock), from PyPI.
#
#   clients/python/setup-venv.sh [VENV]     (default: target/python-clients)
#
# Exits 0 at once when VENV already has that version; non-zero, saying why, when it cannot
# make one.
set -euo pipefail
cd "$(dirname "$0")/../.."
venv="${1:-target/python-clients}"
version=$(awk '/^name = "iceoryx2"$/ { getline; gsub(/version = |"/, ""); print; exit }' Cargo.lock)
if [ -z "$version" ]; then
    echo "setup-venv: no iceoryx2 package in Cargo.lock" >&2
    exit 1
fi
installed=$("$venv/bin/python" -m pip show iceoryx2 2>/dev/null || true)
if grep -qx "Version: $version" <<<"$installed"; then
    exit 0
fi
if ! python3 -m venv "$venv"; then
    echo "setup-venv: python3 -m venv $venv failed: install Python 3 with its venv module" >&2
    exit 1
fi
if ! "$venv/bin/python" -m pip install --quiet --disable-pip-version-check "iceoryx2==$version"; then
    echo "setup-venv: cannot install iceoryx2==$version (the version the pipeline links) from PyPI into $venv" >&2
    exit 1
fi
echo "setup-venv: $venv has iceoryx2 $version"
