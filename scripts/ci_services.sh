#!/usr/bin/env bash
# Services the test suite needs in CI: a real PostgreSQL server on loopback.
#
#   url="$(scripts/ci_services.sh start)"   install postgresql (apt) if missing, start a
#                                           throwaway server, print its URL (what .ci/run
#                                           exports as SAFECLI_TEST_PG_URL)
#   source scripts/ci_services.sh start     the same, exporting SAFECLI_TEST_PG_URL and
#                                           PGTEST_DIR into the calling shell instead
#   scripts/ci_services.sh stop [DIR]       stop that server and delete its data
#
# The server's folder is remembered in a small state file outside the repository (one per
# checkout and user), so `stop` needs no argument. The Python side (psycopg, ray) comes from
# the project's extras: pip install -e ".[dev,postgres,ray]". Tests that need a service skip
# when it is absent, so run this before the tests.

_ci_here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
_ci_state="${TMPDIR:-/tmp}/safecli-ci-services-$(id -u)-$(printf '%s' "$_ci_here" | cksum | cut -d' ' -f1).dir"

_ci_start() {
    local out line url="" dir=""
    out="$(bash "$_ci_here/pg_test_server.sh" start)" || return 1
    for line in $out; do
        case "$line" in
            SAFECLI_TEST_PG_URL=*) url="${line#*=}" ;;
            PGTEST_DIR=*) dir="${line#*=}" ;;
        esac
    done
    [[ -n "$url" && -n "$dir" ]] || { echo "ci_services: no URL from pg_test_server.sh" >&2; return 1; }
    printf '%s\n' "$dir" >"$_ci_state"
    echo "ci_services: PostgreSQL up at ${url##*@}" >&2
    if [[ "$_ci_sourced" == 1 ]]; then
        export SAFECLI_TEST_PG_URL="$url" PGTEST_DIR="$dir"
    else
        printf '%s\n' "$url"
    fi
}

_ci_stop() {
    local dir="${1:-${PGTEST_DIR:-}}"
    if [[ -z "$dir" && -f "$_ci_state" ]]; then dir="$(cat "$_ci_state")"; fi
    if [[ -z "$dir" ]]; then
        echo "ci_services: no server to stop (pass its folder, or set PGTEST_DIR)" >&2
        return 1
    fi
    bash "$_ci_here/pg_test_server.sh" destroy "$dir"
    rm -f "$_ci_state"
}

if [[ "${BASH_SOURCE[0]}" != "$0" ]]; then _ci_sourced=1; else _ci_sourced=0; fi

case "${1:-start}" in
    start) _ci_start ;;
    stop) shift; _ci_stop "$@" ;;
    *) echo "usage: ci_services.sh start|stop [DIR]" >&2; false ;;
esac
