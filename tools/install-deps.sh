#!/usr/bin/env bash
# Installs the Debian packages endodepth needs to build, test and run on PoCL, skipping those already present.
# Usage: tools/install-deps.sh   (as root, or with sudo available)
set -euo pipefail

packages=(
  g++ make cmake pkg-config
  # OpenCL: the ICD loader, headers, the C++ bindings and PoCL's CPU device (clinfo for diagnostics)
  ocl-icd-opencl-dev opencl-headers opencl-clhpp-headers pocl-opencl-icd clinfo
  # libraries
  libeigen3-dev libopencv-dev libopenexr-dev nlohmann-json3-dev libcli11-dev libfmt-dev libarchive-dev
  # data-parallel training (optional in the build; tested in CI)
  libopenmpi-dev openmpi-bin
  # tests and benchmarks
  libgtest-dev libgmock-dev libbenchmark-dev
  # report.html: three.js (copied next to the report) and headless Chromium for its test
  libjs-three chromium
)

missing=()
for p in "${packages[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
    missing+=("$p")
  fi
done

if [ ${#missing[@]} -eq 0 ]; then
  echo "install-deps: all ${#packages[@]} packages are installed"
  exit 0
fi

echo "install-deps: installing ${missing[*]}"
sudo=""
if [ "$(id -u)" -ne 0 ]; then
  if command -v sudo >/dev/null 2>&1; then sudo="sudo"; else
    echo "install-deps: not root and no sudo; install these as root: ${missing[*]}" >&2
    exit 1
  fi
fi
export DEBIAN_FRONTEND=noninteractive
$sudo apt-get update -qq
$sudo apt-get install -y -qq --no-install-recommends "${missing[@]}"
