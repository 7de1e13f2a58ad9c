// The dashboard in a real browser (Debian's headless Chromium, driven by playwright-core)
// against a real cellvisord serving it on --http: log in, watch the state, start the cell and
// see it complete, e-stop it, refuse a wrong token, and show a cell's stated properties.
//   node tests/web/dashboard.test.mjs   (CELLVISOR_BUILD_DIR: the build tree, default build/)
// Exits 77 (skipped) when Chromium or playwright-core are not installed.
import { test, after, before } from "node:test";
import assert from "node:assert/strict";
import { spawn } from "node:child_process";
import { createHash } from "node:crypto";
import { existsSync, mkdtempSync, readFileSync, rmSync, writeFileSync } from "node:fs";
import { createRequire } from "node:module";
import { tmpdir } from "node:os";
import path from "node:path";
import { fileURLToPath } from "node:url";

const source = path.resolve(path.dirname(fileURLToPath(import.meta.url)), "../..");
const build = path.resolve(process.env.CELLVISOR_BUILD_DIR || path.join(source, "build"));
const chromiumPath = process.env.CELLVISOR_CHROMIUM || "/usr/bin/chromium";

let chromium;
try {
  chromium = createRequire(path.join(source, "web/package.json"))("playwright-core").chromium;
} catch {
  console.log("skipped: playwright-core is not installed in web/ (scripts/setup.sh runs npm ci there)");
  process.exit(77);
}
if (!existsSync(chromiumPath)) {
  console.log(`skipped: no Chromium at ${chromiumPath} (apt-get install chromium)`);
  process.exit(77);
}

const OPERATOR = "dashboard-operator-secret";
const OBSERVER = "dashboard-observer-secret";
const sha256 = (s) => createHash("sha256").update(s).digest("hex");

let dir, daemon, port, browser;

// Starts cellvisord on `cell` with the test's tokens; resolves to the process and its http port.
function spawnDaemon(cell, extra) {
  const proc = spawn(path.join(build, "bin/cellvisord"), [
    cell, "--listen", "127.0.0.1:0", "--http", "127.0.0.1:0", "--tokens", path.join(dir, "tokens"), ...extra,
  ], { stdio: ["ignore", "ignore", "pipe"] });
  let err = "";
  return new Promise((resolve, reject) => {
    const timer = setTimeout(() => reject(new Error(`cellvisord did not announce its http port:\n${err}`)), 30000);
    proc.stderr.on("data", (d) => {
      err += d;
      const m = /http listening on 127\.0\.0\.1:(\d+)/.exec(err);
      if (m) { clearTimeout(timer); resolve({ proc, port: Number(m[1]) }); }
    });
    proc.on("exit", (code) => reject(new Error(`cellvisord exited with ${code}:\n${err}`)));
  });
}

async function startDaemon() {
  dir = mkdtempSync(path.join(tmpdir(), "cellvisor-web-"));
  writeFileSync(path.join(dir, "tokens"), `operator ${sha256(OPERATOR)} web test\nobserver ${sha256(OBSERVER)}\n`);
  const d = await spawnDaemon(path.join(source, "tests/integration/api_cell.json"), ["--param", "workpieces=3"]);
  daemon = d.proc;
  return d.port;
}

before(async () => {
  port = await startDaemon();
  browser = await chromium.launch({
    executablePath: chromiumPath,
    args: ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
      "--disable-background-networking", "--disable-component-update", "--disable-sync"],
  });
});

after(async () => {
  if (browser) await browser.close();
  if (daemon && daemon.exitCode === null) daemon.kill("SIGTERM");
  if (dir) rmSync(dir, { recursive: true, force: true });
});

async function openDashboard(at = port) {
  const page = await browser.newPage();
  const errors = [];
  page.on("pageerror", (e) => errors.push(e.message));
  await page.goto(`http://127.0.0.1:${at}/`);
  await page.waitForFunction(() => document.querySelector("#link").textContent === "connected");
  return { page, errors };
}

async function login(page, token) {
  await page.fill("#token", token);
  await page.click("#login button[type=submit]");
}

const stateIs = (page, s) =>
  page.waitForFunction((want) => document.querySelector("#state").textContent === want, s, { timeout: 15000 });

test("without a token the page says one is needed; a wrong one is refused", async () => {
  const { page, errors } = await openDashboard();
  await page.waitForFunction(() => /needs a token/.test(document.querySelector("#role").textContent));
  await login(page, "not-a-token");
  await page.waitForFunction(() => /login refused/.test(document.querySelector("#role").textContent));
  assert.equal(await page.textContent("#state"), "—");
  assert.deepEqual(errors, []);
  await page.close();
});

