#!/usr/bin/env bash
# Load and faults, loopback only, bounded in time: a soak of mixed traffic (every endpoint, REST
# and gRPC) at capacity with RSS sampled every 5 s; an overload at 4x that concurrency with the
# rejection p99 and a normal request right after; SIGTERM with requests in flight; slow clients
# (2,000 half-sent heads and 20 trickled bodies, each opened again when cut) while normal
# traffic runs, with its p99 beside a run without them; concurrent largest targets bodies to a
# replica under the Kubernetes manifest's own limits (a memory cgroup of 512 MiB, its
# environment), every answer 200 or 503 and no OOM. JSON lines. PHASES=soak,shutdown,slow,memory
# (comma-separated) runs only those; all by default.
set -euo pipefail
cd "$(dirname "$0")/.."
SOAK_SECONDS="${SOAK_SECONDS:-60}"
OVERLOAD_SECONDS="${OVERLOAD_SECONDS:-30}"
CAPACITY="${CAPACITY:-4}"      # concurrent clients that keep both cores busy
MAX_JOBS="${MAX_JOBS:-8}"      # job slots: past them the server sheds
SLOW_SECONDS="${SLOW_SECONDS:-45}"   # the slow clients' run: past the 30 s body timeout
NORMAL_SECONDS="${NORMAL_SECONDS:-15}"
cargo build --release --quiet --bin magtensor --example loadgen --example slowclients
LOADGEN=./target/release/examples/loadgen
SLOW=./target/release/examples/slowclients

source scripts/lib.sh
trap 'kill $server 2>/dev/null || true' EXIT
phase() { [[ ",${PHASES:-soak,shutdown,slow,memory}," == *",$1,"* ]]; }

