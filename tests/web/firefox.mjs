// The Firefox half of the dashboard's browser tests: Debian's Firefox ESR, headless, driven by
// puppeteer-core over WebDriver BiDi (from web/'s npm packages), and a page on the dashboard
// that collects every console error. A test file that imports this exits 77 (skipped) when
// Firefox, puppeteer-core or Xvfb are not installed.
//
// Why Xvfb although Firefox runs headless: Firefox on Linux lets a page have WebGL only after
// its GL probe (glxtest) has made an EGL context on an X display; without one it refuses WebGL
// ("glxtest could not use EGL"). Firefox opens no window on that display; it renders WebGL with
// Mesa's llvmpipe (software) through EGL.
import { spawn } from "node:child_process";
import { existsSync } from "node:fs";
import { createRequire } from "node:module";
import path from "node:path";
import { shots, source } from "./harness.mjs";

const firefoxPath = process.env.CELLVISOR_FIREFOX || "/usr/bin/firefox-esr";
const xvfbPath = "/usr/bin/Xvfb";
let puppeteer;
try {
  puppeteer = createRequire(path.join(source, "web/package.json"))("puppeteer-core");
} catch {
  console.log("skipped: puppeteer-core is not installed in web/ (scripts/setup.sh runs npm ci there)");
  process.exit(77);
}
if (!existsSync(firefoxPath)) {
  console.log(`skipped: no Firefox at ${firefoxPath} (apt-get install firefox-esr)`);
  process.exit(77);
}
if (!existsSync(xvfbPath)) {
  console.log(`skipped: no Xvfb at ${xvfbPath}, which Firefox's WebGL probe needs (apt-get install xvfb)`);
  process.exit(77);
}

// An X server of its own on a free display number (Xvfb writes the number to fd 3).
function startXvfb() {
  const proc = spawn(xvfbPath, ["-displayfd", "3", "-screen", "0", "1400x1000x24", "-nolisten", "tcp"],
    { stdio: ["ignore", "ignore", "pipe", "pipe"] });
  let err = "";
  let out = "";
  proc.stderr.on("data", (d) => { err += d; });
  return new Promise((resolve, reject) => {
    const timer = setTimeout(() => reject(new Error(`Xvfb did not say its display:\n${err}`)), 20000);
    proc.stdio[3].on("data", (d) => {
      out += d;
      if (out.includes("\n")) { clearTimeout(timer); resolve({ proc, display: `:${out.trim()}` }); }
    });
    proc.on("exit", (code) => reject(new Error(`Xvfb exited with ${code}:\n${err}`)));
  });
}

// Firefox headless on an Xvfb of its own; close() ends both.
export async function launchBrowser() {
  const x = await startXvfb();
  try {
    const browser = await puppeteer.launch({
      browser: "firefox",
      executablePath: firefoxPath,
      headless: true,
      defaultViewport: { width: 1400, height: 1000 },
      env: { ...process.env, DISPLAY: x.display },
    });
    return {
      browser,
      newPage: () => browser.newPage(),
      close: async () => {
        try { await browser.close(); } finally {
          await new Promise((resolve) => {
            if (x.proc.exitCode !== null || x.proc.signalCode !== null) return resolve();
            x.proc.once("exit", resolve);
            x.proc.kill("SIGTERM");
          });
        }
      },
    };
  } catch (e) {
    x.proc.kill("SIGTERM");
    throw e;
  }
}

// A function of the page, polled every 100 ms until it returns something truthy.
export const waitFor = (page, fn, arg, timeout = 15000) =>
  page.waitForFunction(fn, { polling: 100, timeout }, arg);

// A page on the dashboard at `port`; `errors` collects uncaught exceptions and console errors
// (but those matching `allow`).
export async function openDashboard(browser, port, allow = []) {
  const page = await browser.newPage();
  const errors = [];
  page.on("pageerror", (e) => errors.push(e?.message ?? String(e)));
  page.on("console", (m) => {
    if (m.type() === "error" && !allow.some((re) => re.test(m.text()))) errors.push(m.text());
  });
  await page.goto(`http://127.0.0.1:${port}/`);
  await waitFor(page, () => document.querySelector("#link").textContent === "connected");
  return { page, errors };
}

export async function login(page, token) {
  await page.locator("#token").fill(token);
  await page.click("#login button[type=submit]");
}

export const stateIs = (page, s, timeout = 15000) =>
  waitFor(page, (want) => document.querySelector("#state").textContent === want, s, timeout);

// The command button with this label, once it is there and enabled; clicked with the mouse.
export async function command(page, label) {
  const button = await waitFor(page, (want) =>
    [...document.querySelectorAll("#commands button")].find((b) => b.textContent === want && !b.disabled), label);
  await button.click();
  await button.dispose();
}

export async function shot(page, name, selector) {
  const file = path.join(shots, `firefox-${name}.png`);
  if (!selector) return page.screenshot({ path: file });
  const element = await page.$(selector);
  await element.screenshot({ path: file });
  await element.dispose();
}
