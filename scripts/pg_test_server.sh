#!/usr/bin/env bash
# A throwaway PostgreSQL server for tests: loopback only, data in a temporary folder.
#
#   scripts/pg_test_server.sh start [DIR]   start (or restart) a server; prints, eval-able:
#                                             PGTEST_DIR=...   SAFECLI_TEST_PG_URL=...
#   scripts/pg_test_server.sh stop DIR      fast shutdown (the data stays, `start DIR` resumes)
#   scripts/pg_test_server.sh kill DIR      immediate shutdown (like a crash)
#   scripts/pg_test_server.sh destroy DIR   stop and delete the folder
#   scripts/pg_test_server.sh available     exit 0 when the server binaries are installed
#
# The server runs as the `postgres` system user when this script runs as root (PostgreSQL
# refuses to run as root). The superuser `postgres` gets the password $PGTEST_PASSWORD
# (default "secretpw") for TCP logins, so the password-masking tests see a real password.
# Missing binaries are installed with apt-get unless PGTEST_NO_INSTALL=1.
set -euo pipefail

PASSWORD="${PGTEST_PASSWORD:-secretpw}"
DBNAME="${PGTEST_DBNAME:-safecli_test}"

find_bindir() {
    local d
    for d in "${PGTEST_BINDIR:-}" /usr/lib/postgresql/15/bin; do
        if [[ -n "$d" && -x "$d/initdb" && -x "$d/pg_ctl" ]]; then echo "$d"; return 0; fi
    done
    # Any other installed major version, newest first.
    for d in $(ls -d /usr/lib/postgresql/*/bin 2>/dev/null | sort -V -r); do
        if [[ -x "$d/initdb" && -x "$d/pg_ctl" ]]; then echo "$d"; return 0; fi
    done
    return 1
}

ensure_installed() {
    if find_bindir >/dev/null; then return 0; fi
    if [[ "${PGTEST_NO_INSTALL:-0}" == 1 ]]; then
        echo "pg_test_server: PostgreSQL binaries not found" >&2; return 1
    fi
    echo "pg_test_server: installing postgresql with apt-get" >&2
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq >&2
    apt-get install -y -qq postgresql >&2
    find_bindir >/dev/null
}

# Run a command as the server's owner.
as_owner() {
    if [[ "$(id -u)" == 0 ]]; then
        runuser -u postgres -- "$@"
    else
        "$@"
    fi
}

free_port() {
    local py
    py="$(command -v python3 || command -v python)"
    "$py" -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])'
}

cmd_start() {
    ensure_installed
    local bindir dir port
    bindir="$(find_bindir)"
    dir="${1:-}"
    if [[ -z "$dir" ]]; then
        dir="$(mktemp -d /tmp/safecli-pg.XXXXXX)"
    fi
    mkdir -p "$dir"
    chmod 755 "$dir"
    if [[ "$(id -u)" == 0 ]]; then chown postgres: "$dir"; fi
    if [[ ! -f "$dir/data/PG_VERSION" ]]; then
        port="${PGTEST_PORT:-$(free_port)}"
        echo "$port" >"$dir/port"
        printf '%s\n' "$PASSWORD" >"$dir/pwfile"
        if [[ "$(id -u)" == 0 ]]; then chown postgres: "$dir/port" "$dir/pwfile"; fi
        chmod 600 "$dir/pwfile"
        as_owner "$bindir/initdb" -D "$dir/data" -U postgres --pwfile="$dir/pwfile" \
            --auth-local=trust --auth-host=scram-sha-256 -E UTF8 --no-sync >"$dir/initdb.log" 2>&1 \
            || { cat "$dir/initdb.log" >&2; return 1; }
        rm -f "$dir/pwfile"
        cat >>"$dir/data/postgresql.conf" <<EOF
listen_addresses = '127.0.0.1'
port = $port
unix_socket_directories = '$dir'
max_connections = 200
shared_buffers = 32MB
fsync = off
full_page_writes = off
log_min_messages = warning
EOF
    fi
    port="$(cat "$dir/port")"
    if ! as_owner "$bindir/pg_ctl" -D "$dir/data" status >/dev/null 2>&1; then
        as_owner "$bindir/pg_ctl" -D "$dir/data" -l "$dir/server.log" -w -t 60 start >/dev/null \
            || { tail -20 "$dir/server.log" >&2; return 1; }
    fi
    # The test database (idempotent): over the local socket, where the owner needs no password.
    if ! as_owner "$bindir/psql" -h "$dir" -p "$port" -U postgres -d postgres -tAc \
        "SELECT 1 FROM pg_database WHERE datname = '$DBNAME'" | grep -q 1; then
        as_owner "$bindir/createdb" -h "$dir" -p "$port" -U postgres "$DBNAME"
    fi
    echo "PGTEST_DIR=$dir"
    echo "SAFECLI_TEST_PG_URL=postgresql+psycopg://postgres:$PASSWORD@127.0.0.1:$port/$DBNAME"
}

cmd_stop() {
    local dir="${1:?usage: stop DIR}" mode="${2:-fast}" bindir
    bindir="$(find_bindir)"
    if [[ -f "$dir/data/postmaster.pid" ]]; then
        as_owner "$bindir/pg_ctl" -D "$dir/data" -m "$mode" -w -t 60 stop >/dev/null
    fi
}

cmd_destroy() {
    local dir="${1:?usage: destroy DIR}"
    cmd_stop "$dir" immediate || true
    rm -rf "$dir"
}

case "${1:-}" in
    start) shift; cmd_start "$@" ;;
    stop) shift; cmd_stop "${1:-}" fast ;;
    kill) shift; cmd_stop "${1:-}" immediate ;;
    destroy) shift; cmd_destroy "$@" ;;
    available) PGTEST_NO_INSTALL=1 ensure_installed 2>/dev/null ;;
    *) sed -n '2,14p' "$0" >&2; exit 2 ;;
esac
