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
source scripts/lib.sh
start
trap 'kill $server 2>/dev/null || true' EXIT

"$VENV/bin/schemathesis" run "http://$addr/openapi.json" \
  --checks all --exclude-checks positive_data_acceptance \
  --max-examples "$EXAMPLES" --seed "$SEED" --workers 2
