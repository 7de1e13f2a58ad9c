// What the dashboard's browser tests share, whatever the browser: the build tree, cellvisord
// started on a cell with the tests' tokens, a plain TCP subscriber, screenshots under the build
// tree. Each browser's launcher and page helpers are in its own module (chromium.mjs,
// firefox.mjs), so that a test needs only its own browser's npm package.
// A test file that imports this exits 77 (skipped) when the dashboard was not built.
import { spawn } from "node:child_process";
import net from "node:net";
import { createHash } from "node:crypto";
import { existsSync, mkdirSync, mkdtempSync, readFileSync, rmSync, writeFileSync } from "node:fs";
import { tmpdir } from "node:os";
import path from "node:path";
import { fileURLToPath } from "node:url";

export const source = path.resolve(path.dirname(fileURLToPath(import.meta.url)), "../..");
export const build = path.resolve(process.env.CELLVISOR_BUILD_DIR || path.join(source, "build"));
export const shots = path.join(build, "tests/web/screenshots");

const webIndex = path.join(build, "share/cellvisor/web/index.html");
if (!existsSync(webIndex) || !/assets\/index-[^"]*\.js/.test(readFileSync(webIndex, "utf8"))) {
  console.log(`skipped: the dashboard was not built (${webIndex} is not the bundle; see scripts/setup.sh)`);
  process.exit(77);
}
mkdirSync(shots, { recursive: true });

export const OPERATOR = "dashboard-operator-secret";
export const OBSERVER = "dashboard-observer-secret";
const sha256 = (s) => createHash("sha256").update(s).digest("hex");

// A scratch folder with the tokens file; removed by cleanup().
export function scratch() {
  const dir = mkdtempSync(path.join(tmpdir(), "cellvisor-web-"));
  writeFileSync(path.join(dir, "tokens"), `operator ${sha256(OPERATOR)} web test\nobserver ${sha256(OBSERVER)}\n`,
    { mode: 0o600 });
  return { dir, cleanup: () => rmSync(dir, { recursive: true, force: true }) };
}

// Starts cellvisord on `cell` with the tokens in `dir`; resolves to the process, its http port
// and its TCP API port.
export function spawnDaemon(dir, cell, extra, http = "127.0.0.1:0") {
  const proc = spawn(path.join(build, "bin/cellvisord"), [
    cell, "--listen", "127.0.0.1:0", "--http", http, "--tokens", path.join(dir, "tokens"), ...extra,
  ], { stdio: ["ignore", "ignore", "pipe"] });
  let err = "";
  return new Promise((resolve, reject) => {
    const timer = setTimeout(() => reject(new Error(`cellvisord did not announce its http port:\n${err}`)), 60000);
    proc.stderr.on("data", (d) => {
      err += d;
      const m = /http listening on 127\.0\.0\.1:(\d+)/.exec(err);
      const api = /api listening on 127\.0\.0\.1:(\d+)/.exec(err);
      if (m && api) { clearTimeout(timer); resolve({ proc, port: Number(m[1]), apiPort: Number(api[1]) }); }
    });
    proc.on("exit", (code) => reject(new Error(`cellvisord exited with ${code}:\n${err}`)));
  });
}

// SIGTERM, resolved once the process has exited.
export const stopped = (proc) => new Promise((resolve) => {
  if (proc.exitCode !== null || proc.signalCode !== null) return resolve();
  proc.once("exit", () => resolve());
  proc.kill("SIGTERM");
});

// A plain JSON-RPC client over TCP (node's net, one object per line), subscribed to every event:
// the anchor the page's figures are measured against. `arrivals` maps seq to Date.now().
export function tcpSubscriber(apiPort, token) {
  return new Promise((resolve, reject) => {
    const arrivals = new Map();
    const socket = net.connect(apiPort, "127.0.0.1");
    let buffer = "";
    socket.setEncoding("utf8");
    socket.on("error", reject);
    socket.on("data", (d) => {
      buffer += d;
      for (let nl = buffer.indexOf("\n"); nl >= 0; nl = buffer.indexOf("\n")) {
        const line = buffer.slice(0, nl);
        buffer = buffer.slice(nl + 1);
        const msg = JSON.parse(line);
        if (msg.method === "event") arrivals.set(msg.params.seq, Date.now());
        else if (msg.id === 2) resolve({ arrivals, close: () => socket.destroy() });
      }
    });
    socket.write(`${JSON.stringify({ jsonrpc: "2.0", id: 1, method: "session.login", params: { token } })}\n`);
    socket.write(`${JSON.stringify({ jsonrpc: "2.0", id: 2, method: "events.subscribe", params: {} })}\n`);
  });
}
