#!/usr/bin/env bash
# One ARSM training epoch of the one-layer categorical VAE: probrl beside the PyTorch
# reference (scripts/bench_vae_pytorch.py), in the same session on the same machine.
# Usage: scripts/bench_vae.sh [PYTHON_WITH_TORCH] ; MNIST from $PROBRL_DATA_DIR.
set -euo pipefail
cd "$(dirname "$0")/.."
python="${1:-.venv-bench/bin/python}"
: "${PROBRL_DATA_DIR:=../shared/data/mnist}"
export PROBRL_DATA_DIR
cargo build --release -p probrl-cli --quiet
out="$(mktemp -d)"
./target/release/probrl vae --estimator arsm --epochs 1 --quiet --out "$out/probrl" | tail -1
"$python" scripts/bench_vae_pytorch.py --data-dir "$PROBRL_DATA_DIR" --threads "$(nproc)"
rm -rf "$out"
