#!/usr/bin/env bash
# Device build and ONNX interoperability, end to end on a tiny model:
#   1. no burn in the device build's dependency tree (ci/no_burn.sh);
#   2. simulate a tiny dataset, train a tiny model, export it (burn-onnx + our protobuf fix);
#   3. onnx.checker(full_check) + onnxruntime logits vs tract logits (ci/onnx_check.py, in a
#      throwaway venv);
#   4. the tract-only binary (--no-default-features) gives the same `val` report as burn;
#   5. cross build for aarch64-unknown-linux-gnu and `predict` under qemu-user (skipped with a
#      message when the target, the cross gcc or qemu is missing; CURBFUSE_REQUIRE_AARCH64=1
#      makes that a failure).
# Needs: python3 (venv), network for pip. Uses CARGO_TARGET_DIR when set.
set -euo pipefail
cd "$(dirname "$0")/.."
root=$(pwd)
target="${CARGO_TARGET_DIR:-$root/target}"
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

echo "== no burn in the device build"
bash ci/no_burn.sh

echo "== build (train) and device (--no-default-features) binaries"
cargo build --locked --bin curbfuse
cp "$target/debug/curbfuse" "$work/curbfuse-train"
cargo build --locked --no-default-features --bin curbfuse
cp "$target/debug/curbfuse" "$work/curbfuse-device"
full="$work/curbfuse-train"
dev="$work/curbfuse-device"

echo "== tiny model: simulate, train, export"
cat > "$work/tiny.toml" <<'TOML'
[model]
conv_channels = [8, 8, 8, 8, 8]
ann_widths = [16, 16]
head_widths = [32]

[train]
epochs = 2
batch_size = 8
threads = 2
seed = 1
TOML
(cd "$work" && "$full" simulate --out data --frames 64 --seed 11 >/dev/null)
(cd "$work" && "$full" train --config tiny.toml --data data --name ci --no-export >/dev/null)
(cd "$work" && "$full" export --weights runs/train/ci/weights/best --out model.onnx)

echo "== onnx.checker + onnxruntime vs tract"
(cd "$work" && "$dev" predict --model model.onnx --data data --dump dump.json >/dev/null)
python3 -m venv "$work/venv"
"$work/venv/bin/pip" install --quiet onnx onnxruntime numpy
"$work/venv/bin/python" ci/onnx_check.py "$work/model.onnx" "$work/dump.json"

echo "== same val report: burn weights vs the device binary on ONNX"
(cd "$work" && "$full" val --model runs/train/ci/weights/best --data data --split all --json burn.json >/dev/null)
(cd "$work" && "$dev" val --model model.onnx --data data --split all --json tract.json >/dev/null)
cmp "$work/burn.json" "$work/tract.json"
echo "val reports identical"

echo "== aarch64 cross build + predict under qemu"
have_target=$(rustup target list --installed 2>/dev/null | grep -c '^aarch64-unknown-linux-gnu$' || true)
if [ "$have_target" = "0" ] || ! command -v aarch64-linux-gnu-gcc >/dev/null || ! command -v qemu-aarch64 >/dev/null; then
  msg="aarch64 skipped: needs \`rustup target add aarch64-unknown-linux-gnu\` and \`apt-get install gcc-aarch64-linux-gnu libc6-dev-arm64-cross qemu-user\`"
  if [ "${CURBFUSE_REQUIRE_AARCH64:-0}" = "1" ]; then echo "$msg"; exit 1; fi
  echo "$msg"
  exit 0
fi
export CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_LINKER=aarch64-linux-gnu-gcc
export CC_aarch64_unknown_linux_gnu=aarch64-linux-gnu-gcc
cargo build --locked --no-default-features --bin curbfuse --target aarch64-unknown-linux-gnu
arm="$target/aarch64-unknown-linux-gnu/debug/curbfuse"
file "$arm" 2>/dev/null || true
(cd "$work" && qemu-aarch64 -L /usr/aarch64-linux-gnu "$arm" predict --model model.onnx --data data --dump arm.json --json > arm_frames.json)
"$work/venv/bin/python" - "$work/dump.json" "$work/arm.json" <<'PY'
import json, sys
a, b = (json.load(open(p))["logits"] for p in sys.argv[1:3])
d = max(abs(x - y) for p, q in zip(a, b) for x, y in zip(p, q))
print(f"aarch64 (qemu) vs x86_64 tract logits on {len(a)} frames: max |diff| {d:.2e}")
sys.exit(0 if d <= 1e-4 and len(a) == len(b) else 1)
PY
echo "aarch64 predict ok"
