#!/usr/bin/env bash
# The `cuda` feature, linted and type-checked (not linked, not run): cubecl-cuda's build scripts
# download tracel-ai's LLVM bundle from GitHub, which CI cannot reach, so they are skipped the way
# docs.rs builds skip them (DOCS_RS=1); cudarc is told the CUDA version instead of asking nvcc.
set -euo pipefail
cd "$(dirname "$0")/.."
DOCS_RS=1 CUDARC_CUDA_VERSION="${CUDARC_CUDA_VERSION:-12080}" \
  cargo clippy --locked --features cuda --bin curbfuse -- -D warnings
