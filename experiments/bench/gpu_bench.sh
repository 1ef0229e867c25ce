#!/usr/bin/env bash
# One-command accelerator benchmark (<= 8 minutes): particle-steps/s of the N = 250
# micro-sorter step and of a bed at N = 2000 and 20 000, batch 1 / 8 / 64, float32 and
# float64, each on the fused and the XLA path, then as the budget allows 1 024 copies of
# the sorter and a bed of 10^6 grains -> experiments/bench/out/gpu_bench.json (see
# gpu_bench.py).
#
#   bash experiments/bench/gpu_bench.sh            # from the repository root
#   CPU_SIZES=1 BUDGET=120 bash experiments/bench/gpu_bench.sh   # tiny sizes (CPU fallback test)
#
# The GPU image has jax 0.11 (CUDA) but no jax-md.  Fetch the wheels once, on a machine
# with internet, into .whl/ at the repository root (an untracked, not git-ignored folder
# travels with the working tree):
#
#   pip download --no-deps --only-binary=:all: --python-version 3.12 \
#     --platform manylinux2014_x86_64 --platform manylinux_2_17_x86_64 -d .whl \
#     jax-md==0.2.29 e3nn-jax jraph ml-collections frozendict flax optax absl-py \
#     msgpack rich treescope pyyaml sympy mpmath attrs markdown-it-py mdurl pygments \
#     typing-extensions charset-normalizer
#
# (what `from jax_md import partition, space` imports, checked against sys.modules with
# jax-md 0.2.29: absl, attrs, e3nn_jax, flax, jraph, ml_collections, msgpack, optax,
# rich, scipy, sympy, treescope, yaml, charset_normalizer, mpmath; rich needs
# markdown-it-py/mdurl/pygments.  scipy and numpy come with jax.  Wheels the image
# already has are harmless: --target puts ours first on PYTHONPATH.)
#
# The CUDA kernels (jaxdem/engine/kernels/pairs.cu, walls.cu) are built with nvcc on first use.  If
# the GPU machine has no nvcc, build them here and carry the library in .whl/ (it then sets
# JAXDEM_CUDA_KERNELS):
#
#   python -c "from pathlib import Path; from jaxdem.engine.kernels import build; \
#     build.compile_cuda_library(Path('.whl/jaxdem_kernels_cuda.so'))"
#
# The cached pour of the N = 250 sorter (JAXDEM_CACHE_DIR, default here
# experiments/bench/out/cache) is git-ignored: carry that folder to the GPU machine, or
# the first sorter case pours (about a minute).  If jax_md still does not import, the
# sorter runs with all pairs and the bed cases are skipped (reported in the JSON).
set -euo pipefail
cd "$(dirname "$0")/../.."
PY=${PYTHON:-python3}
if compgen -G ".whl/*.whl" > /dev/null; then
  "$PY" -m pip install -q --no-index --no-deps --no-compile --target /tmp/site .whl/*.whl
  export PYTHONPATH=/tmp/site:${PYTHONPATH:-}
fi
export PYTHONPATH=$PWD:${PYTHONPATH:-}     # jaxdem from this tree (no install needed)
if [[ -f .whl/jaxdem_kernels_cuda.so ]]; then export JAXDEM_CUDA_KERNELS=$PWD/.whl/jaxdem_kernels_cuda.so; fi
export JAXDEM_CACHE_DIR=${JAXDEM_CACHE_DIR:-$PWD/experiments/bench/out/cache}
"$PY" -c "import jax; print('jax', jax.__version__, jax.devices())"
ARGS=(--budget "${BUDGET:-400}")
if [[ -n "${CPU_SIZES:-}" ]]; then ARGS+=(--cpu-sizes); fi
exec timeout "${TIMEOUT:-470}" "$PY" experiments/bench/gpu_bench.py "${ARGS[@]}" "$@"
