// The dashboard in a real browser (Debian's headless Chromium, driven by playwright-core)
// against a real cellvisord serving the bundled dashboard on --http, on the small API test cell
// (sim_device devices): log in, watch the state, the net drawn with its marking, a transition's
// step on click, start the cell and see it complete, e-stop it, refuse a wrong token, an
// observer's disabled commands, the lost-link banner and reconnect across a daemon restart, a
// cell's stated properties. Any console error fails the test.
//   node tests/web/dashboard.test.mjs   (CELLVISOR_BUILD_DIR: the build tree, default build/)
import { test, after, before } from "node:test";
import assert from "node:assert/strict";
import { readFileSync } from "node:fs";
import path from "node:path";
import { OBSERVER, OPERATOR, scratch, source, spawnDaemon, stopped, tcpSubscriber } from "./harness.mjs";
import { launchBrowser, login, openDashboard as open, shot, stateIs } from "./chromium.mjs";

let tmp, daemon, port, apiPort, browser;
const openDashboard = (at = port, allow = []) => open(browser, at, allow);

before(async () => {
  tmp = scratch();
  const d = await spawnDaemon(tmp.dir, path.join(source, "tests/integration/api_cell.json"), ["--param", "workpieces=3"]);
  daemon = d.proc;
  port = d.port;
  apiPort = d.apiPort;
  browser = await launchBrowser();
});

after(async () => {
  if (browser) await browser.close();
  if (daemon) await stopped(daemon);
  if (tmp) tmp.cleanup();
});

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

  // What the page shows is what the cell file says: the marking, the net's nodes, the devices.
  const cell = JSON.parse(readFileSync(path.join(source, "tests/integration/api_cell.json"), "utf8"));
  const places = await page.$$eval("#marking tbody tr td:first-child", (tds) => tds.map((t) => t.textContent));
  assert.deepEqual(places.sort(), Object.keys(cell.net.places).sort());
  const drawn = await page.$$eval("#net [data-place]", (gs) => gs.map((g) => g.dataset.place));
  assert.deepEqual(drawn.sort(), Object.keys(cell.net.places).sort());
  const bars = await page.$$eval("#net [data-transition]", (gs) => gs.map((g) => g.dataset.transition));
  assert.deepEqual(bars.sort(), Object.keys(cell.net.transitions).sort());
  const raw = await page.$eval("#marking tbody", (b) =>
    [...b.rows].find((r) => r.cells[0].textContent === "raw").cells[2].textContent);
  assert.equal(raw, "3");
  assert.equal(await page.textContent("#net [data-place='raw'] .tokens"), "3");
  const devices = await page.$$eval("#devices .device-card", (cards) =>
    cards.map((c) => [c.dataset.device, c.querySelector(".lifecycle").textContent]));
  assert.deepEqual(devices.sort(), Object.keys(cell.devices).sort().map((d) => [d, "active"]));

  // Clicking a transition shows its step.
  const first = Object.entries(cell.net.transitions).find(([, t]) => t.do);
  await page.click(`#net [data-transition='${first[0]}']`);
  const info = await page.textContent("#transition-info");
  assert.match(info, new RegExp(`device${first[1].do.device}`));
  assert.match(info, new RegExp(`instruction${first[1].do.instruction}`));
  assert.equal(await page.isDisabled("#fire"), true);  // Production mode: no firing by hand

  // Event to screen: when each event's line appears in the page's log, against when a plain TCP
  // subscriber received the same event (a figure, not a check).
  const anchor = await tcpSubscriber(apiPort, OBSERVER);
  await page.evaluate(() => {
    window.shown = {};
    new MutationObserver((records) => {
      for (const r of records) for (const n of r.addedNodes) if (n.value) window.shown[n.value] = Date.now();
    }).observe(document.querySelector("#events"), { childList: true });
  });
  await page.click("#commands button:text-is('Start')");
  await stateIs(page, "Complete");
  await shot(page, "api-cell-complete");
  const shown = await page.evaluate(() => window.shown);
  anchor.close();
  const lag = Object.entries(shown).filter(([seq]) => anchor.arrivals.has(Number(seq)))
    .map(([seq, at]) => at - anchor.arrivals.get(Number(seq))).sort((a, b) => a - b);
  if (lag.length > 0)
    console.log(`figure: event to the page's DOM, after a plain TCP subscriber got it: median ${lag[lag.length >> 1]} ms, ` +
      `max ${lag[lag.length - 1]} ms over ${lag.length} events (Date.now() resolution)`);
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

