// The dashboard on a national-scale network in Debian's headless Chromium.
// Run by tests/suite/dashboard.rs:
//   node national.mjs URL NETWORK STATIONS STATION_ID
// Prints one JSON object with what it saw and measured; exits 1 on any
// failed check. Times are measured and reported, never pass/fail.
import { drive } from "./drive.mjs";

const [url, network, stations, wanted] = process.argv.slice(2);
const LOD_LIMIT = 2000;
await drive(async (page, seen, failures) => {
  // From opening the page to the searched station's details.
  const opened = Date.now();
  await page.goto(`${url}/?network=${encodeURIComponent(network)}`);
  await page.waitForSelector("#traverses [data-traverse]", { state: "attached", timeout: 60000 });
  await page.locator("input[type=search]").fill(wanted);
  await page.locator("input[type=search]").press("Enter");
  await page.waitForFunction((id) => document.getElementById("details-title").textContent === `Station ${id}`, wanted, { timeout: 60000 });
  seen.searchAnsweredMs = Date.now() - opened;
  if (!(await page.locator(`#stations [data-station="${wanted}"]`).count())) failures.push("the found station is not drawn");
  seen.markersAtStation = await page.locator("#stations [data-station]").count();
  if (seen.markersAtStation >= LOD_LIMIT) failures.push(`zoomed to a station, ${seen.markersAtStation} markers are drawn`);

  // The whole network: runs and the colour field, not every marker.
  await page.locator("#map-reset").click();
  await page.waitForTimeout(200);
  seen.markersWhole = await page.locator("#stations [data-station]").count();
  seen.fieldCells = await page.locator("#field rect").count();
  seen.runs = await page.locator("#traverses [data-traverse]").count();
  if (seen.markersWhole > 1) failures.push(`the whole network draws ${seen.markersWhole} markers`);
  if (seen.fieldCells === 0) failures.push("no colour field at low zoom");
  if (!(await page.locator("#field-legend").count())) failures.push("the colour field has no legend");
  seen.fieldQuantities = {};
  // The colour field shows station sigma, largest |w| or largest MDB, as
  // chosen; the legend and every cell follow the choice.
  for (const [quantity, words] of [["w", ["|w|", "3.29"]], ["mdb", ["MDB", " m"]], ["sigma", ["σ", " m"]]]) {
    const chosen = Date.now();
    await page.locator("#field-quantity").selectOption(quantity);
    await page.waitForSelector(`#field-legend[data-quantity="${quantity}"]`, { state: "attached", timeout: 60000 });
    const legend = (await page.locator("#field-legend").textContent()).trim();
    const cells = await page.locator("#field rect").count();
    const cellsOfIt = await page.locator(`#field rect[data-quantity="${quantity}"]`).count();
    const valued = await page.locator(`#field rect[data-quantity="${quantity}"]:not([data-value="none"])`).count();
    seen.fieldQuantities[quantity] = { legend, cells, valued, ms: Date.now() - chosen };
    for (const w of words) if (!legend.includes(w)) failures.push(`${quantity}: the legend "${legend}" does not say ${w}`);
    if (cells === 0 || cellsOfIt !== cells) failures.push(`${quantity}: ${cellsOfIt} of ${cells} field cells show it`);
    if (valued === 0) failures.push(`${quantity}: no field cell has a value`);
  }

  // The problems list names every station with a flagged observation (its
  // largest |w| over 3.29), at any size, not only those of failed traverses.
  const reliability = await (await fetch(`${url}/v1/networks/${encodeURIComponent(network)}/reliability`)).json();
  const flagged = reliability.filter(e => e.max_abs_w !== null && e.max_abs_w > 3.29).map(e => e.station);
  await page.waitForFunction((n) => document.querySelectorAll("#problems [data-problem-station]").length >= n, flagged.length, { timeout: 60000 })
    .catch(() => {});
  const listed = new Set(await page.locator("#problems [data-problem-station]").evaluateAll(as => as.map(a => a.dataset.problemStation)));
  seen.flaggedStations = flagged.length;
  seen.problemItems = await page.locator("#problems li").count();
  const missing = flagged.filter(s => !listed.has(s));
  if (missing.length) failures.push(`the problems list misses flagged stations ${missing.slice(0, 5).join(", ")} (${missing.length} of ${flagged.length})`);

  // Panning: frame intervals while dragging across the map.
  const box = await page.locator("#map").boundingBox();
  await page.evaluate(() => {
    window.__frames = [];
    const tick = (t) => { window.__frames.push(t); if (window.__frames.length < 400) requestAnimationFrame(tick); };
    requestAnimationFrame(tick);
  });
  await page.mouse.move(box.x + box.width / 2, box.y + box.height / 2);
  await page.mouse.down();
  const t0 = Date.now();
  for (let k = 1; k <= 60; k++) await page.mouse.move(box.x + box.width / 2 + 4 * k, box.y + box.height / 2 + 2 * k);
  await page.mouse.up();
  seen.panMs = Date.now() - t0;
  const frames = await page.evaluate(() => window.__frames);
  const gaps = frames.slice(1).map((t, i) => t - frames[i]);
  seen.panFrames = gaps.length;
  seen.panFrameMeanMs = gaps.reduce((a, b) => a + b, 0) / Math.max(gaps.length, 1);
  seen.panFrameMaxMs = Math.max(...gaps);

  // Zoomed in far enough, markers with their ids appear.
  await page.mouse.move(box.x + box.width / 2, box.y + box.height / 2);
  // Three steps of e^-0.9: a view of 1/15 the width, about 1/225 of the map.
  for (let k = 0; k < 3; k++) { await page.mouse.wheel(0, -600); await page.waitForTimeout(50); }
  await page.waitForTimeout(400);
  seen.markersZoomedIn = await page.locator("#stations [data-station]").count();
  seen.fieldCellsZoomedIn = await page.locator("#field rect").count();
  if (!(seen.markersZoomedIn > 1 && seen.markersZoomedIn < LOD_LIMIT)) failures.push(`zoomed in, ${seen.markersZoomedIn} markers`);
  if (seen.fieldCellsZoomedIn !== 0) failures.push("zoomed in, the colour field is still drawn");
  seen.ellipsesZoomedIn = await page.locator("#ellipses ellipse").count();
  if (seen.ellipsesZoomedIn !== seen.markersZoomedIn) failures.push("zoomed in, not every marker has its ellipse");
  seen.stations = Number(stations);
});
