// The playground: pick or draw a map, run planners side by side as jobs, compare.
// Plain ES module, no dependencies, no build step; talks only to the service it came from.
//
// Coordinates (planners/grid.py): world frame in metres, y up. A grid of H rows, resolution r
// and origin (ox, oy) has rows[0] at the top; cell (row, col) spans
// x in [ox + col·r, ox + (col+1)·r], y in [oy + (H−row−1)·r, oy + (H−row)·r], centre at
// (ox + (col + 0.5)·r, oy + (H − row − 0.5)·r).

const PALETTE = ["#e6194b", "#3cb44b", "#4363d8", "#f58231", "#911eb4", "#1fa5c9",
  "#f032e6", "#9a6324", "#800000", "#469990", "#808000", "#000075"];
const TERMINAL = new Set(["succeeded", "failed", "cancelled"]);
const $ = (id) => document.getElementById(id);

const state = {
  examples: [],
  algorithms: [],      // GET /v1/algorithms entries
  limits: null,
  map: null,           // {kind:"grid", resolution, origin, w, h, blocked: Uint8Array} | {kind:"polygons", bounds, obstacles}
  start: null,
  goal: null,
  tool: "start",
  draft: [],           // polygon being drawn (world points)
  painting: null,      // 1 paint, 0 erase, null idle
  runs: [],            // one per algorithm of the last Run
  generation: 0,       // bumps on every Run: late events of older runs are ignored
  view: null,          // canvas transform
};

// -- helpers -----------------------------------------------------------------------------

function el(tag, attrs = {}, ...children) {
  const node = document.createElement(tag);
  for (const [key, value] of Object.entries(attrs)) {
    if (value === undefined || value === null || value === false) continue;
    if (key === "class") node.className = value;
    else if (key === "text") node.textContent = value;
    else if (key.startsWith("on")) node.addEventListener(key.slice(2), value);
    else node.setAttribute(key, value === true ? "" : String(value));
  }
  for (const child of children) node.append(child);
  return node;
}

function say(text, kind = "info") {
  const box = $("message");
  box.textContent = text || "";
  box.className = text ? kind : "";
}

function headers(extra = {}) {
  const h = { ...extra };
  const key = $("api-key").value.trim();
  if (key) h.Authorization = `Bearer ${key}`;
  return h;
}

async function problemText(response) {
  let body = null;
  try { body = await response.json(); } catch { /* not JSON */ }
  if (body && typeof body === "object" && body.detail) {
    return { code: body.code || String(response.status), detail: String(body.detail), body };
  }
  return { code: String(response.status), detail: `HTTP ${response.status} ${response.statusText}`, body };
}

const fmt = (v, digits = 3) => (v === null || v === undefined || !Number.isFinite(v) ? "–" : v.toFixed(digits));
const round = (v) => Math.round(v * 1e6) / 1e6;

function modelOf(name) {
  const info = state.algorithms.find((a) => a.name === name);
  return info?.any_angle ? "any-angle" : "grid";
}

function colourOf(name) {
  const i = state.algorithms.findIndex((a) => a.name === name);
  return PALETTE[(i < 0 ? 0 : i) % PALETTE.length];
}

// -- maps ----------------------------------------------------------------------------------

function gridFromRows(rows, resolution = 1, origin = [0, 0]) {
  const h = rows.length;
  const w = h ? rows[0].length : 0;
  const blocked = new Uint8Array(w * h);
  rows.forEach((row, r) => {
    if (row.length !== w) throw new Error(`row ${r} has ${row.length} cells, row 0 has ${w}`);
    for (let c = 0; c < w; c++) {
      const ch = row[c];
      blocked[r * w + c] = ch === "." || ch === "G" || ch === "S" ? 0 : 1;
    }
  });
  return { kind: "grid", resolution, origin: [origin[0], origin[1]], w, h, blocked };
}

function gridFromCells(cells, resolution = 1, origin = [0, 0]) {
  return gridFromRows(cells.map((row) => row.map((v) => (v ? "@" : ".")).join("")), resolution, origin);
}

function mapFromJson(m) {
  if (m.kind === "polygons" || (m.bounds && m.obstacles)) {
    if (!Array.isArray(m.bounds) || m.bounds.length !== 4) throw new Error("a polygon map needs bounds [xmin, ymin, xmax, ymax]");
    return { kind: "polygons", bounds: m.bounds.map(Number), obstacles: (m.obstacles || []).map((p) => p.map(([x, y]) => [Number(x), Number(y)])) };
  }
  const resolution = m.resolution ?? 1;
  const origin = m.origin ?? [0, 0];
  if (m.kind === "movingai" && typeof m.text === "string") {
    const grid = parseMovingAi(m.text);
    return { ...grid, resolution, origin: [origin[0], origin[1]] };
  }
  if (m.kind && m.kind !== "grid") throw new Error(`the playground draws 'grid', 'movingai' and 'polygons' maps, not '${m.kind}'`);
  if (Array.isArray(m.rows)) return gridFromRows(m.rows, resolution, origin);
  if (Array.isArray(m.cells)) return gridFromCells(m.cells, resolution, origin);
  throw new Error("not a map: expected kind 'grid' with rows or cells, or kind 'polygons'");
}

function mapToJson(map) {
  if (map.kind === "polygons") return { kind: "polygons", bounds: map.bounds, obstacles: map.obstacles };
  const rows = [];
  for (let r = 0; r < map.h; r++) {
    let row = "";
    for (let c = 0; c < map.w; c++) row += map.blocked[r * map.w + c] ? "@" : ".";
    rows.push(row);
  }
  return { kind: "grid", resolution: map.resolution, origin: map.origin, rows };
}

