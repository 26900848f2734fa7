#!/usr/bin/env bash
# Set up qadasim on a fresh Debian 12 / Ubuntu 24.04 machine and run one job:
#   bash scripts/setup.sh main   # install, then the main job on the bundled default scene
#   bash scripts/setup.sh test   # install, then the test suite
# Installs Debian's libllvm19 (Mitsuba/Dr.Jit crash with the default libLLVM 15) and a virtual
# environment in .venv with qadasim and its dependencies.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
job="${1:-}"
case "$job" in main|test) ;; *) echo "usage: bash scripts/setup.sh main|test" >&2; exit 2;; esac

SUDO=""
[ "$(id -u)" -ne 0 ] && SUDO="sudo"
pkgs=()
# read ldconfig's list whole: with pipefail, grep -q closing the pipe early made ldconfig fail (SIGPIPE)
# at random, and the package was installed again on every run
grep -q 'libLLVM.so.19\|libLLVM-19' <<<"$(ldconfig -p 2>/dev/null || true)" || pkgs+=(libllvm19)
command -v python3 >/dev/null || pkgs+=(python3)
python3 -c 'import ensurepip' 2>/dev/null || pkgs+=(python3-venv)
# the test job renders every report page in headless Chromium (tests/report)
if [ "$job" = test ] && ! command -v chromium >/dev/null; then pkgs+=(chromium); fi
if [ "${#pkgs[@]}" -gt 0 ]; then
  echo "[setup] apt-get install ${pkgs[*]}"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${pkgs[@]}" >/dev/null
fi
python3 - <<'PY'
import sys
if sys.version_info < (3, 11):
    sys.exit(f"qadasim needs Python >= 3.11, found {sys.version.split()[0]}")
PY
[ -x .venv/bin/python ] || python3 -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip
.venv/bin/python -m pip install -q -e '.[test]'
export PATH="$PWD/.venv/bin:$PATH"

if [ "$job" = test ]; then
  exec python -m pytest -q --durations=15     # the 15 slowest tests listed at the end
fi
# main job: the paper's Figs. 3-6 study on a coarse grid, end to end through the signal chain, and
# its report (figures, tables, HTML) in results/quick/report (see README)
qadasim study quick --out results/quick --resume --report
echo "[setup] report: results/quick/report/index.html"