test("an observer sees the cell but no enabled command, each saying why", async () => {
  const { page, errors } = await openDashboard();
  await login(page, OBSERVER);
  await stateIs(page, "Idle");
  await page.waitForSelector("#commands button:text-is('Start')");
  assert.equal(await page.isDisabled("#commands button:text-is('Start')"), true);
  assert.match(await page.getAttribute("#commands button:text-is('Start')", "title"), /operator role.*observer/);
  for (const b of await page.$$("[data-mode]")) assert.equal(await b.isDisabled(), true);
  assert.equal(await page.isDisabled("#estop"), false);  // the e-stop is always there
  assert.equal(await page.textContent("#state"), "Idle");
  assert.deepEqual(errors, []);
  await page.close();
});

test("a lost link shows a banner; the page reconnects to the restarted daemon", async () => {
  // The browser logs the failed WebSocket handshakes while the daemon is down.
  const { page, errors } = await openDashboard(port, [/WebSocket connection to .* failed/]);
  await login(page, OPERATOR);
  await stateIs(page, "Idle");
  assert.equal(await page.isHidden("#banner"), true);
  await stopped(daemon);
  await page.waitForSelector("#banner", { state: "visible" });
  assert.match(await page.textContent("#banner"), /link to cellvisord is lost/);
  assert.equal(await page.isDisabled("#commands button:text-is('Start')"), true);
  await shot(page, "lost-link");
  const d = await spawnDaemon(tmp.dir, path.join(source, "tests/integration/api_cell.json"), ["--param", "workpieces=2"],
    `127.0.0.1:${port}`);
  daemon = d.proc;
  await page.waitForSelector("#banner", { state: "hidden", timeout: 20000 });
  // The token was kept for the tab: logged in again without asking, the new marking read.
  await page.waitForFunction(() => document.querySelector("#role").textContent === "logged in as operator");
  await page.waitForFunction(() => document.querySelector("#net [data-place='raw'] .tokens").textContent === "2");
  assert.equal(await page.isDisabled("#commands button:text-is('Start')"), false);
  assert.deepEqual(errors, []);
  await page.close();
});

test("a cell's stated properties are listed with their verdicts", async () => {
  // The light-machining cell states a zone and two properties; the start-up analysis proves them.
  const lm = await spawnDaemon(tmp.dir, path.join(source, "cells/light-machining.json"), ["--virtual-time"]);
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
    await stopped(lm.proc);
  }
});


test("the history: the run's steps per device from the journal, utilisation, cycle times, and the journal in pages", async () => {
  const journaled = await spawnDaemon(tmp.dir, path.join(source, "tests/integration/api_cell.json"),
    ["--param", "workpieces=5", "--journal", path.join(tmp.dir, "history.db")]);
  try {
    const { page, errors } = await openDashboard(journaled.port);
    await login(page, OPERATOR);
    await stateIs(page, "Idle");
    await page.click("#commands button:text-is('Start')");
    await stateIs(page, "Complete");
    // Live: a bar per step (5 workpieces: a pick and a place by the robot, a form by the press).
    // (The chart is drawn at most five times a second: the last bar turns done shortly after.)
    await page.waitForFunction(() => {
      const h = window.cellvisor.history();
      return h.bars.length === 15 && h.bars.every((b) => b.cls === "bar done");
    });
    const live = await page.evaluate(() => window.cellvisor.history());
    const per = (h) => h.bars.reduce((m, b) => ({ ...m, [b.device]: (m[b.device] || 0) + 1 }), {});
    assert.deepEqual(per(live), { robot: 10, press: 5 });
    await shot(page, "history", "#history-panel");

    // A page opened afterwards reads the same run from the journal.
    const later = await openDashboard(journaled.port);
    await login(later.page, OPERATOR);
    await later.page.waitForFunction(() => window.cellvisor.history().source.startsWith("journal") &&
      window.cellvisor.history().bars.length === 15);
    const replayed = await later.page.evaluate(() => window.cellvisor.history());
    assert.deepEqual(per(replayed), { robot: 10, press: 5 });
    assert.equal(replayed.utilisation.robot.steps, 10);
    assert.equal(replayed.utilisation.press.steps, 5);
    assert.ok(replayed.utilisation.press.utilisation > 0 && replayed.utilisation.press.utilisation <= 1, JSON.stringify(replayed));
    assert.deepEqual(Object.keys(replayed.cycles).sort(), ["1", "2", "3", "4", "5"]);
    assert.ok(Object.values(replayed.cycles).every((c) => c > 0), JSON.stringify(replayed.cycles));
    const rows = await later.page.$$eval("#utilisation tbody tr", (trs) => trs.map((r) => [r.dataset.device, r.cells[1].textContent]));
    assert.deepEqual(rows.sort(), [["press", "5"], ["robot", "10"]]);

    // The journal in pages of 25, newest first; older, then newer again; filtered by kind.
    const seqs = () => later.page.$$eval("#journal tbody tr", (trs) => trs.map((r) => Number(r.dataset.seq)));
    await later.page.waitForFunction(() => document.querySelectorAll("#journal tbody tr").length === 25);
    const first = await seqs();
    assert.deepEqual(first, [...first].sort((a, b) => b - a));
    assert.equal(await later.page.isDisabled("#journal-older"), false);
    await later.page.click("#journal-older");
    await later.page.waitForFunction((top) => Number(document.querySelector("#journal tbody tr").dataset.seq) < top, first[24]);
    const second = await seqs();
    assert.ok(second.every((s) => s < Math.min(...first)), `${second} after ${first}`);
    await later.page.click("#journal-newer");
    await later.page.waitForFunction((top) => Number(document.querySelector("#journal tbody tr").dataset.seq) === top, first[0]);
    assert.deepEqual(await seqs(), first);
    await later.page.selectOption("#journal-kind", "state");
    await later.page.waitForFunction(() => [...document.querySelectorAll("#journal tbody tr")].every((r) => /^state /.test(r.cells[2].textContent)));
    const states = await later.page.$$eval("#journal tbody tr", (trs) => trs.map((r) => r.cells[2].textContent));
    assert.ok(states.some((s) => /→ Complete/.test(s)), states.join("\n"));
    assert.deepEqual(errors, []);
    assert.deepEqual(later.errors, []);
    await page.close();
    await later.page.close();
  } finally {
    await stopped(journaled.proc);
  }
});