function parseMovingAi(text) {
  const lines = text.split(/\r?\n/);
  const at = lines.findIndex((l) => l.trim() === "map");
  if (at < 0 || !/^type /.test(lines[0] || "")) throw new Error("not a Moving AI .map file (no 'type' / 'map' header)");
  const header = Object.fromEntries(lines.slice(0, at).map((l) => l.trim().split(/\s+/)));
  const h = Number(header.height);
  const w = Number(header.width);
  const rows = lines.slice(at + 1, at + 1 + h).map((l) => l.replace(/\s+$/, ""));
  if (rows.length !== h || rows.some((r) => r.length !== w)) throw new Error(`the map is not ${w}×${h} as its header says`);
  return gridFromRows(rows);
}

function extent(map) {
  if (map.kind === "polygons") return map.bounds;
  const [ox, oy] = map.origin;
  return [ox, oy, ox + map.w * map.resolution, oy + map.h * map.resolution];
}

function cellAt(map, x, y) {
  const [ox, oy] = map.origin;
  const col = Math.floor((x - ox) / map.resolution);
  const row = map.h - 1 - Math.floor((y - oy) / map.resolution);
  if (row < 0 || col < 0 || row >= map.h || col >= map.w) return null;
  return [row, col];
}

function cellCentre(map, row, col) {
  const [ox, oy] = map.origin;
  return [round(ox + (col + 0.5) * map.resolution), round(oy + (map.h - row - 0.5) * map.resolution)];
}

function inside(point, polygon) { // even-odd rule
  const [x, y] = point;
  let hit = false;
  for (let i = 0, j = polygon.length - 1; i < polygon.length; j = i++) {
    const [xi, yi] = polygon[i];
    const [xj, yj] = polygon[j];
    if ((yi > y) !== (yj > y) && x < ((xj - xi) * (y - yi)) / (yj - yi) + xi) hit = !hit;
  }
  return hit;
}

function setMap(map, start, goal, note = "") {
  state.map = map;
  state.start = start ? [Number(start[0]), Number(start[1])] : null;
  state.goal = goal ? [Number(goal[0]), Number(goal[1])] : null;
  state.draft = [];
  clearRuns();
  $("example-source").textContent = note;
  for (const button of document.querySelectorAll("button.tool")) {
    if (button.dataset.tool === "paint") button.disabled = map.kind !== "grid";
  }
  if (map.kind !== "grid" && state.tool === "paint") selectTool("start");
  describeMap();
  layout();
  draw();
}

function describeMap() {
  const m = state.map;
  let text;
  if (m.kind === "grid") {
    let blocked = 0;
    for (const b of m.blocked) blocked += b;
    text = `grid ${m.w}×${m.h} cells of ${m.resolution} m, ${blocked} blocked (${((100 * blocked) / (m.w * m.h)).toFixed(1)} %)`;
    if (state.limits && m.w * m.h > state.limits.max_grid_cells) text += ` – over the service's ${state.limits.max_grid_cells} cells`;
  } else {
    const [x0, y0, x1, y1] = m.bounds;
    text = `polygons: ${m.obstacles.length} obstacles in ${x1 - x0}×${y1 - y0} m`;
  }
  const p = (q) => (q ? `(${q[0]}, ${q[1]})` : "unset");
  $("map-info").textContent = `${text}; start ${p(state.start)}, goal ${p(state.goal)}`;
}

// -- the map canvas ------------------------------------------------------------------------

function layout() {
  const canvas = $("map");
  const [x0, y0, x1, y1] = extent(state.map);
  const maxW = Math.min(canvas.parentElement.clientWidth || 760, 900);
  const maxH = 560;
  const pad = 8;
  const scale = Math.min((maxW - 2 * pad) / (x1 - x0), (maxH - 2 * pad) / (y1 - y0));
  const width = Math.round((x1 - x0) * scale + 2 * pad);
  const height = Math.round((y1 - y0) * scale + 2 * pad);
  const dpr = window.devicePixelRatio || 1;
  canvas.width = Math.round(width * dpr);
  canvas.height = Math.round(height * dpr);
  canvas.style.width = `${width}px`;
  canvas.style.height = `${height}px`;
  state.view = { x0, y0, x1, y1, scale, pad, dpr, width, height };
}

function toCanvas([x, y]) {
  const v = state.view;
  return [v.pad + (x - v.x0) * v.scale, v.pad + (v.y1 - y) * v.scale];
}

function toWorld(px, py) {
  const v = state.view;
  return [v.x0 + (px - v.pad) / v.scale, v.y1 - (py - v.pad) / v.scale];
}

function polyline(ctx, points, close = false) {
  ctx.beginPath();
  points.forEach((p, i) => {
    const [cx, cy] = toCanvas(p);
    if (i === 0) ctx.moveTo(cx, cy); else ctx.lineTo(cx, cy);
  });
  if (close) ctx.closePath();
}

