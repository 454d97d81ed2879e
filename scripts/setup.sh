#!/usr/bin/env bash
# One-time set-up on a fresh machine: system packages (as root), then a virtual
# environment with the project and its test extras. Safe to run again.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}

have_llvm16() {
  # Dr.Jit needs libLLVM >= 16 (15 aborts volpath renders).
  ls /usr/lib/*/libLLVM*.so* /usr/lib/llvm-*/lib/libLLVM*.so* 2>/dev/null \
    | grep -Eq 'libLLVM(-|\.so\.)(1[6-9]|[2-9][0-9])|llvm-(1[6-9]|[2-9][0-9])/'
}

need_pkgs=()
have_llvm16 || need_pkgs+=(libllvm19)
# Headless Chromium: the report test opens the page and checks every figure loads.
command -v chromium >/dev/null 2>&1 || need_pkgs+=(chromium)
# Headless OpenGL on the CPU (EGL + Mesa llvmpipe): tests/test_shader.py runs the exported shaders.
for pkg in libegl1 libegl-mesa0 libgl1-mesa-dri; do
  dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q 'install ok installed' || need_pkgs+=("$pkg")
done
if [ ${#need_pkgs[@]} -gt 0 ]; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
    echo "setup: installing system packages: ${need_pkgs[*]}"
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq
    apt-get install -y -qq --no-install-recommends "${need_pkgs[@]}" >/dev/null
  else
    echo "setup: please install: ${need_pkgs[*]} (needs root and apt-get)" >&2
  fi
fi

if [ ! -x .venv/bin/python ]; then
  "$PY" -m venv .venv
fi
.venv/bin/python -m pip install -q --upgrade pip >/dev/null
.venv/bin/python -m pip install -q -e '.[test]'
.venv/bin/hazestudy doctor --no-render
