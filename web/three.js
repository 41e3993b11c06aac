// three.js helpers for fxz: turn an open FxzDecoder into what three.js plays, or put its
// decoded targets onto a mesh GLTFLoader loaded from the original asset. `THREE` is passed
// in (the package has no runtime dependency; any three.js r150+ works).

/** Most frames turned into one morph target each (frames mode); beyond it, stream frames
 *  with `updateFromDecoder` instead. */
export const MAX_FRAME_TARGETS = 1024;

/**
 * A BufferGeometry (rest positions, triangles, relative morph targets) and an AnimationClip
 * of the weight track, ready for a Mesh and an AnimationMixer.
 *
 * Expressions mode: the file's targets, and their weights keyed at the file's key times.
 * Frames mode: one target per frame with one-hot weights; LINEAR interpolation between two
 * one-hot keys is exactly linear interpolation between the two frames, so the clip plays
 * the cache as `dec.sample(t)` does.
 */
export function fxzToThree(THREE, dec, { name = "fxz" } = {}) {
  const geometry = new THREE.BufferGeometry();
  const rest = dec.rest();
  geometry.setAttribute("position", new THREE.BufferAttribute(rest, 3));
  geometry.setIndex(new THREE.BufferAttribute(dec.triangles(), 1));
  const targets = [];
  const names = [];
  const frames = dec.targetCount === 0;
  const count = frames ? dec.frameCount : dec.targetCount;
  if (frames && count > MAX_FRAME_TARGETS) {
    throw new Error(
      `fxz: ${count} frames is more than ${MAX_FRAME_TARGETS} morph targets; stream them with updateFromDecoder`,
    );
  }
  for (let j = 0; j < count; j++) {
    const shape = frames ? dec.decodeFrame(j) : dec.targetShape(j);
    for (let k = 0; k < shape.length; k++) shape[k] -= rest[k];
    targets.push(new THREE.BufferAttribute(shape, 3));
    names.push(frames ? `frame_${j}` : dec.targetNames[j]);
  }
  if (targets.length) {
    geometry.morphAttributes.position = targets;
    geometry.morphTargetsRelative = true;
  }
  geometry.computeVertexNormals();
  geometry.userData.targetNames = names;
  // The pose without animation, for the mesh's morphTargetInfluences (they live on the Mesh).
  geometry.userData.defaultWeights = frames ? [] : Array.from(dec.defaultWeights());
  let clip = null;
  if (dec.frameCount > 0 && count > 0) {
    const times = new Float32Array(dec.frameCount);
    const values = new Float32Array(dec.frameCount * count);
    for (let i = 0; i < dec.frameCount; i++) {
      times[i] = dec.frameTime(i);
      if (frames) values[i * count + i] = 1;
      else values.set(dec.weights(i), i * count);
    }
    const interpolation =
      dec.interpolation === "STEP" && !frames ? THREE.InterpolateDiscrete : THREE.InterpolateLinear;
    const track = new THREE.NumberKeyframeTrack(".morphTargetInfluences", times, values, interpolation);
    clip = new THREE.AnimationClip(name, -1, [track]);
  }
  return { geometry, clip };
}

/**
 * Streams the animation instead of building targets: writes `dec.sample(t)` into the
 * geometry's position attribute (which must hold dec.vertexCount vertices) and flags it.
 */
export function updateFromDecoder(dec, geometry, t) {
  const attr = geometry.getAttribute("position");
  dec.sample(t, attr.array);
  attr.needsUpdate = true;
  geometry.computeVertexNormals();
}

/**
 * The `--template` case in the browser: puts the decoded targets onto the mesh (or the
 * meshes, one per glTF primitive, in primitive order: GLTFLoader's Group) that GLTFLoader
 * made from the asset the .fxz was encoded from. The decoder's vertices are the primitives'
 * vertices back to back and its deltas are in model units (the encoder applied the mesh
 * node's world transform, e.g. a KHR_mesh_quantization scale); they are taken back into each
 * mesh's space with the inverse of its world matrix, so call this before placing the glTF
 * scene under a transformed parent. Returns the updated meshes.
 */