function draw() {
  const canvas = $("map");
  const ctx = canvas.getContext("2d");
  const v = state.view;
  const m = state.map;
  ctx.setTransform(v.dpr, 0, 0, v.dpr, 0, 0);
  ctx.clearRect(0, 0, v.width, v.height);
  const [c0x, c0y] = toCanvas([v.x0, v.y1]);
  const wPx = (v.x1 - v.x0) * v.scale;
  const hPx = (v.y1 - v.y0) * v.scale;
  ctx.fillStyle = "#fff";
  ctx.fillRect(c0x, c0y, wPx, hPx);
  if (m.kind === "grid") {
    const off = document.createElement("canvas");
    off.width = m.w;
    off.height = m.h;
    const octx = off.getContext("2d");
    const image = octx.createImageData(m.w, m.h);
    for (let i = 0; i < m.w * m.h; i++) {
      const shade = m.blocked[i] ? 52 : 255;
      image.data.set([shade, shade + 6, shade + 14, 255], i * 4);
    }
    octx.putImageData(image, 0, 0);
    ctx.imageSmoothingEnabled = false;
    ctx.drawImage(off, c0x, c0y, wPx, hPx);
    const cellPx = m.resolution * v.scale;
    if ($("show-cells").checked && cellPx >= 6) {
      ctx.strokeStyle = "rgba(0,0,0,0.08)";
      ctx.lineWidth = 1;
      ctx.beginPath();
      for (let c = 0; c <= m.w; c++) { ctx.moveTo(c0x + c * cellPx, c0y); ctx.lineTo(c0x + c * cellPx, c0y + hPx); }
      for (let r = 0; r <= m.h; r++) { ctx.moveTo(c0x, c0y + r * cellPx); ctx.lineTo(c0x + wPx, c0y + r * cellPx); }
      ctx.stroke();
    }
  } else {
    ctx.fillStyle = "#343a48";
    for (const polygon of m.obstacles) { polyline(ctx, polygon, true); ctx.fill(); }
  }
  ctx.strokeStyle = "#8893a0";
  ctx.lineWidth = 1;
  ctx.strokeRect(c0x, c0y, wPx, hPx);

  for (const run of state.runs) {
    const result = run.result;
    if (!result) continue;
    if ($("show-graph").checked && result.graph) drawGraph(ctx, result.graph, run.colour);
    const raw = rawPath(result);
    if ($("show-raw").checked && raw) {
      ctx.setLineDash([4, 4]);
      ctx.strokeStyle = run.colour;
      ctx.globalAlpha = 0.7;
      ctx.lineWidth = 1.5;
      polyline(ctx, raw);
      ctx.stroke();
      ctx.setLineDash([]);
      ctx.globalAlpha = 1;
    }
  }
  for (const run of state.runs) {
    const partial = run.partial?.path;
    if (!partial) continue;
    ctx.strokeStyle = run.colour;
    ctx.lineWidth = 2;
    ctx.setLineDash([6, 3]);
    polyline(ctx, partial);
    ctx.stroke();
    ctx.setLineDash([]);
    const [ex, ey] = toCanvas(partial[partial.length - 1]);
    ctx.lineWidth = 2.5;
    ctx.beginPath();
    ctx.moveTo(ex - 5, ey - 5); ctx.lineTo(ex + 5, ey + 5);
    ctx.moveTo(ex + 5, ey - 5); ctx.lineTo(ex - 5, ey + 5);
    ctx.stroke();
  }
  for (const run of state.runs) {
    const path = run.result?.path;
    if (!path) continue;
    ctx.strokeStyle = run.colour;
    ctx.lineWidth = 3;
    ctx.lineJoin = "round";
    polyline(ctx, path);
    ctx.stroke();
    ctx.fillStyle = run.colour;
    for (const p of path) {
      const [cx, cy] = toCanvas(p);
      ctx.fillRect(cx - 1.5, cy - 1.5, 3, 3);
    }
  }
  if (state.draft.length) {
    ctx.strokeStyle = "#2457c5";
    ctx.fillStyle = "rgba(36,87,197,0.15)";
    ctx.lineWidth = 2;
    polyline(ctx, state.draft, state.draft.length > 2);
    if (state.draft.length > 2) ctx.fill();
    ctx.stroke();
    for (const p of state.draft) {
      const [cx, cy] = toCanvas(p);
      ctx.fillRect(cx - 3, cy - 3, 6, 6);
    }
  }
  marker(ctx, state.start, "#1b8f3a", "S");
  marker(ctx, state.goal, "#c0261c", "G");
  drawLegend();
}

function rawPath(result) {
  if (result.raw?.path) return result.raw.path;
  const stages = Array.isArray(result.stages) ? result.stages : [];
  if (stages.length > 1 && Array.isArray(stages[0].path)) return stages[0].path;
  return null;
}

function drawGraph(ctx, graph, colour) {
  ctx.lineWidth = 1;
  ctx.strokeStyle = "rgba(90,90,90,0.8)";
  ctx.setLineDash([3, 3]);
  for (const link of graph.links || []) { polyline(ctx, link); ctx.stroke(); }
  ctx.setLineDash([]);
  const nodes = graph.nodes || [];
  ctx.strokeStyle = colour;
  ctx.globalAlpha = 0.45;
  for (const [i, j] of graph.edges || []) {
    if (nodes[i] && nodes[j]) { polyline(ctx, [nodes[i], nodes[j]]); ctx.stroke(); }
  }
  ctx.globalAlpha = 1;
  ctx.fillStyle = colour;
  for (const node of nodes) {
    const [cx, cy] = toCanvas(node);
    ctx.beginPath();
    ctx.arc(cx, cy, 3, 0, 2 * Math.PI);
    ctx.fill();
  }
}

function marker(ctx, point, colour, label) {
  if (!point) return;
  const [cx, cy] = toCanvas(point);
  const radius = Number($("radius").value) || 0;
  if (radius > 0) {
    ctx.fillStyle = colour + "33";
    ctx.beginPath();
    ctx.arc(cx, cy, radius * state.view.scale, 0, 2 * Math.PI);
    ctx.fill();
  }
  ctx.fillStyle = colour;
  ctx.beginPath();
  ctx.arc(cx, cy, 7, 0, 2 * Math.PI);
  ctx.fill();
  ctx.fillStyle = "#fff";
  ctx.font = "bold 9px sans-serif";
  ctx.textAlign = "center";
  ctx.textBaseline = "middle";
  ctx.fillText(label, cx, cy + 0.5);
}

function drawLegend() {
  const legend = $("legend");
  legend.replaceChildren(...state.runs.map((run) => el("span", {},
    el("span", { class: "swatch", style: null }), ` ${run.algorithm}${run.result?.length != null ? ` ${fmt(run.result.length, 2)} m` : ""}`)));
  legend.querySelectorAll(".swatch").forEach((s, i) => { s.style.background = state.runs[i].colour; });
}

// -- editing -------------------------------------------------------------------------------

function selectTool(tool) {
  state.tool = tool;
  state.draft = [];
  for (const button of document.querySelectorAll("button.tool")) button.classList.toggle("active", button.dataset.tool === tool);
  draw();
}

