#!/usr/bin/env bash
# The device build must carry tract alone: no crate named burn* in the normal dependency tree of
# `curbfuse --no-default-features`, nor in curb-infer's, and no recording importer (mcap and its
# zstd/lz4) in the device build's. Exit 1 (and list them) otherwise.
set -euo pipefail
cd "$(dirname "$0")/.."
status=0
for args in "-p curbfuse --no-default-features" "-p curb-infer"; do
  # shellcheck disable=SC2086
  n=$(cargo tree $args -e normal --prefix none --locked | grep -c '^burn' || true)
  if [ "$n" != "0" ]; then
    echo "no_burn: \`cargo tree $args -e normal\` has $n burn crate(s):"
    # shellcheck disable=SC2086
    cargo tree $args -e normal --prefix none --locked | grep '^burn' | sort -u
    status=1
  else
    echo "no_burn: \`cargo tree $args -e normal\`: 0 burn crates"
  fi
done
n=$(cargo tree -p curbfuse --no-default-features -e normal --prefix none --locked |
  grep -cE '^(curb-import|mcap|zstd|lz4) ' || true)
if [ "$n" != "0" ]; then
  echo "no_burn: the device build has the recording importer ($n crates)"
  status=1
else
  echo "no_burn: the device build has no recording importer (mcap, zstd, lz4)"
fi
exit $status
