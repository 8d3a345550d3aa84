#!/usr/bin/env bash
# Cross-check of `curbfuse import --bag` with a peer ROS 2 bag writer: mcap-ros2-support (PyPI,
# in a throwaway venv) writes a small bag (Image rgb8/bgr8/mono8, CompressedImage PNG,
# the LeddarSDK driver's PointCloud2, a 16-range LaserScan); it is imported twice (once per
# Leddar message type) and every frame is compared with what was written; the dataset passes
# `check` and `train`/`val` run on it. Needs python3 (venv) and network for pip.
set -euo pipefail
cd "$(dirname "$0")/.."
root=$(pwd)
target="${CARGO_TARGET_DIR:-$root/target}"
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

cargo build --locked --bin curbfuse
bin="$target/debug/curbfuse"
python3 -m venv "$work/venv"
"$work/venv/bin/pip" install --quiet mcap-ros2-support
py="$work/venv/bin/python"

"$py" ci/bag_peer.py write "$work/walk.mcap" "$work/expected.json"
"$bin" import --bag "$work/walk.mcap" --list
cat > "$work/labels.csv" <<'CSV'
session,start_ms,end_ms,label
walk-a,1700000000000,1700000000400,negative
walk-a,1700000000400,1700000000800,positive
walk-b,1700000000800,1700000001200,negative
walk-b,1700000001200,1700000001600,positive
CSV
"$bin" import --bag "$work/walk.mcap" --camera-topic /camera --leddar-topic /leddar/scan_raw \
  --labels "$work/labels.csv" --out "$work/cloud"
"$py" ci/bag_peer.py compare "$work/expected.json" "$work/cloud" camera cloud
"$bin" import --bag "$work/walk.mcap" --camera-topic /camera/compressed --leddar-topic /leddar/scan \
  --labels "$work/labels.csv" --out "$work/scan"
"$py" ci/bag_peer.py compare "$work/expected.json" "$work/scan" compressed scan
"$bin" check --data "$work/cloud"
cat > "$work/tiny.toml" <<'TOML'
[data]
sim_mix = 0

[model]
conv_channels = [4, 4, 4, 4, 4]
ann_widths = [8, 8]
head_widths = [16]

[train]
epochs = 1
min_steps = 0
batch_size = 8
ema_decay = 0.0
threads = 2
seed = 1
TOML
(cd "$work" && "$bin" train --config tiny.toml --data cloud --name bag --no-export >/dev/null)
(cd "$work" && "$bin" val --model runs/train/bag/weights/best --data cloud --split all)
echo "bag cross-check ok"
