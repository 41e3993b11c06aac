// Validates glb files with the Khronos glTF-Validator; exits non-zero if any has errors.
// Usage: node .ci/validate.mjs FILE.glb ... [OUT.glb=TEMPLATE.glb ...]
// (gltf-validator resolved from NODE_PATH). For OUT=TEMPLATE pairs (`fxz decode --template`),
// errors the template itself already has (same code, pointer and message: e.g. skin weights
// in the original asset) are not fxz's and are reported but not counted.
import { readFileSync } from "node:fs";
import { createRequire } from "node:module";
const require = createRequire(process.env.NODE_PATH ? process.env.NODE_PATH + "/" : import.meta.url);
const validator = require("gltf-validator");
const errors = async (f) => {
  // maxIssues 0: every message, so that no error of ours hides behind inherited ones.
  const report = await validator.validateBytes(new Uint8Array(readFileSync(f)), { maxIssues: 0 });
  return { n: report.issues, errs: report.issues.messages.filter((m) => m.severity === 0) };
};
const key = (m) => `${m.code} ${m.pointer ?? ""} ${m.message}`;
let failed = 0;
for (const arg of process.argv.slice(2)) {
  const [f, template] = arg.split("=");
  const { n, errs } = await errors(f);
  let own = errs;
  if (template) {
    const inherited = new Set((await errors(template)).errs.map(key));
    own = errs.filter((m) => !inherited.has(key(m)));
  }
  const note = template ? ` (${errs.length - own.length} inherited from ${template})` : "";
  console.log(`${f}: ${own.length} errors${note}, ${n.numWarnings} warnings, ${n.numInfos} infos`);
  if (own.length > 0) {
    failed++;
    for (const m of own.slice(0, 10)) console.log(`  ${m.code} ${m.pointer ?? ""}: ${m.message}`);
  }
}
process.exit(failed ? 1 : 0);
