// isnet dashboard: a live map and quality panel of one network.
// Plain JS, no dependencies: the page must work with no internet.
"use strict";

const SVG = "http://www.w3.org/2000/svg";
const POLL_MS = 2000;
// view: the map's viewBox (zoom and pan); zoomed: the user chose it;
// map: the projection and scales of the last drawn map.
// fieldQuantity: what the colour field shows (sigma, w or mdb);
// reliability: GET .../reliability by station, read at reliabilityRevision.
const state = { network: null, etag: null, revision: null, stations: [], byId: new Map(), selected: null, view: null, zoomed: false, map: null, dragged: false,
  fieldQuantity: "sigma", reliability: new Map(), reliabilityRevision: null };

function el(name, attrs = {}, parent = null) {
  const e = document.createElementNS(SVG, name);
  for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
  if (parent) parent.appendChild(e);
  return e;
}

function fmt(x, digits = 3) {
  if (x === null || x === undefined) return "–";
  if (typeof x !== "number") return String(x);
  if (x !== 0 && (Math.abs(x) < 1e-3 || Math.abs(x) >= 1e5)) return x.toExponential(2);
  return x.toFixed(digits);
}

async function getJson(path) {
  const r = await fetch(path, { headers: { Accept: "application/json" } });
  if (!r.ok) throw new Error(`${path}: ${r.status}`);
  return r.json();
}

function setStatus(text) {
  document.getElementById("status").textContent = text;
}

// Equirectangular projection of the stations onto the map's viewBox.
function projection(stations, width) {
  const lats = stations.map(s => s.lat), lons = stations.map(s => s.lon);
  const lat0 = Math.min(...lats), lat1 = Math.max(...lats), lon0 = Math.min(...lons), lon1 = Math.max(...lons);
  const cos = Math.cos(((lat0 + lat1) / 2) * Math.PI / 180);
  const margin = 40;
  const k = (width - 2 * margin) / Math.max((lon1 - lon0) * cos, 1e-9);
  const height = Math.max((lat1 - lat0) * k, 1) + 2 * margin + 30;
  // metres per pixel at the map's middle latitude, for drawing metres to scale
  const mPerPx = (111320 * cos) / k;
  return { width, height, mPerPx, xy: (lat, lon) => [margin + (lon - lon0) * cos * k, margin + (lat1 - lat) * k] };
}

// Level of detail: a network of this many stations or more is drawn as runs
// and a colour field (station sigma, largest |w| or largest MDB) until the view holds fewer than this
// many stations; smaller networks always draw every station.
const LOD_LIMIT = 2000;
const FIELD_COLUMNS = 64;

