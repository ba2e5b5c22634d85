#!/usr/bin/env bash
# Schemathesis (from PyPI) against the served /openapi.json: every operation, a bounded number
# of examples, every check. Schema-valid data must be accepted: the built-in
# positive_data_acceptance is replaced by schema_valid_data_is_accepted
# (scripts/schemathesis_hooks.py), the same check with the service's cross-field rules (an
# offset against h, a sensor on the source, equal headings, …) allowed as 422 and nothing else.
# Fails on any server error, response that breaks the schema, or refusal of schema-valid data
# that the schema does not explain. Loopback only; stops by itself.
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

SCHEMATHESIS_HOOKS=scripts/schemathesis_hooks.py "$VENV/bin/schemathesis" run "http://$addr/openapi.json" \
  --checks all --exclude-checks positive_data_acceptance \
  --max-examples "$EXAMPLES" --seed "$SEED" --workers 2
