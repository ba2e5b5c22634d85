# Shared by the scripts: start the release server on a free loopback port.
# start [serve flags...]: sets $server (pid) and $addr (host:port). SERVER_WRAP prefixes the
# command (e.g. `taskset -c 0`: it execs, so the pid is the server's); MAGTENSOR_BIN names
# another build's binary.
start() {
  log=$(mktemp)
  ${SERVER_WRAP:-} env ${SERVER_ENV:-X=1} "${MAGTENSOR_BIN:-./target/release/magtensor}" serve --listen 127.0.0.1:0 --log-format json --log warn,magtensor=info "$@" >"$log" 2>&1 &
  server=$!
  for _ in $(seq 1 100); do
    addr=$(grep -o '"addr":"[0-9.:]*"' "$log" | head -n1 | cut -d'"' -f4 || true)
    [ -n "$addr" ] && return 0
    sleep 0.1
  done
  echo "server did not start" >&2
  cat "$log" >&2
  exit 1
}