function drawMap(stations, traverses, checkpoints) {
  const svg = document.getElementById("map");
  svg.replaceChildren();
  if (stations.length === 0) {
    el("text", { x: 20, y: 40 }, svg).textContent = "No stations yet.";
    svg.setAttribute("viewBox", "0 0 600 80");
    return;
  }
  const p = projection(stations, 1000);
  const full = { x: 0, y: 0, w: p.width, h: p.height };
  // A view the user chose survives redraws; otherwise the map shows all of
  // the (possibly grown) network.
  if (!state.view || !state.zoomed) state.view = { ...full };
  const defs = el("defs", {}, svg);
  const marker = el("marker", { id: "arrow", viewBox: "0 0 10 10", refX: 9, refY: 5, markerWidth: 6, markerHeight: 6, orient: "auto-start-reverse" }, defs);
  el("path", { d: "M 0 0 L 10 5 L 0 10 z", fill: "var(--check)" }, marker);
  el("g", { id: "field" }, svg);
  const gTrav = el("g", { id: "traverses" }, svg);
  el("g", { id: "ellipses" }, svg);
  el("g", { id: "vectors" }, svg);
  el("g", { id: "stations" }, svg);

  for (const t of traverses) {
    const pts = t.stations.map(id => state.byId.get(id)).filter(Boolean).map(s => p.xy(s.lat, s.lon).map(v => v.toFixed(1)).join(","));
    const line = el("polyline", { points: pts.join(" "), class: "traverse", stroke: t.direction === "NS" ? "var(--ns)" : "var(--ew)", "data-traverse": t.id }, gTrav);
    el("title", {}, line).textContent = `${t.id} (${t.direction}, ${t.innovation.passed ? "innovation passed" : "innovation FAILED"})`;
    line.addEventListener("click", () => { if (!state.dragged) showTraverse(t.id); });
  }

  // Ellipses exaggerated so the largest is about 14 px across its semi-major axis.
  const maxAxis = Math.max(...stations.map(s => s.ellipse.semi_major_m), 1e-6);
  const exaggeration = niceNumber((14 * p.mPerPx) / maxAxis);
  // Check-point residual vectors (published minus adjusted), like the paper's Fig. 3.
  const maxVec = Math.max(...checkpoints.points.map(c => Math.hypot(c.d_north_m, c.d_east_m)), 1e-6);
  const vecScale = 60 / maxVec; // px per metre
  state.map = { p, full, checkpoints, exaggeration, vecScale, field: fieldRange(stations) };
  drawDetail();
  applyView();

  // Scale bar for the residual vectors.
  const bar = niceNumber(maxVec / 2);
  const yb = p.height - 18;
  el("line", { x1: 40, y1: yb, x2: 40 + bar * vecScale, y2: yb, stroke: "var(--check)", "stroke-width": 3 }, svg);
  el("text", { x: 40, y: yb + 14, "font-size": 12 }, svg).textContent = `${bar} m (check-point vectors)`;

  document.getElementById("field-choice").hidden = stations.length < LOD_LIMIT;
  document.getElementById("legend").innerHTML =
    `<span><svg width="24" height="8"><line x1="0" y1="4" x2="24" y2="4" stroke="var(--ns)" stroke-width="3"/></svg>north-south run</span>` +
    `<span><svg width="24" height="8"><line x1="0" y1="4" x2="24" y2="4" stroke="var(--ew)" stroke-width="3"/></svg>east-west run</span>` +
    `<span><svg width="14" height="14"><polygon points="7,1 1,13 13,13" fill="var(--constraint)"/></svg>constraint</span>` +
    `<span><svg width="14" height="14"><circle cx="7" cy="7" r="5" fill="white" stroke="var(--check)" stroke-width="2"/></svg>check point (vector: published − adjusted)</span>` +
    `<span><svg width="14" height="14"><circle cx="7" cy="7" r="3" fill="#333"/></svg>station</span>` +
    `<span id="ellipse-legend"><svg width="20" height="14"><ellipse cx="10" cy="7" rx="9" ry="5" fill="none" stroke="var(--ellipse)"/></svg>standard error ellipses ×${exaggeration}</span>` +
    (stations.length >= LOD_LIMIT ? fieldLegend() : "");
}

// What the colour field can show: a label, the unit and a station's value
// (null where it has none: no controlled observation).
const FIELD_QUANTITIES = {
  sigma: { label: "station σ (largest of north, east)", unit: "m", value: s => stationSigma(s) },
  w: { label: "largest |w| of the station's observations", unit: "", value: s => state.reliability.get(s.station)?.max_abs_w ?? null },
  mdb: { label: "largest MDB of the station's observations", unit: "m", value: s => state.reliability.get(s.station)?.max_mdb_m ?? null },
};
const W_CRITICAL = 3.29;
const NO_VALUE_COLOUR = "#b0b0b0";

// The range of the chosen quantity over the stations.
function fieldRange(stations) {
  const q = FIELD_QUANTITIES[state.fieldQuantity];
  let min = Infinity, max = -Infinity, missing = 0;
  for (const s of stations) {
    const v = q.value(s);
    if (v === null) { missing++; continue; }
    if (v < min) min = v;
    if (v > max) max = v;
  }
  if (min > max) { min = 0; max = 0; }
  return { quantity: state.fieldQuantity, min, max, missing };
}

function fieldLegend() {
  const f = state.map.field, q = FIELD_QUANTITIES[f.quantity];
  const unit = q.unit ? ` ${q.unit}` : "";
  // For |w| the ramp carries a tick at the critical value when it is in range.
  const span = Math.max(f.max - f.min, 1e-9);
  const tick = f.quantity === "w" && W_CRITICAL > f.min && W_CRITICAL < f.max
    ? `<line x1="${(80 * (W_CRITICAL - f.min) / span).toFixed(1)}" y1="0" x2="${(80 * (W_CRITICAL - f.min) / span).toFixed(1)}" y2="10" stroke="black" stroke-width="2"/>` : "";
  const critical = f.quantity === "w" ? ` (critical value ${W_CRITICAL}: above it an observation is flagged)` : "";
  const grey = f.missing ? ` <svg width="10" height="10"><rect width="10" height="10" fill="${NO_VALUE_COLOUR}"/></svg> grey: no controlled observation (${f.missing} stations)` : "";
  return `<span id="field-legend" data-quantity="${f.quantity}">${q.label} when zoomed out: <svg width="80" height="10"><defs><linearGradient id="ramp"><stop offset="0" stop-color="${fieldColour(0)}"/><stop offset="1" stop-color="${fieldColour(1)}"/></linearGradient></defs><rect width="80" height="10" fill="url(#ramp)"/>${tick}</svg> ${fmt(f.min, 2)} – ${fmt(f.max, 2)}${unit}${critical}${grey}</span>`;
}

