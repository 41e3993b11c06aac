// The decoder and the three.js helpers in a real browser (headless Chromium driven by
// puppeteer-core): web/test/page.js runs there and reports its checks and timings.
//
// Usage (repository root, after bash web/build.sh):
//   NODE_PATH=TOOLS/node_modules node web/test/browser.mjs \
//     --expr F.fxz --glb ORIGINAL.glb [--frames G.fxz] [--packed ORIGINAL_PACKED.glb]
//     [--pc2 REF.pc2] [--time H.fxz ...]
// (--packed: `fxz pack ORIGINAL.glb` at the default 0.05 %; --pc2: `fxz decode F.fxz REF.pc2`,
// which the page compares with its own decode, positions and pixels.)
// TOOLS/node_modules holds puppeteer-core and three; the browser is $CHROME, else the first
// of chromium-headless-shell, chromium, google-chrome on the PATH.
import { createServer } from "node:http";
import { readFileSync, existsSync, statSync } from "node:fs";
import { createRequire } from "node:module";
import { execFileSync } from "node:child_process";
import path from "node:path";

const require = createRequire(path.join(process.env.NODE_PATH ?? ".", "x.js"));
const puppeteer = require("puppeteer-core");
// three exports no package.json subpath: find its folder beside puppeteer-core.
const threeDir = path.join(path.dirname(require.resolve("puppeteer-core/package.json")), "..", "three");

const args = process.argv.slice(2);
const files = {};
const timed = [];
for (let i = 0; i < args.length; i += 2) {
  const key = args[i].replace(/^--/, "");
  if (key === "time") timed.push(args[i + 1]);
  else files[key] = args[i + 1];
}
for (const k of ["expr", "glb"]) {
  if (!files[k]) throw new Error(`--${k} is required`);
}
timed.forEach((f, i) => (files[`time${i}`] = f));

const root = path.resolve(new URL("../..", import.meta.url).pathname);
const types = { ".js": "text/javascript", ".mjs": "text/javascript", ".wasm": "application/wasm", ".html": "text/html" };
const server = createServer((req, res) => {
  const url = new URL(req.url, "http://x");
  // Only the named files and files under web/ and three's folder (no ".." escape).
  const inside = (dir, rel) => {
    const f = path.resolve(dir, "." + path.posix.normalize("/" + rel));
    return f.startsWith(dir + path.sep) ? f : null;
  };
  let file = null;
  if (url.pathname.startsWith("/web/")) file = inside(path.join(root, "web"), url.pathname.slice(5));
  else if (url.pathname.startsWith("/three/")) file = inside(threeDir, url.pathname.slice(7));
  else if (url.pathname.startsWith("/spec/")) file = inside(path.join(root, "spec"), url.pathname.slice(6));
  else if (url.pathname.startsWith("/files/")) file = files[url.pathname.slice(7)] ?? null;
  const allowed = file !== null;
  if (url.pathname === "/") {
    res.writeHead(200, { "content-type": "text/html" });
    res.end(`<!doctype html><meta charset="utf-8"><script type="importmap">
{"imports": {"three": "/three/build/three.module.js", "three/addons/": "/three/examples/jsm/"}}
</script><script type="module" src="/web/test/page.js"></script>`);
    return;
  }
  if (!allowed || !existsSync(file) || !statSync(file).isFile()) {
    res.writeHead(404);
    res.end();
    return;
  }
  res.writeHead(200, { "content-type": types[path.extname(file)] ?? "application/octet-stream" });
  res.end(readFileSync(file));
});
await new Promise((r) => server.listen(0, "127.0.0.1", r));
const port = server.address().port;

const which = (c) => {
  try {
    return execFileSync("sh", ["-c", `command -v ${c}`]).toString().trim();
  } catch {
    return "";
  }
};
const chrome =
  process.env.CHROME ||
  ["chromium-headless-shell", "chromium", "google-chrome"].map(which).find((p) => p);
if (!chrome) throw new Error("no Chromium found: install chromium-headless-shell (Debian) or set CHROME");

const browser = await puppeteer.launch({
  executablePath: chrome,
  headless: true,
  args: ["--no-sandbox", "--disable-gpu", "--use-angle=swiftshader", "--enable-unsafe-swiftshader"],
});
let failed = false;
try {
  const page = await browser.newPage();
  page.on("console", (m) => console.log(`  [page] ${m.text()}`));
  page.on("pageerror", (e) => console.error(`  [page error] ${e.message}`));
  const query = new URLSearchParams({
    frames: files.frames ? "1" : "",
    packed: files.packed ? "1" : "",
    pc2: files.pc2 ? "1" : "",
    timed: String(timed.length),
  });
  await page.goto(`http://127.0.0.1:${port}/?${query}`);
  await page.waitForFunction("window.__done === true", { timeout: 600_000 });
  const r = await page.evaluate("window.__result");
  console.log(`browser: ${await browser.version()}`);
  for (const c of r.checks) {
    console.log(`  ${c.ok ? "ok  " : "FAIL"} ${c.what}`);
    if (!c.ok) failed = true;
  }
  for (const [k, v] of Object.entries(r.timings)) console.log(`  time ${k}: ${v.toFixed(1)} ms`);
  if (!r.checks.length) failed = true;
} finally {
  await browser.close();
  server.close();
}
if (failed) {
  console.error("browser test failed");
  process.exit(1);
}
