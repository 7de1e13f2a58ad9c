// The dashboard in Firefox (Debian's Firefox ESR, headless, driven by puppeteer-core over
// WebDriver BiDi) against a real cellvisord on the CANopen light-machining cell
// (cells/light-machining-modular.json) in real time, one workpiece, Robot B's milling cut to
// a few seconds so that the run takes about half a minute: the page connects, an operator logs
// in, Robot A is drawn in the 3D view at its initial_q; Start, a transition is highlighted while
// its step runs, Robot A's joints move in the scene (read back through window.cellvisor, not
// from pixels); hold and unhold; Complete; the Gantt chart's bars per device, the journal's
// rows; an observer sees no enabled command. Any page or console error fails the test.
// Screenshots: firefox-*.png in $CELLVISOR_BUILD_DIR/tests/web/screenshots/; the 3D view's frame
// rate in Firefox is printed (a figure, not a check).
//   node tests/web/firefox.test.mjs   (CELLVISOR_BUILD_DIR: the build tree, default build/;
//                                      CELLVISOR_FIREFOX: the browser, default /usr/bin/firefox-esr)
import { test, after, before } from "node:test";
import assert from "node:assert/strict";
import { readFileSync } from "node:fs";
import path from "node:path";
import { OBSERVER, OPERATOR, scratch, source, spawnDaemon, stopped } from "./harness.mjs";
import { command, launchBrowser, login, openDashboard, shot, stateIs, waitFor } from "./firefox.mjs";

const cellFile = path.join(source, "cells/light-machining-modular.json");
const cell = JSON.parse(readFileSync(cellFile, "utf8"));
let tmp, daemon, port, browser;

before(async () => {
  tmp = scratch();
  const d = await spawnDaemon(tmp.dir, cellFile, ["--param", "workpieces=1",
    "--set", '/devices/robotB/instructions/mill/duration_s={"min":3,"max":4}',
    "--journal", path.join(tmp.dir, "journal.db")]);
  daemon = d.proc;
  port = d.port;
  browser = await launchBrowser();
});

after(async () => {
  if (browser) await browser.close();
  if (daemon) await stopped(daemon);
  if (tmp) tmp.cleanup();
});

