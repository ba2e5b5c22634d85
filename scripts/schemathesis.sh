#!/usr/bin/env bash
# Schemathesis (from PyPI) against the served /openapi.json: every operation, a bounded number
# of examples, all checks but positive_data_acceptance (the physics refuses some schema-valid
# requests on purpose: a sensor on the source, a rotation set Euler cannot start from, both or
# neither of line and stations). Fails on any server error or response that breaks the schema.
# Loopback only; stops by itself.
set -euo pipefail
cd "$(dirname "$0")/.."
EXAMPLES="${SCHEMATHESIS_EXAMPLES:-200}"
SEED="${SCHEMATHESIS_SEED:-20201290}"
VENV="${SCHEMATHESIS_VENV:-target/schemathesis-venv}"

if [ ! -x "$VENV/bin/schemathesis" ]; then
  python3 -m venv "$VENV"
  "$VENV/bin/pip" install --quiet --disable-pip-version-check "schemathesis==4.32.5"
fi

cargo build --release --quiet --bin magtensor
log=$(mktemp)
./target/release/magtensor serve --listen 127.0.0.1:0 --log-format json >"$log" 2>&1 &
server=$!
trap 'kill $server 2>/dev/null || true; rm -f "$log"' EXIT
addr=""
for _ in $(seq 1 100); do
  addr=$(grep -o '"addr":"[0-9.:]*"' "$log" | head -n1 | cut -d'"' -f4 || true)
  [ -n "$addr" ] && break
  sleep 0.1
done
[ -n "$addr" ] || { echo "server did not start"; cat "$log"; exit 1; }

"$VENV/bin/schemathesis" run "http://$addr/openapi.json" \
  --checks all --exclude-checks positive_data_acceptance \
  --max-examples "$EXAMPLES" --seed "$SEED" --workers 2
