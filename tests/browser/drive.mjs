// What both dashboard scripts share: Debian's headless Chromium through
// playwright-core, one page, its console errors collected, and the one
// JSON object of what was seen and what failed printed at the end (exit 1
// on any failure).
import { chromium } from "playwright-core";

// Runs `check(page, seen, failures)` on a fresh page and reports.
export async function drive(check) {
  const browser = await chromium.launch({
    executablePath: process.env.CHROMIUM || "/usr/bin/chromium",
    args: ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
           "--disable-background-networking", "--disable-component-update", "--disable-sync"],
  });
  const failures = [];
  const seen = {};
  const errors = [];
  try {
    const page = await browser.newPage({ viewport: { width: 1400, height: 900 } });
    page.on("console", (m) => { if (m.type() === "error") errors.push(m.text()); });
    page.on("pageerror", (e) => errors.push(String(e)));
    await check(page, seen, failures);
  } catch (e) {
    failures.push(String(e));
  } finally {
    await browser.close();
  }
  if (errors.length) failures.push(`console errors: ${errors.join(" | ")}`);
  console.log(JSON.stringify({ seen, errors, failures }));
  process.exit(failures.length ? 1 : 0);
}
