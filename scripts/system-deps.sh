#!/usr/bin/env bash
# Installs the Debian libraries the pipeline needs, when they are missing:
#   libusb-1.0-0  (Open3D 0.20 links it)   libosmesa6 (pyrender's CPU OpenGL)
# As root it calls apt-get directly; otherwise through sudo; with neither it stops
# with the command to run by hand. tests/test_setup.py runs it against fake tools.
set -euo pipefail
need=()
for pkg in libusb-1.0-0 libosmesa6; do
  dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" || need+=("$pkg")
done
[ ${#need[@]} -eq 0 ] && exit 0
echo "Installing Debian packages: ${need[*]}"
if [ "$(id -u)" -eq 0 ]; then
  as_root=()
elif command -v sudo >/dev/null 2>&1; then
  as_root=(sudo)
else
  echo "error: missing Debian packages ${need[*]} and no sudo; as root run: apt-get install -y ${need[*]}" >&2
  exit 1
fi
# `env` carries the variable through sudo and works without it (a bare VAR=value
# after an empty command prefix would be taken as a command name).
if ! { "${as_root[@]}" apt-get update -qq &&
       "${as_root[@]}" env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${need[@]}"; }; then
  echo "error: could not install ${need[*]} with apt-get; install them by hand: apt-get install -y ${need[*]}" >&2
  exit 1
fi
