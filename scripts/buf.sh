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

# The commit that fixed the v1 contract; every later proto must stay wire- and
# source-compatible with it (buf's FILE rules, buf.yaml). A clone without this commit (a
# shallow one) cannot check, and fails here rather than skip the check.
V1=51b727a5bd7a9d2487f93a4549a46b8773befef0
if ! git cat-file -e "$V1^{commit}" 2>/dev/null; then
  echo "buf breaking: commit $V1 (the v1 contract) is not in this clone; clone with history" >&2
  exit 1
fi
echo "buf breaking against $V1"
"$buf" breaking --against ".git#ref=$V1"
