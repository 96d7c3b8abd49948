#!/usr/bin/env bash
# Installs the Debian packages the project needs, only when one is missing. Run by `make setup`
# (target system-deps) as root, or through sudo when the caller is not root.
#   libusb, libgomp          open3d
#   libegl*, libgl*, mesa    offscreen MuJoCo rendering (MUJOCO_GL=egl)
#   ffmpeg                   video encode/decode
#   postgresql               the server binaries (initdb, pg_ctl under /usr/lib/postgresql/*/bin) for
#                            tests/test_postgres_storage.py, which runs a throwaway cluster in a temp dir;
#                            the Debian service cluster it creates is not used and not started by the tests
#   chromium, chromium-driver  headless browser for tests/test_ui_browser.py (Playwright launches
#                            /usr/bin/chromium; no browser is downloaded)
set -euo pipefail
pkgs=(libusb-1.0-0 libgomp1 libegl1 libgl1 libegl-mesa0 libgl1-mesa-dri ffmpeg
      postgresql chromium chromium-driver)
missing=()
for p in "${pkgs[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -eq 0 ]; then exit 0; fi
echo "installing Debian packages: ${missing[*]}"
SUDO=""
if [ "$(id -u)" -ne 0 ]; then
  if ! command -v sudo >/dev/null 2>&1; then
    echo "install_system_deps.sh: not root and no sudo; install as root: apt-get install ${missing[*]}" >&2
    exit 1
  fi
  SUDO="sudo"
fi
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -qq
$SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
