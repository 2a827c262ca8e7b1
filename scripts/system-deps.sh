#!/usr/bin/env bash
# Installs the system packages odip needs on Debian/Ubuntu, if missing:
# Mesa's software Vulkan driver (lavapipe) and the Vulkan loader, so the
# renderer works on a machine without a GPU; Mesa's GL driver (the fallback);
# and a C compiler (bundled SQLite, the tests' stand-in libraries).
set -euo pipefail
need=()
ldconfig -p 2>/dev/null | grep -q 'libvulkan.so.1' || need+=(libvulkan1)
ls /usr/share/vulkan/icd.d/lvp_icd*.json >/dev/null 2>&1 || need+=(mesa-vulkan-drivers)
# Mesa's GL driver (EGL + llvmpipe): the renderer's fallback without Vulkan, and the
# backend tests/python/test_second_llvm.py checks the clear error on
ldconfig -p 2>/dev/null | grep -q 'libEGL_mesa.so.0' || need+=(libegl1 libegl-mesa0)
ls /usr/lib/*/dri/swrast_dri.so >/dev/null 2>&1 || need+=(libgl1-mesa-dri)
# a C compiler: the linker of every Rust binary, and the bundled SQLite of the run database
command -v cc >/dev/null 2>&1 || need+=(gcc libc6-dev)
if [ ${#need[@]} -gt 0 ]; then
  SUDO=""
  [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  echo "odip: installing ${need[*]}"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${need[@]}" >/dev/null
fi