// Reads the stations' reliability once per revision.
async function loadReliability() {
  if (state.reliabilityRevision === state.revision) return;
  const revision = state.revision;
  const list = await getJson(`/v1/networks/${encodeURIComponent(state.network)}/reliability`);
  state.reliability = new Map(list.map(e => [e.station, e]));
  state.reliabilityRevision = revision;
}

// Redraws the colour field and its legend for the chosen quantity.
async function chooseFieldQuantity(quantity) {
  if (quantity !== "sigma") {
    try { await loadReliability(); } catch (e) { setStatus(`reliability: ${e.message}`); return; }
  }
  state.fieldQuantity = quantity;
  if (!state.map || state.stations.length < LOD_LIMIT) return;
  state.map.field = fieldRange(state.stations);
  document.getElementById("field-legend").outerHTML = fieldLegend();
  drawDetail();
}

function stationSigma(s) {
  return Math.max(s.sigma_north_m, s.sigma_east_m);
}

// Light yellow to dark red.
function fieldColour(t) {
  const c = Math.min(Math.max(t, 0), 1);
  return `hsl(${(55 - 55 * c).toFixed(0)}, 90%, ${(85 - 50 * c).toFixed(0)}%)`;
}

function zoom() {
  return state.map ? state.map.full.w / state.view.w : 1;
}

function inView(s, v) {
  const [x, y] = state.map.p.xy(s.lat, s.lon);
  return x >= v.x && x <= v.x + v.w && y >= v.y && y <= v.y + v.h;
}

// The per-station layers for the current view: every station of a small
// network; for a large one the stations in view once they are fewer than
// LOD_LIMIT, else the colour field (and the selected station).
function drawDetail() {
  if (!state.map) return;
  const { p, checkpoints, exaggeration, vecScale } = state.map;
  const gField = document.getElementById("field"), gEll = document.getElementById("ellipses");
  const gVec = document.getElementById("vectors"), gSta = document.getElementById("stations");
  for (const g of [gField, gEll, gVec, gSta]) g.replaceChildren();
  const v = state.view;
  let shown = state.stations;
  if (state.stations.length >= LOD_LIMIT) {
    shown = state.stations.filter(s => inView(s, v));
    if (shown.length >= LOD_LIMIT) {
      drawField(gField, shown);
      shown = state.selected && state.byId.has(state.selected) ? [state.byId.get(state.selected)] : [];
    }
  }
  const k = 1 / zoom(); // markers keep their size on screen
  for (const s of shown) {
    const [x, y] = p.xy(s.lat, s.lon);
    const rx = (s.ellipse.semi_major_m * exaggeration) / p.mPerPx, ry = (s.ellipse.semi_minor_m * exaggeration) / p.mPerPx;
    el("ellipse", { cx: x, cy: y, rx, ry, fill: "none", stroke: "var(--ellipse)", "stroke-width": 1, transform: `rotate(${s.ellipse.azimuth_deg - 90} ${x} ${y})` }, gEll);
  }
  const shownIds = new Set(shown.map(s => s.station));
  for (const c of checkpoints.points) {
    const s = state.byId.get(c.station);
    if (!s || !shownIds.has(c.station)) continue;
    const [x, y] = p.xy(s.lat, s.lon);
    const x1 = x + c.d_east_m * vecScale, y1 = y - c.d_north_m * vecScale;
    el("line", { x1: x, y1: y, x2: x1, y2: y1, stroke: "var(--check)", "stroke-width": 2, "marker-end": "url(#arrow)" }, gVec);
  }
  for (const s of shown) {
    const [x, y] = p.xy(s.lat, s.lon);
    const role = s.control ? s.control.role : null;
    let mark;
    if (role === "constraint") {
      mark = el("polygon", { points: `${x},${y - 7 * k} ${x - 6 * k},${y + 5 * k} ${x + 6 * k},${y + 5 * k}`, fill: "var(--constraint)" }, gSta);
    } else if (role === "check") {
      mark = el("circle", { cx: x, cy: y, r: 5.5 * k, fill: "white", stroke: "var(--check)", "stroke-width": 2 }, gSta);
    } else {
      mark = el("circle", { cx: x, cy: y, r: 3 * k, fill: "#333" }, gSta);
    }
    mark.classList.add("station");
    mark.setAttribute("data-station", s.station);
    if (state.selected === s.station) mark.classList.add("selected");
    el("title", {}, mark).textContent = s.station;
    mark.addEventListener("click", () => { if (!state.dragged) showStation(s.station); });
  }
}

