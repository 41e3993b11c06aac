// The JS decoder in Node: every valid spec vector decodes to the frame CRCs that
// spec/vectors/valid.json records (computed by the Rust implementation, checked by the C test
// too), every invalid vector and junk throw an Error with the decoder's message, the API's
// argument checks hold, and (given `--pc2 FILE.fxz REF.pc2`) a corpus file decodes to exactly
// the floats `fxz decode` wrote.
// Usage (repository root, after bash web/build.sh): node web/test/node.mjs [--pc2 F.fxz R.pc2]
import { readFileSync } from "node:fs";
import { FxzDecoder } from "../index.js";
import { crc32, le } from "./crc.js";

const root = new URL("../../", import.meta.url);
const read = (p) => new Uint8Array(readFileSync(new URL(p, root)));
let failures = 0;
const check = (ok, what) => {
  if (!ok) {
    failures++;
    console.error(`FAIL: ${what}`);
  }
};

async function throws(f, what) {
  try {
    await f();
  } catch (e) {
    check(e instanceof Error && e.message.startsWith("fxz: ") && e.message.length > 6, `${what}: ${e}`);
    return e;
  }
  check(false, `${what}: no error`);
}

const valid = JSON.parse(readFileSync(new URL("spec/vectors/valid.json", root), "utf8"));
for (const v of valid) {
  const dec = await FxzDecoder.create(read(`spec/vectors/${v.file}`));
  check(dec.frameCount === v.frame_crc32.length, `${v.file}: ${dec.frameCount} frames`);
  const pos = new Float32Array(3 * dec.vertexCount);
  v.frame_crc32.forEach((want, i) => {
    dec.decodeFrame(i, pos);
    const got = crc32(le(pos)).toString(16).padStart(8, "0");
    check(got === want.toLowerCase(), `${v.file} frame ${i}: CRC ${got}, want ${want}`);
  });
  const tri = dec.triangles();
  check(tri.length === 3 * dec.triangleCount && tri.every((i) => i < dec.vertexCount), `${v.file}: triangles`);
  check(dec.targetNames.length === dec.targetCount, `${v.file}: names`);
  if (dec.targetCount > 0) {
    const pose = dec.defaultWeights();
    const want = v.info.default_weights.length ? v.info.default_weights : new Array(dec.targetCount).fill(0);
    check(
      pose.length === want.length && pose.every((w, j) => w === Math.fround(want[j])),
      `${v.file}: default weights ${Array.from(pose)}, want ${want}`,
    );
  } else await throws(() => dec.defaultWeights(), `${v.file}: default weights of a frames file`);
  for (let j = 0; j < dec.targetCount; j++) dec.targetShape(j);
  for (const { t, crc32: want } of v.sample_crc32 ?? []) {
    const got = crc32(le(dec.sample(t, pos))).toString(16).padStart(8, "0");
    check(got === want, `${v.file} sample at t = ${t}: CRC ${got}, want ${want}`);
  }
  check(dec.interpolation === v.interpolation.toUpperCase(), `${v.file}: interpolation ${dec.interpolation}`);
  if (dec.frameCount > 1) {
    const t = dec.frameTime(1);
    const a = dec.sample(t);
    const b = dec.decodeFrame(1);
    check(a.every((x, k) => x === b[k]), `${v.file}: sample at a key time is the key's frame`);
  }
  await throws(() => dec.decodeFrame(dec.frameCount), `${v.file}: frame out of range`);
  await throws(() => dec.decodeFrame(0, new Float32Array(3 * dec.vertexCount - 1)), `${v.file}: short array`);
  await throws(() => dec.sample(NaN), `${v.file}: NaN time`);
  await throws(() => dec.targetShape(dec.targetCount), `${v.file}: target out of range`);
  if (dec.targetCount === 0) await throws(() => dec.weights(0), `${v.file}: weights of a frames file`);
  else if (dec.frameCount > 0) check(dec.weights(0).length === dec.targetCount, `${v.file}: weights`);
  else await throws(() => dec.weights(0), `${v.file}: weights without a track`);
  dec.free();
  dec.free();
  await throws(() => dec.decodeFrame(0), `${v.file}: use after free`);
}
console.log(`node: ${valid.length} spec vectors match their frame CRCs`);

const invalid = JSON.parse(readFileSync(new URL("spec/vectors/invalid.json", root), "utf8"));
for (const v of invalid) {
  await throws(() => FxzDecoder.create(read(`spec/vectors/${v.file}`)), `invalid ${v.file}`);
}
const junk = new Uint8Array(64).map((_, i) => (i * 37 + 11) & 0xff);
await throws(() => FxzDecoder.create(junk), "junk");
const b = read(`spec/vectors/${valid[0].file}`);
for (let k = 0; k < b.length; k += Math.max(1, b.length >> 6)) {
  await throws(() => FxzDecoder.create(b.subarray(0, k)), `prefix of ${k} bytes`);
}
// After all these errors the module still opens valid files (no trap, no leak of state).
(await FxzDecoder.create(b)).free();
console.log(`node: ${invalid.length} invalid vectors, junk and prefixes throw Errors with messages`);

const at = process.argv.indexOf("--pc2");
if (at > 0) {
  const [file, ref] = process.argv.slice(at + 1, at + 3);
  const dec = await FxzDecoder.create(new Uint8Array(readFileSync(file)));
  const pc2 = new Uint8Array(readFileSync(ref));
  const dv = new DataView(pc2.buffer, pc2.byteOffset);
  const n = dv.getInt32(16, true);
  const f = dv.getInt32(28, true);
  check(n === dec.vertexCount && f === dec.frameCount, `${ref}: ${n} × ${f}`);
  const pos = new Float32Array(3 * n);
  let differing = 0;
  for (let i = 0; i < f; i++) {
    const got = le(dec.decodeFrame(i, pos));
    const want = pc2.subarray(32 + 12 * n * i, 32 + 12 * n * (i + 1));
    if (!got.every((x, k) => x === want[k])) differing++;
  }
  check(differing === 0, `${differing} of ${f} frames differ from ${ref}`);
  console.log(`node: ${file}: ${f} frames of ${n} vertices equal to fxz decode's ${ref}`);
  dec.free();
}

if (failures) {
  console.error(`${failures} failures`);
  process.exit(1);
}
