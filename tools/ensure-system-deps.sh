#!/usr/bin/env bash
# System packages fgnav needs: libusb-1.0 (open3d loads it at import time) and, optionally, headless Chromium.
set -euo pipefail
# Headless Chromium: the browser test of the QC report (tests/test_report.py; optional, it skips without).
SUDO=""
if [ "$(id -u)" -ne 0 ] && command -v sudo >/dev/null 2>&1; then SUDO="sudo"; fi
can_install() { [ "$(id -u)" -eq 0 ] || [ -n "$SUDO" ]; }
apt_install() {  # apt_install PACKAGE...: install, updating the package lists once if the first try fails
  $SUDO apt-get install -y -q "$@" >/dev/null 2>&1 || { $SUDO apt-get update -q >/dev/null && $SUDO apt-get install -y -q "$@" >/dev/null; }
}
if ! ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so.0'; then
  if ! can_install; then
    echo "fgnav: libusb-1.0-0 is missing and this user cannot install it; run: apt-get install libusb-1.0-0" >&2
    exit 1
  fi
  echo "fgnav: installing libusb-1.0-0 (needed by open3d) with apt-get" >&2
  apt_install libusb-1.0-0
fi
if ! command -v chromium >/dev/null 2>&1 && command -v apt-get >/dev/null 2>&1; then
  if can_install; then
    echo "fgnav: installing chromium (the report's browser test) with apt-get" >&2
    apt_install chromium || echo "fgnav: chromium could not be installed; the browser test will skip" >&2
  else
    echo "fgnav: chromium missing (apt-get install chromium); the report's browser test will skip" >&2
  fi
fi
