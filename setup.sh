#!/usr/bin/env bash
# Sets up pcvr on a fresh machine: system libraries for headless OpenGL (EGL on Mesa), then a
# virtual environment in .venv/ with pcvr and its dependencies. Safe to run again: it only installs
# what is missing. `--test` adds the test tools.
set -euo pipefail
cd "$(dirname "$0")"
extras="."
[ "${1:-}" = "--test" ] && extras=".[test]"

need_apt=()
# EGL/GL on Mesa (headless rendering) and what Qt's offscreen platform needs (the control panel)
for lib in libEGL.so.1 libEGL_mesa.so.0 libGL.so.1 libxkbcommon.so.0 libfontconfig.so.1 libdbus-1.so.3 libglib-2.0.so.0; do
  ldconfig -p 2>/dev/null | grep -q "$lib" || need_apt+=("$lib")
done
ls /usr/lib/*/dri/swrast_dri.so >/dev/null 2>&1 || ls /usr/lib/*/dri/kms_swrast_dri.so >/dev/null 2>&1 || need_apt+=(dri)
apt_pkgs=()
[ ${#need_apt[@]} -gt 0 ] && apt_pkgs+=(libegl1 libegl-mesa0 libgl1 libgl1-mesa-dri libgbm1 libxkbcommon0 libfontconfig1 libdbus-1-3 libglib2.0-0)
# the tests open the desktop backend's window on a virtual X server
[ "${1:-}" = "--test" ] && ! command -v Xvfb >/dev/null 2>&1 && apt_pkgs+=(xvfb) && need_apt+=(Xvfb)
if [ ${#apt_pkgs[@]} -gt 0 ]; then
  echo "setup: installing system libraries with apt-get (missing: ${need_apt[*]})"
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${apt_pkgs[@]}" >/dev/null
fi

PY=${PYTHON:-python3}
[ -x .venv/bin/python ] || "$PY" -m venv .venv
hash=$(sha1sum < pyproject.toml | cut -c1-12)
stamp=".venv/.pcvr-installed-$hash-${extras//[^a-z]/}"
# an environment set up with the test tools also serves the main job
if [ ! -f "$stamp" ] && ! { [ "$extras" = "." ] && [ -f ".venv/.pcvr-installed-$hash-test" ]; }; then
  echo "setup: installing pcvr and its Python dependencies into .venv/"
  .venv/bin/python -m pip install -q --upgrade pip
  .venv/bin/python -m pip install -q -e "$extras"
  echo "setup: compiling the kd-tree build and LoD selection kernels (numba cache, ~40 s once)"
  .venv/bin/python -c "from services.launcher.warm import warm_up_kernels; warm_up_kernels()"
  rm -f .venv/.pcvr-installed-*; touch "$stamp"
fi