function eventPoint(event) {
  const rect = $("map").getBoundingClientRect();
  return toWorld(event.clientX - rect.left, event.clientY - rect.top);
}

function snap(point) {
  const m = state.map;
  if (m.kind === "grid") {
    const cell = cellAt(m, point[0], point[1]);
    return cell ? cellCentre(m, cell[0], cell[1]) : null;
  }
  const [x0, y0, x1, y1] = m.bounds;
  const step = Math.max(0.01, 10 ** Math.floor(Math.log10((x1 - x0) / 500)));
  const q = (v) => round(Math.round(v / step) * step);
  const [x, y] = [q(point[0]), q(point[1])];
  return x >= x0 && x <= x1 && y >= y0 && y <= y1 ? [x, y] : null;
}

function paintAt(point, value) {
  const m = state.map;
  const cell = cellAt(m, point[0], point[1]);
  if (!cell) return;
  const i = cell[0] * m.w + cell[1];
  if (m.blocked[i] !== value) { m.blocked[i] = value; draw(); }
}

function closeDraft() {
  const polygon = state.draft;
  state.draft = [];
  if (polygon.length < 3) { draw(); return; }
  const m = state.map;
  if (m.kind === "polygons") {
    m.obstacles.push(polygon);
  } else {
    for (let r = 0; r < m.h; r++) {
      for (let c = 0; c < m.w; c++) if (inside(cellCentre(m, r, c), polygon)) m.blocked[r * m.w + c] = 1;
    }
  }
  edited();
}

function edited() {
  clearRuns();
  describeMap();
  draw();
}

function onPointerDown(event) {
  if (!state.map) return;
  const point = eventPoint(event);
  const tool = state.tool;
  if (tool === "start" || tool === "goal") {
    const p = snap(point);
    if (p) { state[tool] = p; edited(); }
  } else if (tool === "paint" || tool === "erase") {
    if (state.map.kind === "grid") {
      state.painting = tool === "paint" ? 1 : 0;
      paintAt(point, state.painting);
      $("map").setPointerCapture(event.pointerId);
    } else if (tool === "erase") {
      const i = state.map.obstacles.findLastIndex((polygon) => inside(point, polygon));
      if (i >= 0) { state.map.obstacles.splice(i, 1); edited(); }
    }
  } else if (tool === "polygon") {
    const p = snap(point) || point;
    if (state.draft.length > 2) {
      const [fx, fy] = toCanvas(state.draft[0]);
      const [cx, cy] = toCanvas(p);
      if (Math.hypot(fx - cx, fy - cy) < 8) { closeDraft(); return; }
    }
    const last = state.draft[state.draft.length - 1];
    if (!last || last[0] !== p[0] || last[1] !== p[1]) state.draft.push(p);
    draw();
  }
}

function onPointerMove(event) {
  if (!state.map || !state.view) return;
  const point = eventPoint(event);
  let text = `x ${point[0].toFixed(2)}, y ${point[1].toFixed(2)} m`;
  if (state.map.kind === "grid") {
    const cell = cellAt(state.map, point[0], point[1]);
    if (cell) text += ` · cell row ${cell[0]}, col ${cell[1]}`;
  }
  $("cursor").textContent = text;
  if (state.painting !== null) paintAt(point, state.painting);
}

function onPointerUp() {
  if (state.painting !== null) { state.painting = null; edited(); }
}

// -- algorithms and their forms -------------------------------------------------------------

function paramInput(name, schema) {
  const kinds = schema.anyOf ? schema.anyOf.map((s) => s.type) : [schema.type];
  const choices = schema.enum || (schema.anyOf || []).flatMap((s) => s.enum || (s.const !== undefined ? [s.const] : []));
  let input;
  if (choices.length) {
    input = el("select", {}, ...choices.map((c) => el("option", { value: JSON.stringify(c), text: String(c) })));
    input.value = JSON.stringify(schema.default);
  } else if (kinds.includes("boolean")) {
    input = el("input", { type: "checkbox" });
    input.checked = Boolean(schema.default);
  } else if (kinds.includes("integer") || kinds.includes("number")) {
    const integer = kinds.includes("integer") && !kinds.includes("number");
    input = el("input", {
      type: "number",
      step: integer ? 1 : "any",
      min: schema.minimum ?? schema.exclusiveMinimum,
      max: schema.maximum ?? schema.exclusiveMaximum,
      value: schema.default ?? "",
    });
    input.dataset.integer = integer ? "1" : "";
  } else {
    input = el("input", { type: "text", value: schema.default ?? "" });
  }
  input.dataset.param = name;
  return input;
}

function buildForms() {
  const box = $("params");
  const selected = selectedAlgorithms();
  const keep = new Map([...box.querySelectorAll("fieldset")].map((f) => [f.dataset.algorithm, f]));
  const forms = selected.map((info) => {
    if (keep.has(info.name)) return keep.get(info.name);
    const props = info.params_schema?.properties || {};
    const fields = Object.entries(props).map(([name, schema]) => {
      const input = paramInput(name, schema);
      return el("label", { title: schema.description || "" }, el("span", { text: name }), input);
    });
    const swatch = el("span", { class: "swatch" });
    swatch.style.background = colourOf(info.name);
    const about = el("p", { class: "hint", text: `${info.native_kind}${info.stochastic ? ", stochastic" : ""}${info.any_angle ? ", any-angle" : ""}: ${info.description}` });
    let body;
    if (!fields.length) body = [el("p", { class: "hint", text: "no parameters" })];
    else if (fields.length <= 4) body = fields;
    else body = [el("details", {}, el("summary", { text: `${fields.length} parameters (defaults from the planner)` }), ...fields)];
    return el("fieldset", { "data-algorithm": info.name }, el("legend", {}, swatch, info.name), about, ...body);
  });
  box.replaceChildren(...forms);
}