// Cells of the view coloured by the largest value of the chosen quantity
// in them; a cell whose stations have no value is grey.
function drawField(g, stations) {
  const { p, field } = state.map;
  const value = FIELD_QUANTITIES[field.quantity].value;
  const v = state.view;
  const cell = v.w / FIELD_COLUMNS;
  const cells = new Map();
  for (const s of stations) {
    const [x, y] = p.xy(s.lat, s.lon);
    const key = `${Math.floor((x - v.x) / cell)},${Math.floor((y - v.y) / cell)}`;
    const q = value(s), had = cells.get(key);
    cells.set(key, had === undefined || had === null ? q : q === null ? had : Math.max(had, q));
  }
  const span = Math.max(field.max - field.min, 1e-9);
  for (const [key, q] of cells) {
    const [i, j] = key.split(",").map(Number);
    el("rect", { x: v.x + i * cell, y: v.y + j * cell, width: cell, height: cell, fill: q === null ? NO_VALUE_COLOUR : fieldColour((q - field.min) / span), opacity: 0.8,
      "data-quantity": field.quantity, "data-value": q === null ? "none" : q.toFixed(3) }, g);
  }
}

function applyView() {
  const v = state.view;
  state.zoomed = v.x !== state.map.full.x || v.y !== state.map.full.y || v.w !== state.map.full.w;
  document.getElementById("map").setAttribute("viewBox", `${v.x} ${v.y} ${v.w} ${v.h}`);
}

// A redraw of the per-station layers once the view stops changing.
let detailTimer = null;
function viewChanged() {
  applyView();
  clearTimeout(detailTimer);
  detailTimer = setTimeout(drawDetail, 120);
}

function svgPoint(svg, clientX, clientY) {
  const pt = svg.createSVGPoint();
  pt.x = clientX; pt.y = clientY;
  return pt.matrixTransform(svg.getScreenCTM().inverse());
}

function zoomAt(x, y, factor) {
  const v = state.view, full = state.map.full;
  const w = Math.min(Math.max(v.w * factor, full.w / 1000), full.w);
  const f = w / v.w;
  state.view = { x: x - (x - v.x) * f, y: y - (y - v.y) * f, w, h: v.h * f };
  viewChanged();
}

// Centres the view on a box of map units, at least `minW` wide.
function zoomTo(x0, y0, x1, y1, minW) {
  const full = state.map.full;
  const w = Math.min(Math.max(x1 - x0, (y1 - y0) * full.w / full.h, minW) * 1.2, full.w);
  const h = w * full.h / full.w;
  state.view = { x: (x0 + x1) / 2 - w / 2, y: (y0 + y1) / 2 - h / 2, w, h };
  applyView();
  drawDetail();
}

function zoomToStation(id) {
  const s = state.byId.get(id);
  if (!s || !state.map) return;
  const [x, y] = state.map.p.xy(s.lat, s.lon);
  zoomTo(x, y, x, y, state.map.full.w / 20);
}

function zoomToTraverse(t) {
  if (!state.map) return;
  const xy = t.stations.map(id => state.byId.get(id)).filter(Boolean).map(s => state.map.p.xy(s.lat, s.lon));
  if (xy.length === 0) return;
  const xs = xy.map(q => q[0]), ys = xy.map(q => q[1]);
  zoomTo(Math.min(...xs), Math.min(...ys), Math.max(...xs), Math.max(...ys), state.map.full.w / 20);
}

