#!/usr/bin/env bash
# shoal's test command: install shoal with its test extras, make sure the browser
# for the report test is there, then run ruff and the whole test suite.
#
#   ./scripts/test.sh                  everything (extra arguments go to pytest)
#   ./scripts/test.sh --check-browser  only find or install the browser, then stop
#
# The report test renders report.html in Debian's chromium, driven by Playwright.
# This script installs chromium with apt-get when it is missing, as root or
# through a sudo that needs no password. If it cannot, it stops and says how to
# install it. It never skips the browser test: it sets SHOAL_REQUIRE_BROWSER=1,
# so the test fails, rather than skips, without a browser.
set -euo pipefail
cd "$(dirname "$0")/.."

find_browser() {
    command -v chromium 2>/dev/null || command -v chromium-browser 2>/dev/null || true
}

install_browser() {
    local sudo=""
    command -v apt-get >/dev/null 2>&1 || return 1
    if [ "$(id -u)" != 0 ]; then
        # -n: never wait for a password prompt; fail instead.
        command -v sudo >/dev/null 2>&1 && sudo -n true 2>/dev/null || return 1
        sudo="sudo -n"
    fi
    echo "installing chromium for the report test (apt-get install chromium)..." >&2
    { $sudo apt-get update -qq \
        && DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq chromium; } >/dev/null 2>&1
}

ensure_browser() {
    if [ -n "$(find_browser)" ]; then
        return 0
    fi
    install_browser || true
    if [ -z "$(find_browser)" ]; then
        cat >&2 <<'EOF'
error: the report test needs a Chromium browser, and none was found or could be installed.
  shoal's tests render report.html in Chromium (`chromium` or `chromium-browser` on PATH).
  On Debian or Ubuntu, install it as root:  apt-get install chromium
  (this script does so itself when it runs as root or with a sudo that needs no password).
  Elsewhere, install Chromium so that `chromium` is on PATH, then run this command again.
EOF
        exit 3
    fi
}

ensure_browser
if [ "${1:-}" = "--check-browser" ]; then
    echo "chromium: $(find_browser)"
    exit 0
fi

python -m pip install --quiet --disable-pip-version-check -e ".[test]"
ruff check .
ruff format --check .
SHOAL_REQUIRE_BROWSER=1 python -m pytest -q -p no:cacheprovider "$@"