function selectedAlgorithms() {
  const names = [...$("algorithms").selectedOptions].map((o) => o.value);
  return state.algorithms.filter((a) => names.includes(a.name));
}

function paramsOf(info) {
  const form = $("params").querySelector(`fieldset[data-algorithm="${info.name}"]`);
  const params = {};
  if (!form) return params;
  const props = info.params_schema?.properties || {};
  for (const input of form.querySelectorAll("[data-param]")) {
    const name = input.dataset.param;
    let value;
    if (input.type === "checkbox") value = input.checked;
    else if (input.tagName === "SELECT") value = JSON.parse(input.value);
    else if (input.type === "number") {
      if (input.value === "") continue;
      value = Number(input.value);
    } else value = input.value;
    if (JSON.stringify(value) !== JSON.stringify(props[name]?.default)) params[name] = value;
  }
  return params;
}

// -- running -------------------------------------------------------------------------------

function requestFor(info) {
  const body = {
    map: mapToJson(state.map),
    start: state.start,
    goal: state.goal,
    algorithm: info.name,
  };
  const params = paramsOf(info);
  if (Object.keys(params).length) body.params = params;
  const radius = Number($("radius").value);
  if (radius > 0) body.robot_radius = radius;
  if ($("seed").value !== "") body.seed = Number($("seed").value);
  if ($("time-limit").value !== "") body.time_limit_s = Number($("time-limit").value);
  if ($("raster").value !== "" && Number($("raster").value) > 0) body.raster_resolution = Number($("raster").value);
  if ($("compare").checked) body.compare_optimal = true;
  if ($("refine").checked) body.refine = true;
  if ($("connectivity").value === "4") body.connectivity = 4;
  if ($("corner-cutting").checked) body.allow_corner_cutting = true;
  return body;
}

function curlFor(run) {
  const origin = window.location.origin;
  const auth = $("api-key").value.trim() ? ` -H "Authorization: Bearer $PLANNER_API_KEY"` : "";
  const body = JSON.stringify(run.request).replaceAll("'", "'\\''");
  return `curl -s ${origin}/v1/plan -H 'content-type: application/json'${auth} -d '${body}'`;
}

function clearRuns() {
  state.generation += 1;
  for (const run of state.runs) run.abort?.abort();
  state.runs = [];
  renderTable();
  plot();
}

async function runAll() {
  if (!state.map) return;
  const chosen = selectedAlgorithms();
  if (!chosen.length) { say("Choose at least one algorithm.", "error"); return; }
  if (!state.start || !state.goal) { say("Set a start and a goal on the map first.", "error"); return; }
  clearRuns();
  say("");
  const generation = state.generation;
  state.runs = chosen.map((info) => ({
    algorithm: info.name,
    colour: colourOf(info.name),
    request: requestFor(info),
    phase: "submitting",
    jobId: null,
    live: [],          // [iteration, best_length, best_walk_length] from progress events
    result: null,
    problem: null,
    abort: new AbortController(),
  }));
  renderTable();
  draw();
  await Promise.all(state.runs.map((run) => runOne(run, generation)));
}

async function runOne(run, generation) {
  const stale = () => generation !== state.generation;
  try {
    const response = await fetch("/v1/jobs", {
      method: "POST",
      headers: headers({ "content-type": "application/json", accept: "application/json" }),
      body: JSON.stringify(run.request),
      signal: run.abort.signal,
    });
    if (stale()) return;
    if (!response.ok) { settle(run, null, await problemText(response)); return; }
    const job = await response.json();
    run.jobId = job.id;
    run.phase = job.state;
    renderTable();
    await follow(run, stale);
  } catch (error) {
    if (!stale() && error.name !== "AbortError") settle(run, null, { code: "NETWORK", detail: String(error.message || error) });
  }
}

function parseEvent(block) {
  let kind = "message";
  const data = [];
  for (const line of block.split(/\r?\n/)) {
    if (line.startsWith(":")) continue;
    const at = line.indexOf(":");
    const field = at < 0 ? line : line.slice(0, at);
    let value = at < 0 ? "" : line.slice(at + 1);
    if (value.startsWith(" ")) value = value.slice(1);
    if (field === "event") kind = value;
    else if (field === "data") data.push(value);
  }
  return { kind, data: data.join("\n") };
}

// Server-Sent Events through fetch() (EventSource cannot send an Authorization header).
async function follow(run, stale) {
  const response = await fetch(`/v1/jobs/${run.jobId}/events`, {
    headers: headers({ accept: "text/event-stream" }),
    signal: run.abort.signal,
  });
  if (stale()) return;
  if (!response.ok) { settle(run, null, await problemText(response)); return; }
  const reader = response.body.pipeThrough(new TextDecoderStream()).getReader();
  let buffer = "";
  let done = false;
  while (!done) {
    const chunk = await reader.read();
    if (stale()) { reader.cancel().catch(() => {}); return; }
    done = chunk.done;
    buffer += chunk.value || "";
    let match;
    while ((match = /\r?\n\r?\n/.exec(buffer))) {
      const block = buffer.slice(0, match.index);
      buffer = buffer.slice(match.index + match[0].length);
      if (block.trim()) onEvent(run, parseEvent(block));
    }
  }
  if (run.phase !== "done") { // the stream closed without an outcome: ask for the job
    const answer = await fetch(`/v1/jobs/${run.jobId}`, { headers: headers() });
    if (!answer.ok) { settle(run, null, await problemText(answer)); return; }
    const job = await answer.json();
    settle(run, job.result, job.error ? { code: job.error.code, detail: job.error.detail, body: job.error } : null, job.state);
  }
}

