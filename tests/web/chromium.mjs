// The Chromium half of the dashboard's browser tests: Debian's headless Chromium driven by
// playwright-core (from web/'s npm packages), and a page on the dashboard that collects every
// console error. A test file that imports this exits 77 (skipped) when Chromium or
// playwright-core are not installed.
import { existsSync } from "node:fs";
import { createRequire } from "node:module";
import path from "node:path";
import { shots, source } from "./harness.mjs";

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

export function launchBrowser() {
  return chromium.launch({
    executablePath: chromiumPath,
    // WebGL in software (SwiftShader): the 3D view renders without a GPU.
    args: ["--headless", "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
      "--disable-quic", "--no-first-run", "--disable-background-networking", "--disable-component-update",
      "--disable-sync"],
  });
}

// A page on the dashboard at `port`; `errors` collects uncaught exceptions and console errors
// (but those matching `allow`).
export async function openDashboard(browser, port, allow = []) {
  const page = await browser.newPage({ viewport: { width: 1400, height: 1000 } });
  const errors = [];
  page.on("pageerror", (e) => errors.push(e.message));
  page.on("console", (m) => {
    if (m.type() === "error" && !allow.some((re) => re.test(m.text()))) errors.push(m.text());
  });
  await page.goto(`http://127.0.0.1:${port}/`);
  await page.waitForFunction(() => document.querySelector("#link").textContent === "connected");
  return { page, errors };
}

export async function login(page, token) {
  await page.fill("#token", token);
  await page.click("#login button[type=submit]");
}

export const stateIs = (page, s, timeout = 15000) =>
  page.waitForFunction((want) => document.querySelector("#state").textContent === want, s, { timeout });

export const shot = (page, name, selector) =>
  (selector ? page.locator(selector) : page).screenshot({ path: path.join(shots, `${name}.png`) });
