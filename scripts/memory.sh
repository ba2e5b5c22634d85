#!/usr/bin/env bash
# What a replica holds per byte of input: for each job (localize, targets) and body format
# (JSON objects, JSON columns, protobuf columns), a fresh server on the Kubernetes settings
# (--max-jobs 8 --max-body-bytes 16777216 --workers 2) answers one body of about 15 MB, then
# another fresh one CONCURRENCY copies of it at once; its peak RSS (VmHWM) less its RSS at
# start, over the body's bytes. JSON lines, one a job, format and concurrency.
set -euo pipefail
cd "$(dirname "$0")/.."
CONCURRENCY="${CONCURRENCY:-8}"
cargo build --release --quiet --bin magtensor --example loadgen
LOADGEN=./target/release/examples/loadgen
source scripts/lib.sh
trap 'kill $server 2>/dev/null || true' EXIT
dir=$(mktemp -d)

# job format loadgen-args...: bodies of about 15 MB each.
bodies=(
  "localize json --samples 48000"
  "localize protobuf-columns --samples 115000"
  "targets json --job targets --lines 10 --points 4100 --targets 5"
  "targets json-columns --job targets --lines 10 --points 4600 --targets 5"
  "targets protobuf-columns --job targets --lines 10 --points 9000 --targets 5"
)
for b in "${bodies[@]}"; do
  read -r job format rest <<<"$b"
  # ONLY=targets (a job) or ONLY=targets:json (a job and format) runs only those.
  case "${ONLY:-}" in ""|"$job"|"$job:$format") ;; *) continue ;; esac
  body="$dir/$job-$format.bin"
  # shellcheck disable=SC2086
  "$LOADGEN" body --format "$format" --out "$body" $rest
  case "$format" in
    protobuf*) ct=application/x-protobuf ;;
    *) ct=application/json ;;
  esac
  for n in 1 "$CONCURRENCY"; do
    start --max-jobs 8 --max-body-bytes 16777216 --workers 2 ${MEMORY_FLAGS:-}
    base=$(grep VmRSS /proc/$server/status | awk '{print $2}')
    codes=$(for _ in $(seq 1 "$n"); do
      curl -s -o /dev/null -w '%{http_code}\n' -H "content-type: $ct" --data-binary @"$body" "http://$addr/v1/$job" &
    done; wait)
    peak=$(grep VmHWM /proc/$server/status | awk '{print $2}')
    kill $server; wait $server 2>/dev/null || true
    python3 - "$job" "$format" "$n" "$(stat -c %s "$body")" "$base" "$peak" "$codes" <<'PY'
import json, sys
job, fmt, n, size, base, peak = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4]), int(sys.argv[5]) * 1024, int(sys.argv[6]) * 1024
codes = sys.argv[7].split()
print(json.dumps({"job": job, "format": fmt, "concurrent": n, "body_bytes": size,
                  "rss_at_start_bytes": base, "peak_rss_bytes": peak,
                  "held_per_body_byte": round((peak - base) / (n * size), 2),
                  "statuses": {c: codes.count(c) for c in sorted(set(codes))}}))
PY
  done
done
rm -rf "$dir"
