#!/usr/bin/env bash
# Set up what `make demo` and `make test` need on a fresh machine:
#  - system libraries (libusb-1.0-0 for Open3D; pcl-tools for the parity tests with --with-pcl),
#    installed with apt when run as root, otherwise a clear message with the command to run;
#  - a virtual environment in .venv with the pinned versions of requirements.lock.
set -euo pipefail
cd "$(dirname "$0")/.."

PYTHON=${PYTHON:-python3.11}
WITH_PCL=0
for arg in "$@"; do
  case "$arg" in
    --with-pcl) WITH_PCL=1 ;;
    *) echo "setup.sh: unknown option $arg" >&2; exit 2 ;;
  esac
done

have_lib() { ldconfig -p 2>/dev/null | grep -q "$1"; }

missing=()
have_lib 'libusb-1.0.so.0' || missing+=(libusb-1.0-0)
have_lib 'libgomp.so.1' || missing+=(libgomp1)
if [ "$WITH_PCL" = 1 ] && ! command -v pcl_voxel_grid >/dev/null 2>&1; then
  missing+=(pcl-tools)
fi

if [ ${#missing[@]} -gt 0 ]; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
    echo "setup: installing system packages: ${missing[*]}"
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq
    apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
  else
    required=()
    for p in "${missing[@]}"; do [ "$p" != pcl-tools ] && required+=("$p"); done
    if [ ${#required[@]} -gt 0 ]; then
      echo "setup: missing system packages: ${required[*]}" >&2
      echo "setup: run:  sudo apt-get install -y ${missing[*]}" >&2
      exit 1
    fi
    echo "setup: pcl-tools not installed: the PCL parity tests will be skipped." >&2
    echo "setup: to run them:  sudo apt-get install -y pcl-tools" >&2
  fi
fi

if ! command -v "$PYTHON" >/dev/null 2>&1; then
  echo "setup: $PYTHON not found; install Python 3.11 (or set PYTHON=/path/to/python3.11)" >&2
  exit 1
fi

stamp=.venv/.installed
if [ ! -f "$stamp" ] || [ requirements.lock -nt "$stamp" ] || [ pyproject.toml -nt "$stamp" ]; then
  if [ ! -x .venv/bin/python ]; then
    echo "setup: creating .venv with $PYTHON"
    "$PYTHON" -m venv .venv
  fi
  echo "setup: installing pinned dependencies into .venv (requirements.lock)"
  # (this machine's pip config may add find-links folders that do not exist: hide that noise)
  quiet_pip() {
    .venv/bin/python -m pip install -q --disable-pip-version-check "$@" 2>&1 \
      | { grep -v "^WARNING: Location 'file://" || true; }
  }
  quiet_pip -r requirements.lock
  quiet_pip --no-deps -e .
  .venv/bin/python -m ipykernel install --sys-prefix --name python3 >/dev/null
  touch "$stamp"
fi
