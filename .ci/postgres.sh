# shellcheck shell=bash
# Start a throw-away PostgreSQL server on loopback for the distributed-tuning tests.
#
# Usage (sourced, so the URL reaches pytest):   source .ci/postgres.sh
# Exports FOLLOW_TUNE_POSTGRES_URL=postgresql+psycopg2://tuner@127.0.0.1:PORT/follow_tune
# and stops the server when the sourcing shell exits (unless that shell has its own EXIT trap:
# then call follow_tune_pg_stop yourself). Nothing is done if the variable is already set.
#
# The server binaries are found on PATH or under /usr/lib/postgresql/*/bin, else installed with
# apt-get (Debian package "postgresql"). PostgreSQL refuses to run as root, so as root initdb
# and pg_ctl run as the unprivileged user "postgres" (created by the package; otherwise a
# system user "followpg" is created). Listens on 127.0.0.1 only, on a free port, trust auth,
# fsync off (test data only). Set FOLLOW_TUNE_PG_OPTIONAL=1 to warn instead of failing when no
# server can be started (the PostgreSQL tests then skip, saying why).

follow_tune_pg_log() { echo "postgres.sh: $*" >&2; }

follow_tune_pg_bindir() {
    local d
    if command -v pg_ctl >/dev/null 2>&1 && command -v initdb >/dev/null 2>&1; then
        dirname "$(readlink -f "$(command -v pg_ctl)")"
        return 0
    fi
    for d in $(ls -d /usr/lib/postgresql/*/bin 2>/dev/null | sort -V -r); do
        if [ -x "$d/pg_ctl" ] && [ -x "$d/initdb" ]; then
            echo "$d"
            return 0
        fi
    done
    return 1
}

follow_tune_pg_install() {
    if ! command -v apt-get >/dev/null 2>&1 || [ "$(id -u)" -ne 0 ]; then
        follow_tune_pg_log "PostgreSQL is not installed and apt-get (as root) is not available"
        return 1
    fi
    follow_tune_pg_log "installing PostgreSQL with apt-get"
    DEBIAN_FRONTEND=noninteractive apt-get update -qq >/dev/null &&
        DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
            postgresql >/dev/null
}

follow_tune_pg_as() {  # run a command as the server user
    local user=$1
    shift
    if [ -z "$user" ]; then
        "$@"
    elif command -v runuser >/dev/null 2>&1; then
        runuser -u "$user" -- "$@"
    else
        su -s /bin/sh "$user" -c "$(printf '%q ' "$@")"
    fi
}

follow_tune_pg_stop() {
    if [ -n "${FOLLOW_TUNE_PG_DIR:-}" ] && [ -d "$FOLLOW_TUNE_PG_DIR/data" ]; then
        follow_tune_pg_as "${FOLLOW_TUNE_PG_USER:-}" "$FOLLOW_TUNE_PG_BIN/pg_ctl" \
            -D "$FOLLOW_TUNE_PG_DIR/data" -m fast -w stop >/dev/null 2>&1 || true
        rm -rf "$FOLLOW_TUNE_PG_DIR"
    fi
}

follow_tune_pg_start() {
    local bin user dir port
    bin=$(follow_tune_pg_bindir) || { follow_tune_pg_install && bin=$(follow_tune_pg_bindir); } ||
        return 1
    user=""
    if [ "$(id -u)" -eq 0 ]; then
        user=postgres
        if ! id "$user" >/dev/null 2>&1; then
            user=followpg
            id "$user" >/dev/null 2>&1 ||
                useradd --system --no-create-home --shell /usr/sbin/nologin "$user" || return 1
        fi
    fi
    dir=$(mktemp -d /tmp/follow-tune-pg.XXXXXX) || return 1
    [ -z "$user" ] || chown "$user" "$dir" || return 1
    port=$(python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1]); s.close()') ||
        return 1
    follow_tune_pg_as "$user" "$bin/initdb" -D "$dir/data" -U tuner -A trust --no-sync \
        -E UTF8 >"$dir/initdb.log" 2>&1 || { cat "$dir/initdb.log" >&2; return 1; }
    follow_tune_pg_as "$user" "$bin/pg_ctl" -D "$dir/data" -l "$dir/server.log" -w -t 60 \
        -o "-c listen_addresses=127.0.0.1 -p $port -c unix_socket_directories=$dir -c fsync=off -c max_connections=50" \
        start >/dev/null || { cat "$dir/server.log" >&2; return 1; }
    follow_tune_pg_as "$user" "$bin/createdb" -h 127.0.0.1 -p "$port" -U tuner follow_tune ||
        return 1
    export FOLLOW_TUNE_PG_DIR=$dir FOLLOW_TUNE_PG_USER=$user FOLLOW_TUNE_PG_BIN=$bin
    export FOLLOW_TUNE_POSTGRES_URL="postgresql+psycopg2://tuner@127.0.0.1:$port/follow_tune"
    follow_tune_pg_log "PostgreSQL $("$bin/postgres" --version | awk '{print $3}') on 127.0.0.1:$port, FOLLOW_TUNE_POSTGRES_URL=$FOLLOW_TUNE_POSTGRES_URL"
}

if [ -n "${FOLLOW_TUNE_POSTGRES_URL:-}" ]; then
    follow_tune_pg_log "using FOLLOW_TUNE_POSTGRES_URL=$FOLLOW_TUNE_POSTGRES_URL"
elif follow_tune_pg_start; then
    if [ -z "$(trap -p EXIT)" ]; then
        trap follow_tune_pg_stop EXIT
    fi
elif [ "${FOLLOW_TUNE_PG_OPTIONAL:-0}" = "1" ]; then
    follow_tune_pg_log "warning: no PostgreSQL server; the PostgreSQL tests will skip"
else
    follow_tune_pg_log "error: could not start PostgreSQL (FOLLOW_TUNE_PG_OPTIONAL=1 to go on without)"
    return 1 2>/dev/null || exit 1
fi
