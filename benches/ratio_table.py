#!/usr/bin/env python3
"""Issue 9's side-by-side table: fxz against the best peer at the same max error.

For every animated corpus file and every budget (1 %, 0.3 %, 0.1 %, 0.03 %, 0.01 % of the
diagonal) fxz encodes the file and `fxz verify` measures the decoded bytes. The peers' curves
are built here: for glTF, `gltfpack -cc -vp B` (B = 8 … 16, npm gltfpack) on the morph-only
glb both tools are given, then `zstd -19`, its error measured by `fxz compare` on gltfpack's
decoded output; for vertex caches, the trivial cache codec (`examples/peers.rs trivial`,
B = 4 … 20 bits). The peer's bytes at fxz's measured max error are interpolated log-log between
neighbouring bit depths ("ext" marks an extrapolation beyond the peer's range).

glTF inputs are also encoded with `fxz encode --reorder --merge-copies` (the file numbers the
vertices its own way and decodes one vertex per distinct trajectory, as gltfpack's output of
the position-only morph glb does, so no map from the source's order is stored; `fxz verify`
matches its vertices to the source's); vertex caches are not, as the trivial codec keeps the
order.

Run from the repository root: `python3 benches/ratio_table.py [FILES...] > table.md`
(needs node/npm, zstd, ../shared/corpora; about 15 minutes on 2 cores).
"""
import json, math, os, subprocess, sys, tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
C = os.path.join(ROOT, "..", "shared", "corpora")
WORK = os.path.join(tempfile.gettempdir(), "fxz-ratio")
os.makedirs(WORK, exist_ok=True)
BUDGETS = ["1%", "0.3%", "0.1%", "0.03%", "0.01%"]
GLTF = ["derived/ict_facecap_anim.glb", "facecap/facecap_plain.glb", "threejs/Horse.glb",
        "threejs/RobotExpressive.glb", "khronos/AnimatedMorphCube/AnimatedMorphCube.gltf",
        "khronos/AnimatedMorphSphere/AnimatedMorphSphere.gltf",
        "khronos/SimpleMorph/SimpleMorph.gltf", "peer-dev/synth_face.glb"]
CACHES = ["sequences/horse-gallop.pc2", "sequences/chickenCrossing.pc2",
          "sequences/samba.pc2", "sequences/face-poses.pc2", "md2/sydney_frames.pc2",
          "md2/faerie_frames.pc2"]


def run(*cmd, **kw):
    return subprocess.run(cmd, check=True, capture_output=True, text=True, **kw).stdout


def build():
    run("cargo", "build", "--release", "--quiet", "--bins", "--examples", cwd=ROOT)
    if not os.path.exists(os.path.join(WORK, "node_modules/.bin/gltfpack")):
        run("npm", "install", "--silent", "--no-audit", "--no-fund", "gltfpack", cwd=WORK)


FXZ = os.path.join(ROOT, "target/release/fxz")
PEERS = os.path.join(ROOT, "target/release/examples/peers")
GLTFPACK = os.path.join(WORK, "node_modules/.bin/gltfpack")


def zstd_len(path):
    out = path + ".zst"
    run("zstd", "-19", "-q", "-f", path, "-o", out)
    return os.path.getsize(out)


def gltfpack_curve(glb):
    pts = []
    for b in range(8, 17):
        out = os.path.join(WORK, f"gp{b}.glb")
        run(GLTFPACK, "-i", glb, "-o", out, "-cc", "-vp", str(b))
        err = json.loads(run(FXZ, "compare", glb, out, "--json"))["error"]["max_rel"]
        pts.append((err, zstd_len(out), f"gltfpack -cc -vp {b} + zstd"))
    return pts


def trivial_curve(cache):
    pts = []
    for b in range(4, 21):
        nbytes, err = run(PEERS, "trivial", cache, str(b)).split()
        pts.append((float(err), int(nbytes), f"trivial {b}-bit"))
    return pts


