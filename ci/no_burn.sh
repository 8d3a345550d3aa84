#!/usr/bin/env bash
# The device build must carry tract alone: no crate named burn* in the normal dependency tree of
# `curbfuse --no-default-features`, nor in curb-infer's. Exit 1 (and list them) otherwise.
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
exit $status