if phase soak; then
# Soak.
start --max-jobs "$MAX_JOBS"
( for _ in $(seq 1 $((SOAK_SECONDS / 5))); do sleep 5; grep VmRSS /proc/$server/status | awk '{print $2}'; done ) >/tmp/magtensor-rss.txt &
sampler=$!
"$LOADGEN" mixed --addr "$addr" --seconds "$SOAK_SECONDS" --concurrency "$CAPACITY" >/tmp/magtensor-soak.json
wait $sampler || true
python3 - <<'PY'
import json
s = json.load(open("/tmp/magtensor-soak.json"))
rss = [int(x) * 1024 for x in open("/tmp/magtensor-rss.txt").read().split()]
s["mode"] = "soak"; s["rss_bytes_every_5s"] = rss
s["rss_growth_second_half_bytes"] = (rss[-1] - rss[len(rss) // 2]) if len(rss) > 1 else 0
print(json.dumps(s))
PY

# Overload: 4x the soak's concurrency; then one normal request within a second.
"$LOADGEN" mixed --addr "$addr" --seconds "$OVERLOAD_SECONDS" --concurrency $((CAPACITY * 4)) >/tmp/magtensor-overload.json
t0=$(date +%s.%N)
code=000
for _ in $(seq 1 100); do
  code=$(curl -s -o /dev/null -w '%{http_code}' -H 'content-type: application/json' -d @examples/calibrate.json "http://$addr/v1/calibrate" || true)
  [ "$code" = 200 ] && break
  sleep 0.01
done
t1=$(date +%s.%N)
alive=$(kill -0 $server 2>/dev/null && echo true || echo false)
python3 - "$code" "$t0" "$t1" "$alive" <<'PY'
import json, sys
s = json.load(open("/tmp/magtensor-overload.json"))
s["mode"] = "overload"; s["server_alive"] = sys.argv[4] == "true"
s["first_normal_answer_after_s"] = float(sys.argv[3]) - float(sys.argv[2]); s["first_normal_status"] = sys.argv[1]
print(json.dumps(s))
PY
kill $server; wait $server 2>/dev/null || true
fi

if phase shutdown; then
# Shutdown under load: SIGTERM while slow requests fill every job slot; none may be lost.
start --max-jobs "$MAX_JOBS" --workers 2
"$LOADGEN" inflight --addr "$addr" --requests "$MAX_JOBS" >/tmp/magtensor-inflight.json 2>/tmp/magtensor-inflight.err &
client=$!
for _ in $(seq 1 200); do grep -q inflight-started /tmp/magtensor-inflight.err && break; sleep 0.05; done
kill -TERM $server
wait $client
set +e; wait $server; exit_code=$?; set -e
python3 - "$exit_code" <<'PY'
import json, sys
s = json.load(open("/tmp/magtensor-inflight.json"))
s["mode"] = "shutdown"; s["server_exit_code"] = int(sys.argv[1])
print(json.dumps(s))
PY
fi

if phase slow; then
# Slow clients: the normal traffic's p99 alone, then with 2,000 half-sent heads and 20 trickled
# bodies holding connections (each opened again when the server cuts it), on the defaults
# (--header-timeout 10, --body-timeout 30).
start --max-jobs "$MAX_JOBS"
"$LOADGEN" mixed --addr "$addr" --seconds "$NORMAL_SECONDS" --concurrency "$CAPACITY" >/tmp/magtensor-normal.json
"$SLOW" --addr "$addr" --half 2000 --trickle 20 --seconds "$SLOW_SECONDS" >/tmp/magtensor-slow.json 2>/tmp/magtensor-slow.err &
slow=$!
for _ in $(seq 1 200); do grep -q slow-clients-open /tmp/magtensor-slow.err && break; sleep 0.05; done
open_fds=$(ls /proc/$server/fd | wc -l)
"$LOADGEN" mixed --addr "$addr" --seconds "$NORMAL_SECONDS" --concurrency "$CAPACITY" >/tmp/magtensor-under-slow.json
wait $slow
alive=$(kill -0 $server 2>/dev/null && echo true || echo false)
python3 - "$open_fds" "$alive" <<'PY'
import json, sys
alone = json.load(open("/tmp/magtensor-normal.json"))
under = json.load(open("/tmp/magtensor-under-slow.json"))
slow = json.load(open("/tmp/magtensor-slow.json"))
keep = ("requests", "requests_per_s", "ok", "shed", "errors", "ok_p50_ms", "ok_p99_ms")
print(json.dumps({
    "mode": "slow-clients",
    "normal_alone": {k: alone.get(k) for k in keep},
    "normal_with_slow_clients": {k: under.get(k) for k in keep},
    "server_fds_while_slow_clients_open": int(sys.argv[1]),
    "server_alive": sys.argv[2] == "true",
    "slow_clients": slow,
}))
PY
kill $server; wait $server 2>/dev/null || true
fi

# Memory: CONCURRENT copies of the largest targets bodies the manifest admits (16 MiB, JSON
# samples as objects and protobuf columns) sent at once to a replica in a memory cgroup of the
# manifest's limit (512 MiB) with its environment (8 jobs, 16 MiB bodies, 2 workers) and no
# --max-inflight-bytes: the budget is taken from the cgroup. Every answer must be 200 or 503,
# the server alive, the cgroup without an OOM kill.
if phase memory; then
  CONCURRENT="${CONCURRENT:-16}"
  LIMIT=$((512 * 1024 * 1024))
  cg=""
  own=$(grep -E '^[0-9]+:([^:]*,)?memory(,[^:]*)?:' /proc/self/cgroup | cut -d: -f3 || true)
  if [ -n "$own" ] && mkdir -p "/sys/fs/cgroup/memory$own/magtensor-rel-$$" 2>/dev/null; then
    cg="/sys/fs/cgroup/memory$own/magtensor-rel-$$"; v=1
    echo "$LIMIT" >"$cg/memory.limit_in_bytes"
    [ -f "$cg/memory.memsw.limit_in_bytes" ] && echo "$LIMIT" >"$cg/memory.memsw.limit_in_bytes"
  else
    own2=$(grep '^0::' /proc/self/cgroup | cut -d: -f3 || true)
    if [ -n "$own2" ] && mkdir -p "/sys/fs/cgroup$own2/magtensor-rel-$$" 2>/dev/null && [ -f "/sys/fs/cgroup$own2/magtensor-rel-$$/memory.max" ]; then
      cg="/sys/fs/cgroup$own2/magtensor-rel-$$"; v=2
      echo "$LIMIT" >"$cg/memory.max"
      [ -f "$cg/memory.swap.max" ] && echo 0 >"$cg/memory.swap.max"
    fi
  fi
  if [ -z "$cg" ]; then
    echo '{"mode": "memory", "skipped": "no memory cgroup could be made here"}'
  else
    dir=$(mktemp -d)
    "$LOADGEN" body --job targets --format json --lines 10 --points 4100 --targets 5 --out "$dir/json.bin"
    "$LOADGEN" body --job targets --format protobuf-columns --lines 10 --points 10400 --targets 5 --out "$dir/pb.bin"
    SERVER_WRAP="sh scripts/in-cgroup.sh $cg" SERVER_ENV="MAGTENSOR_MAX_JOBS=8 MAGTENSOR_MAX_BODY_BYTES=16777216" \
      start --workers 2
    budget=$(grep -o '"max_inflight_bytes":"[^"]*"' "$log" | head -n1 | cut -d'"' -f4)
    codes=$( (for _ in $(seq 1 $((CONCURRENT / 2))); do
      curl -s -o /dev/null -w '%{http_code}\n' -H 'content-type: application/json' --data-binary @"$dir/json.bin" "http://$addr/v1/targets" &
      curl -s -o /dev/null -w '%{http_code}\n' -H 'content-type: application/x-protobuf' --data-binary @"$dir/pb.bin" "http://$addr/v1/targets" &
    done; wait) )
    alive=$(kill -0 $server 2>/dev/null && echo true || echo false)
    if [ "$v" = 1 ]; then
      peak=$(cat "$cg/memory.max_usage_in_bytes"); ooms=$(awk '/oom_kill /{print $2}' "$cg/memory.oom_control"); ooms=${ooms:-0}
    else
      peak=$(cat "$cg/memory.peak" 2>/dev/null || echo 0); ooms=$(awk '/oom_kill /{print $2}' "$cg/memory.events")
    fi
    kill $server 2>/dev/null; wait $server 2>/dev/null || true
    rmdir "$cg" 2>/dev/null || true
    python3 - "$codes" "$alive" "$peak" "$ooms" "$LIMIT" "$budget" "$(stat -c %s "$dir/json.bin")" "$(stat -c %s "$dir/pb.bin")" <<'PY'
import json, sys
codes = sys.argv[1].split()
s = {"mode": "memory", "requests": len(codes), "statuses": {c: codes.count(c) for c in sorted(set(codes))},
     "server_alive": sys.argv[2] == "true", "cgroup_peak_bytes": int(sys.argv[3]), "oom_kills": int(sys.argv[4]),
     "cgroup_limit_bytes": int(sys.argv[5]), "max_inflight_bytes": sys.argv[6],
     "json_body_bytes": int(sys.argv[7]), "protobuf_body_bytes": int(sys.argv[8])}
print(json.dumps(s))
lost = [c for c in codes if c not in ("200", "503")]
sys.exit(1 if lost or not s["server_alive"] or s["oom_kills"] else 0)
PY
    rm -rf "$dir"
  fi
fi
