// Runs in the browser (web/test/browser.mjs serves it). Each check compares what three.js
// computes from the helpers' output (its AnimationMixer's influences, GLTFLoader's meshes and
// world matrices) against the decoder's own frames, so the glue is tested against the
// decoder, and the decoder against the spec vectors in test/node.mjs.
import * as THREE from "three";
import { GLTFLoader } from "three/addons/loaders/GLTFLoader.js";
import { MeshoptDecoder } from "three/addons/libs/meshopt_decoder.module.js";
import { FxzDecoder } from "/web/index.js";
import { fxzToThree, applyToGltfMesh, FxzGltfPlugin } from "/web/three.js";
import { crc32, le } from "/web/test/crc.js";

const result = { checks: [], timings: {} };
const check = (ok, what) => result.checks.push({ ok: !!ok, what });
const bytes = async (name) => new Uint8Array(await (await fetch(`/files/${name}`)).arrayBuffer());

function extent(p) {
  let lo = Infinity;
  let hi = -Infinity;
  for (const x of p) {
    lo = Math.min(lo, x);
    hi = Math.max(hi, x);
  }
  return hi - lo;
}

// Positions three.js would draw for `mesh` (relative morph targets, current influences).
function morphed(mesh) {
  const g = mesh.geometry;
  const pos = g.getAttribute("position");
  const out = new Float32Array(3 * pos.count);
  const v = new THREE.Vector3();
  const d = new THREE.Vector3();
  const morphs = g.morphAttributes.position ?? [];
  for (let i = 0; i < pos.count; i++) {
    v.fromBufferAttribute(pos, i);
    morphs.forEach((m, j) => {
      const w = mesh.morphTargetInfluences[j];
      if (w) v.add(d.fromBufferAttribute(m, i).multiplyScalar(w));
    });
    v.applyMatrix4(mesh.matrixWorld);
    out.set([v.x, v.y, v.z], 3 * i);
  }
  return out;
}

const maxDiff = (a, b) => a.reduce((m, x, k) => Math.max(m, Math.abs(x - b[k])), 0);

// The clip from fxzToThree, played by three's AnimationMixer between keys, is dec.sample(t).
function checkClip(dec, label) {
  const { geometry, clip } = fxzToThree(THREE, dec, { name: label });
  const n = dec.targetCount || dec.frameCount;
  check(geometry.morphAttributes.position.length === n, `${label}: ${n} morph targets`);
  check(clip && clip.tracks.length === 1, `${label}: one weight track`);
  const mesh = new THREE.Mesh(geometry, new THREE.MeshBasicMaterial());
  mesh.updateMorphTargets();
  const mixer = new THREE.AnimationMixer(mesh);
  mixer.clipAction(clip).play();
  const size = extent(dec.rest());
  let worst = 0;
  const f = dec.frameCount;
  for (const i of [0, Math.floor(f / 3), Math.floor((2 * f) / 3), f - 2]) {
    if (i < 0 || i + 1 >= f) continue;
    const t = 0.5 * (dec.frameTime(i) + dec.frameTime(i + 1));
    mixer.setTime(t);
    mesh.updateMatrixWorld(true);
    worst = Math.max(worst, maxDiff(morphed(mesh), dec.sample(t)));
  }
  check(worst <= 1e-5 * size, `${label}: AnimationMixer between keys = dec.sample(t) (max diff ${worst.toExponential(2)}, extent ${size.toFixed(3)})`);
}


