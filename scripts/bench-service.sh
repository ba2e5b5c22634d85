#!/usr/bin/env bash
# Service benchmarks (loopback only, bounded): small-request ratio with oha, bulk 100,000-sample
# jobs as JSON / protobuf over REST / gRPC against serde_json's parse-only rate, the stream, and
# peak RSS while serving the JSON job. Installs oha from crates.io if missing (small requests go
# through `loadgen small` when it cannot be). Prints JSON lines.
set -euo pipefail
cd "$(dirname "$0")/.."
SECONDS_PER_RUN="${BENCH_SECONDS:-10}"
CONCURRENCY="${BENCH_CONCURRENCY:-16}"
# oha, for the small-request part only. `cargo install oha --locked` needs every pin of oha's
# lockfile still on crates.io (oha 1.17's actix-web 4.19.0 was yanked), and without --locked its
# newest dependencies may need a newer rustc than this machine's: OHA_VERSION picks another.
need_oha() {
  if ! command -v oha >/dev/null 2>&1 && ! [ -x "$HOME/.cargo/bin/oha" ]; then
    cargo install oha --locked ${OHA_VERSION:+--version "$OHA_VERSION"} || return 1
  fi
  OHA=$(command -v oha || echo "$HOME/.cargo/bin/oha")
}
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
if part small && ! need_oha; then
  # No oha here: the project's own client (reqwest, keep-alive), the same connections, rounds
  # alternating localize and /healthz. Its ratio is its own (a heavier client than oha).
  echo "bench-service: oha is not installed and cannot be: small requests by loadgen small" >&2
  "$LOADGEN" small --addr "$addr" --seconds "$SECONDS_PER_RUN" --concurrency "$CONCURRENCY" \
    --rounds "${BENCH_REPEATS:-6}"
elif part small; then
body=$(mktemp)
python3 - "$body" <<'PY'
import json, sys
d = json.load(open("examples/localize.json")); d["method"] = "euler"
json.dump(d, open(sys.argv[1], "w"))
PY
# The targets of a round: /healthz and the one-sample job; with BENCH_FLOORS=1 also the same POST
# body to a route that does not read it (405) and a localize body that is read and parsed but
# refused (422, no job): what HTTP and the body alone cost.
empty=$(mktemp)
echo '{"gradiometer":{"half_baseline_m":0.5},"samples":[]}' >"$empty"
targets="healthz localize"
[ -z "${BENCH_FLOORS:-}" ] || targets="$targets floor405 floor422"
run_target() {
  case "$1" in
    healthz) set -- "http://$addr/healthz" ;;
    localize) set -- -m POST -H 'content-type: application/json' -D "$body" "http://$addr/v1/localize" ;;
    floor405) set -- -m POST -H 'content-type: application/json' -D "$body" "http://$addr/healthz" ;;
    floor422) set -- -m POST -H 'content-type: application/json' -D "$empty" "http://$addr/v1/localize" ;;
  esac
  $CLIENT_WRAP "$OHA" -z "${SECONDS_PER_RUN}s" -c "$CONCURRENCY" --no-tui --output-format json "$@"
}
# BENCH_REPEATS rounds (7 by default), each running every target once in an order rotated from
# round to round; a ratio is the median over rounds of the ratio within a round (this machine's
# speed drifts between rounds). Around each run, the server's CPU time (utime + stime from /proc,
# clock ticks) and the client's (bash's `time`): CPU per request on each side.
cpu() { awk '{print $14 + $15}' "/proc/$server/stat"; }
TIMEFORMAT='%U %S'
rounds="${BENCH_REPEATS:-7}"
for i in $(seq 1 "$rounds"); do
  order=$(echo "$targets" | tr ' ' '\n' | awk -v r="$i" '{a[NR] = $0} END {for (k = 0; k < NR; k++) print a[(k + r) % NR + 1]}')
  for t in $order; do
    c0=$(cpu)
    { time run_target "$t" >"/tmp/magtensor-oha-$t-$i.json"; } 2>"/tmp/magtensor-oha-client-$t-$i.txt"
    c1=$(cpu)
    echo "$((c1 - c0))" >"/tmp/magtensor-oha-server-$t-$i.txt"
  done
done
python3 - "$rounds" "$(getconf CLK_TCK)" "${BENCH_PIN:-}" "$targets" "$CONCURRENCY" "$SECONDS_PER_RUN" <<'PY'
import json, statistics, sys
n, tick, pinned, targets = int(sys.argv[1]), int(sys.argv[2]), bool(sys.argv[3]), sys.argv[4].split()
med = lambda xs: round(statistics.median(xs), 3)
runs = {t: [] for t in targets}
for t in targets:
    for i in range(1, n + 1):
        x = json.load(open(f"/tmp/magtensor-oha-{t}-{i}.json"))
        count = sum(x["statusCodeDistribution"].values())
        server = int(open(f"/tmp/magtensor-oha-server-{t}-{i}.txt").read()) / tick
        client = sum(map(float, open(f"/tmp/magtensor-oha-client-{t}-{i}.txt").read().split()))
        runs[t].append({"rps": x["summary"]["requestsPerSec"], "status": x["statusCodeDistribution"],
                        "server_us": server / count * 1e6, "client_us": client / count * 1e6,
                        "p99_ms": x["latencyPercentiles"]["p99"] * 1e3})
out = {"mode": "small", "pinned": pinned, "connections": int(sys.argv[5]), "seconds": int(sys.argv[6]), "rounds": n}
for t in targets:
    r = runs[t]
    out[t] = {"rps": [round(x["rps"]) for x in r], "rps_median": med([x["rps"] for x in r]),
              "server_cpu_us_per_request": med([x["server_us"] for x in r]),
              "client_cpu_us_per_request": med([x["client_us"] for x in r]),
              "p99_ms_median": med([x["p99_ms"] for x in r]),
              "status": sorted({k for x in r for k in x["status"]})}
    if t != "healthz":
        ratios = [a["rps"] / h["rps"] for a, h in zip(r, runs["healthz"])]
        out[t]["ratio_to_healthz"] = [round(q, 3) for q in ratios]
        out[t]["ratio_median"] = med(ratios)
out["ratio_median"] = out["localize"]["ratio_median"]
print(json.dumps(out))
PY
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
