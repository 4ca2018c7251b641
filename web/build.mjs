// Builds cgahand's browser assets into ../api/static (served by the service under
// /static, see api/webassets.py): cgahand-client.js and the page of /viewer
// (viewer.html, and viewer.js with three.js: src/, bundled by esbuild as ES modules),
// and the Swagger UI of /docs and the ReDoc of /redoc, taken from their npm packages. The output is not in git; `make web` runs this.
import { build } from "esbuild";
import { copyFileSync, mkdirSync, readFileSync, rmSync, writeFileSync } from "node:fs";
import { dirname, join } from "node:path";
import { fileURLToPath } from "node:url";

const here = dirname(fileURLToPath(import.meta.url));
const out = process.env.CGAHAND_WEB_OUT || join(here, "..", "api", "static");

// package -> [file in the package, file in the output]
const assets = {
  "swagger-ui-dist": [
    ["swagger-ui-bundle.js", "swagger-ui/swagger-ui-bundle.js"],
    ["swagger-ui.css", "swagger-ui/swagger-ui.css"],
    ["favicon-32x32.png", "swagger-ui/favicon-32x32.png"],
    ["LICENSE", "swagger-ui/LICENSE"],
    ["NOTICE", "swagger-ui/NOTICE"],
  ],
  three: [["LICENSE", "three/LICENSE"]],
  redoc: [
    ["bundles/redoc.standalone.js", "redoc/redoc.standalone.js"],
    ["bundles/redoc.standalone.js.LICENSE.txt", "redoc/redoc.standalone.js.LICENSE.txt"],
    ["LICENSE", "redoc/LICENSE"],
  ],
};

rmSync(out, { recursive: true, force: true });
await build({
  entryPoints: {
    "cgahand-client": join(here, "src", "cgahand-client.js"),
    viewer: join(here, "src", "viewer.js"),
  },
  outdir: out,
  bundle: true,
  format: "esm",
  target: "es2022",
  sourcemap: true,
  minify: true, // three.js: 1.2 MB as written, 0.7 MB minified
  logLevel: "warning",
});
copyFileSync(join(here, "src", "viewer.html"), join(out, "viewer.html"));
const versions = {};
for (const [pkg, files] of Object.entries(assets)) {
  const root = join(here, "node_modules", pkg); // three exports no ./package.json
  versions[pkg] = JSON.parse(readFileSync(join(root, "package.json"), "utf8")).version;
  for (const [from, to] of files) {
    mkdirSync(dirname(join(out, to)), { recursive: true });
    copyFileSync(join(root, from), join(out, to));
  }
}
// written last: its presence tells the service that the build is complete
writeFileSync(join(out, "manifest.json"), JSON.stringify({ versions }, null, 2) + "\n");
console.log(`cgahand web assets built into ${out}:`, versions);
