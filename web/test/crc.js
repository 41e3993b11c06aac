// CRC-32 (IEEE, as zlib) and little-endian f32 bytes: how spec/vectors records frames.
// Shared by the Node test and the browser page.
const table = new Uint32Array(256).map((_, n) => {
  let c = n;
  for (let k = 0; k < 8; k++) c = c & 1 ? 0xedb88320 ^ (c >>> 1) : c >>> 1;
  return c >>> 0;
});

export function crc32(bytes) {
  let c = 0xffffffff;
  for (const b of bytes) c = table[(c ^ b) & 0xff] ^ (c >>> 8);
  return (c ^ 0xffffffff) >>> 0;
}

// Little-endian f32 bytes, whatever the host's byte order.
export function le(f32) {
  const out = new Uint8Array(f32.length * 4);
  const v = new DataView(out.buffer);
  f32.forEach((x, i) => v.setFloat32(4 * i, x, true));
  return out;
}