function setUpMapControls() {
  const svg = document.getElementById("map");
  svg.addEventListener("wheel", (e) => {
    if (!state.map) return;
    e.preventDefault();
    const q = svgPoint(svg, e.clientX, e.clientY);
    zoomAt(q.x, q.y, Math.exp(e.deltaY * 0.0015));
  }, { passive: false });
  let drag = null;
  svg.addEventListener("pointerdown", (e) => {
    if (!state.map || e.button !== 0) return;
    drag = { x: e.clientX, y: e.clientY, view: { ...state.view }, perPx: state.view.w / svg.getBoundingClientRect().width };
    state.dragged = false;
  });
  svg.addEventListener("pointermove", (e) => {
    if (!drag) return;
    const dx = e.clientX - drag.x, dy = e.clientY - drag.y;
    if (!state.dragged && Math.hypot(dx, dy) < 4) return;
    if (!state.dragged) svg.setPointerCapture(e.pointerId);
    state.dragged = true;
    state.view = { ...drag.view, x: drag.view.x - dx * drag.perPx, y: drag.view.y - dy * drag.perPx };
    viewChanged();
  });
  const end = () => { drag = null; setTimeout(() => { state.dragged = false; }, 0); };
  svg.addEventListener("pointerup", end);
  svg.addEventListener("pointercancel", end);
  document.getElementById("map-reset").addEventListener("click", () => {
    if (!state.map) return;
    state.view = { ...state.map.full };
    applyView();
    drawDetail();
  });
  const search = document.getElementById("station-search");
  const find = () => {
    const q = search.value.trim();
    if (!q) return;
    const id = state.byId.has(q) ? q : [...state.byId.keys()].find(k => k.toLowerCase() === q.toLowerCase());
    if (!id) { setStatus(`no station ${q}`); return; }
    state.selected = id;
    zoomToStation(id);
    showStation(id);
  };
  search.addEventListener("keydown", (e) => { if (e.key === "Enter") find(); });
  search.addEventListener("search", find);
}

// Failed innovation tests and flagged observations (|w| > 3.29), each a
// link to its traverse or station. Residuals come from every traverse of a
// network of up to 100 traverses; in a larger one from the traverses that
// failed and those through a station whose largest |w| (GET .../reliability,
// one read per revision) is over the critical value, so that the list is
// complete at any size and costs reads in proportion to the problems.
async function drawProblems(traverses, quality) {
  const list = document.getElementById("problems");
  const items = [];
  for (const t of traverses) {
    if (!t.innovation.passed) items.push(`<li><a href="#" data-problem-traverse="${t.id}">traverse ${t.id}</a>: innovation test failed (p ${fmt(t.innovation.p_value, 3)})</li>`);
  }
  let look = traverses;
  if (traverses.length > 100) {
    const ids = new Set(traverses.filter(t => !t.innovation.passed).map(t => t.id));
    if (quality.max_abs_w) ids.add(quality.max_abs_w.traverse);
    await loadReliability();
    for (const e of state.reliability.values()) {
      if (e.max_abs_w !== null && e.max_abs_w > W_CRITICAL) {
        for (const t of (state.byId.get(e.station)?.traverses || [])) ids.add(t);
      }
    }
    look = traverses.filter(t => ids.has(t.id));
  }
  const base = `/v1/networks/${encodeURIComponent(state.network)}`;
  const views = await Promise.all(look.map(t => getJson(`${base}/traverses/${encodeURIComponent(t.id)}`).catch(() => null)));
  for (const v of views.filter(Boolean)) {
    for (const r of v.residuals) {
      for (const [flag, w, c] of [[r.flagged_lat, r.w_lat, "lat"], [r.flagged_lon, r.w_lon, "lon"]]) {
        if (flag) items.push(`<li><a href="#" data-problem-station="${r.station}">${r.station}</a> in <a href="#" data-problem-traverse="${v.id}">${v.id}</a>: |w| ${fmt(Math.abs(w), 2)} (${c})</li>`);
      }
    }
  }
  list.innerHTML = items.length ? items.join("") : `<li class="muted">none</li>`;
  const byId = new Map(traverses.map(t => [t.id, t]));
  list.querySelectorAll("[data-problem-traverse]").forEach(a => a.addEventListener("click", (ev) => {
    ev.preventDefault();
    const t = byId.get(a.dataset.problemTraverse);
    if (t) zoomToTraverse(t);
    showTraverse(a.dataset.problemTraverse);
  }));
  list.querySelectorAll("[data-problem-station]").forEach(a => a.addEventListener("click", (ev) => {
    ev.preventDefault();
    state.selected = a.dataset.problemStation;
    zoomToStation(a.dataset.problemStation);
    showStation(a.dataset.problemStation);
  }));
}

