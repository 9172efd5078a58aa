#!/usr/bin/env bash
# PyTorch CPU baseline for `uavirs bench update --algo hmca`: makes bench/pytorch/.venv with torch
# from PyPI (once), runs the numerical checks, then times one HMCA update in fp32 and
# bf16-autocast at 1 and 2 threads, one JSON line per run.
#
#   bash bench/pytorch/run.sh                      # ITERS=20 WARMUP=3 REPEATS=3
#   ITERS=3 REPEATS=1 bash bench/pytorch/run.sh    # smoke test
#   UAVIRS_BIN=target/release/uavirs bash bench/pytorch/run.sh   # interleave the Rust bench
#
# PyPI has no CPU-only torch wheel for Linux x86_64: `pip install torch` brings the CUDA build
# and its nvidia-* wheels (~5.6 GB in the venv). It runs on the CPU all the same (no GPU is
# touched), and `--no-deps` does not work: `import torch` needs the CUDA libraries to load.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
TORCH_VERSION="${TORCH_VERSION:-2.16.0}"
ITERS="${ITERS:-20}"
WARMUP="${WARMUP:-3}"
REPEATS="${REPEATS:-3}"
PY="$here/.venv/bin/python"
if [ -n "${UAVIRS_BIN:-}" ]; then
    UAVIRS_BIN="$(cd "$(dirname "$UAVIRS_BIN")" && pwd)/$(basename "$UAVIRS_BIN")"
fi
cd "$here"

if [ ! -x "$PY" ]; then
    python3 -m venv .venv
fi
if ! "$PY" -c "import torch, numpy" 2>/dev/null; then
    "$PY" -m pip install --quiet --upgrade pip
    "$PY" -m pip install --quiet "torch==$TORCH_VERSION" numpy
fi
"$PY" -c "import torch; print('torch', torch.__version__, 'cpu capability', torch.backends.cpu.get_cpu_capability())" >&2

"$PY" hmca_update.py --check >&2

for threads in 1 2; do
    for precision in fp32 bf16-autocast; do
        "$PY" hmca_update.py --threads "$threads" --precision "$precision" \
            --iters "$ITERS" --warmup "$WARMUP" --repeats "$REPEATS" --json
        if [ -n "${UAVIRS_BIN:-}" ]; then
            rust_precision=fp32
            [ "$precision" = bf16-autocast ] && rust_precision=bf16
            "$UAVIRS_BIN" bench update --algo hmca --threads "$threads" \
                --precision "$rust_precision" --iters "$ITERS" --json
        fi
    done
done
