// fxz decoder for JavaScript: the C ABI of ffi/ compiled to WebAssembly (web/build.sh), wrapped
// in a class. No runtime dependencies; works in browsers and in Node 18+.
//
// Memory: the module's linear memory holds the file and the decoder; each call copies the
// result into a typed array the caller owns (or passes in), so nothing returned aliases wasm
// memory, which may move when it grows.

const ERRORS = {
  [-1]: "null pointer",
  [-2]: "buffer too short",
  [-3]: "index out of range",
  [-4]: "format error",
  [-5]: "unsupported file",
  [-6]: "limit exceeded",
  [-7]: "invalid argument",
  [-8]: "internal error",
};

let modulePromise = null;

async function wasmBytes(source) {
  if (source instanceof ArrayBuffer || ArrayBuffer.isView(source)) return source;
  if (typeof Response !== "undefined" && source instanceof Response) return source.arrayBuffer();
  const url = source ?? new URL("./fxz.wasm", import.meta.url);
  const href = url instanceof URL ? url.href : String(url);
  if (href.startsWith("file:") && typeof process !== "undefined" && process.versions?.node) {
    const { readFile } = await import("node:fs/promises");
    return readFile(new URL(href));
  }
  const r = await fetch(href);
  if (!r.ok) throw new Error(`fxz: cannot load the decoder from ${href}: HTTP ${r.status}`);
  return r.arrayBuffer();
}

/**
 * Loads and instantiates the WebAssembly decoder once (later calls reuse it). `source`: a URL
 * of fxz.wasm, its bytes, a fetch Response or a compiled WebAssembly.Module; default: the
 * fxz.wasm beside this file.
 */
export async function init(source) {
  if (modulePromise && source === undefined) return modulePromise;
  modulePromise = (async () => {
    const mod =
      source instanceof WebAssembly.Module
        ? source
        : await WebAssembly.compile(await wasmBytes(source));
    const instance = await WebAssembly.instantiate(mod, {});
    return { exports: instance.exports, dead: false };
  })();
  try {
    return await modulePromise;
  } catch (e) {
    modulePromise = null;
    throw e;
  }
}

function cString(wasm, ptr) {
  if (!ptr) return "";
  const mem = new Uint8Array(wasm.exports.memory.buffer);
  let end = ptr;
  while (mem[end] !== 0) end++;
  return new TextDecoder().decode(mem.subarray(ptr, end));
}

/** An open .fxz file. Create with `await FxzDecoder.create(bytes)`; release with `free()`. */
export class FxzDecoder {
  #wasm;
  #dec = 0;
  #scratch = 0;
  #scratchLen = 0;

