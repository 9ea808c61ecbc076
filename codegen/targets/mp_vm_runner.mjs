// Runs one job in the real MicroPython VM (npm @micropython/micropython-webassembly-pyscript).
// stdin: JSON {"package": dir, "heapsize": n, "files": [{"path": p, "b64": data}], "script": code}
// stdout: JSON {"stdout": text, "error": null | text}
// Why a file and not `node -e`: the job (sources, .mpy bytes, input vectors) travels as JSON on
// stdin, so nothing is quoted through a shell.
import { readFileSync } from "node:fs";
import { pathToFileURL } from "node:url";
import path from "node:path";

const job = JSON.parse(readFileSync(0, "utf8"));
const entry = pathToFileURL(path.join(job.package, "micropython.mjs")).href;
const { loadMicroPython } = await import(entry);
const chunks = [];
const mp = await loadMicroPython({
  heapsize: job.heapsize,
  linebuffer: false,
  stdout: (data) => chunks.push(typeof data === "string" ? data : new TextDecoder().decode(data)),
  stderr: (data) => chunks.push(typeof data === "string" ? data : new TextDecoder().decode(data)),
});
for (const f of job.files) {
  const dir = path.posix.dirname(f.path);
  if (dir !== "/") {
    try { mp.FS.mkdirTree(dir); } catch (e) { /* exists */ }
  }
  mp.FS.writeFile(f.path, Buffer.from(f.b64, "base64"));
}
let error = null;
try {
  mp.runPython(job.script);
} catch (e) {
  error = String(e && e.message ? e.message : e);
}
process.stdout.write(JSON.stringify({ stdout: chunks.join(""), error }));
