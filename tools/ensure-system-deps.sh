#!/usr/bin/env bash
# System libraries fgnav's wheels need: open3d loads libusb-1.0 at import time.
set -euo pipefail
if ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so.0'; then
  exit 0
fi
echo "fgnav: installing libusb-1.0-0 (needed by open3d) with apt-get" >&2
SUDO=""
if [ "$(id -u)" -ne 0 ]; then
  if command -v sudo >/dev/null 2>&1; then SUDO="sudo"; else
    echo "fgnav: libusb-1.0-0 is missing and this user cannot install it; run: apt-get install libusb-1.0-0" >&2
    exit 1
  fi
fi
$SUDO apt-get install -y -q libusb-1.0-0 >/dev/null 2>&1 || { $SUDO apt-get update -q >/dev/null && $SUDO apt-get install -y -q libusb-1.0-0 >/dev/null; }