// Draws `positions` (with the decoder's triangles) into a fixed camera and returns the RGBA
// pixels; the same renderer, scene and camera for every call.
function renderer(dec) {
  const canvas = document.createElement("canvas");
  canvas.width = 256;
  canvas.height = 256;
  const gl = new THREE.WebGLRenderer({ canvas, preserveDrawingBuffer: true, antialias: false });
  gl.setSize(256, 256, false);
  const geometry = new THREE.BufferGeometry();
  geometry.setIndex(new THREE.BufferAttribute(dec.triangles(), 1));
  const pos = new THREE.BufferAttribute(new Float32Array(3 * dec.vertexCount), 3);
  geometry.setAttribute("position", pos);
  const scene = new THREE.Scene();
  scene.background = new THREE.Color(0x000000);
  scene.add(new THREE.Mesh(geometry, new THREE.MeshNormalMaterial()));
  const rest = dec.rest();
  const box = new THREE.Box3().setFromArray(rest);
  const c = box.getCenter(new THREE.Vector3());
  const r = box.getSize(new THREE.Vector3()).length();
  const camera = new THREE.PerspectiveCamera(35, 1, r / 100, r * 10);
  camera.position.set(c.x, c.y, c.z + 2.2 * r);
  camera.lookAt(c);
  const ctx = gl.getContext();
  return (positions) => {
    pos.array.set(positions);
    pos.needsUpdate = true;
    geometry.computeVertexNormals();
    gl.render(scene, camera);
    const px = new Uint8Array(256 * 256 * 4);
    ctx.readPixels(0, 0, 256, 256, ctx.RGBA, ctx.UNSIGNED_BYTE, px);
    return px;
  };
}

