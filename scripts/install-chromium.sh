#!/bin/sh
# Installs Debian's chromium (the browser tests drive /usr/bin/chromium headless) when
# it is missing. Called by `make test`; a no-op when the browser is there.
set -eu
CHROMIUM="${CGAHAND_CHROMIUM:-/usr/bin/chromium}"
if [ -x "$CHROMIUM" ]; then
    exit 0
fi
if ! command -v apt-get >/dev/null 2>&1; then
    echo "chromium: $CHROMIUM is missing and apt-get is not available;" \
         "install chromium (e.g. 'apt-get install -y chromium') for the browser tests" >&2
    exit 0
fi
SUDO=""
if [ "$(id -u)" != 0 ]; then
    if command -v sudo >/dev/null 2>&1; then
        SUDO="sudo"
    else
        echo "chromium: $CHROMIUM is missing and installing it needs root;" \
             "run 'apt-get install -y chromium' as root for the browser tests" >&2
        exit 0
    fi
fi
echo "chromium: installing Debian's chromium for the browser tests"
$SUDO apt-get update -qq
DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends chromium
