#!/usr/bin/env bash
# Sets up a fresh Debian 12 machine for visreach: the Vulkan driver SAPIEN renders with, and a
# virtual environment with the CPU build of torch and the project. Safe to run again.
set -euo pipefail
cd "$(dirname "$0")/.."
VENV=${VENV:-.venv}
PYTHON=${PYTHON:-python3}

# SAPIEN 3 needs a recent Mesa lavapipe: Debian 12's 22.3 finds no device, bookworm-backports' works.
if ! ls /usr/share/vulkan/icd.d/lvp_icd*.json >/dev/null 2>&1 || ! dpkg --compare-versions \
    "$(dpkg-query -W -f='${Version}' mesa-vulkan-drivers 2>/dev/null || echo 0)" ge 24; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    . /etc/os-release
    if [ "${VERSION_CODENAME:-}" = bookworm ] && ! grep -rqs bookworm-backports /etc/apt/sources.list /etc/apt/sources.list.d; then
      echo "deb http://deb.debian.org/debian bookworm-backports main" > /etc/apt/sources.list.d/bookworm-backports.list
    fi
    apt-get update -qq
    if [ "${VERSION_CODENAME:-}" = bookworm ]; then
      DEBIAN_FRONTEND=noninteractive apt-get install -y -qq -t bookworm-backports mesa-vulkan-drivers libvulkan1 >/dev/null
    else
      DEBIAN_FRONTEND=noninteractive apt-get install -y -qq mesa-vulkan-drivers libvulkan1 >/dev/null
    fi
  else
    echo "warning: no recent Vulkan driver; install mesa-vulkan-drivers (>= 24) for the SAPIEN sensors" >&2
  fi
fi

# The report test opens the report in a real headless browser.
if ! command -v chromium >/dev/null && [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
  apt-get update -qq
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null || echo "warning: chromium not installed; the browser test will be skipped" >&2
fi

if [ ! -x "$VENV/bin/python" ]; then
  "$PYTHON" -m venv "$VENV"
fi
PIP="$VENV/bin/python -m pip --disable-pip-version-check -q"
# torch first and pinned: left to the resolver, it pulls a multi-GB CUDA build.
$VENV/bin/python -c "import torch" 2>/dev/null || $PIP install torch==2.13.0
$PIP install -e ".[test,ray,render]"
touch "$VENV/.installed"
