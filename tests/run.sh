#!/usr/bin/env bash
# Installs everything the test suite needs on a fresh Debian machine and runs it:
# a venv with the project and its test extras, Debian's chromium for the browser tests (when
# missing), then ruff, mypy and pytest. pytest runs in a private network namespace
# (tests/netns.sh) so that DDS and LSL discovery, which multicast, never leave this machine,
# on one pytest-xdist worker per core; the realtime tests all go to one of them, one after
# another (tests/conftest.py).
# Exits non-zero if anything fails or no test ran.
set -euo pipefail
cd "$(dirname "$0")/.."

if [ ! -x .venv/bin/python ]; then
    python3 -m venv .venv
fi
.venv/bin/python -m pip install -q --disable-pip-version-check -e '.[test]'

if [ ! -x /usr/bin/chromium ]; then
    echo "tests/run.sh: installing Debian's chromium for the browser tests" >&2
    SUDO=""
    if [ "$(id -u)" != "0" ]; then SUDO="sudo"; fi
    $SUDO apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq chromium >/dev/null
fi

echo "== ruff"
.venv/bin/ruff check .
.venv/bin/ruff format --check .
echo "== mypy"
.venv/bin/mypy
echo "== pytest (in a private network namespace: only lo, multicast routed to it)"
set +e
bash tests/netns.sh .venv/bin/python -m pytest -q -p no:cacheprovider -n auto --dist loadgroup "$@"
rc=$?
set -e
if [ "$rc" = "5" ]; then
    echo "tests/run.sh: no tests ran" >&2
    exit 1
fi
exit "$rc"
