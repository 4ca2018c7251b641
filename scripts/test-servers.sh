#!/usr/bin/env bash
# Installs the servers the tests start (tests/api/servers_support.py) when they are
# missing: redis-server and PostgreSQL, from their Debian packages. Run by `make test`.
set -euo pipefail

missing=()
command -v redis-server >/dev/null 2>&1 || missing+=(redis-server)
if ! compgen -G "/usr/lib/postgresql/*/bin/initdb" >/dev/null \
    && ! command -v initdb >/dev/null 2>&1; then
    missing+=(postgresql)
fi
[ "${#missing[@]}" -eq 0 ] && exit 0

if ! command -v apt-get >/dev/null 2>&1; then
    echo "the tests need ${missing[*]}: install them with this system's package manager" >&2
    exit 1
fi
sudo=()
if [ "$(id -u)" -ne 0 ]; then
    command -v sudo >/dev/null 2>&1 || {
        echo "the tests need ${missing[*]}: run 'apt-get install -y ${missing[*]}' as root" >&2
        exit 1
    }
    sudo=(sudo)
fi
echo "installing ${missing[*]} for the tests"
export DEBIAN_FRONTEND=noninteractive
"${sudo[@]}" apt-get update -q
# the packages' own services are not needed (the tests start their own servers)
"${sudo[@]}" apt-get install -y -q --no-install-recommends "${missing[@]}"
