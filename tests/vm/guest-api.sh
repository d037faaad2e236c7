# The guest scripts' client of the daemon's control API (sourced from /guest/api.sh, which
# tests/vm/run.sh stages beside every guest script): its token and one HTTP request over busybox nc.
# shellcheck shell=sh

# The daemon's API token (docs/security.md): its 0600 file in the first per-user directory that
# has it, as the CLI looks for it (bench::token); empty before the daemon has written it.
api_token() {
    uid="$(id -u)"
    f="api-${API%:*}-${API#*:}.token"
    for d in ${XDG_RUNTIME_DIR:+"$XDG_RUNTIME_DIR/spoolbench"} "/run/user/$uid/spoolbench" "/tmp/spoolbench-$uid"; do
        if [ -f "$d/$f" ]; then
            cat "$d/$f"
            return 0
        fi
    done
}

# http METHOD PATH [JSON]: the response body on stdout; status 0 for a 2xx answer. busybox nc,
# not wget: the static busybox's wget looks up the "http" service through glibc's NSS, which a
# static binary cannot load (it segfaults in the guest). nc's stdin stays open (a FIFO held by
# fd 3) until the daemon has answered and closed: on EOF nc half-closes the socket, and the
# daemon's HTTP server drops a connection whose client half-closed before it answered.
http() {
    req_body="${3:-}"
    fifo="/tmp/.http.$$.fifo"
    rm -f "$fifo" /tmp/.http.resp
    mkfifo "$fifo"
    timeout 15 nc "${API%:*}" "${API#*:}" <"$fifo" >/tmp/.http.resp &
    nc_pid=$!
    exec 3>"$fifo"
    printf '%s %s HTTP/1.1\r\nHost: %s\r\nAuthorization: Bearer %s\r\nConnection: close\r\nContent-Type: application/json\r\nContent-Length: %d\r\n\r\n%s' \
        "$1" "$2" "$API" "$(api_token)" "${#req_body}" "$req_body" >&3
    nc_rc=0
    wait "$nc_pid" || nc_rc=$?
    exec 3>&-
    rm -f "$fifo"
    [ "$nc_rc" -eq 0 ] || return 1
    code="$(head -n 1 /tmp/.http.resp | cut -d' ' -f2)"
    sed '1,/^\r$/d' /tmp/.http.resp
    echo
    case "$code" in 2??) return 0 ;; *) return 1 ;; esac
}
http_get() { http GET "$1"; }
