#!/usr/bin/env bash
# Scale-out on one machine: three replicas on loopback behind HAProxy as the L7 balancer (REST
# over HTTP/1.1 and gRPC over h2c on one front port, balanced per request), mixed traffic from
# examples/loadgen (every endpoint, REST JSON and protobuf, gRPC), one replica killed with
# SIGKILL a third of the way in and started again at two thirds. Prints one JSON line: requests
# sent, failed (anything but 200 / OK), per replica answered, retried and redispatched, and
# what the restarted replica answered after it came back. Exits non-zero when a request was
# lost or a replica answered none (the restarted one: none after it came back).
#
# Two kinds of retry keep every job: HAProxy's (a connection refused or closed before any answer,
# a 503) and the client's. A SIGKILL can cut an answer that HAProxy has begun to forward; no
# balancer can send half an answer again, so the load generator, like any client of a stateless
# service, sends such a job once more (--client-retries) and the summary counts those apart.
#
# Environment: SCALE_SECONDS (default 30), CONCURRENCY (loadgen clients, default 6), WORKERS
# (job threads a replica, default 1: three replicas share two cores), RETRY_ON (HAProxy's
# retry-on list; "none" turns retries off, to see what they save), CLIENT_RETRIES (default 1;
# 0 shows the answers a kill cuts). Installs haproxy with apt
# when it is missing.
set -euo pipefail
cd "$(dirname "$0")/.."
RUN_SECONDS="${SCALE_SECONDS:-30}"
CONCURRENCY="${CONCURRENCY:-6}"
WORKERS="${WORKERS:-1}"
CLIENT_RETRIES="${CLIENT_RETRIES:-1}"
RETRY_ON="${RETRY_ON:-conn-failure empty-response junk-response response-timeout 503}"
if [ "$RETRY_ON" = none ]; then
  retry_config="retries 0"
else
  retry_config="retries 3
  option redispatch 1
  retry-on $RETRY_ON"
fi

if ! command -v haproxy >/dev/null 2>&1; then
  echo "== installing haproxy (apt)" >&2
  apt-get update -qq
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq haproxy >/dev/null
fi
cargo build --release --quiet --bin magtensor --example loadgen
BIN=./target/release/magtensor
LOADGEN=./target/release/examples/loadgen

work=$(mktemp -d /tmp/magtensor-scale.XXXXXX)
pids=()
cleanup() {
  for p in "${pids[@]}"; do kill "$p" 2>/dev/null || true; done
  wait 2>/dev/null || true
  rm -rf "$work"
}
trap cleanup EXIT

# Five free loopback ports: three replicas, the front, HAProxy's stats page.
read -r P1 P2 P3 FRONT STATS < <(python3 - <<'PY'
import socket
socks = [socket.socket() for _ in range(5)]
for s in socks:
    s.bind(("127.0.0.1", 0))
print(*[s.getsockname()[1] for s in socks])
PY
)
ports=("$P1" "$P2" "$P3")
declare -A replica_pid

wait_healthy() { # wait_healthy PORT
  for _ in $(seq 1 100); do
    "$BIN" health --addr "127.0.0.1:$1" --timeout 1 2>/dev/null && return 0
    sleep 0.1
  done
  echo "replica on $1 did not become healthy" >&2
  exit 1
}
start_replica() { # start_replica N
  local port=${ports[$(($1 - 1))]}
  "$BIN" serve --listen "127.0.0.1:$port" --workers "$WORKERS" --log-format json --log warn \
    >>"$work/replica$1.log" 2>&1 &
  replica_pid[$1]=$!
  pids+=("$!")
  wait_healthy "$port"
}
for n in 1 2 3; do start_replica "$n"; done

cat >"$work/haproxy.cfg" <<EOF
global
  maxconn 2048
  # Requests are buffered whole (option http-buffer-request) so that they can be retried:
  # the largest request of the mix is a 200-sample protobuf body of ~25 kB.
  tune.bufsize 131072

defaults
  mode http
  timeout connect 500ms
  timeout client 60s
  timeout server 60s
  timeout http-request 10s
  option http-buffer-request
  # A request whose replica refused the connection, closed it without an answer or shed it
  # (503) is sent again, to another replica. The service is stateless: every job may be redone.
  $retry_config

