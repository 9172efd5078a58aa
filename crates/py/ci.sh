#!/usr/bin/env bash
# CI of the Python bindings (crates/py): a fresh virtual environment with pinned tools from
# PyPI, the module built and installed with pip exactly as the README tells users, then
# pytest (warnings are errors, see pyproject.toml), the example script included.
#
# Needs the release `uavirs` binary for the comparisons with Rust (built if missing) and
# network access to PyPI: without it this script fails loudly, it never skips.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
repo="$(cd "$here/../.." && pwd)"
cd "$repo"

python="${PYTHON:-python3}"
venv="${UAVIRS_PY_VENV:-$repo/target/py-ci/venv}"
log() { echo "== crates/py/ci.sh: $*" >&2; }

"$python" -c 'import sys; sys.exit(sys.version_info < (3, 10))' || {
    echo "crates/py/ci.sh: needs CPython >= 3.10, $python is $("$python" --version 2>&1)" >&2
    exit 1
}

log "fresh virtual environment in $venv ($("$python" --version 2>&1))"
rm -rf "$venv"
"$python" -m venv "$venv"
# maturin's build hook runs `maturin` from PATH (no build isolation below).
export PATH="$venv/bin:$PATH"
pip=("$venv/bin/python" -m pip --disable-pip-version-check)
if ! "${pip[@]}" install --quiet --requirement "$here/requirements-ci.txt"; then
    echo "=====================================================================" >&2
    echo "FAILED: pip could not install crates/py/requirements-ci.txt from PyPI" >&2
    echo "=====================================================================" >&2
    exit 1
fi

bin="${UAVIRS_BIN:-$repo/target/release/uavirs}"
if [[ ! -x "$bin" ]]; then
    log "building $bin"
    cargo build --release -p uavirs-cli --bin uavirs
fi
export UAVIRS_BIN="$bin"

# What the README tells users, with the pinned maturin of the venv instead of an isolated one.
log "pip install ./crates/py"
"${pip[@]}" install --no-build-isolation --verbose ./crates/py > "$repo/target/py-ci/pip-install.log" 2>&1 || {
    tail -n 60 "$repo/target/py-ci/pip-install.log" >&2
    echo "FAILED: pip install ./crates/py" >&2
    exit 1
}

# The hand-written stubs of the native module against the module itself, and the package's
# annotations (from outside the source tree, so the installed package is checked).
log "stubtest + mypy"
(cd "$repo/target/py-ci" && "$venv/bin/python" -m mypy.stubtest uavirs._native \
    && "$venv/bin/python" -m mypy --ignore-missing-imports --no-incremental -p uavirs)

log "pytest"
cd "$here"
"$venv/bin/python" -m pytest -q -p no:cacheprovider tests