  constructor(wasm, dec) {
    this.#wasm = wasm;
    this.#dec = dec;
    this.vertexCount = this.#call((x) => x.fxz_vertex_count(dec)) >>> 0;
    this.frameCount = this.#call((x) => x.fxz_frame_count(dec)) >>> 0;
    this.targetCount = this.#call((x) => x.fxz_target_count(dec)) >>> 0;
    this.triangleCount = this.#call((x) => x.fxz_triangle_count(dec)) >>> 0;
    this.interpolation = this.#call((x) => x.fxz_interpolation(dec)) === 0 ? "STEP" : "LINEAR";
    this.targetNames = [];
    for (let j = 0; j < this.targetCount; j++) {
      this.targetNames.push(cString(wasm, this.#call((x) => x.fxz_target_name(dec, j))));
    }
    this.#scratchLen = 4 * Math.max(3 * this.vertexCount, 3 * this.triangleCount, this.targetCount, 1);
    this.#scratch = this.#call((x) => x.fxz_alloc(this.#scratchLen));
    if (!this.#scratch) throw new Error("fxz: out of memory for the output buffer");
  }

  /**
   * Opens a file. `bytes`: Uint8Array or ArrayBuffer. `options.wasm`: where fxz.wasm is (see
   * `init`). Throws an Error with the decoder's message for anything that is not a valid file.
   */
  static async create(bytes, options = {}) {
    const wasm = await init(options.wasm);
    if (wasm.dead) throw new Error("fxz: the decoder trapped earlier; call init() again");
    const data = bytes instanceof Uint8Array ? bytes : new Uint8Array(bytes);
    const x = wasm.exports;
    const len = Math.max(data.length, 1);
    const ptr = guard(wasm, () => x.fxz_alloc(len));
    if (!ptr) throw new Error(`fxz: out of memory for a ${data.length}-byte file`);
    const outPtr = guard(wasm, () => x.fxz_alloc(8));
    try {
      new Uint8Array(x.memory.buffer, ptr, data.length).set(data);
      const rc = guard(wasm, () => x.fxz_open(ptr, data.length, outPtr));
      if (rc !== 0) throw failure(wasm, rc);
      const dec = new Uint32Array(x.memory.buffer, outPtr, 1)[0];
      return new FxzDecoder(wasm, dec);
    } finally {
      guard(wasm, () => x.fxz_free(ptr, len));
      guard(wasm, () => x.fxz_free(outPtr, 8));
    }
  }

  #call(f) {
    if (!this.#dec) throw new Error("fxz: the decoder was freed");
    return guard(this.#wasm, () => f(this.#wasm.exports));
  }

  #into(count, out, Kind, f) {
    const result = out ?? new Kind(count);
    if (result.length < count) {
      throw new Error(`fxz: output array has ${result.length} elements, ${count} are needed`);
    }
    const rc = this.#call((x) => f(x, this.#scratch, count));
    if (rc !== 0) throw failure(this.#wasm, rc);
    result.set(new Kind(this.#wasm.exports.memory.buffer, this.#scratch, count));
    return result;
  }

  /** Triangles over the output vertices, 3 indices each. */
  triangles(out) {
    return this.#into(3 * this.triangleCount, out, Uint32Array, (x, p, n) =>
      x.fxz_triangles(this.#dec, p, n),
    );
  }

  /** Time of frame `i`, seconds. */
  frameTime(i) {
    if (!(i >= 0 && i < this.frameCount)) {
      throw new Error(`fxz: frame ${i} out of range (${this.frameCount} frames)`);
    }
    return this.#call((x) => x.fxz_frame_time(this.#dec, i));
  }

  /** The rest pose (every weight zero), 3 floats a vertex: what targets and frames displace. */
  rest(out) {
    return this.#into(3 * this.vertexCount, out, Float32Array, (x, p, n) =>
      x.fxz_rest(this.#dec, p, n),
    );
  }

  /** Positions of frame `i` (3 floats a vertex) into `out` (or a new Float32Array). */
  decodeFrame(i, out) {
    return this.#into(3 * this.vertexCount, out, Float32Array, (x, p, n) =>
      x.fxz_decode_frame(this.#dec, i >>> 0, p, n),
    );
  }

  /** Positions at time `t` (seconds), with the file's interpolation, clamped to its keys. */
  sample(t, out) {
    return this.#into(3 * this.vertexCount, out, Float32Array, (x, p, n) =>
      x.fxz_sample(this.#dec, t, p, n),
    );
  }

  /** Expressions mode: positions of target `j` at weight 1. */
  targetShape(j, out) {
    return this.#into(3 * this.vertexCount, out, Float32Array, (x, p, n) =>
      x.fxz_target_shape(this.#dec, j >>> 0, p, n),
    );
  }

  /** Expressions mode: the weights of frame `i`, one per target. */
  weights(i, out) {
    return this.#into(this.targetCount, out, Float32Array, (x, p, n) =>
      x.fxz_weights(this.#dec, i >>> 0, p, n),
    );
  }

  /**
   * Expressions mode: the default weights, one per target: the pose the mesh shows when no
   * animation plays (glTF's mesh `weights`; all 0 when the file stores none).
   */
  defaultWeights(out) {
    return this.#into(this.targetCount, out, Float32Array, (x, p, n) =>
      x.fxz_default_weights(this.#dec, p, n),
    );
  }

  /** Releases the decoder's memory; the object is unusable afterwards. Idempotent. */
  free() {
    if (!this.#dec) return;
    const x = this.#wasm.exports;
    if (!this.#wasm.dead) {
      x.fxz_free(this.#scratch, this.#scratchLen);
      x.fxz_close(this.#dec);
    }
    this.#dec = 0;
  }
}

// A trap (the module aborted) leaves its memory in an unknown state: the module is marked
// dead and every later call fails until init() loads a fresh one.
function guard(wasm, f) {
  if (wasm.dead) throw new Error("fxz: the decoder trapped earlier; call init() again");
  try {
    return f();
  } catch (e) {
    if (e instanceof WebAssembly.RuntimeError) {
      wasm.dead = true;
      modulePromise = null;
      throw new Error(`fxz: the decoder trapped (${e.message})`);
    }
    throw e;
  }
}

function failure(wasm, rc) {
  const msg = cString(wasm, wasm.exports.fxz_last_error());
  const e = new Error(`fxz: ${msg || ERRORS[rc] || `error ${rc}`}`);
  e.code = rc;
  return e;
}
