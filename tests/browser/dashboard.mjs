// Drives the dashboard in Debian's headless Chromium through playwright-core.
// Run by tests/suite/dashboard.rs:
//   node dashboard.mjs URL NETWORK STATIONS SIGMA0_TEXT NEXT_TRAVERSE.json [SCREENSHOT.png]
// Prints one JSON object with what it saw; exits 1 on any failed check.
import { drive } from "./drive.mjs";
import { readFileSync } from "node:fs";

const [url, network, stations, sigma0, nextFile, screenshot] = process.argv.slice(2);
const next = JSON.parse(readFileSync(nextFile, "utf8"));
await drive(async (page, seen, failures) => {
  await page.goto(`${url}/?network=${encodeURIComponent(network)}`);
  await page.waitForSelector("#stations [data-station]", { timeout: 10000 });

  seen.stations = await page.locator("#stations [data-station]").count();
  if (seen.stations !== Number(stations)) failures.push(`drew ${seen.stations} stations, expected ${stations}`);
  seen.titles = await page.locator("#stations [data-station] title").count();
  if (seen.titles !== seen.stations) failures.push("a station has no tooltip");
  seen.sigma0 = (await page.locator("#sigma0").textContent()).trim();
  if (seen.sigma0 !== sigma0) failures.push(`sigma0^2 shown as ${seen.sigma0}, expected ${sigma0}`);
  seen.ellipseLegend = (await page.locator("#ellipse-legend").textContent()).trim();
  if (!/×\d/.test(seen.ellipseLegend)) failures.push("the legend does not state the ellipse exaggeration");

  // Details on click.
  await page.locator('#stations [data-station]').first().click();
  seen.stationDetails = (await page.locator("#details-title").textContent()).trim();
  if (!seen.stationDetails.startsWith("Station ")) failures.push("clicking a station shows no details");
  // Its observations in every traverse through it, with w, r and MDB.
  await page.waitForSelector("#details table.observations tbody tr", { timeout: 5000 })
    .catch(() => failures.push("a station's details list none of its observations"));
  seen.stationObservations = await page.locator("#details table.observations tbody tr").count();
  seen.stationColumns = await page.locator("#details table.observations thead th").allTextContents();
  if (!seen.stationColumns.includes("MDB N (m)") || !seen.stationColumns.includes("r lat")) failures.push(`station observation columns ${seen.stationColumns}`);
  await page.locator("#traverses [data-traverse]").first().dispatchEvent("click");
  // The traverse's own table (the station's observations table may still be
  // on the page until the traverse's details replace it).
  await page.waitForSelector("#details table.residuals tbody tr", { timeout: 5000 });
  seen.traverseDetails = (await page.locator("#details-title").textContent()).trim();
  if (!seen.traverseDetails.startsWith("Traverse ")) failures.push("clicking a traverse shows no details");
  // Every residual row has w, r and MDB: numbers, or the uncontrolled mark.
  const cells = await page.locator("#details table.residuals tbody tr").first().locator("td").allTextContents();
  seen.traverseRow = cells;
  if (cells.length !== 9) failures.push(`a residual row has ${cells.length} cells, expected 9`);
  else if (!cells.slice(5).every(c => c === "uncontrolled" || Number.isFinite(Number(c)))) failures.push(`r and MDB cells ${cells.slice(5)}`);

  // A traverse posted while the page is open appears without a reload.
  const before = await page.locator("#traverses [data-traverse]").count();
  const t0 = Date.now();
  const resp = await fetch(`${url}/v1/networks/${encodeURIComponent(network)}/traverses`, {
    method: "POST", headers: { "Content-Type": "application/json" }, body: JSON.stringify(next),
  });
  if (resp.status !== 201) failures.push(`posting the next traverse answered ${resp.status}`);
  // "attached": a straight polyline has a zero-area box, which Playwright
  // never calls visible.
  await page.waitForSelector(`#traverses [data-traverse="${next.id}"]`, { state: "attached", timeout: 5000 })
    .catch(() => failures.push("the new traverse did not appear within 5 s"));
  seen.appearedMs = Date.now() - t0;
  seen.traversesBefore = before;
  seen.traversesAfter = await page.locator("#traverses [data-traverse]").count();
  seen.lastTraverse = (await page.locator("#last-traverse").textContent().catch(() => "")).trim();
  if (seen.lastTraverse !== next.id) failures.push(`quality panel shows last traverse ${seen.lastTraverse}`);

  // Zoom with the wheel about the map's centre, pan by dragging, reset.
  const viewBox = async () => (await page.locator("#map").getAttribute("viewBox")).split(" ").map(Number);
  const full = await viewBox();
  const box = await page.locator("#map").boundingBox();
  await page.mouse.move(box.x + box.width / 2, box.y + box.height / 2);
  await page.mouse.wheel(0, -600);
  await page.waitForTimeout(300);
  const zoomed = await viewBox();
  seen.zoom = full[2] / zoomed[2];
  if (!(seen.zoom > 1.5)) failures.push(`the wheel zoomed by ${seen.zoom}`);
  await page.mouse.move(box.x + box.width / 2, box.y + box.height / 2);
  await page.mouse.down();
  await page.mouse.move(box.x + box.width / 2 + 100, box.y + box.height / 2, { steps: 5 });
  await page.mouse.up();
  const panned = await viewBox();
  // 100 px to the right moves the view left by 100 px worth of map units.
  const expected = zoomed[0] - (100 * zoomed[2]) / box.width;
  seen.panError = Math.abs(panned[0] - expected) / zoomed[2];
  if (!(seen.panError < 0.01)) failures.push(`dragging panned to x ${panned[0]}, expected ${expected}`);
  await page.locator("#map-reset").click();
  const reset = await viewBox();
  if (reset.join(" ") !== full.join(" ")) failures.push(`reset shows ${reset.join(" ")}, not the whole map ${full.join(" ")}`);
  seen.markersAfterZoom = await page.locator("#stations [data-station]").count();
  if (seen.markersAfterZoom !== Number(stations)) failures.push(`after zooming ${seen.markersAfterZoom} stations are drawn`);

  // Search a station: the map zooms to it and its details show.
  const wanted = await page.locator("#stations [data-station]").last().getAttribute("data-station");
  await page.locator("input[type=search]").fill(wanted);
  await page.locator("input[type=search]").press("Enter");
  seen.searchDetails = (await page.locator("#details-title").textContent()).trim();
  if (seen.searchDetails !== `Station ${wanted}`) failures.push(`search for ${wanted} shows ${seen.searchDetails}`);
  const found = await viewBox();
  if (!(found[2] < full[2] / 5)) failures.push("search did not zoom to the station");
  if (!(await page.locator(`#stations [data-station="${wanted}"].selected`).count())) failures.push("the found station is not marked");
  seen.problems = await page.locator("#problems li").count();
  if (seen.problems < 1) failures.push("no problems list");
  await page.locator("#map-reset").click();

  if (screenshot) {
    await page.locator("#stations [data-station]").first().click();
    await page.screenshot({ path: screenshot, fullPage: true });
  }
});
