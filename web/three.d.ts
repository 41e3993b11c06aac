import type { FxzDecoder } from "./index.js";

/** Most frames fxzToThree turns into morph targets (frames mode). */
export const MAX_FRAME_TARGETS: number;

/** A BufferGeometry with relative morph targets and an AnimationClip of the weight track
 *  (null without one). `THREE` is the three.js module namespace. */
export function fxzToThree(
  THREE: any,
  dec: FxzDecoder,
  options?: { name?: string },
): { geometry: any; clip: any | null };

/** Writes dec.sample(t) into the geometry's position attribute (streaming playback). */
export function updateFromDecoder(dec: FxzDecoder, geometry: any, t: number): void;

/** Replaces the morph targets of a GLTFLoader mesh (or Group of primitive meshes) with the
 *  decoded ones; returns the meshes updated. */
export function applyToGltfMesh(THREE: any, dec: FxzDecoder, meshOrGroup: any): any[];

/** GLTFLoader plugin for FXZ_morph_compression: loader.register((p) => new FxzGltfPlugin(p, THREE)). */
export class FxzGltfPlugin {
  constructor(parser: any, THREE: any, options?: { wasm?: import("./index.js").WasmSource });
  readonly name: "FXZ_morph_compression";
  afterRoot(result: any): Promise<void>;
}