try {
  const params = new URLSearchParams(location.search);
  // Every valid spec vector, in the browser too, against its recorded frame CRCs.
  const valid = await (await fetch("/spec/vectors/valid.json")).json();
  let vectorsOk = true;
  for (const v of valid) {
    const d = await FxzDecoder.create(new Uint8Array(await (await fetch(`/spec/vectors/${v.file}`)).arrayBuffer()));
    v.frame_crc32.forEach((want, i) => {
      const got = crc32(le(d.decodeFrame(i))).toString(16).padStart(8, "0");
      if (got !== want.toLowerCase()) vectorsOk = false;
    });
    d.free();
  }
  check(vectorsOk, `${valid.length} spec vectors match their frame CRCs`);
  const expr = await bytes("expr");
  let t0 = performance.now();
  const dec = await FxzDecoder.create(expr);
  result.timings["open expr (first, compiles the module)"] = performance.now() - t0;
  check(dec.targetCount > 0 && dec.frameCount > 1, `expressions file: ${dec.vertexCount} vertices, ${dec.targetCount} targets, ${dec.frameCount} frames`);
  checkClip(dec, "expressions");
  if (params.get("pc2")) {
    // The implicit-basis corpus file against the native decoder: positions, then pixels.
    const pc2 = await bytes("pc2");
    const dv = new DataView(pc2.buffer);
    const n = dv.getInt32(16, true);
    const f = dv.getInt32(28, true);
    let differing = 0;
    const mine = new Float32Array(3 * n);
    for (let i = 0; i < f; i++) {
      const a = le(dec.decodeFrame(i, mine));
      const b = pc2.subarray(32 + 12 * n * i, 32 + 12 * n * (i + 1));
      if (!a.every((x, k) => x === b[k])) differing++;
    }
    check(n === dec.vertexCount && f === dec.frameCount && differing === 0, `${f} frames equal to fxz decode's (${differing} differ)`);
    const draw = renderer(dec);
    const frame = Math.floor(f / 2);
    const native = new Float32Array(pc2.buffer.slice(32 + 12 * n * frame, 32 + 12 * n * (frame + 1)));
    const a = draw(dec.decodeFrame(frame));
    const b = draw(native);
    let lit = 0;
    let diff = 0;
    for (let k = 0; k < a.length; k += 4) {
      if (a[k] || a[k + 1] || a[k + 2]) lit++;
      if (a[k] !== b[k] || a[k + 1] !== b[k + 1] || a[k + 2] !== b[k + 2]) diff++;
    }
    check(lit > 2000 && diff === 0, `three.js render of frame ${frame}: ${lit} face pixels, ${diff} differ from the natively decoded frame's`);
  }

  // The template case: GLTFLoader's mesh of the original asset, its targets replaced.
  const gltf = await new GLTFLoader().setMeshoptDecoder(MeshoptDecoder).loadAsync("/files/glb");
  const meshes = [];
  gltf.scene.traverse((o) => o.isMesh && o.geometry.morphAttributes.position && meshes.push(o));
  applyToGltfMesh(THREE, dec, meshes.length === 1 ? meshes[0] : gltf.scene);
  const size = extent(dec.rest());
  let worst = 0;
  for (const i of [1, Math.floor(dec.frameCount / 2), dec.frameCount - 1]) {
    const w = dec.weights(i);
    for (const m of meshes) w.forEach((x, j) => (m.morphTargetInfluences[j] = x));
    gltf.scene.updateMatrixWorld(true);
    const got = new Float32Array(3 * dec.vertexCount);
    let base = 0;
    for (const m of meshes) {
      const p = morphed(m);
      got.set(p, base);
      base += p.length;
    }
    // The glb's rest is the original's, the decoder's its reconstruction: equal within the
    // file's error bound (the CI file: 0.1 % of the diagonal).
    worst = Math.max(worst, maxDiff(got, dec.decodeFrame(i)));
  }
  check(worst <= 2e-3 * size, `template: GLTFLoader mesh with decoded targets = dec.decodeFrame (max diff ${worst.toExponential(2)})`);
  dec.free();

  if (params.get("frames")) {
    const fr = await FxzDecoder.create(await bytes("frames"));
    check(fr.targetCount === 0, `frames file: ${fr.vertexCount} vertices, ${fr.frameCount} frames`);
    checkClip(fr, "frames");
    fr.free();
  }

  if (params.get("packed")) {
    // fxz pack's output through GLTFLoader with the plugin, against the original asset
    // through GLTFLoader alone: every target within the pack's error bound.
    const plain = await new GLTFLoader().setMeshoptDecoder(MeshoptDecoder).loadAsync("/files/glb");
    const loader = new GLTFLoader().setMeshoptDecoder(MeshoptDecoder);
    loader.register((parser) => new FxzGltfPlugin(parser, THREE));
    const packed = await loader.loadAsync("/files/packed");
    const morphMeshes = (g) => {
      const out = [];
      g.scene.traverse((o) => o.isMesh && o.geometry.morphAttributes.position && out.push(o));
      return out;
    };
    const [a, b] = [morphMeshes(plain), morphMeshes(packed)];
    check(a.length === b.length && a.length > 0, `packed: ${b.length} meshes with morph targets, as the original`);
    let worst = 0;
    let diag = 0;
    let normals = 0;
    a.forEach((ma, mi) => {
      const mb = b[mi];
      const ta = ma.geometry.morphAttributes.position;
      const tb = mb.geometry.morphAttributes.position;
      check(ta.length === tb.length, `packed mesh ${mi}: ${tb.length} targets`);
      ma.geometry.computeBoundingBox();
      diag = Math.max(diag, ma.geometry.boundingBox.getSize(new THREE.Vector3()).length());
      const va = new THREE.Vector3();
      const vb = new THREE.Vector3();
      ta.forEach((t, j) => {
        for (let i = 0; i < t.count; i++) {
          worst = Math.max(worst, va.fromBufferAttribute(t, i).distanceTo(vb.fromBufferAttribute(tb[j], i)));
        }
      });
      normals += (mb.geometry.morphAttributes.normal ?? []).length;
    });
    check(worst <= 0.0005 * diag * 1.01, `packed: every target within 0.05 % of the original (max ${(100 * worst / diag).toFixed(4)} % of the diagonal)`);
    check(normals > 0, `packed: ${normals} derived normal targets`);
  }

  let threw = null;
  try {
    await FxzDecoder.create(new Uint8Array(64).fill(7));
  } catch (e) {
    threw = e;
  }
  check(threw instanceof Error && /^fxz: ./.test(threw.message), `junk throws an Error: ${threw && threw.message}`);

  for (let i = 0; i < Number(params.get("timed") || 0); i++) {
    const b = await bytes(`time${i}`);
    t0 = performance.now();
    const d = await FxzDecoder.create(b);
    const ms = performance.now() - t0;
    result.timings[`open time${i} (${d.vertexCount} vertices, ${d.targetCount} targets, ${b.length} bytes)`] = ms;
    const out = new Float32Array(3 * d.vertexCount);
    t0 = performance.now();
    for (let f = 0; f < d.frameCount; f++) d.decodeFrame(f, out);
    result.timings[`decode every frame of time${i} (${d.frameCount})`] = performance.now() - t0;
    d.free();
  }
} catch (e) {
  check(false, `exception: ${e && e.stack ? e.stack : e}`);
}
window.__result = result;
window.__done = true;
