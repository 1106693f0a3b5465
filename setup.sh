#!/usr/bin/env bash
# Installs everything probrl needs on a fresh Debian machine that has the Rust
# toolchain, then builds the `probrl` binary in release mode and installs it into
# ~/.cargo/bin (on PATH for rustup installs). Safe to run again: it only rebuilds what
# changed. Usage: ./setup.sh && probrl toy
set -euo pipefail
cd "$(dirname "$0")"

if ! command -v cargo >/dev/null 2>&1; then
    echo "setup.sh: cargo not found; install the Rust toolchain (rustup) first" >&2
    exit 1
fi

# System packages: the Box2D build and the Python side, and EGL with Mesa's software
# driver, through which MuJoCo renders offscreen where there is no GPU driver (Burn's
# `flex` backend is pure Rust and plots use a bundled font). Only missing ones are
# installed.
packages="cmake g++ pkg-config python3-venv python3-dev swig libegl1 libegl-mesa0 libgl1-mesa-dri"
missing=""
for p in $packages; do
    dpkg -s "$p" >/dev/null 2>&1 || missing="$missing $p"
done
if [ -n "$missing" ]; then
    echo "setup.sh: installing apt packages:$missing"
    sudo_cmd=""
    [ "$(id -u)" -ne 0 ] && sudo_cmd="sudo"
    $sudo_cmd apt-get update -qq
    # shellcheck disable=SC2086
    $sudo_cmd apt-get install -y -qq $missing
fi

# The pinned Python environment: Gymnasium 1.4.0 for fixtures and benchmark baselines.
python="${PYTHON:-python3}"
if [ ! -x .venv/bin/python ]; then
    "$python" -m venv .venv
fi
if ! .venv/bin/pip freeze 2>/dev/null | grep -qx "gymnasium==1.4.0" \
    || ! .venv/bin/pip freeze 2>/dev/null | grep -qx "mujoco==3.17.0"; then
    echo "setup.sh: installing requirements-gym.txt into .venv"
    .venv/bin/pip install -q --upgrade pip
    .venv/bin/pip install -q -r requirements-gym.txt
fi

# libmujoco.so for the `mujoco` feature: the wheel's library under the name the linker
# looks for (.cargo/config.toml points MUJOCO_DYNAMIC_LINK_DIR here).
mujoco_lib=$(.venv/bin/python -c 'import mujoco, os; print(os.path.dirname(mujoco.__file__))')
mkdir -p .venv/mujoco-lib
ln -sf "$mujoco_lib/libmujoco.so.3.17.0" .venv/mujoco-lib/libmujoco.so
ln -sf "$mujoco_lib/libmujoco.so.3.17.0" .venv/mujoco-lib/libmujoco.so.3.17.0

echo "setup.sh: building probrl with the MuJoCo tasks (release; a clean build takes about 15 minutes on 2 cores)"
cargo build --release --locked -p probrl-cli --features mujoco
# The Python package `probrl` (python/) into .venv, with the MuJoCo tasks: the
# release wheel shares the binary's build.
echo "setup.sh: building the Python package probrl into .venv"
.venv/bin/pip install -q "maturin>=1.9,<2"
rm -rf target/wheels
.venv/bin/maturin build --release --features mujoco --auditwheel skip --locked -m python/Cargo.toml --out target/wheels
.venv/bin/pip install -q --force-reinstall --no-deps target/wheels/probrl-*.whl
bin_dir="${CARGO_HOME:-$HOME/.cargo}/bin"
mkdir -p "$bin_dir"
install -m 755 target/release/probrl "$bin_dir/probrl"
echo "setup.sh: installed $bin_dir/probrl"
case ":$PATH:" in
    *":$bin_dir:"*) ;;
    *) echo "setup.sh: add $bin_dir to PATH to run \`probrl\`" ;;
esac