function onEvent(run, event) {
  let data = null;
  try { data = event.data ? JSON.parse(event.data) : null; } catch { return; }
  if (event.kind === "state" && data) {
    run.phase = data.state;
    run.jobState = data.state;
    if (!TERMINAL.has(data.state)) renderTable();
  } else if (event.kind === "progress" && data) {
    run.live.push([data.iteration, data.best_length, data.best_walk_length ?? null]);
    run.progressEvents = (run.progressEvents || 0) + 1;
    schedulePlot();
  } else if (event.kind === "result" && data) {
    run.result = data; // a failed or cancelled job's error event follows
    if (run.jobState === "succeeded") settle(run, data, null, run.jobState);
  } else if (event.kind === "error" && data) {
    settle(run, run.result, { code: data.code || "ERROR", detail: data.detail || "", body: data }, run.jobState);
  }
}

function settle(run, result, problem, jobState) {
  run.result = result || null;
  run.problem = problem || null;
  // a failure's problem carries what the planner had (LOCAL_MINIMUM: the partial trajectory)
  const body = problem?.body;
  run.partial = !result && body && (body.path || body.convergence) ? body : null;
  run.jobState = jobState || run.jobState;
  run.phase = "done";
  renderTable();
  plot();
  draw();
  const finished = state.runs.filter((r) => r.phase === "done").length;
  if (finished === state.runs.length) say(`${finished} run${finished > 1 ? "s" : ""} finished.`);
}

async function cancelRun(run) {
  if (!run.jobId) return;
  const response = await fetch(`/v1/jobs/${run.jobId}/cancel`, { method: "POST", headers: headers() });
  if (!response.ok) say((await problemText(response)).detail, "error");
}

// -- results table -------------------------------------------------------------------------

function statusOf(run) {
  if (run.phase !== "done") return run.phase;
  if (run.result && run.result.status === "SOLVED") return "SOLVED";
  if (run.problem) return run.problem.code;
  return run.result?.status || run.jobState || "unknown";
}

function notesOf(run) {
  const notes = [];
  if (run.problem) notes.push(run.problem.detail);
  if (run.partial?.path) notes.push(`partial path drawn dashed (${fmt(run.partial.length, 2)} m until it stopped)`);
  const info = state.algorithms.find((a) => a.name === run.algorithm);
  if (info && run.result?.status === "SOLVED") {
    notes.push(info.any_angle ? "any-angle path" : "8-connected grid path");
  }
  const result = run.result;
  if (result) {
    const stages = Array.isArray(result.stages) ? result.stages : [];
    if (stages.length > 1) notes.push(`stages: ${stages.map((s) => `${s.name} ${fmt(s.length, 2)}`).join(" → ")}`);
    else if (result.raw) notes.push(`raw walk ${fmt(result.raw.length, 2)} m, ${result.raw.turns} turns → smoothed`);
    if (result.optimal != null) notes.push(`${modelOf(run.algorithm)} optimum ${fmt(result.optimal, 3)} m`);
    for (const warning of result.warnings || []) notes.push(`⚠ ${warning}`);
    if (result.message && !run.problem) notes.push(result.message);
  }
  return notes.join(" · ");
}

function renderTable() {
  const body = $("results").querySelector("tbody");
  const rows = state.runs.map((run) => {
    const result = run.result;
    const done = run.phase === "done";
    const status = statusOf(run);
    const ok = done && result && result.status === "SOLVED";
    const swatch = el("span", { class: "swatch" });
    swatch.style.background = run.colour;
    const iterations = result?.iterations != null ? `${result.iterations}${result.best_iteration != null ? ` (${result.best_iteration})` : ""}` : "–";
    const copy = el("button", { type: "button", text: "copy as curl", title: "POST /v1/plan with this run's request", onclick: () => copyCurl(run) });
    const actions = el("td", {}, copy);
    if (!done && run.jobId) actions.append(" ", el("button", { type: "button", text: "cancel", onclick: () => cancelRun(run) }));
    const row = el("tr", {
      "data-testid": done ? "result-row" : "pending-row",
      "data-algorithm": run.algorithm,
      "data-status": status,
      "data-length": ok ? String(result.length) : "",
      "data-job": run.jobId || "",
      "data-progress-events": String(run.progressEvents || 0),
      class: done && !ok ? "failed" : "",
    },
    el("td", {}, swatch),
    el("td", { text: run.algorithm }),
    el("td", { class: "status", text: status }),
    el("td", { class: "num", text: ok ? fmt(result.length) : "–" }),
    el("td", { class: "num", text: ok && result.turns != null ? String(result.turns) : "–" }),
    el("td", { class: "num", text: ok && result.optimality_gap != null ? `${result.optimality_gap >= 0 ? "+" : ""}${(100 * result.optimality_gap).toFixed(2)} %` : "–" }),
    el("td", { class: "num", text: fmt((result || run.partial)?.planning_time_ms, 1) }),
    el("td", { class: "num", text: iterations }),
    el("td", { class: `detail${run.problem ? " bad" : ""}`, text: done ? notesOf(run) : (run.live.length ? `iteration ${run.live[run.live.length - 1][0]}` : "") }),
    actions);
    return row;
  });
  body.replaceChildren(...rows);
}

async function copyCurl(run) {
  const text = curlFor(run);
  const pre = $("curl");
  pre.hidden = false;
  pre.textContent = text;
  try {
    await navigator.clipboard.writeText(text);
    say(`Copied the curl command for ${run.algorithm}.`);
  } catch {
    say("The clipboard is not available here: the command is shown below the table.");
  }
}

// -- convergence plot ----------------------------------------------------------------------

let plotQueued = false;
function schedulePlot() {
  if (plotQueued) return;
  plotQueued = true;
  requestAnimationFrame(() => { plotQueued = false; plot(); renderTable(); });
}

function seriesOf(run) {
  const conv = run.result?.convergence || run.partial?.convergence;
  if (conv && Array.isArray(conv.iteration) && conv.iteration.length) {
    const walk = conv.best_walk_length;
    return conv.iteration.map((it, i) => [it, conv.best_length[i], walk ? walk[i] : null]);
  }
  return run.live;
}