function niceNumber(x) {
  const p = Math.pow(10, Math.floor(Math.log10(x)));
  for (const k of [1, 2, 5, 10]) if (k * p >= x) return +(k * p).toPrecision(3);
  return 10 * p;
}

function drawQuality(q, history) {
  const last = [...history].reverse().find(h => h.traverse !== null);
  const verdict = (ok) => `<span class="${ok ? "pass" : "fail"}">${ok ? "passed" : "failed"}</span>`;
  const gt = q.global_test;
  const rows = [
    ["revision", `<span id="revision">${q.revision}</span>`],
    ["traverses / stations", `${q.traverses} / ${q.stations}`],
    ["observations", `${q.observations} + ${q.prior_observations} prior`],
    ["parameters / dof", `${q.parameters} / ${q.dof}`],
    ["σ₀²", `<span id="sigma0">${fmt(q.sigma0_squared, 3)}</span>`],
    ["global test", gt.lower === null ? "no redundancy" : `${verdict(gt.passed)} (v'Pv ${fmt(q.vtpv, 1)} in ${fmt(gt.lower, 1)}–${fmt(gt.upper, 1)})`],
    ["max |w|", q.max_abs_w ? `<span class="${q.max_abs_w.value > 3.29 ? "fail" : ""}">${fmt(q.max_abs_w.value, 2)}</span> ${q.max_abs_w.traverse} at ${q.max_abs_w.station} (${q.max_abs_w.component})` : "–"],
    ["last traverse", last ? `<span id="last-traverse">${last.traverse}</span>: innovation ${verdict(last.innovation.passed)} (p ${fmt(last.innovation.p_value, 3)})` : "–"],
    ["updated", q.updated_at],
  ];
  document.getElementById("quality").innerHTML = rows.map(([k, v]) => `<dt>${k}</dt><dd>${v}</dd>`).join("");
}

function drawChart(id, history, key, label) {
  const svg = document.getElementById(id);
  svg.replaceChildren();
  const w = 340, h = 130, l = 46, r = 8, t = 16, b = 22;
  svg.setAttribute("viewBox", `0 0 ${w} ${h}`);
  const pts = history.filter(e => e[key] !== null && e[key] !== undefined);
  el("text", { x: l, y: 11, "font-size": 11 }, svg).textContent = label;
  if (pts.length === 0) return;
  const r0 = history[0].revision, r1 = Math.max(history[history.length - 1].revision, r0 + 1);
  const vmax = Math.max(...pts.map(e => e[key])) * 1.1 || 1;
  const x = (rev) => l + ((rev - r0) / (r1 - r0)) * (w - l - r);
  const y = (v) => t + (1 - v / vmax) * (h - t - b);
  el("line", { x1: l, y1: h - b, x2: w - r, y2: h - b, stroke: "#999" }, svg);
  el("line", { x1: l, y1: t, x2: l, y2: h - b, stroke: "#999" }, svg);
  el("text", { x: l - 4, y: t + 4, "text-anchor": "end", "font-size": 10 }, svg).textContent = fmt(vmax, 2);
  el("text", { x: l - 4, y: h - b, "text-anchor": "end", "font-size": 10 }, svg).textContent = "0";
  el("text", { x: l, y: h - 6, "font-size": 10 }, svg).textContent = `revision ${r0}`;
  el("text", { x: w - r, y: h - 6, "text-anchor": "end", "font-size": 10 }, svg).textContent = `${r1}`;
  el("polyline", { points: pts.map(e => `${x(e.revision).toFixed(1)},${y(e[key]).toFixed(1)}`).join(" "), fill: "none", stroke: "#263238", "stroke-width": 1.5 }, svg);
  if (key === "sigma0_squared" && vmax > 1) {
    el("line", { x1: l, y1: y(1), x2: w - r, y2: y(1), stroke: "#2e7d32", "stroke-dasharray": "4 3" }, svg);
  }
}

