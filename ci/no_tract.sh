#!/usr/bin/env bash
# Training needs the model I/O contract (curb-data), not the device runtime: no crate named
# tract* in curb-model's normal dependency tree. Exit 1 (and list them) otherwise.
set -euo pipefail
cd "$(dirname "$0")/.."
n=$(cargo tree -p curb-model -e normal --prefix none --locked | grep -c '^tract' || true)
if [ "$n" != "0" ]; then
  echo "no_tract: \`cargo tree -p curb-model -e normal\` has $n tract crate(s):"
  cargo tree -p curb-model -e normal --prefix none --locked | grep '^tract' | sort -u
  exit 1
fi
echo "no_tract: \`cargo tree -p curb-model -e normal\`: 0 tract crates"
