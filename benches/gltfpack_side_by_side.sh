#!/usr/bin/env bash
# Side-by-side figures for issue 4: `gltfpack -cc` (npm gltfpack) and `fxz encode` on the same
# glb inputs, both measured by `fxz compare` against the input (same metrics, same vertex
# correspondence), with wall time and peak memory (/usr/bin/time).
# Usage: bash benches/gltfpack_side_by_side.sh [FILES...]   (from the repository root;
# needs node/npm and ../shared/corpora). Prints a Markdown table.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
work=${TMPDIR:-/tmp}/fxz-gltfpack
mkdir -p "$work"
if [ ! -x "$work/node_modules/.bin/gltfpack" ]; then
  (cd "$work" && npm install --silent --no-audit --no-fund gltfpack >/dev/null)
fi
gltfpack="$work/node_modules/.bin/gltfpack"
cargo build --release --quiet --manifest-path "$root/Cargo.toml"
fxz="$root/target/release/fxz"
files=("$@")
if [ ${#files[@]} -eq 0 ]; then
  c="$root/../shared/corpora"
  files=("$c/facecap/facecap_plain.glb" "$c/derived/ict_facecap_anim.glb"
         "$c/ict-facekit/ict_facekit_expressions.glb" "$c/threejs/Horse.glb"
         "$c/threejs/RobotExpressive.glb")
fi
measure() { # measure CMD... -> "seconds peakMB"
  /usr/bin/time -f "%e %M" -o "$work/time.txt" "$@" >/dev/null 2>&1
  awk '{printf "%.2f %.0f", $1, $2/1024}' "$work/time.txt"
}
echo "| input | input bytes | tool | bytes | ratio | max % | p99 % | rms % | KG % | encode s / MB | decode s / MB |"
echo "|---|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|"
for f in "${files[@]}"; do
  b=$(basename "$f" .glb)
  in_bytes=$(stat -c %s "$f")
  row() { # tool out_glb enc_time dec_time bytes
    j=$("$fxz" compare "$f" "$2" --json)
    e=$(echo "$j" | jq -r '.error | [.max_rel*100, .p99_rel*100, .rms_rel*100, .kg_percent] | map(. * 10000 | round / 10000) | @tsv')
    read -r mx p99 rms kg <<<"$e"
    echo "| $b | $in_bytes | $1 | $5 | $(awk "BEGIN{printf \"%.1f\", $in_bytes/$5}") | $mx | $p99 | $rms | $kg | $3 | $4 |"
  }
  t=$(measure "$gltfpack" -i "$f" -o "$work/$b.gltfpack.glb" -cc)
  row "gltfpack -cc" "$work/$b.gltfpack.glb" "${t// / s / } MB" "—" "$(stat -c %s "$work/$b.gltfpack.glb")"
  gp_max=$("$fxz" compare "$f" "$work/$b.gltfpack.glb" --json | jq -r '.error.max_rel*100')
  for budget in 0.1% "$(awk "BEGIN{m=$gp_max; if (m < 0.01) m = 0.01; printf \"%.4f%%\", m}")"; do
    t=$(measure "$fxz" encode "$f" "$work/$b.fxz" --max-error "$budget")
    d=$(measure "$fxz" decode "$work/$b.fxz" "$work/$b.fxz.glb")
    row "fxz --max-error $budget" "$work/$b.fxz.glb" "${t// / s / } MB" "${d// / s / } MB" "$(stat -c %s "$work/$b.fxz")"
  done
done