frontend magtensor
  # Clear text: HTTP/1.1 for REST, and the HTTP/2 preface (h2c, gRPC) is detected by itself.
  bind 127.0.0.1:$FRONT
  default_backend replicas

backend replicas
  balance roundrobin
  option httpchk GET /readyz
  http-check expect status 200
  # HTTP/2 to the replicas: REST and gRPC streams share a few connections, balanced per request.
  default-server proto h2 check inter 250ms fall 2 rise 2
  server r1 127.0.0.1:$P1
  server r2 127.0.0.1:$P2
  server r3 127.0.0.1:$P3

frontend stats
  bind 127.0.0.1:$STATS
  stats enable
  stats uri /stats
EOF
haproxy -c -q -f "$work/haproxy.cfg"
haproxy -db -f "$work/haproxy.cfg" >"$work/haproxy.log" 2>&1 &
pids+=("$!")
for _ in $(seq 1 100); do
  curl -fsS -o /dev/null "http://127.0.0.1:$FRONT/readyz" 2>/dev/null && break
  sleep 0.1
done
stats() { curl -fsS "http://127.0.0.1:$STATS/stats;csv"; }

echo "== $RUN_SECONDS s of mixed traffic, $CONCURRENCY clients, through HAProxy 127.0.0.1:$FRONT to 3 replicas" >&2
"$LOADGEN" mixed --addr "127.0.0.1:$FRONT" --seconds "$RUN_SECONDS" --concurrency "$CONCURRENCY" \
  --client-retries "$CLIENT_RETRIES" >"$work/loadgen.json" &
load=$!
third=$(python3 -c "print($RUN_SECONDS / 3)")
sleep "$third"
echo "== SIGKILL replica 2 (pid ${replica_pid[2]})" >&2
kill -KILL "${replica_pid[2]}"
wait "${replica_pid[2]}" 2>/dev/null || true
stats >"$work/stats-killed.csv"
sleep "$third"
echo "== replica 2 started again" >&2
start_replica 2
sleep 1 # HAProxy's check: rise 2 × 250 ms
stats >"$work/stats-back.csv"
wait "$load"
stats >"$work/stats-end.csv"

RETRY_ON_SHOWN="$RETRY_ON" python3 - "$work" <<'PY'
import csv, json, os, sys
work = sys.argv[1]
def servers(name):
    lines = open(f"{work}/{name}").read().splitlines()
    rows = csv.DictReader([lines[0].lstrip("# ")] + lines[1:])
    return {r["svname"]: r for r in rows if r["pxname"] == "replicas" and r["svname"].startswith("r")}
load = json.load(open(f"{work}/loadgen.json"))
killed, back, end = servers("stats-killed.csv"), servers("stats-back.csv"), servers("stats-end.csv")
answered = lambda r: sum(int(r[f"hrsp_{c}xx"] or 0) for c in range(1, 6))
per = {
    s: {
        "answered": answered(r),
        "answered_2xx": int(r["hrsp_2xx"] or 0),
        "retries": int(r["wretr"] or 0),
        "redispatches": int(r["wredis"] or 0),
        "went_down": int(r["chkdown"] or 0),
        "status_at_end": r["status"],
    }
    for s, r in end.items()
}
per["r2"]["answered_before_kill"] = answered(killed["r2"])
per["r2"]["answered_after_restart"] = answered(end["r2"]) - answered(back["r2"])
failed = load["requests"] - load["ok"]
summary = {
    "mode": "scale-out", "seconds": load["seconds"], "concurrency": load["concurrency"],
    "replicas": 3, "retry_on": os.environ.get("RETRY_ON_SHOWN", ""), "requests": load["requests"], "requests_per_s": round(load["requests_per_s"], 1),
    "ok": load["ok"], "failed": failed, "outcomes": load["outcomes"],
    "client_retries": load["client_retries"], "retried_errors": load["retried_errors"],
    "ok_p50_ms": load["ok_p50_ms"], "ok_p99_ms": load["ok_p99_ms"], "per_replica": per,
}
print(json.dumps(summary))
problems = []
if failed:
    problems.append(f"{failed} requests lost")
for s, p in per.items():
    if p["answered"] == 0:
        problems.append(f"replica {s} answered none")
if per["r2"]["answered_after_restart"] == 0:
    problems.append("replica r2 answered none after it came back")
if problems:
    sys.exit("scale-out: " + "; ".join(problems))
PY
