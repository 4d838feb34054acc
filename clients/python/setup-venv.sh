#!/usr/bin/env bash
# The virtual environment the Python clients run in, from PyPI: iceoryx2's official Python
# binding and Zenoh's (eclipse-zenoh), each at the version of the crate the pipeline links
# (from Cargo.lock).
#
#   clients/python/setup-venv.sh [VENV]     (default: target/python-clients)
#
# Exits 0 at once when VENV already has those versions; non-zero, saying why, when it cannot
# make one.
set -euo pipefail
cd "$(dirname "$0")/../.."
venv="${1:-target/python-clients}"

# The version Cargo.lock gives the crate named $1.
locked() {
    awk -v name="name = \"$1\"" '$0 == name { getline; gsub(/version = |"/, ""); print; exit }' Cargo.lock
}

# Python package, and the crate whose version it must have.
packages=("iceoryx2 iceoryx2" "eclipse-zenoh zenoh")
wanted=()
for pair in "${packages[@]}"; do
    read -r package crate <<<"$pair"
    version=$(locked "$crate")
    if [ -z "$version" ]; then
        echo "setup-venv: no $crate package in Cargo.lock" >&2
        exit 1
    fi
    installed=$("$venv/bin/python" -m pip show "$package" 2>/dev/null || true)
    if ! grep -qx "Version: $version" <<<"$installed"; then
        wanted+=("$package==$version")
    fi
done
if [ ${#wanted[@]} -eq 0 ]; then
    exit 0
fi
if [ ! -x "$venv/bin/python" ] && ! python3 -m venv "$venv"; then
    echo "setup-venv: python3 -m venv $venv failed: install Python 3 with its venv module" >&2
    exit 1
fi
if ! "$venv/bin/python" -m pip install --quiet --disable-pip-version-check "${wanted[@]}"; then
    echo "setup-venv: cannot install ${wanted[*]} (the versions the pipeline links) from PyPI into $venv" >&2
    exit 1
fi
echo "setup-venv: $venv has ${wanted[*]}"
