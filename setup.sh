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

# System packages: none are needed yet. Burn's `flex` backend is pure Rust and the
# plots use a bundled font. (Later parts — Box2D, MuJoCo, Gymnasium — add theirs here.)

echo "setup.sh: building probrl (release; a clean build takes about 15 minutes on 2 cores)"
cargo build --release --locked -p probrl-cli
bin_dir="${CARGO_HOME:-$HOME/.cargo}/bin"
mkdir -p "$bin_dir"
install -m 755 target/release/probrl "$bin_dir/probrl"
echo "setup.sh: installed $bin_dir/probrl"
case ":$PATH:" in
    *":$bin_dir:"*) ;;
    *) echo "setup.sh: add $bin_dir to PATH to run \`probrl\`" ;;
esac
