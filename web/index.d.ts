/** Where the WebAssembly decoder comes from: a URL of fxz.wasm, its bytes, a fetch Response
 *  or a compiled module. Default: the fxz.wasm beside index.js. */
export type WasmSource = URL | string | ArrayBuffer | ArrayBufferView | Response | WebAssembly.Module;

/** Loads the decoder once; later calls without a source reuse it. */
export function init(source?: WasmSource): Promise<unknown>;

/** An open .fxz file. Every method throws an `Error` whose message is the decoder's. */
export class FxzDecoder {
  private constructor();
  /** Opens a file (Uint8Array or ArrayBuffer). */
  static create(bytes: Uint8Array | ArrayBuffer, options?: { wasm?: WasmSource }): Promise<FxzDecoder>;
  /** Output vertices per frame (the source's own vertex order). */
  readonly vertexCount: number;
  /** Keys of the animation (0 for targets without a weight track). */
  readonly frameCount: number;
  /** Morph targets (0 in frames mode). */
  readonly targetCount: number;
  /** Triangles over the output vertices. */
  readonly triangleCount: number;
  /** Target names, one per target. */
  readonly targetNames: string[];
  /** How the file plays between keys. */
  readonly interpolation: "STEP" | "LINEAR";
  /** 3·triangleCount vertex indices. */
  triangles(out?: Uint32Array): Uint32Array;
  /** Time of frame i, seconds. */
  frameTime(i: number): number;
  /** The rest pose, 3·vertexCount floats. */
  rest(out?: Float32Array): Float32Array;
  /** Positions of frame i, 3·vertexCount floats. */
  decodeFrame(i: number, out?: Float32Array): Float32Array;
  /** Positions at time t (seconds) with the file's interpolation, clamped to its keys. */
  sample(t: number, out?: Float32Array): Float32Array;
  /** Expressions mode: positions of target j at weight 1. */
  targetShape(j: number, out?: Float32Array): Float32Array;
  /** Expressions mode: the weights of frame i, one per target. */
  weights(i: number, out?: Float32Array): Float32Array;
  /** Expressions mode: the default weights (the pose without animation), one per target. */
  defaultWeights(out?: Float32Array): Float32Array;
  /** Releases the decoder; idempotent. */
  free(): void;
}
