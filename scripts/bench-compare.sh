#!/usr/bin/env bash
# The service figures of this tree against another commit's, in the same hour: both release
# servers run side by side on loopback and this tree's load generator (examples/loadgen)
# alternates between them, ROUNDS times (the machine's speed drifts between minutes).
#   bash scripts/bench-compare.sh BASE_COMMIT [ROUNDS]
# Builds BASE_COMMIT in a git worktree under target/ (sharing this target directory's
# dependencies) and prints one JSON line per measurement and a summary: each figure's median
# over rounds, for the base and for this tree, and their ratio.
set -euo pipefail
cd "$(dirname "$0")/.."
BASE="${1:?usage: bench-compare.sh BASE_COMMIT [ROUNDS]}"
ROUNDS="${2:-3}"
out=target/bench-compare
mkdir -p "$out"
wt="$out/worktree"
if [ ! -d "$wt" ]; then
  git worktree add --detach "$wt" "$BASE" >/dev/null
else
  git -C "$wt" checkout --quiet --detach "$BASE"
fi
(cd "$wt" && CARGO_TARGET_DIR="$PWD/../../../target" cargo build --release --quiet --bin magtensor)
cp target/release/magtensor "$out/magtensor-base"
cargo build --release --quiet --bin magtensor --example loadgen
cp target/release/magtensor "$out/magtensor-head"
LOADGEN=./target/release/examples/loadgen

source scripts/lib.sh
MAGTENSOR_BIN="$out/magtensor-base" start
base_pid=$server base_addr=$addr
MAGTENSOR_BIN="$out/magtensor-head" start
head_pid=$server head_addr=$addr
trap 'kill $base_pid $head_pid 2>/dev/null || true' EXIT

results="$out/results.jsonl"
: >"$results"
measure() { # measure NAME ADDR: every figure once against ADDR
  local name=$1 addr=$2
  for cmd in "bulk --samples 100000 --reps 3" \
             "stream --samples 2000000 --batch 1000 --columns" \
             "stream --samples 400000 --batch 1000" \
             "small --seconds 3 --concurrency 16 --rounds 2"; do
    # shellcheck disable=SC2086
    "$LOADGEN" $cmd --addr "$addr" | python3 -c '
import json, sys
o = json.loads(sys.stdin.read()); o["build"] = sys.argv[1]; print(json.dumps(o))' "$name" | tee -a "$results"
  done
}
for r in $(seq 1 "$ROUNDS"); do
  if [ $((r % 2)) -eq 1 ]; then
    measure base "$base_addr"; measure head "$head_addr"
  else
    measure head "$head_addr"; measure base "$base_addr"
  fi
done
python3 - "$results" "$BASE" <<'PY'
import json, statistics, sys
rows = [json.loads(l) for l in open(sys.argv[1])]
figures = {
    "bulk JSON end to end": ("bulk", "json_end_to_end_samples_per_s"),
    "bulk protobuf over REST, columns": ("bulk", "protobuf_rest_columns_samples_per_s"),
    "bulk protobuf over REST, messages": ("bulk", "protobuf_rest_samples_per_s"),
    "bulk gRPC, columns": ("bulk", "grpc_columns_samples_per_s"),
    "bulk gRPC, messages": ("bulk", "grpc_samples_per_s"),
    "stream, columns": ("stream/columns", "samples_per_s"),
    "stream, rows": ("stream/rows", "samples_per_s"),
    "one-sample localize / healthz": ("small", "localize_over_healthz"),
}
def mode(o):
    return o["mode"] + ("/" + o["form"] if o["mode"] == "stream" else "")
summary = {"base": sys.argv[2], "figures": {}}
for name, (m, key) in figures.items():
    v = {b: [o[key] for o in rows if o["build"] == b and mode(o) == m] for b in ("base", "head")}
    if v["base"] and v["head"]:
        b, h = statistics.median(v["base"]), statistics.median(v["head"])
        summary["figures"][name] = {"base": b, "head": h, "head_over_base": round(h / b, 3),
                                    "base_runs": v["base"], "head_runs": v["head"]}
print(json.dumps(summary, indent=1))
PY
