#!/usr/bin/env bash
# Measure and write BENCHMARKS.md's tables (scripts/bench-report.py): each table is replaced by
# the figures of this run, with the commit, date, CPU and toolchain above it.
#   bash scripts/bench-report.sh [core] [router] [service] [cli] [targets]   (all by default)
# core, router: criterion (`cargo bench`, fat LTO: the first build takes minutes);
# service: scripts/bench-service.sh (BENCH_SECONDS, BENCH_ONLY as there);
# cli: `magtensor localize` on 400,000 CSV rows (examples/survey.csv repeated), timed;
# targets: whole targets jobs (loadgen targets, over REST and in the process), 10⁵ and 10⁶ samples.
set -euo pipefail
cd "$(dirname "$0")/.."
areas=("$@")
[ ${#areas[@]} -gt 0 ] || areas=(core router service cli targets)
out=target/bench-report
mkdir -p "$out"
written=()
for area in "${areas[@]}"; do
  python3 scripts/bench-report.py --stamp "$area"
  case "$area" in
    core)
      cargo bench --bench core -- --warm-up-time 1 --measurement-time 3 >"$out/core.txt"
      ;;
    router)
      cargo bench --bench service -- --warm-up-time 1 --measurement-time 3 >"$out/router.txt"
      ;;
    service)
      BENCH_SECONDS="${BENCH_SECONDS:-4}" bash scripts/bench-service.sh | tee "$out/service.jsonl"
      ;;
    cli)
      cargo build --release --quiet --bin magtensor
      big="$out/big.csv"
      python3 - "$big" <<'PY'
import sys
lines = open("examples/survey.csv").read().splitlines()
head, rows = lines[0], lines[1:]
with open(sys.argv[1], "w") as f:
    f.write(head + "\n")
    for _ in range(400000 // len(rows)):
        f.write("\n".join(rows) + "\n")
PY
      rows=$(($(wc -l <"$big") - 1))
      /usr/bin/time -f "%e %M" -o "$out/cli.time" \
        ./target/release/magtensor localize --input "$big" --half-baseline-m 0.5 --background none --output "$out/big-out.csv"
      read -r secs kb <"$out/cli.time"
      echo "{\"mode\": \"cli\", \"rows\": $rows, \"bytes\": $(stat -c %s "$big"), \"seconds\": $secs, \"peak_rss_kb\": $kb}" |
        tee "$out/cli.jsonl"
      ;;
    targets)
      cargo build --release --quiet --bin magtensor --example loadgen
      source scripts/lib.sh
      # 10⁶ samples are a 160 MB body.
      start --max-body-bytes 268435456
      {
        ./target/release/examples/loadgen targets --addr "$addr" --lines 20 --points 5000 --targets 10 --reps 5
        ./target/release/examples/loadgen targets --addr "$addr" --lines 100 --points 10000 --targets 50 --reps 5
      } | tee "$out/targets.jsonl"
      kill "$server"; wait "$server" 2>/dev/null || true
      ./target/release/examples/loadgen targets-job --lines 100 --points 10000 --targets 50 --reps 5 |
        tee -a "$out/targets.jsonl"
      ;;
    *)
      echo "unknown area $area: core, router, service, cli, targets" >&2
      exit 2
      ;;
  esac
  written+=("$area")
done
IFS=,
python3 scripts/bench-report.py --areas "${written[*]}" --service "$out/service.jsonl" --cli "$out/cli.jsonl" \
  --targets "$out/targets.jsonl"
