#!/usr/bin/env bash
# The committed OpenAPI document is valid OpenAPI (openapi-spec-validator, from PyPI, pinned;
# installed into target/ on first use). A test keeps the file equal to what the code generates.
set -euo pipefail
cd "$(dirname "$0")/.."
VENV="${OPENAPI_VENV:-target/openapi-venv}"
if [ ! -x "$VENV/bin/openapi-spec-validator" ]; then
  python3 -m venv "$VENV"
  "$VENV/bin/pip" install --quiet --disable-pip-version-check "openapi-spec-validator==0.7.2"
fi
"$VENV/bin/openapi-spec-validator" openapi/openapi.json