function showStation(id) {
  const s = state.byId.get(id);
  if (!s) return;
  state.selected = id;
  document.querySelectorAll(".station.selected").forEach(e => e.classList.remove("selected"));
  document.querySelectorAll(`[data-station="${CSS.escape(id)}"]`).forEach(e => e.classList.add("selected"));
  document.getElementById("details-title").textContent = `Station ${id}`;
  const c = s.control ? `${s.control.role} (published ${s.control.lat.toFixed(9)}, ${s.control.lon.toFixed(9)})` : "–";
  document.getElementById("details").innerHTML = `<dl>
    <dt>latitude</dt><dd>${s.lat.toFixed(9)}°</dd><dt>longitude</dt><dd>${s.lon.toFixed(9)}°</dd>
    <dt>σ lat / lon</dt><dd>${fmt(s.sigma_lat_arcsec, 4)}" / ${fmt(s.sigma_lon_arcsec, 4)}"</dd>
    <dt>σ north / east</dt><dd>${fmt(s.sigma_north_m, 3)} m / ${fmt(s.sigma_east_m, 3)} m</dd>
    <dt>ellipse</dt><dd>${fmt(s.ellipse.semi_major_m, 3)} × ${fmt(s.ellipse.semi_minor_m, 3)} m at ${s.ellipse.azimuth_deg.toFixed(1)}° (95 %: ${fmt(s.ellipse.semi_major_95_m, 3)} × ${fmt(s.ellipse.semi_minor_95_m, 3)} m)</dd>
    <dt>control</dt><dd>${c}</dd>
    <dt>traverses</dt><dd>${s.traverses.map(t => `<a href="#" data-open-traverse="${t}">${t}</a>`).join(", ")}</dd></dl>`;
  document.querySelectorAll("[data-open-traverse]").forEach(a => a.addEventListener("click", (ev) => { ev.preventDefault(); showTraverse(a.dataset.openTraverse); }));
  showStationObservations(id, s.traverses).catch(() => {});
}

async function showTraverse(id) {
  const t = await getJson(`/v1/networks/${encodeURIComponent(state.network)}/traverses/${encodeURIComponent(id)}`);
  document.querySelectorAll(".traverse.selected").forEach(e => e.classList.remove("selected"));
  document.querySelectorAll(`[data-traverse="${CSS.escape(id)}"]`).forEach(e => e.classList.add("selected"));
  document.getElementById("details-title").textContent = `Traverse ${id}`;
  const p = t.parameters;
  const inn = t.innovation;
  document.getElementById("details").innerHTML = `<dl>
    <dt>direction / origin</dt><dd>${t.direction} / ${t.origin}</dd>
    <dt>innovation</dt><dd><span class="${inn.passed ? "pass" : "fail"}">${inn.passed ? "passed" : "failed"}</span> v'Pv ${fmt(inn.vtpv, 2)}, dof ${inn.dof}, p ${fmt(inn.p_value, 3)}</dd>
    <dt>S<sub>φ</sub></dt><dd>${fmt(p.scale_lat.value)} ± ${fmt(p.scale_lat.sigma)}</dd>
    <dt>S<sub>λ</sub></dt><dd>${fmt(p.scale_lon.value)} ± ${fmt(p.scale_lon.sigma)}</dd>
    <dt>θ<sub>n</sub></dt><dd>${fmt(p.misalignment_n.value)} ± ${fmt(p.misalignment_n.sigma)}</dd>
    <dt>θ<sub>e</sub></dt><dd>${fmt(p.misalignment_e.value)} ± ${fmt(p.misalignment_e.sigma)}</dd>
    <dt>Schuler a</dt><dd>${fmt(p.schuler_amplitude.value_arcsec, 4)}" ± ${fmt(p.schuler_amplitude.sigma_arcsec, 4)}"</dd></dl>
    <table class="residuals"><thead><tr><th>station</th><th>v N (m)</th><th>v E (m)</th>${RELIABILITY_HEAD}</tr></thead><tbody>
    ${t.residuals.map(r => `<tr><td>${r.station}</td><td>${fmt(r.v_north_m, 3)}</td><td>${fmt(r.v_east_m, 3)}</td>${reliabilityCells(r)}</tr>`).join("")}
    </tbody></table>`;
}

