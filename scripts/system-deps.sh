#!/usr/bin/env bash
# Installs the system packages odip needs on Debian/Ubuntu, if missing:
# Mesa's software Vulkan driver (lavapipe) and the Vulkan loader, so the
# renderer works on a machine without a GPU; and a C compiler (bundled SQLite).
set -euo pipefail
need=()
ldconfig -p 2>/dev/null | grep -q 'libvulkan.so.1' || need+=(libvulkan1)
ls /usr/share/vulkan/icd.d/lvp_icd*.json >/dev/null 2>&1 || need+=(mesa-vulkan-drivers)
# a C compiler: the linker of every Rust binary, and the bundled SQLite of the run database
command -v cc >/dev/null 2>&1 || need+=(gcc libc6-dev)
if [ ${#need[@]} -gt 0 ]; then
  SUDO=""
  [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  echo "odip: installing ${need[*]}"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${need[@]}" >/dev/null
fi
