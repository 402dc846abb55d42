#!/usr/bin/env bash
# Install what rfca needs, only what is missing: Debian's yade and liggghts, and a virtual
# environment (.venv) holding rfca and its Python dependencies. Safe to rerun.
set -euo pipefail
cd "$(dirname "$0")/.."

need_apt=()
command -v yade >/dev/null 2>&1 || need_apt+=(yade)
command -v liggghts >/dev/null 2>&1 || need_apt+=(liggghts)
command -v mpirun >/dev/null 2>&1 || need_apt+=(openmpi-bin)   # LIGGGHTS runs under mpirun
command -v ip >/dev/null 2>&1 || need_apt+=(iproute2)          # loopback in its private netns
command -v unshare >/dev/null 2>&1 || need_apt+=(util-linux)
command -v python3 >/dev/null 2>&1 || need_apt+=(python3)
python3 -m venv --help >/dev/null 2>&1 || need_apt+=(python3-venv)
if [ ${#need_apt[@]} -gt 0 ]; then
  echo "setup: installing Debian packages: ${need_apt[*]}"
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${need_apt[@]}" >/dev/null
fi
# python3 -m venv may exist but lack ensurepip on Debian: python3-venv provides it.
if [ ! -x .venv/bin/python ]; then
  python3 -m venv .venv || { rm -rf .venv; SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo";
    $SUDO apt-get update -qq; DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq python3-venv >/dev/null;
    python3 -m venv .venv; }
fi
stamp=.venv/.rfca-installed
if [ ! -f "$stamp" ] || [ pyproject.toml -nt "$stamp" ]; then
  .venv/bin/python -m pip install -q --upgrade pip
  .venv/bin/python -m pip install -q -e ".[test]"
  touch "$stamp"
fi
