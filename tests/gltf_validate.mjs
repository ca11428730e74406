// Validate a .gltf / .glb file with the Khronos glTF-Validator (npm package gltf-validator).
// Usage: node tests/gltf_validate.mjs FILE [--max-issues N]
// Prints the validator's JSON report on stdout; exits 0 when it has no errors, 1 when it
// has errors, 2 when the file cannot be read or the validator cannot run.
// Install the validator once with: npm install --prefix tests
import { readFile } from 'node:fs/promises';
import { createRequire } from 'node:module';
import path from 'node:path';

const require = createRequire(import.meta.url);
const file = process.argv[2];
if (!file) {
  console.error('usage: node gltf_validate.mjs FILE.gltf|FILE.glb');
  process.exit(2);
}
let validator;
try {
  validator = require('gltf-validator');
} catch (e) {
  console.error('gltf-validator is not installed: run npm install --prefix tests');
  process.exit(2);
}
try {
  const bytes = new Uint8Array(await readFile(file));
  const dir = path.dirname(path.resolve(file));
  const report = await validator.validateBytes(bytes, {
    uri: path.basename(file),
    format: /\.(glb|vrma)$/i.test(file) ? 'glb' : 'gltf',
    maxIssues: 0,
    writeTimestamp: false,
    // Local resources only, inside the file's folder; never fetch anything remote.
    externalResourceFunction: async (uri) => {
      const p = path.resolve(dir, decodeURIComponent(uri));
      if (/^[a-z][a-z0-9+.-]*:/i.test(uri) || !p.startsWith(dir + path.sep)) {
        throw new Error(`refusing external resource ${uri}`);
      }
      return new Uint8Array(await readFile(p));
    },
  });
  // exitCode, not exit(): node then leaves only once stdout is written (exit() cut a piped
  // report off at 64 KiB)
  process.exitCode = report.issues.numErrors > 0 ? 1 : 0;
  process.stdout.write(JSON.stringify(report, null, 1) + '\n');
} catch (e) {
  console.error(`cannot validate ${file}: ${e && e.message ? e.message : e}`);
  process.exit(2);
}