export function applyToGltfMesh(THREE, dec, meshOrGroup) {
  const meshes = [];
  if (meshOrGroup.isMesh) meshes.push(meshOrGroup);
  else meshOrGroup.traverse((o) => o.isMesh && o.geometry.morphAttributes.position && meshes.push(o));
  const total = meshes.reduce((n, m) => n + m.geometry.getAttribute("position").count, 0);
  if (total !== dec.vertexCount) {
    throw new Error(`fxz: the meshes have ${total} vertices, the file ${dec.vertexCount}`);
  }
  for (const m of meshes) {
    const morphs = m.geometry.morphAttributes.position;
    if (!morphs || morphs.length !== dec.targetCount) {
      throw new Error(
        `fxz: a mesh has ${morphs ? morphs.length : 0} morph targets, the file ${dec.targetCount}`,
      );
    }
  }
  meshOrGroup.updateWorldMatrix(true, true);
  const toMesh = meshes.map((m) => new THREE.Matrix3().setFromMatrix4(m.matrixWorld).invert());
  const rest = dec.rest();
  const v = new THREE.Vector3();
  for (let j = 0; j < dec.targetCount; j++) {
    const shape = dec.targetShape(j);
    let base = 0;
    meshes.forEach((m, mi) => {
      const g = m.geometry;
      const pos = g.getAttribute("position");
      const n = pos.count;
      const out = new Float32Array(3 * n);
      for (let i = 0; i < n; i++) {
        const k = 3 * (base + i);
        v.set(shape[k] - rest[k], shape[k + 1] - rest[k + 1], shape[k + 2] - rest[k + 2]);
        v.applyMatrix3(toMesh[mi]);
        // Absolute targets (morphTargetsRelative false) are positions, not deltas.
        if (!g.morphTargetsRelative) v.add(new THREE.Vector3().fromBufferAttribute(pos, i));
        out[3 * i] = v.x;
        out[3 * i + 1] = v.y;
        out[3 * i + 2] = v.z;
      }
      g.morphAttributes.position[j] = new THREE.BufferAttribute(out, 3);
      base += n;
    });
  }
  return meshes;
}

/**
 * GLTFLoader plugin for the FXZ_morph_compression extension (spec/FXZ_morph_compression.md):
 * `loader.register((parser) => new FxzGltfPlugin(parser, THREE, { wasm }))`. After the asset
 * loads, every packed mesh's payload is decoded and its primitives' morph targets (positions,
 * and normals when the extension says "derived") are set from it, in the mesh's own space.
 */
export class FxzGltfPlugin {
  constructor(parser, THREE, options = {}) {
    this.name = "FXZ_morph_compression";
    this.parser = parser;
    this.THREE = THREE;
    this.options = options;
  }

  async afterRoot(result) {
    const { parser, THREE } = this;
    const { FxzDecoder } = await import("./index.js");
    const meshDefs = parser.json.meshes ?? [];
    for (let mi = 0; mi < meshDefs.length; mi++) {
      const ext = meshDefs[mi].extensions?.[this.name];
      if (!ext) continue;
      const view = await parser.getDependency("bufferView", ext.bufferView);
      const dec = await FxzDecoder.create(new Uint8Array(view), { wasm: this.options.wasm });
      try {
        // The three.js meshes of glTF mesh mi, in primitive order.
        const parts = [];
        result.scene.traverse((o) => {
          const a = parser.associations.get(o);
          if (o.isMesh && a && a.meshes === mi) parts.push([a.primitives ?? 0, o]);
        });
        parts.sort((x, y) => x[0] - y[0]);
        const seen = new Set();
        const meshes = parts.map((p) => p[1]).filter((m) => !seen.has(m.geometry) && seen.add(m.geometry));
        const rest = dec.rest();
        let base = 0;
        for (const m of meshes) {
          const g = m.geometry;
          const n = g.getAttribute("position").count;
          const relative = g.morphTargetsRelative;
          const positions = [];
          for (let j = 0; j < dec.targetCount; j++) {
            const shape = dec.targetShape(j);
            const out = new Float32Array(3 * n);
            for (let k = 0; k < 3 * n; k++) {
              out[k] = shape[3 * base + k] - (relative ? rest[3 * base + k] : 0);
            }
            positions.push(new THREE.BufferAttribute(out, 3));
          }
          g.morphAttributes.position = positions;
          if (ext.normals === "derived" && g.getAttribute("normal")) {
            const p0 = new THREE.BufferGeometry();
            p0.setAttribute("position", new THREE.BufferAttribute(rest.slice(3 * base, 3 * (base + n)), 3));
            if (g.index) p0.setIndex(g.index);
            p0.computeVertexNormals();
            const n0 = p0.getAttribute("normal").array;
            g.morphAttributes.normal = positions.map((d) => {
              const moved = new Float32Array(3 * n);
              for (let k = 0; k < 3 * n; k++) {
                moved[k] = (relative ? rest[3 * base + k] : 0) + d.array[k];
              }
              const p1 = new THREE.BufferGeometry();
              p1.setAttribute("position", new THREE.BufferAttribute(moved, 3));
              if (g.index) p1.setIndex(g.index);
              p1.computeVertexNormals();
              const n1 = p1.getAttribute("normal").array;
              const out = new Float32Array(3 * n);
              for (let k = 0; k < 3 * n; k++) out[k] = relative ? n1[k] - n0[k] : n1[k];
              return new THREE.BufferAttribute(out, 3);
            });
          }
          m.updateMorphTargets();
          base += n;
        }
        if (base !== dec.vertexCount) {
          throw new Error(`fxz: mesh ${mi} has ${base} vertices, its payload ${dec.vertexCount}`);
        }
      } finally {
        dec.free();
      }
    }
  }
}
