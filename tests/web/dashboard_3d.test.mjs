// The dashboard on the real-stack light-machining cell (cells/light-machining-real.json) in
// real time: Robot A (serial7) and Robot B (3-RRRS) modular_robot devices and the stage on
// simulated CiA 402 drives, one workpiece, in headless Chromium. Both robots are drawn from
// their device.model; Robot A's joints move in the scene (read back from the scene's objects
// through window.cellvisor, not from pixels); a transition is highlighted while its step runs;
// hold and unhold; Robot B's milling path drawn; Complete. Any console error fails the test.
// Screenshots of each view go to $CELLVISOR_BUILD_DIR/tests/web/screenshots/, and the 3D view's
// frame rate is printed (a figure, not a check).
//   node tests/web/dashboard_3d.test.mjs   (CELLVISOR_BUILD_DIR: the build tree, default build/)
import { test, after, before } from "node:test";
import assert from "node:assert/strict";
import { readFileSync } from "node:fs";
import path from "node:path";
import { OPERATOR, scratch, source, spawnDaemon, stopped } from "./harness.mjs";
import { launchBrowser, login, openDashboard, shot, stateIs } from "./chromium.mjs";

let tmp, browser;

before(async () => {
  tmp = scratch();
  browser = await launchBrowser();
});

after(async () => {
  if (browser) await browser.close();
  if (tmp) tmp.cleanup();
});

test("the real-stack cell in 3D: robots move, steps light up, hold and unhold, Complete", { timeout: 600000 }, async () => {
  const cellFile = path.join(source, "cells/light-machining-real.json");
  const lm = await spawnDaemon(tmp.dir, cellFile, ["--param", "workpieces=1"]);
  try {
    const { page, errors } = await openDashboard(browser, lm.port);
    await login(page, OPERATOR);
    await stateIs(page, "Idle");
    const cell = JSON.parse(readFileSync(cellFile, "utf8"));
    // Both robots and the stage drawn, with as many joint objects as their models have joints.
    await page.waitForFunction(() => Object.keys(window.cellvisor.scene().robots).length === 3);
    const before = await page.evaluate(() => window.cellvisor.scene());
    assert.deepEqual(Object.keys(before.robots).sort(), ["robotA", "robotB", "stage"]);
    assert.equal(before.robots.robotA.joints.length, cell.devices.robotA.initial_q.length);
    // The scene holds the drives' positions: Robot A starts at its initial_q.
    await page.waitForFunction((q0) => {
      const q = window.cellvisor.scene().robots.robotA.joints;
      return q.every((v, i) => Math.abs(v - q0[i]) < 1e-3);
    }, cell.devices.robotA.initial_q);
    const q0 = (await page.evaluate(() => window.cellvisor.scene())).robots.robotA.joints;
    // The device cards show the joints as bars.
    assert.equal(await page.locator("#devices [data-device='robotA'] .bar-row").count(), q0.length);
    await shot(page, "view-3d-idle", "#view3d-panel");

    await page.click("#commands button:text-is('Start')");
    await stateIs(page, "Execute");
    // A transition is highlighted while its step runs, and it is the step the marking says runs.
    await page.waitForSelector("#net .transition.running", { timeout: 30000 });
    const lit = await page.$$eval("#net .transition.running", (gs) => gs.map((g) => g.dataset.transition));
    const running = await page.$$eval("#running li", (lis) => lis.map((l) => l.textContent));
    assert.ok(lit.length > 0 && lit.every((t) => running.some((r) => r.startsWith(`${t}:`))), `${lit} / ${running}`);
    await shot(page, "view-net-running", "#net-panel");
    // Robot A's joints move in the scene.
    await page.waitForFunction((start) => {
      const q = window.cellvisor.scene().robots.robotA.joints;
      return q.some((v, i) => Math.abs(v - start[i]) > 0.05);
    }, q0, { timeout: 60000 });
    await shot(page, "view-3d-moving", "#view3d-panel");
    await shot(page, "view-devices", "#devices-panel");
    // The history's joint plot: a drawn robot's positions as they come, a line per joint.
    await page.waitForFunction(() => {
      const h = window.cellvisor.history();
      const lines = document.querySelectorAll("#joint-plot polyline").length;
      return h.samples > 5 && lines > 0 && h.plotted in window.cellvisor.scene().robots;
    }, null, { timeout: 30000 });

    await page.click("#commands button:text-is('Hold')");
    await stateIs(page, "Held", 60000);
    await shot(page, "view-held");
    await page.click("#commands button:text-is('Unhold')");
    await stateIs(page, "Execute", 60000);

    // Robot B mills: its tool's path is drawn as a line.
    await page.waitForFunction(() => window.cellvisor.scene().trail > 10, null, { timeout: 300000, polling: 500 });
    await shot(page, "view-3d-milling", "#view3d-panel");
    await stateIs(page, "Complete", 400000);
    const log = await page.$$eval("#events li", (lis) => lis.map((l) => l.textContent));
    assert.ok(log.some((l) => /done {2}\S+ {2}robotB\.mill_path/.test(l)), log.join("\n"));
    await shot(page, "dashboard-complete");

    const fps = await page.evaluate(() => window.cellvisor.fps(2000));
    console.log(`figure: the 3D view renders ${fps.toFixed(1)} frames per second in headless Chromium (SwiftShader, 1400x1000 page)`);
    assert.deepEqual(errors, []);
    await page.close();
  } finally {
    await stopped(lm.proc);
  }
});