function plot() {
  const canvas = $("convergence");
  const cssW = canvas.clientWidth || 760;
  const cssH = 260;
  const dpr = window.devicePixelRatio || 1;
  canvas.width = Math.round(cssW * dpr);
  canvas.height = Math.round(cssH * dpr);
  canvas.style.height = `${cssH}px`;
  const ctx = canvas.getContext("2d");
  ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
  ctx.clearRect(0, 0, cssW, cssH);
  const series = state.runs.map((run) => ({ run, points: seriesOf(run) }));
  const values = [];
  const flats = [];
  let maxIt = 1;
  let points = 0;
  for (const { run, points: pts } of series) {
    for (const [it, best, walk] of pts) {
      maxIt = Math.max(maxIt, it);
      if (Number.isFinite(best)) { values.push(best); points += 1; }
      if (Number.isFinite(walk)) values.push(walk);
    }
    if (pts.length && run.result?.length != null) values.push(run.result.length);
    if (!pts.length && run.result?.length != null) flats.push(run.result.length);
    if (run.result?.optimal != null) values.push(run.result.optimal);
  }
  // a flat line far above the others (a 1000 m reactive detour) would squash every curve:
  // such lines are drawn at the top edge, marked off scale
  const core = values.length ? values : flats;
  const [cmin, cmax] = [Math.min(...core), Math.max(...core)];
  for (const v of flats) if (v <= cmax + 2 * Math.max(cmax - cmin, 0.25 * cmax)) values.push(v);
  canvas.dataset.points = String(points);
  const left = 56, right = 12, top = 12, bottom = 30;
  const w = cssW - left - right;
  const h = cssH - top - bottom;
  ctx.font = "11px sans-serif";
  ctx.fillStyle = "#5d6875";
  if (!values.length) {
    ctx.textAlign = "center";
    ctx.fillText("Run one or more algorithms to see their convergence.", cssW / 2, cssH / 2);
    return;
  }
  let lo = Math.min(...values);
  let hi = Math.max(...values);
  if (hi - lo < 1e-9) { lo -= 1; hi += 1; }
  const margin = (hi - lo) * 0.06;
  lo -= margin; hi += margin;
  const X = (it) => left + (maxIt <= 1 ? 0 : ((it - 1) / (maxIt - 1)) * w);
  const Y = (v) => top + (1 - (v - lo) / (hi - lo)) * h;
  // axes and ticks
  ctx.strokeStyle = "#d5dbe2";
  ctx.lineWidth = 1;
  ctx.textAlign = "right";
  ctx.textBaseline = "middle";
  for (let k = 0; k <= 4; k++) {
    const v = lo + ((hi - lo) * k) / 4;
    ctx.beginPath(); ctx.moveTo(left, Y(v)); ctx.lineTo(left + w, Y(v)); ctx.stroke();
    ctx.fillText(v.toFixed(2), left - 4, Y(v));
  }
  ctx.textAlign = "center";
  ctx.textBaseline = "top";
  const step = Math.max(1, Math.ceil(maxIt / 8));
  for (let it = 1; it <= maxIt; it += step) ctx.fillText(String(it), X(it), top + h + 4);
  ctx.fillText("iteration", left + w / 2, top + h + 16);
  ctx.save();
  ctx.translate(12, top + h / 2);
  ctx.rotate(-Math.PI / 2);
  ctx.fillText("length (m)", 0, 0);
  ctx.restore();
  // the optima, where known: grid planners are measured against the best grid path, any-angle
  // planners against the Euclidean (visibility-graph) optimum
  const optima = new Map();
  for (const run of state.runs) {
    if (run.result?.optimal != null) optima.set(run.result.optimal.toFixed(6), [run.result.optimal, modelOf(run.algorithm)]);
  }
  let slot = 0;
  for (const [optimum, model] of optima.values()) {
    ctx.setLineDash([2, 3]);
    ctx.strokeStyle = "#1d232b";
    ctx.beginPath(); ctx.moveTo(left, Y(optimum)); ctx.lineTo(left + w, Y(optimum)); ctx.stroke();
    ctx.setLineDash([]);
    ctx.textAlign = "left";
    ctx.textBaseline = "bottom";
    ctx.fillStyle = "#1d232b";
    ctx.fillText(`${model} optimum ${optimum.toFixed(3)}`, left + 4 + 170 * slot++, Y(optimum) - 2);
  }
  for (const { run, points: pts } of series) {
    ctx.strokeStyle = run.colour;
    ctx.fillStyle = run.colour;
    if (!pts.length) { // no iterations: the final length as a flat reference line
      if (run.result?.length == null) continue;
      const length = run.result.length;
      const off = length > hi;
      const y = off ? top + 1 : Y(length);
      ctx.setLineDash([8, 4]);
      ctx.lineWidth = 1.5;
      ctx.beginPath(); ctx.moveTo(left, y); ctx.lineTo(left + w, y); ctx.stroke();
      ctx.setLineDash([]);
      ctx.textAlign = "right";
      ctx.textBaseline = off ? "top" : "bottom";
      ctx.fillText(`${run.algorithm} ${length.toFixed(3)}${off ? " (off scale ↑)" : ""}`, left + w - 2, off ? y + 2 : y - 2);
      continue;
    }
    line(ctx, pts.map(([it, , walk]) => [it, walk]), X, Y, [3, 3], 1);
    line(ctx, pts.map(([it, best]) => [it, best]), X, Y, [], 2);
    const final = run.result?.length;
    const last = pts[pts.length - 1];
    if (final != null && last && Math.abs(final - last[1]) > 1e-9) { // a stage after the history
      const x = X(last[0]);
      ctx.setLineDash([2, 2]);
      ctx.lineWidth = 1;
      ctx.beginPath(); ctx.moveTo(x, Y(last[1])); ctx.lineTo(x, Y(final)); ctx.stroke();
      ctx.setLineDash([]);
      ctx.beginPath(); ctx.arc(x, Y(final), 4, 0, 2 * Math.PI); ctx.fill();
      ctx.textAlign = "right";
      ctx.textBaseline = "bottom";
      ctx.fillText(`${run.algorithm} result ${final.toFixed(3)}`, x - 6, Y(final) - 3);
    }
  }
}

