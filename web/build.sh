#!/usr/bin/env bash
# Builds the WebAssembly decoder (the C ABI crate, ffi/, compiled for wasm32: pure Rust, no C
# toolchain) into web/fxz.wasm. Run from anywhere: bash web/build.sh
set -euo pipefail
cd "$(dirname "$0")/.."
rustup target list --installed 2>/dev/null | grep -qx wasm32-unknown-unknown \
  || rustup target add wasm32-unknown-unknown
cargo build -p fxz-ffi --profile wasm --target wasm32-unknown-unknown --quiet
cp target/wasm32-unknown-unknown/wasm/fxz_ffi.wasm web/fxz.wasm
bytes=$(wc -c < web/fxz.wasm)
gz=$(gzip -9 -c web/fxz.wasm | wc -c)
echo "web/fxz.wasm: $bytes bytes ($gz gzipped)"
