#!/usr/bin/env bash
# Mesa's software Vulkan driver (lavapipe), so that the test suite's wgpu tests
# (tests/gpu_cli.rs) run on a machine without a GPU. Installs Debian's mesa-vulkan-drivers when
# its ICD is missing.
set -euo pipefail
if ls /usr/share/vulkan/icd.d/lvp_icd.*.json >/dev/null 2>&1; then
  exit 0
fi
echo "installing Mesa's software Vulkan driver (lavapipe)"
sudo=""
if [ "$(id -u)" != 0 ]; then sudo="sudo"; fi
$sudo apt-get update -qq
DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq --no-install-recommends mesa-vulkan-drivers
