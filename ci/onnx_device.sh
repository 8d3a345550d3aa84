#!/usr/bin/env bash
# Device build and ONNX interoperability, end to end on the main job's model:
#   1. no burn in the device build's dependency tree (ci/no_burn.sh);
#   2. simulate a small dataset, train the README main job's network (configs/quick.toml) for one
#      epoch on it, export it (burn-onnx + our protobuf fix);
#   3. onnx.checker(full_check) + onnxruntime logits vs tract logits (ci/onnx_check.py, in a
#      throwaway venv);
#   4. `val` on the ONNX file (tract) gives the same report as on the burn weights;
#   5. cross build for aarch64-unknown-linux-gnu (profile `device-ci`: dependencies at
#      opt-level 0 but tract's core, data and linalg crates at 1, to keep CI short) of the
#      device binary (--no-default-features: no burn), then
#      `predict` under qemu-user (logits compared with x86_64's) and `val` (the same report).
#      Installs the rustup target and Debian's cross gcc + qemu-user when they are missing.
# Needs: python3 (venv), network for pip, rustup and apt. Uses CARGO_TARGET_DIR when set.
set -euo pipefail
cd "$(dirname "$0")/.."
root=$(pwd)
target="${CARGO_TARGET_DIR:-$root/target}"
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

echo "== no burn in the device build"
bash ci/no_burn.sh

echo "== build the training binary"
# (The device binary, --no-default-features, is the aarch64 one below: building it for x86_64 as
# well would compile tract a second time, as burn's feature choices differ.)
cargo build --locked --bin curbfuse
cp "$target/debug/curbfuse" "$work/curbfuse-train"
full="$work/curbfuse-train"

echo "== the main job's model (configs/quick.toml: full FusionNet), 1 epoch on 96 frames: train, export"
(cd "$work" && "$full" simulate --out data --frames 96 --seed 11 >/dev/null)
(cd "$work" && "$full" train --config "$root/configs/quick.toml" --data data --epochs 1 --name ci --no-export >/dev/null)
(cd "$work" && "$full" export --weights runs/train/ci/weights/best --out model.onnx)
# The checks below run on a separate 32-frame set (the aarch64 ones under emulation).
(cd "$work" && "$full" simulate --out check --frames 32 --seed 12 >/dev/null)

echo "== onnx.checker + onnxruntime vs tract"
(cd "$work" && "$full" predict --model model.onnx --data check --dump dump.json >/dev/null)
python3 -m venv "$work/venv"
"$work/venv/bin/pip" install --quiet onnx onnxruntime numpy
"$work/venv/bin/python" ci/onnx_check.py "$work/model.onnx" "$work/dump.json"

echo "== same val report: burn weights vs tract on the ONNX file"
(cd "$work" && "$full" val --model runs/train/ci/weights/best --data check --split all --json burn.json >/dev/null)
(cd "$work" && "$full" val --model model.onnx --data check --split all --json tract.json >/dev/null)
cmp "$work/burn.json" "$work/tract.json"
echo "val reports identical"

echo "== aarch64 cross build + predict under qemu"
# Install what is missing: the Rust target (rustup) and Debian's cross gcc, libc and qemu-user.
# CURBFUSE_REQUIRE_AARCH64=0 turns a failed install into a skip (a machine without network).
require="${CURBFUSE_REQUIRE_AARCH64:-1}"
skip() {
  echo "aarch64 skipped: $1"
  if [ "$require" = "1" ]; then exit 1; fi
  exit 0
}
if ! rustup target list --installed 2>/dev/null | grep -q '^aarch64-unknown-linux-gnu$'; then
  rustup target add aarch64-unknown-linux-gnu || skip "\`rustup target add aarch64-unknown-linux-gnu\` failed"
fi
if ! command -v aarch64-linux-gnu-gcc >/dev/null || ! command -v qemu-aarch64 >/dev/null; then
  sudo=""
  if [ "$(id -u)" != "0" ]; then sudo="sudo"; fi
  { $sudo apt-get update -qq && DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq \
      gcc-aarch64-linux-gnu libc6-dev-arm64-cross qemu-user >/dev/null; } ||
    skip "apt-get install gcc-aarch64-linux-gnu libc6-dev-arm64-cross qemu-user failed"
fi
export CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_LINKER=aarch64-linux-gnu-gcc
export CC_aarch64_unknown_linux_gnu=aarch64-linux-gnu-gcc
start=$(date +%s)
cargo build --locked --no-default-features --bin curbfuse --target aarch64-unknown-linux-gnu \
  --profile device-ci
echo "aarch64 build: $(( $(date +%s) - start )) s"
arm="$target/aarch64-unknown-linux-gnu/device-ci/curbfuse"
file "$arm" 2>/dev/null || true
(cd "$work" && qemu-aarch64 -L /usr/aarch64-linux-gnu "$arm" predict --model model.onnx --data check --dump arm.json --json > arm_frames.json)
(cd "$work" && qemu-aarch64 -L /usr/aarch64-linux-gnu "$arm" val --model model.onnx --data check --split all --json arm_val.json >/dev/null)
cmp "$work/burn.json" "$work/arm_val.json"
echo "aarch64 device binary (no burn): val report identical to burn's"
# Commands of the training machine are absent from the device binary, not stubs.
for cmd in train export compare import; do
  if qemu-aarch64 -L /usr/aarch64-linux-gnu "$arm" "$cmd" --help >/dev/null 2>&1; then
    echo "the device binary has \`$cmd\`"
    exit 1
  fi
done
echo "aarch64 device binary: no train, export, compare or import"
"$work/venv/bin/python" - "$work/dump.json" "$work/arm.json" <<'PY'
import json, sys
a, b = (json.load(open(p))["logits"] for p in sys.argv[1:3])
d = max(abs(x - y) for p, q in zip(a, b) for x, y in zip(p, q))
print(f"aarch64 (qemu) vs x86_64 tract logits on {len(a)} frames: max |diff| {d:.2e}")
sys.exit(0 if d <= 1e-4 and len(a) == len(b) else 1)
PY
echo "aarch64 predict ok"