test("in Manual mode an operator runs an instruction from a form generated from its schema", async () => {
  const own = await spawnDaemon(tmp.dir, path.join(source, "tests/integration/api_cell.json"), ["--param", "workpieces=1"]);
  try {
    const { page, errors } = await openDashboard(own.port);
    await login(page, OPERATOR);
    await stateIs(page, "Idle");
    const card = "#devices .device-card[data-device='press']";
    // The press's one instruction, form, with its schema's argument: a number of at least 0.
    await page.click(`${card} details.manual summary`);
    assert.deepEqual(await page.$$eval(`${card} select.instruction option`, (os) => os.map((o) => o.value)), ["form"]);
    const force = `${card} input[name='force_kN']`;
    assert.equal(await page.getAttribute(force, "type"), "number");
    assert.equal(await page.getAttribute(force, "min"), "0");
    // Production mode: the button is off and says why.
    assert.equal(await page.isDisabled(`${card} button.run`), true);
    assert.match(await page.getAttribute(`${card} button.run`, "title"), /needs Manual mode/);
    // The robot's pick has a required string argument.
    const robot = "#devices .device-card[data-device='robot']";
    await page.click(`${robot} details.manual summary`);
    await page.selectOption(`${robot} select.instruction`, "pick");
    assert.match(await page.textContent(`${robot} form.args`), /at \*/);

    await page.click("[data-mode='manual']");
    await page.waitForFunction(() => document.querySelector("#mode").textContent === "Manual");
    await page.waitForFunction((sel) => !document.querySelector(sel).disabled, `${card} button.run`);
    // Below the schema's minimum: the browser holds the form back (the field carries the bound),
    // nothing is sent.
    await page.fill(force, "-3");
    await page.click(`${card} button.run`);
    assert.equal(await page.$eval(force, (i) => i.validity.rangeUnderflow), true);
    assert.equal(await page.textContent(`${card} .outcome`), "");
    // Without its required argument the daemon refuses the pick, and the card says where.
    await page.click(`${robot} button.run`);
    await page.waitForFunction((sel) => /refused/.test(document.querySelector(sel).textContent), `${robot} .outcome`);
    assert.match(await page.textContent(`${robot} .outcome`), /\/params\/args/);
    // A good one runs on the device: its result, and the manual step in the event log.
    await page.fill(force, "12");
    await page.click(`${card} button.run`);
    await page.waitForFunction((sel) => /^done/.test(document.querySelector(sel).textContent), `${card} .outcome`);
    await page.waitForFunction(() => [...document.querySelectorAll("#events li")].some((l) => /done {2}manual {2}press\.form/.test(l.textContent)));
    await shot(page, "view-manual", card);
    assert.deepEqual(errors, []);
    await page.close();
  } finally {
    await stopped(own.proc);
  }
});
