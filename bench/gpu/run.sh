#!/usr/bin/env bash
# bench/gpu/run.sh: run ON THE GPU MACHINE (after bench/gpu/prepare.sh here), one command, < 8 min:
#   1. unpacks the carried GL loader .debs and points EGL at NVIDIA's vendor library,
#   2. installs the carried wheels into a temporary site (nothing of the machine's Python changes),
#   3. runs the GL tests (render pipeline and point renderer) against that EGL,
#   4. `pcvr bench render` at the paper's resolution, 2 x 1512x1680, Tables 1-2 and both point
#      paths (GL_POINTS and the compute rasterizer) on a 20M-point outdoor scene plus the real scan,
#   5. the budget hold (`pcvr bench lod --hold --targets`) on the real samples at the headset's size,
# writing JSON, PNG plots and the log to $OUT (default bench/out/gpu).
# `--smoke` runs every step at a tiny size on whatever GL is here (llvmpipe), so the kit cannot rot:
# tests/bench/test_gpu_kit.py runs it that way.
set -uo pipefail
cd "$(dirname "$0")/../.."
smoke=0
[[ ${1:-} == --smoke ]] && smoke=1
OUT=${OUT:-bench/out/gpu}
mkdir -p "$OUT"
PY=${PYTHON:-python3}
log() { echo "== $*" | tee -a "$OUT/run.log"; }
: >"$OUT/run.log"
status=0
step() {  # step NAME TIMEOUT_S COMMAND...: run one step, its output into the log; a failed step is noted, not fatal
    local name=$1 limit=$2
    shift 2
    log "$name: $*"
    local t0=$SECONDS
    timeout "$limit" "$@" 2>&1 | tee -a "$OUT/run.log"
    local rc=${PIPESTATUS[0]}
    log "$name: exit $rc after $((SECONDS - t0)) s"
    [[ $rc -eq 0 ]] || status=1
}

vendor=""
for f in /usr/local/nvidia/share/glvnd/egl_vendor.d/10_nvidia.json /usr/share/glvnd/egl_vendor.d/10_nvidia.json; do
    [[ -f $f ]] && vendor=$f && break
done
if [[ -n $vendor ]]; then
    if compgen -G "bench/gpu/debs/*.deb" >/dev/null; then
        for f in bench/gpu/debs/*.deb; do dpkg -x "$f" /; done
        ldconfig
    fi
    export __EGL_VENDOR_LIBRARY_FILENAMES=$vendor
    log "EGL vendor: $vendor"
fi

site=$(mktemp -d)
trap 'rm -rf "$site"' EXIT
if compgen -G "bench/gpu/wheels/*.whl" >/dev/null && "$PY" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 12))'; then
    "$PY" -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --target "$site" bench/gpu/wheels/*.whl ||
        { log "the carried wheels did not install"; exit 1; }
    export PYTHONPATH="$site:$PWD"
else
    export PYTHONPATH="$PWD${PYTHONPATH:+:$PYTHONPATH}"
fi
export PYTHONUNBUFFERED=1
log "python $("$PY" -c 'import sys; print(sys.version.split()[0])'); GL: $("$PY" -c 'import moderngl; print(moderngl.create_standalone_context(backend="egl", require=450).info["GL_RENDERER"])' 2>&1 | tail -1)"
pcvr=("$PY" -m services.launcher.cli)

if [[ $smoke -eq 1 ]]; then
    step "GL tests" 120 "$PY" -m pytest -q -p no:cacheprovider -x tests/services/render/pipeline/test_schemes.py
    step "bench render" 120 env PCVR_BENCH_EYE_SIZE=64x72 "${pcvr[@]}" bench render --frames 1 --points 20000 \
        --budget 10000 --no-scan --json "$OUT/render.json" --plot "$OUT/render.png"
else
    step "GL tests" 120 "$PY" -m pytest -q -p no:cacheprovider tests/services/render/pipeline \
        tests/services/render/test_simple_points.py
    step "bench render" 240 env PCVR_BENCH_EYE_SIZE=1512x1680 "${pcvr[@]}" bench render --frames 3 --points 20000000 \
        --budget 3000000 --json "$OUT/render.json" --plot "$OUT/render.png"
    step "budget hold" 110 "${pcvr[@]}" bench lod --hold --targets 0.25 0.5 0.75 --scale 1.4 --settle 6 \
        --hold-out "$OUT/lod_targets.json" --hold-plot "$OUT/lod_targets.png"
fi
log "done: $(ls "$OUT" | tr '\n' ' ')"
exit $status
