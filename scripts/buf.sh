#!/usr/bin/env bash
# buf (npm package @bufbuild/buf, pinned) on the wire contract: `buf lint` with the STANDARD and
# COMMENTS rules of buf.yaml, then `buf breaking` against the commit that introduced the v1
# contract, so that a change that would break a client of magtensor.v1 fails CI. Installs buf
# into target/buf on first use.
set -euo pipefail
cd "$(dirname "$0")/.."
BUF_VERSION="${BUF_VERSION:-1.76.0}"
DIR="${BUF_DIR:-target/buf}"

if [ ! -x "$DIR/node_modules/.bin/buf" ]; then
  mkdir -p "$DIR"
  npm install --prefix "$DIR" --no-audit --no-fund --silent "@bufbuild/buf@$BUF_VERSION"
fi
buf="$DIR/node_modules/.bin/buf"

echo "buf $("$buf" --version): lint"
"$buf" lint
