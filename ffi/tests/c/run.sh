#!/usr/bin/env bash
# Builds ffi/tests/c/check.c with the system C compiler against libfxz_ffi.a and
# libfxz_ffi.so and runs it on every valid spec vector (frame CRCs from valid.json), on the
# error paths, and on an implicit-basis corpus file against `fxz decode`'s PC2 of it.
# Usage (repository root): bash ffi/tests/c/run.sh [CORPUS.fxz-source]
# FXZ_PROFILE=release checks the release libraries; the default, the dev profile (the
# dependencies optimised, see Cargo.toml), reuses what `cargo test` built and saves CI two
# release builds.
set -euo pipefail
cd "$(dirname "$0")/../../.."
cc=${CC:-cc}
profile=${FXZ_PROFILE:-dev}
case "$profile" in
  dev) lib=target/debug ;;
  *) lib=target/$profile ;;
esac
cargo build -p fxz-ffi --profile "$profile" --quiet
if [ "$profile" = dev ]; then
  # The fxz binary `cargo test` builds (its dev-dependencies change the features of shared
  # crates, so a plain `cargo build --bin fxz` would compile faer again).
  cargo test --no-run --quiet
else
  cargo build --profile "$profile" --quiet --bin fxz
fi
out=$(mktemp -d)
"$cc" -std=c99 -Wall -Wextra -Werror -O2 -Iffi/include ffi/tests/c/check.c "$lib/libfxz_ffi.a" \
  -lpthread -ldl -lm -o "$out/check_static"
"$cc" -std=c99 -Wall -Wextra -Werror -O2 -Iffi/include ffi/tests/c/check.c -L"$lib" -lfxz_ffi \
  -Wl,-rpath,"$PWD/$lib" -lm -o "$out/check_shared"
for bin in "$out/check_static" "$out/check_shared"; do
  n=0
  while read -r file crcs; do
    # shellcheck disable=SC2086
    "$bin" crc "spec/vectors/$file" $crcs
    n=$((n + 1))
  done < <(jq -r '.[] | "\(.file) \(.frame_crc32 | join(" "))"' spec/vectors/valid.json)
  p=0
  while read -r file weights; do
    # shellcheck disable=SC2086
    "$bin" pose "spec/vectors/$file" $weights
    p=$((p + 1))
  done < <(jq -r '.[] | select(.info.targets > 0) | "\(.file) \(.info.default_weights | map(tostring) | join(" "))"' spec/vectors/valid.json)
  "$bin" errors spec/vectors/expr_implicit_residual.fxz
  "$bin" errors spec/vectors/frames_stored_residual.fxz
  echo "$(basename "$bin"): $n spec vectors match their frame CRCs, $p their default weights; error paths hold"
done
src=${1:-../shared/corpora/facecap/facecap_plain.glb}
"$lib/fxz" encode "$src" "$out/corpus.fxz" --max-error 0.1% --control-points 64 >/dev/null
"$lib/fxz" decode "$out/corpus.fxz" "$out/corpus.pc2" >/dev/null
"$out/check_static" pc2 "$out/corpus.fxz" "$out/corpus.pc2"
"$out/check_shared" pc2 "$out/corpus.fxz" "$out/corpus.pc2"
rm -rf "$out"