test("an operator logs in, starts the cell and watches it to Complete", async () => {
  const { page, errors } = await openDashboard();
  await login(page, OPERATOR);
  await page.waitForFunction(() => document.querySelector("#role").textContent === "logged in as operator");
  await stateIs(page, "Idle");
  assert.equal(await page.textContent("#cell-name"), "api-test");
  assert.equal(await page.textContent("#mode"), "Production");

  // What the page shows is what the cell file says.
  const cell = JSON.parse(readFileSync(path.join(source, "tests/integration/api_cell.json"), "utf8"));
  const places = await page.$$eval("#marking tbody tr td:first-child", (tds) => tds.map((t) => t.textContent));
  assert.deepEqual(places.sort(), Object.keys(cell.net.places).sort());
  const raw = await page.$eval("#marking tbody", (b) =>
    [...b.rows].find((r) => r.cells[0].textContent === "raw").cells[2].textContent);
  assert.equal(raw, "3");
  const devices = await page.$$eval("#devices tbody tr", (rows) => rows.map((r) => [r.cells[0].textContent, r.cells[2].textContent]));
  assert.deepEqual(devices.sort(), Object.keys(cell.devices).sort().map((d) => [d, "active"]));

  await page.click("#commands button:text-is('Start')");
  await stateIs(page, "Complete");
  const log = await page.$$eval("#events li", (lis) => lis.map((l) => l.textContent));
  assert.ok(log.some((l) => /state Completing → Complete/.test(l)), log.join("\n"));
  assert.ok(log.filter((l) => /done {2}\S+ {2}robot\.pick/.test(l)).length >= 3, log.join("\n"));
  // The event log is numbered by sequence number, without gaps.
  const seqs = await page.$$eval("#events li", (lis) => lis.map((l) => l.value));
  for (let i = 1; i < seqs.length; ++i) assert.equal(seqs[i], seqs[i - 1] + 1);
  await page.waitForFunction(() => {
    const row = [...document.querySelector("#marking tbody").rows].find((r) => r.cells[0].textContent === "raw");
    return row && row.cells[2].textContent === "0";
  });

  await page.click("#estop");
  await stateIs(page, "Aborted");
  assert.ok((await page.$$eval("#events li", (lis) => lis.map((l) => l.textContent))).some((l) => /E-STOP/.test(l)));
  await page.click("#commands button:text-is('Clear')");
  await stateIs(page, "Stopped");
  await page.click("#commands button:text-is('Reset')");
  await stateIs(page, "Idle");
  assert.deepEqual(errors, []);
  await page.close();
});

test("an observer sees the cell but its commands are refused", async () => {
  const { page, errors } = await openDashboard();
  await login(page, OBSERVER);
  await stateIs(page, "Idle");
  await page.click("#commands button:text-is('Start')");
  await page.waitForFunction(() => /operator/.test(document.querySelector("#error").textContent));
  assert.equal(await page.textContent("#state"), "Idle");
  assert.deepEqual(errors, []);
  await page.close();
});

test("a cell's stated properties are listed with their verdicts", async () => {
  // The light-machining cell states a zone and two properties; the start-up analysis proves them.
  const lm = await spawnDaemon(path.join(source, "cells/light-machining.json"), ["--virtual-time"]);
  try {
    const { page, errors } = await openDashboard(lm.port);
    await login(page, OBSERVER);
    await stateIs(page, "Idle");
    await page.waitForFunction(() => document.querySelectorAll("#properties tbody tr[data-property]").length > 0);
    const rows = await page.$$eval("#properties tbody tr", (trs) =>
      trs.map((r) => [...r.cells].map((c) => c.textContent)));
    const cell = JSON.parse(readFileSync(path.join(source, "cells/light-machining.json"), "utf8"));
    const stated = [...Object.keys(cell.properties || {}),
      ...Object.entries(cell.zones || {}).filter(([, z]) => z.exclusive).map(([n]) => `zone ${n}`)];
    assert.deepEqual(rows.map((r) => r[0]).sort(), stated.sort());
    for (const r of rows) assert.equal(r[2], "holds", r.join(" | "));
    // The zone is a watched invariant; always_possible is proved before start only.
    const byName = Object.fromEntries(rows.map((r) => [r[0], r]));
    assert.equal(byName["zone stage"][3], "watched");
    assert.equal(byName.batch_can_finish[3], "proved before start only");
    assert.match(byName["zone stage"][1], /robotA/);
    assert.deepEqual(errors, []);
    await page.close();
  } finally {
    lm.proc.kill("SIGTERM");
  }
});