function line(ctx, pts, X, Y, dash, width) {
  ctx.setLineDash(dash);
  ctx.lineWidth = width;
  ctx.beginPath();
  let pen = false;
  for (const [it, v] of pts) {
    if (!Number.isFinite(v)) { pen = false; continue; }
    if (pen) ctx.lineTo(X(it), Y(v)); else ctx.moveTo(X(it), Y(v));
    pen = true;
  }
  ctx.stroke();
  ctx.setLineDash([]);
  if (pts.length === 1 && Number.isFinite(pts[0][1])) {
    ctx.beginPath(); ctx.arc(X(pts[0][0]), Y(pts[0][1]), 3, 0, 2 * Math.PI); ctx.fill();
  }
}

// -- start-up ------------------------------------------------------------------------------

function loadExample(id) {
  const example = state.examples.find((e) => e.id === id);
  if (!example) return;
  setMap(mapFromJson(example.map), example.start, example.goal, example.source ? `from ${example.source}` : "");
}

async function onUpload(event) {
  const file = event.target.files[0];
  if (!file) return;
  try {
    const text = await file.text();
    if (/\.map$/i.test(file.name) || /^type /.test(text)) {
      const map = parseMovingAi(text);
      setMap(map, null, null, `uploaded ${file.name}`);
      say("Moving AI map loaded: click to set the start, then the goal.");
      selectTool("start");
    } else {
      const json = JSON.parse(text);
      const request = json.map ? json : null;
      const map = mapFromJson(request ? json.map : json);
      setMap(map, request?.start, request?.goal, `uploaded ${file.name}`);
      if (request?.robot_radius != null) $("radius").value = request.robot_radius;
      if (request?.algorithm) {
        for (const option of $("algorithms").options) option.selected = option.value === request.algorithm;
        buildForms();
      }
      say(request ? "Plan request loaded." : "Map loaded: click to set the start and the goal.");
    }
  } catch (error) {
    say(`Could not read ${file.name}: ${error.message || error}`, "error");
  } finally {
    event.target.value = "";
  }
}

function downloadMap() {
  const body = { map: mapToJson(state.map), start: state.start, goal: state.goal };
  const radius = Number($("radius").value);
  if (radius > 0) body.robot_radius = radius;
  const url = URL.createObjectURL(new Blob([JSON.stringify(body)], { type: "application/json" }));
  const a = el("a", { href: url, download: "plan-request.json" });
  document.body.append(a);
  a.click();
  a.remove();
  setTimeout(() => URL.revokeObjectURL(url), 1000);
}

async function loadAlgorithms() {
  const response = await fetch("/v1/algorithms", { headers: headers({ accept: "application/json" }) });
  if (!response.ok) {
    const problem = await problemText(response);
    say(`GET /v1/algorithms: ${problem.detail}${response.status === 401 ? " Enter an API key." : ""}`, "error");
    return false;
  }
  const body = await response.json();
  state.algorithms = body.algorithms;
  state.limits = body.limits;
  const select = $("algorithms");
  const before = new Set([...select.selectedOptions].map((o) => o.value));
  const initial = before.size ? before : new Set(["aco_hybrid", "astar", "theta_star"]);
  select.replaceChildren(...state.algorithms.map((a) => el("option", {
    value: a.name,
    text: `${a.name} (${a.native_kind}${a.stochastic ? ", ants" : ""}${a.reactive ? ", reactive" : ""})`,
    title: a.description,
    selected: initial.has(a.name),
  })));
  buildForms();
  if (state.map) describeMap();
  return true;
}

async function main() {
  const canvas = $("map");
  canvas.addEventListener("pointerdown", onPointerDown);
  canvas.addEventListener("pointermove", onPointerMove);
  canvas.addEventListener("pointerup", onPointerUp);
  canvas.addEventListener("dblclick", (e) => { if (state.tool === "polygon") { e.preventDefault(); closeDraft(); } });
  document.addEventListener("keydown", (e) => {
    if (state.tool !== "polygon" || !state.draft.length) return;
    if (e.key === "Enter") closeDraft();
    if (e.key === "Escape") { state.draft = []; draw(); }
  });
  for (const button of document.querySelectorAll("button.tool")) button.addEventListener("click", () => selectTool(button.dataset.tool));
  $("clear-obstacles").addEventListener("click", () => {
    if (state.map.kind === "grid") state.map.blocked.fill(0); else state.map.obstacles = [];
    edited();
  });
  $("download-map").addEventListener("click", downloadMap);
  $("example").addEventListener("change", (e) => loadExample(e.target.value));
  $("upload").addEventListener("change", onUpload);
  $("algorithms").addEventListener("change", buildForms);
  $("run").addEventListener("click", runAll);
  $("radius").addEventListener("input", () => draw());
  for (const id of ["show-graph", "show-raw", "show-cells"]) $(id).addEventListener("change", () => draw());
  // the key lives for this tab only (sessionStorage), never in the page's URL or in curl output
  $("api-key").value = sessionStorage.getItem("planner-api-key") || "";
  $("api-key").addEventListener("change", () => {
    sessionStorage.setItem("planner-api-key", $("api-key").value.trim());
    say("");
    loadAlgorithms();
  });
  window.addEventListener("resize", () => { if (state.map) { layout(); draw(); plot(); } });

  const examples = await (await fetch("/static/examples.json")).json();
  state.examples = examples.examples;
  $("example").replaceChildren(...state.examples.map((e) => el("option", { value: e.id, text: e.title })));
  loadExample(state.examples[0].id);
  await loadAlgorithms();
  document.body.dataset.ready = "true";
}

main().catch((error) => say(`The playground could not start: ${error.message || error}`, "error"));