// w-test, redundancy number and minimal detectable bias of one point's two
// observations (DESIGN.md sections 6 and 9); an uncontrolled observation
// (no other observation checks it) is marked instead of given numbers.
const RELIABILITY_HEAD = "<th>w lat</th><th>w lon</th><th>r lat</th><th>r lon</th><th>MDB N (m)</th><th>MDB E (m)</th>";
function reliabilityCells(r) {
  const w = (v, flagged) => `<td class="${flagged ? "flag" : ""}">${v === null ? "–" : fmt(v, 2)}</td>`;
  const num = (v, digits) => v === null ? `<td class="uncontrolled" title="uncontrolled: no other observation checks it">uncontrolled</td>` : `<td>${fmt(v, digits)}</td>`;
  return `${w(r.w_lat, r.flagged_lat)}${w(r.w_lon, r.flagged_lon)}${num(r.r_lat, 3)}${num(r.r_lon, 3)}${num(r.mdb_lat_m, 3)}${num(r.mdb_lon_m, 3)}`;
}

// The observations of a station in every traverse through it, with their
// reliability, appended to its details once the traverses are read.
async function showStationObservations(id, traverses) {
  const base = `/v1/networks/${encodeURIComponent(state.network)}/traverses/`;
  const views = await Promise.all(traverses.map(t => getJson(base + encodeURIComponent(t))));
  if (state.selected !== id) return;
  const rows = views.flatMap(t => t.residuals.filter(r => r.station === id).map(r =>
    `<tr><td>${t.id}</td><td>${r.time.slice(11, 19)}</td>${reliabilityCells(r)}</tr>`));
  const table = document.createElement("table");
  table.className = "observations";
  table.innerHTML = `<thead><tr><th>traverse</th><th>time</th>${RELIABILITY_HEAD}</tr></thead><tbody>${rows.join("")}</tbody>`;
  document.getElementById("details").append(table);
}

async function redraw() {
  const base = `/v1/networks/${encodeURIComponent(state.network)}`;
  const [stations, traverses, checkpoints, quality, history] = await Promise.all([
    getJson(`${base}/stations`), getJson(`${base}/traverses`), getJson(`${base}/checkpoints`), getJson(`${base}/quality`), getJson(`${base}/history`),
  ]);
  state.stations = stations;
  state.byId = new Map(stations.map(s => [s.station, s]));
  state.revision = quality.revision;
  if (state.fieldQuantity !== "sigma") {
    // The field keeps showing the chosen quantity at the new revision.
    await loadReliability().catch(e => setStatus(`reliability: ${e.message}`));
  }
  drawMap(stations, traverses, checkpoints);
  drawQuality(quality, history);
  drawProblems(traverses, quality).catch(e => setStatus(`problems: ${e.message}`));
  drawChart("history-sigma0", history, "sigma0_squared", "σ₀² by revision");
  drawChart("history-sigma", history, "max_station_sigma_m", "largest station σ (m) by revision");
  if (state.selected && state.byId.has(state.selected)) showStation(state.selected);
}

async function poll() {
  try {
    const headers = state.etag ? { "If-None-Match": state.etag } : {};
    const r = await fetch(`/v1/networks/${encodeURIComponent(state.network)}/quality`, { headers, cache: "no-store" });
    if (r.status === 200) {
      state.etag = r.headers.get("ETag");
      const q = await r.json();
      if (q.revision !== state.revision) await redraw();
    }
    setStatus(`live · revision ${state.revision} · ${new Date().toLocaleTimeString()}`);
  } catch (e) {
    setStatus(`connection lost (${e.message}); retrying`);
  }
  setTimeout(poll, POLL_MS);
}

async function main() {
  const networks = await getJson("/v1/networks");
  const select = document.getElementById("network-select");
  const wanted = new URLSearchParams(location.search).get("network");
  for (const n of networks) {
    const o = document.createElement("option");
    o.value = n.network;
    o.textContent = `${n.network} (${n.traverses} traverses)`;
    select.appendChild(o);
  }
  if (networks.length === 0) {
    setStatus("no networks yet; waiting");
    setTimeout(() => location.reload(), 5000);
    return;
  }
  state.network = networks.some(n => n.network === wanted) ? wanted : networks[0].network;
  select.value = state.network;
  select.addEventListener("change", () => { location.search = `?network=${encodeURIComponent(select.value)}`; });
  setUpMapControls();
  const quantity = document.getElementById("field-quantity");
  quantity.value = "sigma";
  quantity.addEventListener("change", () => chooseFieldQuantity(quantity.value));
  await redraw();
  poll();
}

main().catch(e => setStatus(`error: ${e.message}`));
