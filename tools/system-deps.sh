#!/usr/bin/env bash
# Debian packages the project needs beyond Python: Mesa's EGL stack for headless MuJoCo rendering
# (MUJOCO_GL=egl), and a C compiler for the matmul path's small extension (dalewm/_mkl_vendor.c; without
# one the install still succeeds and torch keeps MKL's default kernels). Installs only what is missing;
# does nothing when all are present.
set -euo pipefail
need=()
for pkg in libegl1 libegl-mesa0 libgl1-mesa-dri libopengl0 gcc libc6-dev; do
  dpkg -s "$pkg" >/dev/null 2>&1 || need+=("$pkg")
done
[ ${#need[@]} -eq 0 ] && exit 0
if ! command -v apt-get >/dev/null 2>&1; then
  echo "missing system packages for headless rendering: ${need[*]} (install them with your package manager)" >&2
  exit 1
fi
SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
echo "installing ${need[*]}" >&2
$SUDO apt-get update -qq
DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${need[@]}"