test("an operator runs the CANopen cell to Complete in Firefox: 3D, net, hold and unhold, history, journal",
  { timeout: 180000 }, async () => {
    const { page, errors } = await openDashboard(browser, port);
    assert.equal(await page.$eval("#link", (e) => e.textContent), "connected");
    await login(page, OPERATOR);
    await waitFor(page, () => document.querySelector("#role").textContent === "logged in as operator");
    await stateIs(page, "Idle");
    assert.equal(await page.$eval("#cell-name", (e) => e.textContent), cell.cell);

    // WebGL works: the 3D view draws Robot A with as many joints as its initial_q, at initial_q.
    await waitFor(page, () => /drawn from the models/.test(document.querySelector("#view3d-note").textContent));
    assert.doesNotMatch(await page.$eval("#view3d-note", (e) => e.textContent), /needs WebGL/);
    assert.equal(await page.$$eval("#view3d canvas", (cs) => cs.length), 1);
    await waitFor(page, () => "robotA" in window.cellvisor.scene().robots);
    const q0 = cell.devices.robotA.initial_q;
    await waitFor(page, (want) => {
      const q = window.cellvisor.scene().robots.robotA.joints;
      return q.length === want.length && q.every((v, i) => Math.abs(v - want[i]) < 1e-3);
    }, q0);
    const idle = await page.evaluate(() => window.cellvisor.scene());
    assert.equal(idle.robots.robotA.names.length, q0.length);
    assert.ok(idle.frames > 0, JSON.stringify(idle));
    await shot(page, "view-3d-idle", "#view3d-panel");

    await command(page, "Start");
    await stateIs(page, "Execute");
    // A transition is highlighted while its step runs, and it is a step the page lists as running.
    await waitFor(page, () => document.querySelector("#net .transition.running") !== null, null, 30000);
    const { lit, running } = await page.evaluate(() => ({
      lit: [...document.querySelectorAll("#net .transition.running")].map((g) => g.dataset.transition),
      running: [...document.querySelectorAll("#running li")].map((l) => l.textContent),
    }));
    assert.ok(lit.length > 0 && lit.every((t) => running.some((r) => r.startsWith(`${t}:`))), `${lit} / ${running}`);
    await shot(page, "view-net-running", "#net-panel");
    // Robot A's joints move in the scene.
    await waitFor(page, (start) => {
      const q = window.cellvisor.scene().robots.robotA.joints;
      return q.some((v, i) => Math.abs(v - start[i]) > 0.05);
    }, q0, 30000);
    await shot(page, "view-3d-moving", "#view3d-panel");

    await command(page, "Hold");
    await stateIs(page, "Held", 60000);
    await shot(page, "view-held");
    await command(page, "Unhold");
    await stateIs(page, "Execute", 60000);
    await stateIs(page, "Complete", 120000);
    await shot(page, "dashboard-complete");

    // The Gantt chart: a bar per step, all done: Robot A picks and places twice, the stage
    // moves there and back, Robot B mills rough and finish.
    await waitFor(page, () => {
      const h = window.cellvisor.history();
      return h.bars.length === 8 && h.bars.every((b) => b.cls === "bar done");
    }, null, 10000);
    const history = await page.evaluate(() => window.cellvisor.history());
    const per = history.bars.reduce((m, b) => ({ ...m, [b.device]: (m[b.device] || 0) + 1 }), {});
    assert.deepEqual(per, { robotA: 4, robotB: 2, stage: 2 });
    assert.equal(history.utilisation.robotB.steps, 2);
    await shot(page, "history-gantt", "#gantt");
    // The journal's newest page follows the events: the run's last state change is there.
    await waitFor(page, () => [...document.querySelectorAll("#journal tbody tr")]
      .some((r) => /→ Complete/.test(r.cells[2].textContent)), null, 10000);
    const rows = await page.$$eval("#journal tbody tr", (trs) => trs.map((r) => Number(r.dataset.seq)));
    assert.ok(rows.length > 1, String(rows));
    assert.deepEqual(rows, [...rows].sort((a, b) => b - a));

    const log = await page.$$eval("#events li", (lis) => lis.map((l) => l.textContent));
    assert.ok(log.some((l) => /state Execute → Holding/.test(l)), log.join("\n"));
    assert.ok(log.some((l) => /done {2}\S+ {2}robotB\.mill/.test(l)), log.join("\n"));

    const fps = await page.evaluate(() => window.cellvisor.fps(2000));
    console.log(`figure: the 3D view renders ${fps.toFixed(1)} frames per second in headless Firefox ESR ` +
      "(Mesa llvmpipe WebGL, 1400x1000 page; requestAnimationFrame caps it at the 60 Hz refresh)");
    assert.deepEqual(errors, []);
    await page.close();
  });

test("an observer in Firefox sees the cell but no enabled command, each saying why", async () => {
  const { page, errors } = await openDashboard(browser, port);
  await login(page, OBSERVER);
  await waitFor(page, () => document.querySelector("#role").textContent === "logged in as observer");
  await waitFor(page, () => ["Idle", "Complete"].includes(document.querySelector("#state").textContent));
  await waitFor(page, () => document.querySelectorAll("#commands button").length > 0);
  // The cell's commands, the modes, firing a transition and running an instruction by hand.
  const buttons = await page.$$eval("#commands button, [data-mode], #fire, #devices button.run", (bs) =>
    bs.map((b) => ({ label: b.textContent, disabled: b.disabled, title: b.title, command: !!b.closest("#commands") })));
  assert.ok(buttons.filter((b) => b.command).length > 0 && buttons.length > 3, JSON.stringify(buttons));
  for (const b of buttons) assert.equal(b.disabled, true, JSON.stringify(b));
  for (const b of buttons.filter((x) => x.command)) assert.match(b.title, /operator role.*observer/, JSON.stringify(b));
  assert.equal(await page.$eval("#estop", (b) => b.disabled), false);  // the e-stop is always there
  await shot(page, "observer");
  assert.deepEqual(errors, []);
  await page.close();
});
