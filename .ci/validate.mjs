// Validates glb files with the Khronos glTF-Validator; exits non-zero if any has errors.
// Usage: node .ci/validate.mjs FILE.glb ...   (gltf-validator resolved from NODE_PATH)
import { readFileSync } from "node:fs";
import { createRequire } from "node:module";
const require = createRequire(process.env.NODE_PATH ? process.env.NODE_PATH + "/" : import.meta.url);
const validator = require("gltf-validator");
let failed = 0;
for (const f of process.argv.slice(2)) {
  const report = await validator.validateBytes(new Uint8Array(readFileSync(f)));
  const n = report.issues;
  console.log(`${f}: ${n.numErrors} errors, ${n.numWarnings} warnings, ${n.numInfos} infos`);
  if (n.numErrors > 0) {
    failed++;
    for (const m of n.messages.filter((m) => m.severity === 0).slice(0, 10)) console.log(`  ${m.code} ${m.pointer ?? ""}: ${m.message}`);
  }
}
process.exit(failed ? 1 : 0);
