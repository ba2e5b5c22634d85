#!/usr/bin/env bash
# Service benchmarks (loopback only, bounded): small-request ratio with oha, bulk 100,000-sample
# jobs as JSON / protobuf over REST / gRPC against serde_json's parse-only rate, the stream, and
# peak RSS while serving the JSON job. Installs oha from crates.io if missing. Prints JSON lines.
set -euo pipefail
cd "$(dirname "$0")/.."
SECONDS_PER_RUN="${BENCH_SECONDS:-10}"
CONCURRENCY="${BENCH_CONCURRENCY:-16}"
command -v oha >/dev/null 2>&1 || [ -x "$HOME/.cargo/bin/oha" ] || cargo install oha --locked
OHA=$(command -v oha || echo "$HOME/.cargo/bin/oha")
cargo build --release --quiet --bin magtensor --example loadgen
LOADGEN=./target/release/examples/loadgen

source scripts/lib.sh
# BENCH_ONLY=small,bulk,stream,memory (comma-separated) runs only those parts; all by default.
part() { [ -z "${BENCH_ONLY:-}" ] || [[ ",$BENCH_ONLY," == *",$1,"* ]]; }
stop() { kill "$server" 2>/dev/null || true; wait "$server" 2>/dev/null || true; }
trap stop EXIT

# 1. Small requests: one-sample Euler localize over GET /healthz, same client and concurrency.
# BENCH_PIN=1: the server on CPU 0 and oha on CPU 1 for this part (client and server no longer
# take each other's core; the rest runs unpinned).
CLIENT_WRAP=""
if part small && [ -n "${BENCH_PIN:-}" ]; then
  SERVER_WRAP="taskset -c 0" start
  CLIENT_WRAP="taskset -c 1"
else
  start
fi
if part small; then
body=$(mktemp)
python3 - "$body" <<'PY'
import json, sys
d = json.load(open("examples/localize.json")); d["method"] = "euler"
json.dump(d, open(sys.argv[1], "w"))
PY
# Alternate the two, BENCH_REPEATS pairs, and report the median ratio: this machine's speed drifts.
# The server's CPU time (utime + stime, clock ticks) is read around each run: CPU per request.
cpu() { awk '{print $14 + $15}' "/proc/$server/stat"; }
for i in $(seq 1 "${BENCH_REPEATS:-3}"); do
  c0=$(cpu)
  $CLIENT_WRAP "$OHA" -z "${SECONDS_PER_RUN}s" -c "$CONCURRENCY" --no-tui --output-format json "http://$addr/healthz" >"/tmp/magtensor-oha-healthz-$i.json"
  c1=$(cpu)
  $CLIENT_WRAP "$OHA" -z "${SECONDS_PER_RUN}s" -c "$CONCURRENCY" --no-tui --output-format json -m POST \
    -H 'content-type: application/json' -D "$body" "http://$addr/v1/localize" >"/tmp/magtensor-oha-localize-$i.json"
  c2=$(cpu)
  echo "$((c1 - c0)) $((c2 - c1))" >"/tmp/magtensor-oha-cpu-$i.txt"
done
python3 - "${BENCH_REPEATS:-3}" "$(getconf CLK_TCK)" "${BENCH_PIN:-}" <<'PY'
import json, statistics, sys
n, tick = int(sys.argv[1]), int(sys.argv[2])
h = [json.load(open(f"/tmp/magtensor-oha-healthz-{i}.json")) for i in range(1, n + 1)]
l = [json.load(open(f"/tmp/magtensor-oha-localize-{i}.json")) for i in range(1, n + 1)]
cpu = [list(map(int, open(f"/tmp/magtensor-oha-cpu-{i}.txt").read().split())) for i in range(1, n + 1)]
hr = [x["summary"]["requestsPerSec"] for x in h]; lr = [x["summary"]["requestsPerSec"] for x in l]
count = lambda x: sum(x["statusCodeDistribution"].values())
us = lambda ticks, x: ticks / tick / count(x) * 1e6
ratios = [b / a for a, b in zip(hr, lr)]
print(json.dumps({"mode": "small", "pinned": bool(sys.argv[3]), "healthz_rps": hr, "localize_one_rps": lr, "ratios": ratios,
                  "ratio_median": statistics.median(ratios),
                  "server_cpu_us_per_healthz": [us(c[0], x) for c, x in zip(cpu, h)],
                  "server_cpu_us_per_localize": [us(c[1], x) for c, x in zip(cpu, l)],
                  "healthz_status": [x["statusCodeDistribution"] for x in h],
                  "localize_status": [x["statusCodeDistribution"] for x in l],
                  "localize_p99_ms": [x["latencyPercentiles"]["p99"] * 1e3 for x in l]}))
PY
  # Floors: the same POST body to a route that does not read it (405), and a localize body that
  # is read and parsed but refused (422, no job): what HTTP and the body alone cost.
  if [ -n "${BENCH_FLOORS:-}" ]; then
    empty=$(mktemp)
    echo '{"gradiometer":{"half_baseline_m":0.5},"samples":[]}' >"$empty"
    for target in "405 $body /healthz" "422 $empty /v1/localize"; do
      read -r code file path <<<"$target"
      c0=$(cpu)
      $CLIENT_WRAP "$OHA" -z "${SECONDS_PER_RUN}s" -c "$CONCURRENCY" --no-tui --output-format json -m POST \
        -H 'content-type: application/json' -D "$file" "http://$addr$path" >/tmp/magtensor-oha-floor.json
      c1=$(cpu)
      python3 - "$code" "$((c1 - c0))" "$(getconf CLK_TCK)" <<'PY'
import json, sys
x = json.load(open("/tmp/magtensor-oha-floor.json"))
n = sum(x["statusCodeDistribution"].values())
print(json.dumps({"mode": "small-floor", "answer": sys.argv[1], "rps": x["summary"]["requestsPerSec"],
                  "status": x["statusCodeDistribution"],
                  "server_cpu_us_per_request": int(sys.argv[2]) / int(sys.argv[3]) / n * 1e6}))
PY
    done
  fi
fi
if part small && [ -n "${BENCH_PIN:-}" ]; then
  stop
  SERVER_WRAP="" start
fi

# 2. Bulk: 100,000 samples in three encodings, and the parse-only rate.
if part bulk; then
  "$LOADGEN" bulk --addr "$addr" --samples 100000 --reps 5
fi
# 3. The stream over one connection.
if part stream; then
  "$LOADGEN" stream --addr "$addr" --samples 4000000 --batch 1000
  "$LOADGEN" stream --addr "$addr" --samples 4000000 --batch 1000 --columns
fi
stop
part memory || exit 0

# 4. Peak RSS of a fresh server serving the JSON job (VmHWM), against the body size.
start
base=$(grep VmRSS /proc/$server/status | awk '{print $2}')
out=$("$LOADGEN" bulk --addr "$addr" --samples 100000 --reps 3 --only-json)
peak=$(grep VmHWM /proc/$server/status | awk '{print $2}')
python3 - "$out" "$base" "$peak" <<'PY'
import json, sys
o = json.loads(sys.argv[1]); base, peak = int(sys.argv[2]) * 1024, int(sys.argv[3]) * 1024
print(json.dumps({"mode": "memory", "json_body_bytes": o["json_body_bytes"], "rss_at_start_bytes": base,
                  "peak_rss_bytes": peak, "peak_over_body": peak / o["json_body_bytes"],
                  "json_end_to_end_samples_per_s": o["json_end_to_end_samples_per_s"]}))
PY