def peer_at(pts, e):
    """Bytes of the peer curve at max error e, log-log interpolated; best point if several."""
    pts = sorted((p for p in pts if p[0] > 0), key=lambda p: p[0])
    # The curve is the lower envelope: for each error, the fewest bytes at or below it.
    best = None
    for i in range(len(pts) - 1):
        (e0, b0, _), (e1, b1, _) = pts[i], pts[i + 1]
        if e0 <= e <= e1 and e1 > e0:
            t = (math.log(e) - math.log(e0)) / (math.log(e1) - math.log(e0))
            v = math.exp(math.log(b0) + t * (math.log(b1) - math.log(b0)))
            best = v if best is None else min(best, v)
    if best is not None:
        return best, ""
    # Outside the peer's range no extrapolation is trusted: below its finest error the peer
    # never gets there (its finest point is a lower bound on what it would need: fxz / peer
    # is at most the printed ratio); above its coarsest, its fewest bytes are an upper bound
    # on what it would need (the ratio is at least the printed one).
    if e < pts[0][0]:
        return pts[0][1], f" (peer's finest: {pts[0][0]*100:.4f} %)", "≤ "
    return min(p[1] for p in pts), f" (peer's coarsest: {pts[-1][0]*100:.4f} %)", "≥ "


def main():
    build()
    files = sys.argv[1:] or [os.path.join(C, f) for f in GLTF + CACHES]
    print("| input | raw f32 cache B | budget | fxz B | fxz max % (verify) | fxz --reorder --merge-copies B | its max % (verify) | peer | peer B at fxz's max | fxz / peer | --reorder / peer |")
    print("|---|---:|---|---:|---:|---:|---:|---|---:|---:|---:|")
    worst, worst_any = None, None
    for f in files:
        name = os.path.relpath(f, C) if f.startswith(C) else f
        is_cache = f.endswith((".pc2", ".mdd"))
        src = f
        try:
            if is_cache:
                pts, peer = trivial_curve(f), "trivial cache codec"
            else:
                src = os.path.join(WORK, "morph_only.glb")
                run(PEERS, "morph-only", f, src)
                pts, peer = gltfpack_curve(src), "gltfpack -cc + zstd -19"
        except subprocess.CalledProcessError as e:
            print(f"| {name} | | | peer failed: {e.stderr.strip()[:80]} | | | | | | | |")
            continue

        def fxz(budget, extra):
            """Bytes, verified max error (of the diagonal), raw f32 cache bytes."""
            out = os.path.join(WORK, "x.fxz")
            rep = json.loads(run(FXZ, "encode", src, out, "--max-error", budget, "--json", *extra))
            ver = json.loads(run(FXZ, "verify", out, "--against", src, "--json"))
            # A reordered file may keep the source's order (SimpleMorph's already is the
            # coder's); one encoded without --reorder must.
            if ver["reordered"] and not extra:
                raise RuntimeError("verify saw a file in another order than the source's")
            return os.path.getsize(out), ver["error"]["max_rel"], rep.get("raw_f32_bytes", 0)

        def ratio(nbytes, ver):
            got = peer_at(pts, ver)
            pb, ext, bound = got if len(got) == 3 else (*got, "")
            return nbytes / pb, pb, ext, bound

        for budget in BUDGETS:
            try:
                nbytes, ver, raw = fxz(budget, [])
                re = None if is_cache else fxz(budget, ["--reorder", "--merge-copies"])
            except (subprocess.CalledProcessError, RuntimeError) as e:
                why = e.stderr.strip()[:80] if hasattr(e, "stderr") and e.stderr else str(e)[:80]
                print(f"| {name} | | {budget} | failed: {why} | | | | | | | |")
                continue
            held = raw >= 64 * 1024
            small = "" if held else " (small, not held)"
            r, pb, ext, bound = ratio(nbytes, ver)
            if re:
                rr, _, _, rbound = ratio(re[0], re[1])
                re_cols = f"{re[0]} | {re[1]*100:.4f}"
                re_ratio = f"{rbound}{rr:.2f}{small}"
            else:
                rr, rbound = r, bound
                re_cols, re_ratio = "— | —", "—"
            print(f"| {name} | {raw} | {budget} | {nbytes} | {ver*100:.4f} | {re_cols} | {peer} | "
                  f"{pb:.0f}{ext} | {bound}{r:.2f}{small} | {re_ratio} |", flush=True)
            if held and bound != "≤ " and (worst is None or r > worst[0]):
                worst = (r, name, budget)
            best, bb = (rr, rbound) if rr < r else (r, bound)
            if held and bb != "≤ " and (worst_any is None or best > worst_any[0]):
                worst_any = (best, name, budget)
    if worst:
        print(f"\nWorst held row, vertex order kept: {worst[1]} at {worst[2]}: fxz / peer = {worst[0]:.2f}.")
    if worst_any:
        print(f"Worst held row, glTF files with --reorder --merge-copies (as gltfpack): {worst_any[1]} at "
              f"{worst_any[2]}: fxz / peer = {worst_any[0]:.2f}.")


if __name__ == "__main__":
    main()
