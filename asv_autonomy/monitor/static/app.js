// asv-autonomy live monitor: draws the parts the server streams over SSE.
// Everything arrives in metres in one local ENU frame; the map is north-up.
// Headings are radians from north, clockwise.  No external assets.
"use strict";

(function () {
  const errors = [];
  window.__monitorErrors = errors;
  window.addEventListener("error", (e) => errors.push(String(e.message || e)));
  window.addEventListener("unhandledrejection", (e) => errors.push("unhandled rejection: " + String(e.reason)));

  const S = {                       // everything received, by part
    chart: null, live: null, plan: {}, risk: {},
    events: { chart: 0, live: 0, plan: 0, risk: 0 }, connected: false,
  };
  const view = { scale: 3, cx: 0, cy: 0, fitted: false, userMoved: false };  // px per metre, centre (m)
  const dbg = { connected: false, events: S.events, frames: 0, vessels: [], selected: "", layer: "hazard",
                drawn: {}, banner: null, errors };
  window.__monitorState = dbg;
  window.__monitorW2S = (e, n) => w2s(e, n);     // for tests: world metres -> canvas pixels

  const $ = (id) => document.getElementById(id);
  const canvas = $("map");
  const ctx = canvas.getContext("2d");
  const VESSEL_COLOURS = ["#1565c0", "#00897b", "#6a1b9a", "#ef6c00", "#2e7d32", "#ad1457"];
  const riskImages = {};            // vessel -> {key, canvas}
  const KEY_W_PX = 206;
  let cssW = 0, cssH = 0;           // canvas size in CSS pixels (all drawing is in these)
  let dirty = true;

  // ---------------------------------------------------------------- colour map (YlOrRd, log scale)
  const STOPS = [[0, [255, 255, 178]], [0.25, [254, 204, 92]], [0.5, [253, 141, 60]],
                 [0.75, [240, 59, 32]], [1, [177, 0, 38]]];
  function rampRGB(f) {
    for (let i = 1; i < STOPS.length; i++) {
      if (f <= STOPS[i][0]) {
        const [f0, c0] = STOPS[i - 1], [f1, c1] = STOPS[i];
        const u = (f - f0) / (f1 - f0);
        return c0.map((c, k) => Math.round(c + u * (c1[k] - c)));
      }
    }
    return STOPS[STOPS.length - 1][1];
  }
  const LUT = new Uint8ClampedArray(256 * 4);
  for (let c = 1; c < 256; c++) {
    const f = (c - 1) / 254, rgb = rampRGB(f);
    LUT.set([rgb[0], rgb[1], rgb[2], Math.round(255 * (0.18 + 0.62 * f))], c * 4);
  }

  // ---------------------------------------------------------------- helpers
  const fmt = (x, d = 1, unit = "") => (x === null || x === undefined || !isFinite(x)) ? "-" : x.toFixed(d) + unit;
  const esc = (s) => String(s).replace(/[&<>"]/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;" }[c]));
  function w2s(e, n) {
    return [cssW / 2 + (e - view.cx) * view.scale, cssH / 2 - (n - view.cy) * view.scale];
  }
  function s2w(x, y) {
    return [view.cx + (x - cssW / 2) / view.scale, view.cy - (y - cssH / 2) / view.scale];
  }
  function selectedVessels() {
    const live = S.live ? S.live.vessels : {};
    const sel = $("vessel").value;
    return sel && live[sel] ? [sel] : Object.keys(live).sort();
  }
  function colourOf(vid) {
    const ids = S.live ? Object.keys(S.live.vessels).sort() : [];
    return VESSEL_COLOURS[Math.max(0, ids.indexOf(vid)) % VESSEL_COLOURS.length];
  }

  // ---------------------------------------------------------------- data in
  function connect() {
    const es = new EventSource("/events");
    es.onopen = () => { S.connected = true; dbg.connected = true; setConn(); };
    es.onerror = () => { S.connected = false; dbg.connected = false; setConn(); };
    es.addEventListener("chart", (ev) => { S.chart = JSON.parse(ev.data); S.events.chart++; view.fitted = view.userMoved; dirty = true; });
    es.addEventListener("live", (ev) => { S.live = JSON.parse(ev.data); S.events.live++; updateVesselList(); dirty = true; });
    es.addEventListener("plan", (ev) => { const d = JSON.parse(ev.data); S.plan[d.vessel_id] = d; S.events.plan++; dirty = true; });
    es.addEventListener("risk", (ev) => { const d = JSON.parse(ev.data); S.risk[d.vessel_id] = d.risk; delete riskImages[d.vessel_id]; S.events.risk++; dirty = true; });
  }
  function setConn() {
    const c = $("conn");
    c.textContent = S.connected ? "live" : "disconnected - retrying";
    c.className = "conn " + (S.connected ? "on" : "off");
  }
  function updateVesselList() {
    const sel = $("vessel");
    const ids = Object.keys(S.live.vessels).sort();
    const have = Array.from(sel.options).map((o) => o.value).filter((v) => v);
    if (ids.join(",") !== have.join(",")) {
      const cur = sel.value;
      sel.innerHTML = '<option value="">all</option>' + ids.map((v) => `<option value="${esc(v)}">${esc(v)}</option>`).join("");
      sel.value = ids.includes(cur) ? cur : (ids.length === 1 ? ids[0] : "");
    }
    dbg.vessels = ids;
  }

  // ---------------------------------------------------------------- view fitting
  function extent() {
    const ch = S.chart && S.chart.chart;
    if (ch) { const b = ch.bounds; return [b.east_min_m, b.east_max_m, b.north_min_m, b.north_max_m]; }
    let e0 = Infinity, e1 = -Infinity, n0 = Infinity, n1 = -Infinity;
    const add = (e, n) => { if (e === null || n === null) return; e0 = Math.min(e0, e); e1 = Math.max(e1, e); n0 = Math.min(n0, n); n1 = Math.max(n1, n); };
    for (const vid of selectedVessels()) {
      const v = S.live.vessels[vid];
      if (v.ownship) add(v.ownship.east_m, v.ownship.north_m);
      for (const t of v.targets) add(t.east_m, t.north_m);
      const p = S.plan[vid] && S.plan[vid].plan;
      if (p) for (const q of p.smoothed) add(q[0], q[1]);
      const r = S.risk[vid];
      if (r) { add(r.east_min_m, r.north_min_m); add(r.east_min_m + r.nx * r.resolution_m, r.north_min_m + r.ny * r.resolution_m); }
    }
    if (!isFinite(e0)) return null;
    const pad = 40;
    return [e0 - pad, e1 + pad, n0 - pad, n1 + pad];
  }
  function fit() {
    const ex = extent();
    if (!ex) return false;
    // keep the map clear of the key box on the left when it is shown
    const keyW = $("show-key").checked && cssW > 700 ? KEY_W_PX + 16 : 0;
    view.scale = 0.92 * Math.min((cssW - keyW) / Math.max(ex[1] - ex[0], 1), cssH / Math.max(ex[3] - ex[2], 1));
    view.cx = (ex[0] + ex[1]) / 2 - keyW / 2 / view.scale; view.cy = (ex[2] + ex[3]) / 2;
    view.fitted = true;
    return true;
  }

  // ---------------------------------------------------------------- drawing
  function poly(pts, close = true) {
    ctx.beginPath();
    pts.forEach((p, i) => { const [x, y] = w2s(p[0], p[1]); if (i) ctx.lineTo(x, y); else ctx.moveTo(x, y); });
    if (close) ctx.closePath();
  }
  function drawChart() {
    const ch = S.chart && S.chart.chart;
    ctx.fillStyle = "#cfe6f5";      // water
    ctx.fillRect(0, 0, cssW, cssH);
    if (!ch) return;
    const b = ch.bounds;
    const [x0, y0] = w2s(b.east_min_m, b.north_max_m), [x1, y1] = w2s(b.east_max_m, b.north_min_m);
    ctx.fillStyle = "#b7d8ee";
    ctx.fillRect(x0, y0, x1 - x0, y1 - y0);
    for (const a of ch.depth) {
      poly(a.polygon);
      ctx.fillStyle = a.shallow ? "#e7d9a8" : (a.depth_m < 2 * ch.draught_m + 1 ? "#d5e9d9" : "#c4e0f0");
      ctx.fill();
      ctx.setLineDash([4, 3]); ctx.strokeStyle = "#6f8fa3"; ctx.lineWidth = 1; ctx.stroke(); ctx.setLineDash([]);
    }
    ctx.strokeStyle = "#5a7890"; ctx.lineWidth = 1.5; ctx.strokeRect(x0, y0, x1 - x0, y1 - y0);
  }
  function drawLand() {
    const ch = S.chart && S.chart.chart;
    if (!ch) return;
    for (const p of ch.land) {
      poly(p.polygon);
      ctx.fillStyle = "#d9c9a3"; ctx.fill();
      ctx.strokeStyle = "#7d6a45"; ctx.lineWidth = 1.2; ctx.stroke();
    }
    if (ch.labels === false) {       // a chart from ENC / coastline files: say which, not area names
      ctx.font = "11px system-ui, sans-serif"; ctx.fillStyle = "#41657c"; ctx.textAlign = "left";
      (ch.sources || []).forEach((s, i) => ctx.fillText(s, 8, cssH - 10 - 14 * i));
      return;
    }
    ctx.font = "11px system-ui, sans-serif"; ctx.fillStyle = "#5d4d2e"; ctx.textAlign = "center";
    for (const p of ch.land) {
      let e = 0, n = 0; for (const q of p.polygon) { e += q[0]; n += q[1]; }
      const [x, y] = w2s(e / p.polygon.length, n / p.polygon.length);
      ctx.fillText(p.name, x, y);
    }
    for (const a of ch.depth) {
      let e = 0, n = 0; for (const q of a.polygon) { e += q[0]; n += q[1]; }
      const [x, y] = w2s(e / a.polygon.length, n / a.polygon.length);
      ctx.fillStyle = "#41657c"; ctx.fillText(`${a.depth_m} m`, x, y);
    }
    ctx.textAlign = "left";
  }
  function riskImage(vid, layer) {
    const r = S.risk[vid];
    if (!r) return null;
    const hit = riskImages[vid];
    if (hit && hit.layer === layer) return hit;
    const raw = atob(r.layers[layer]);
    const off = document.createElement("canvas");
    off.width = r.nx; off.height = r.ny;
    const octx = off.getContext("2d");
    const img = octx.createImageData(r.nx, r.ny);
    let nonzero = 0;
    for (let j = 0; j < r.ny; j++) {
      const row = r.ny - 1 - j;            // row 0 on the wire is the southmost
      for (let i = 0; i < r.nx; i++) {
        const c = raw.charCodeAt(j * r.nx + i);
        if (c) nonzero++;
        img.data.set(LUT.subarray(c * 4, c * 4 + 4), (row * r.nx + i) * 4);
      }
    }
    octx.putImageData(img, 0, 0);
    return (riskImages[vid] = { layer, canvas: off, nonzero });
  }
  function drawRisk(vid, layer) {
    const r = S.risk[vid];
    if (!r || layer === "none") return null;
    const im = riskImage(vid, layer);
    const h = r.resolution_m / 2;
    const [x0, y0] = w2s(r.east_min_m - h, r.north_min_m + (r.ny - 1) * r.resolution_m + h);
    const [x1, y1] = w2s(r.east_min_m + (r.nx - 1) * r.resolution_m + h, r.north_min_m - h);
    ctx.imageSmoothingEnabled = view.scale * r.resolution_m < 12;
    ctx.drawImage(im.canvas, x0, y0, x1 - x0, y1 - y0);
    ctx.imageSmoothingEnabled = true;
    return { layer, nonzero: im.nonzero, max: r.max[layer], cells: r.nx * r.ny };
  }
  function line(pts, colour, width, dash) {
    if (!pts || pts.length < 2) return;
    poly(pts, false);
    ctx.strokeStyle = colour; ctx.lineWidth = width; ctx.setLineDash(dash || []); ctx.stroke(); ctx.setLineDash([]);
  }
  function drawPlan(vid, colour) {
    const d = S.plan[vid];
    const out = { planId: null, planPoints: 0, previousPoints: 0 };
    if (!d) return out;
    if (d.previous && $("show-previous").checked) {
      ctx.globalAlpha = 0.35; line(d.previous.smoothed, "#37474f", 2, [6, 4]); ctx.globalAlpha = 1;
      out.previousPoints = d.previous.smoothed.length;
    }
    const p = d.plan;
    if (!p || !$("show-plan").checked) return out;
    if ($("show-waypoints").checked && p.waypoints.length) {
      line(p.waypoints, "rgba(40,40,40,.55)", 1, [2, 3]);
      ctx.fillStyle = "#263238";
      for (const q of p.waypoints) { const [x, y] = w2s(q[0], q[1]); ctx.fillRect(x - 2.5, y - 2.5, 5, 5); }
    }
    // halo then path coloured by hazard along it
    line(p.smoothed, "rgba(255,255,255,.85)", 5.5);
    for (let i = 1; i < p.smoothed.length; i++) {
      const hz = p.hazard.length === p.smoothed.length ? Math.max(p.hazard[i], p.hazard[i - 1]) : 0;
      const f = hz > 1e-4 ? Math.min(1, (Math.log10(hz) + 4) / 4) : 0;
      ctx.strokeStyle = hz > 0.1 ? `rgb(${rampRGB(f).join(",")})` : colour;
      ctx.lineWidth = 3;
      const [x0, y0] = w2s(p.smoothed[i - 1][0], p.smoothed[i - 1][1]), [x1, y1] = w2s(p.smoothed[i][0], p.smoothed[i][1]);
      ctx.beginPath(); ctx.moveTo(x0, y0); ctx.lineTo(x1, y1); ctx.stroke();
    }
    const end = p.smoothed[p.smoothed.length - 1];
    if (end) {
      const [x, y] = w2s(end[0], end[1]);
      ctx.beginPath(); ctx.arc(x, y, 6, 0, 2 * Math.PI); ctx.strokeStyle = colour; ctx.lineWidth = 2; ctx.stroke();
      ctx.beginPath(); ctx.arc(x, y, 2, 0, 2 * Math.PI); ctx.fillStyle = colour; ctx.fill();
    }
    out.planId = p.plan_id; out.planPoints = p.smoothed.length;
    return out;
  }
  function hull(e, n, heading, length_m, beam_m, fill, stroke) {
    // scale up tiny hulls so a 2 m boat stays visible on a 1 km map
    const k = Math.max(1, 16 / Math.max(length_m * view.scale, 1e-6));
    const L = length_m * k, B = beam_m * k;
    const f = [Math.sin(heading), Math.cos(heading)], sb = [Math.cos(heading), -Math.sin(heading)];
    const loc = [[L / 2, 0], [L / 6, B / 2], [-L / 2, B / 2], [-L / 2, -B / 2], [L / 6, -B / 2]];
    poly(loc.map(([a, b]) => [e + a * f[0] + b * sb[0], n + a * f[1] + b * sb[1]]));
    ctx.fillStyle = fill; ctx.fill(); ctx.strokeStyle = stroke; ctx.lineWidth = 1.2; ctx.stroke();
  }
  function arrow(e0, n0, e1, n1, colour) {
    const [x0, y0] = w2s(e0, n0), [x1, y1] = w2s(e1, n1);
    const a = Math.atan2(y1 - y0, x1 - x0);
    ctx.strokeStyle = colour; ctx.fillStyle = colour; ctx.lineWidth = 1.8;
    ctx.beginPath(); ctx.moveTo(x0, y0); ctx.lineTo(x1, y1); ctx.stroke();
    ctx.beginPath(); ctx.moveTo(x1, y1);
    ctx.lineTo(x1 - 8 * Math.cos(a - 0.4), y1 - 8 * Math.sin(a - 0.4));
    ctx.lineTo(x1 - 8 * Math.cos(a + 0.4), y1 - 8 * Math.sin(a + 0.4));
    ctx.closePath(); ctx.fill();
  }
  let labelBoxes = [];               // screen boxes of labels drawn this frame, to avoid overlaps
  function placeLabel(x, y, h = 13) {
    for (let k = 0; k < 6 && labelBoxes.some(([bx, by]) => Math.abs(bx - x) < 120 && Math.abs(by - y) < h); k++) y += h;
    labelBoxes.push([x, y]);
    return y;
  }
  function drawTargets(v) {
    const ids = [];
    if (!$("show-targets").checked) return ids;
    for (const t of v.targets) {
      const pr = t.predicted;
      line(pr, "rgba(183,28,28,.7)", 1.5, [5, 4]);
      // tick every 10 s along the prediction
      const h = S.live.prediction_horizon_s;
      for (let s = 10; s < h; s += 10) {
        const [x, y] = w2s(t.east_m + t.ve_mps * s, t.north_m + t.vn_mps * s);
        ctx.fillStyle = "rgba(183,28,28,.6)"; ctx.fillRect(x - 1.5, y - 1.5, 3, 3);
      }
      if (t.cpa) {
        const c = t.cpa;
        line([[c.own_east_m, c.own_north_m], [c.east_m, c.north_m]], "#d81b60", 1.2, [2, 2]);
        const [x, y] = w2s(c.east_m, c.north_m);
        ctx.strokeStyle = "#d81b60"; ctx.lineWidth = 2;
        ctx.beginPath(); ctx.moveTo(x - 5, y - 5); ctx.lineTo(x + 5, y + 5); ctx.moveTo(x + 5, y - 5); ctx.lineTo(x - 5, y + 5); ctx.stroke();
        ctx.font = "10px system-ui, sans-serif"; ctx.fillStyle = "#880e4f";
        ctx.fillText(`CPA ${fmt(c.dcpa_m, 0)} m / ${fmt(c.tcpa_s, 0)} s`, x + 7, placeLabel(x + 7, y + 12, 12));
      }
      // velocity vector: where the target is in 30 s
      if (t.speed_mps > 0.05) arrow(t.east_m, t.north_m, t.east_m + 30 * t.ve_mps, t.north_m + 30 * t.vn_mps, "#b71c1c");
      hull(t.east_m, t.north_m, t.heading_rad, t.length_m || 8, t.beam_m || 3,
           t.kind === "ais" ? "#ef5350" : "#ffa726", "#5d1010");
      const [x, y0] = w2s(t.east_m, t.north_m);
      const y = placeLabel(x + 10, y0 - 8);
      ctx.font = "bold 11px system-ui, sans-serif"; ctx.fillStyle = "#3e0c0c";
      const label = (t.kind === "ais" ? "AIS " : "radar ") + t.id + (t.name ? ` ${t.name}` : "");
      ctx.lineWidth = 3; ctx.strokeStyle = "rgba(255,255,255,.8)"; ctx.strokeText(label, x + 10, y);
      ctx.fillText(label, x + 10, y);
      ids.push(t.id);
    }
    return ids;
  }
  function drawOwnship(vid, v, colour) {
    if ($("show-trail").checked && v.trail.length > 1) line(v.trail, colour + "aa", 2);
    const g = v.goal;
    if (g && g.waypoints.length) {
      g.waypoints.forEach((q, i) => {
        const [x, y] = w2s(q[0], q[1]);
        ctx.strokeStyle = "#1b5e20"; ctx.lineWidth = 2;
        ctx.beginPath(); ctx.arc(x, y, Math.max(5, (g.radius_m || 3) * view.scale), 0, 2 * Math.PI); ctx.stroke();
        ctx.fillStyle = "#1b5e20"; ctx.font = "bold 11px system-ui"; ctx.fillText(`WP${i + 1}`, x + 8, y + 4);
      });
    }
    const o = v.ownship;
    if (!o) return null;
    const dims = (S.chart && S.chart.chart && S.chart.chart.ownship) || { length_m: 2, beam_m: 1 };
    const ve = o.speed_mps * Math.sin(o.course_rad), vn = o.speed_mps * Math.cos(o.course_rad);
    if (o.speed_mps > 0.05) arrow(o.east_m, o.north_m, o.east_m + 30 * ve, o.north_m + 30 * vn, colour);
    hull(o.east_m, o.north_m, o.heading_rad, dims.length_m, dims.beam_m, colour, "#0b2545");
    const [x, y] = w2s(o.east_m, o.north_m);
    ctx.font = "bold 12px system-ui, sans-serif"; ctx.lineWidth = 3; ctx.strokeStyle = "rgba(255,255,255,.85)";
    ctx.strokeText(vid, x + 12, y + 14); ctx.fillStyle = "#0b2545"; ctx.fillText(vid, x + 12, y + 14);
    return [o.east_m, o.north_m, o.heading_rad];
  }
  function drawScenarioGoal() {
    const ch = S.chart && S.chart.chart;
    if (!ch || !ch.goal) return;
    const [x, y] = w2s(ch.goal.east_m, ch.goal.north_m);
    ctx.strokeStyle = "rgba(27,94,32,.6)"; ctx.setLineDash([3, 3]); ctx.lineWidth = 1.5;
    ctx.beginPath(); ctx.arc(x, y, Math.max(5, ch.goal.radius_m * view.scale), 0, 2 * Math.PI); ctx.stroke(); ctx.setLineDash([]);
  }
  function niceLength(m) {
    const p = Math.pow(10, Math.floor(Math.log10(m)));
    for (const k of [5, 2, 1]) if (k * p <= m) return k * p;
    return p;
  }
  function drawOverlay(layer, riskInfo) {
    const W = cssW, H = cssH;
    // scale bar (bottom left)
    const len = niceLength(140 / view.scale), px = len * view.scale;
    const x0 = 16, y0 = H - 22;
    ctx.fillStyle = "rgba(255,255,255,.8)"; ctx.fillRect(x0 - 8, y0 - 20, px + 16, 32);
    ctx.fillStyle = "#111"; ctx.fillRect(x0, y0, px / 2, 5); ctx.strokeStyle = "#111"; ctx.lineWidth = 1; ctx.strokeRect(x0, y0, px, 5);
    ctx.font = "11px system-ui, sans-serif"; ctx.textAlign = "center";
    ctx.fillText("0", x0, y0 - 4); ctx.fillText(len >= 1000 ? `${len / 1000} km` : `${len} m`, x0 + px, y0 - 4);
    ctx.textAlign = "left";
    // north arrow (top right); the map is always north-up
    const nx = W - 34, ny = 56;
    ctx.fillStyle = "rgba(255,255,255,.8)"; ctx.beginPath(); ctx.arc(nx, ny, 22, 0, 2 * Math.PI); ctx.fill();
    ctx.fillStyle = "#b71c1c"; ctx.beginPath(); ctx.moveTo(nx, ny - 17); ctx.lineTo(nx + 7, ny + 4); ctx.lineTo(nx, ny); ctx.closePath(); ctx.fill();
    ctx.fillStyle = "#333"; ctx.beginPath(); ctx.moveTo(nx, ny - 17); ctx.lineTo(nx - 7, ny + 4); ctx.lineTo(nx, ny); ctx.closePath(); ctx.fill();
    ctx.font = "bold 12px system-ui, sans-serif"; ctx.textAlign = "center"; ctx.fillText("N", nx, ny + 17); ctx.textAlign = "left";
    // legend (bottom right)
    if (layer !== "none") {
      const lw = 200, lh = 12, lx = W - lw - 24, ly = H - 34;
      ctx.fillStyle = "rgba(255,255,255,.85)"; ctx.fillRect(lx - 10, ly - 36, lw + 22, 64);
      const grad = ctx.createLinearGradient(lx, 0, lx + lw, 0);
      for (let i = 0; i <= 10; i++) { const c = rampRGB(i / 10); grad.addColorStop(i / 10, `rgb(${c.join(",")})`); }
      ctx.fillStyle = grad; ctx.fillRect(lx, ly, lw, lh); ctx.strokeStyle = "#555"; ctx.strokeRect(lx, ly, lw, lh);
      ctx.fillStyle = "#111"; ctx.font = "bold 11px system-ui, sans-serif";
      const title = { hazard: "hazard h (log scale)", p_collision: "P(collision) (log scale)", p_grounding: "P(grounding) (log scale)" }[layer];
      ctx.fillText(title, lx, ly - 20);
      ctx.font = "10px system-ui, sans-serif";
      ctx.fillText(riskInfo ? `max ${fmt(riskInfo.max, 3)}   transparent below 1e-4` : "no risk map received", lx, ly - 7);
      ctx.font = "10px system-ui, sans-serif"; ctx.textAlign = "center";
      ["1e-4", "1e-3", "0.01", "0.1", "1"].forEach((s, i) => { const x = lx + (i / 4) * lw; ctx.fillRect(x, ly + lh, 1, 3); ctx.fillText(s, x, ly + lh + 13); });
      ctx.textAlign = "left";
    }
  }

  function drawKey() {
    const ch = S.chart && S.chart.chart;
    const items = [
      ["hull", "#1565c0", "own ship, vector = 30 s ahead"], ["hull", "#ef5350", "AIS target"],
      ["hull", "#ffa726", "radar target"], ["dash", "#b71c1c", "target prediction (ticks 10 s)"],
      ["x", "#d81b60", "CPA (closest point of approach)"], ["line", "#1565c0", "plan (warm colours: hazard > 0.1)"],
      ["dash", "#90a4ae", "previous plan"], ["sq", "#263238", "planner waypoints"],
      ["fill", "#d9c9a3", "land"], ["fill", "#e7d9a8", "shallower than draught"], ["fill", "#d5e9d9", "depth area (charted m)"],
    ];
    const x0 = 10, y0 = 30, lh = 14;
    ctx.fillStyle = "rgba(255,255,255,.82)"; ctx.fillRect(x0 - 4, y0 - 12, KEY_W_PX, items.length * lh + (ch ? 22 : 8));
    ctx.font = "10.5px system-ui, sans-serif";
    items.forEach(([kind, col, text], i) => {
      const y = y0 + i * lh;
      ctx.fillStyle = col; ctx.strokeStyle = col; ctx.lineWidth = 2; ctx.setLineDash(kind === "dash" ? [4, 3] : []);
      if (kind === "hull") { ctx.beginPath(); ctx.moveTo(x0, y - 6); ctx.lineTo(x0 + 14, y - 3); ctx.lineTo(x0, y); ctx.closePath(); ctx.fill(); }
      else if (kind === "line" || kind === "dash") { ctx.beginPath(); ctx.moveTo(x0, y - 3); ctx.lineTo(x0 + 16, y - 3); ctx.stroke(); }
      else if (kind === "x") { ctx.beginPath(); ctx.moveTo(x0 + 3, y - 7); ctx.lineTo(x0 + 10, y); ctx.moveTo(x0 + 10, y - 7); ctx.lineTo(x0 + 3, y); ctx.stroke(); }
      else if (kind === "sq") ctx.fillRect(x0 + 5, y - 6, 5, 5);
      else { ctx.fillRect(x0, y - 8, 16, 9); ctx.strokeStyle = "#7d6a45"; ctx.lineWidth = 0.8; ctx.strokeRect(x0, y - 8, 16, 9); }
      ctx.setLineDash([]);
      ctx.fillStyle = "#1d2b38"; ctx.fillText(text, x0 + 22, y);
    });
    if (ch) {
      const d = S.chart.datum;
      ctx.fillStyle = "#455a64";
      ctx.fillText(`${ch.name}  datum ${d.lat_deg.toFixed(5)}°, ${d.lon_deg.toFixed(5)}°  ENU m`, x0, y0 + items.length * lh + 4);
    }
  }

  function render() {
    const r = canvas.getBoundingClientRect();
    // draw in CSS pixels on a device-pixel canvas: sharp on HiDPI screens
    const dpr = window.devicePixelRatio || 1;
    if (cssW !== Math.round(r.width) || cssH !== Math.round(r.height) || canvas.width !== Math.round(r.width * dpr)) {
      cssW = Math.round(r.width); cssH = Math.round(r.height);
      canvas.width = Math.round(cssW * dpr); canvas.height = Math.round(cssH * dpr);
      if (!view.userMoved) view.fitted = false;
    }
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    if (!view.fitted) fit();
    const layer = $("layer").value;
    labelBoxes = [];
    drawChart();
    const vids = S.live ? selectedVessels() : [];
    const drawn = { ownship: {}, targets: [], planId: null, planPoints: 0, previousPoints: 0, risk: null };
    const riskVid = vids.find((v) => S.risk[v]);
    if (riskVid) drawn.risk = drawRisk(riskVid, layer);
    drawLand();
    drawScenarioGoal();
    for (const vid of vids) {
      const v = S.live.vessels[vid];
      const pl = drawPlan(vid, colourOf(vid));
      if (pl.planId) { drawn.planId = pl.planId; drawn.planPoints += pl.planPoints; }
      drawn.previousPoints += pl.previousPoints;
      drawn.targets.push(...drawTargets(v));
      const o = drawOwnship(vid, v, colourOf(vid));
      if (o) drawn.ownship[vid] = o;
    }
    drawOverlay(layer, drawn.risk);
    if ($("show-key").checked) drawKey();
    dbg.drawn = drawn; dbg.layer = layer; dbg.selected = $("vessel").value; dbg.frames++;
    renderBanner(vids);
    renderPanel(vids);
  }

  function renderBanner(vids) {
    const el = $("banner");
    let best = null;
    const rank = { alarm: 4, offline: 3, warn: 2, info: 1 };
    for (const vid of vids) {
      const b = S.live.vessels[vid].banner;
      if (b && (!best || rank[b.level] > rank[best.level])) best = { ...b, text: (vids.length > 1 ? vid + ": " : "") + b.text };
    }
    if (!S.connected && S.events.live > 0) best = { level: "offline", text: "monitor connection lost - retrying" };
    dbg.banner = best;
    if (!best) { el.className = "hidden"; el.textContent = ""; return; }
    el.className = best.level; el.textContent = best.text;
  }

  function row(k, v, cls = "") { return `<tr><td class="k">${esc(k)}</td><td class="v ${cls}">${v}</td></tr>`; }
  function counters(obj) {
    const e = Object.entries(obj || {}).filter(([, n]) => n > 0);
    return e.length ? e.map(([k, n]) => `${esc(k)}&nbsp;${n}`).join(", ") : '<span class="muted">none</span>';
  }
  function renderPanel(vids) {
    const el = $("panel");
    if (!S.live || !vids.length) { el.innerHTML = '<p class="muted">waiting for data... (no vessel seen yet)</p>'; return; }
    if (vids.length > 1) {
      el.innerHTML = "<h2>vessels</h2>" + vids.map((vid) => {
        const v = S.live.vessels[vid], st = v.status;
        const state = !v.online && v.node_seen ? "offline" : (st ? st.state : "-");
        return `<div class="vcard"><b style="color:${colourOf(vid)}">${esc(vid)}</b> <span class="state ${state}">${state}</span>
          <table>${row("plan age", fmt(v.plan_age_s, 1, " s"))}${row("targets", v.targets.length)}
          ${row("replans", st ? st.replan_count : "-")}</table></div>`;
      }).join("") + '<p class="muted">choose a vessel above for details</p>';
      return;
    }
    const vid = vids[0], v = S.live.vessels[vid], st = v.status, p = S.plan[vid] && S.plan[vid].plan;
    const state = !v.online && v.node_seen ? "offline" : (st ? st.state : "unknown");
    let h = `<h2>node ${esc(vid)}</h2><table>`;
    h += row("state", `<span class="state ${state}">${esc(state)}</span>`);
    h += row("liveliness", v.online ? '<span class="good">online</span>' : (v.node_seen ? '<span class="bad">offline</span>' : '<span class="muted">not seen</span>'));
    if (st) {
      h += row("reason", esc(st.reason || "-"));
      h += row("uptime", fmt(st.uptime_s, 0, " s"));
      h += row("status age", fmt(st.age_s, 1, " s"));
    }
    h += row("node restarts seen", v.node_restarts);
    h += row("processes", esc(v.processes.join(", ") || "-"));
    h += "</table><h2>plan</h2><table>";
    h += row("plan", p ? esc(p.plan_id) : "none");
    h += row("plan age", fmt(v.plan_age_s, 1, " s"));
    const pc = v.plan_check;
    if (pc) h += row("safety check (here)", pc.valid ? `keeps every domain (${fmt(pc.min_margin_m, 1, " m")} to spare)`
                                                 : `${esc(pc.reason)}: ${esc(pc.detail)}`, pc.valid ? "good" : "bad");
    if (p) {
      h += row("α (length/risk)", fmt(p.alpha, 2)) + row("β", fmt(p.beta, 1));
      h += row("D length", fmt(p.length_m, 1, " m")) + row("B risk integral", fmt(p.risk_integral, 3, " m"));
      h += row("J cost", fmt(p.cost, 2));
      h += row("max hazard on path", fmt(p.hazard_max, 4), p.hazard_max > 0.3 ? "bad" : "");
      h += row("mean hazard", fmt(p.hazard_mean, 4));
      h += row("max P(col) / P(gr)", `${fmt(p.p_collision_max, 3)} / ${fmt(p.p_grounding_max, 3)}`);
      h += row("min clearance land", fmt(p.min_clearance_land_m, 1, " m"));
      h += row("min dist. target", fmt(p.min_distance_target_m, 1, " m"));
      if (p.speed_fraction !== undefined && p.speed_fraction !== null && p.speed_fraction < 1)
        h += row("timed at", `${fmt(p.speed_fraction * 100, 0, " %")} of cruise (slowed for traffic)`, "warn");
      h += row("planning time", fmt(p.planning_time_s * 1000, 0, " ms"));
      h += row("iterations", p.iterations) + row("trigger", esc(p.trigger)) + row("smoothing", esc(p.smoothing));
    }
    if (st) {
      h += row("replans", `${st.replan_count}`);
      h += row("by trigger", counters(st.replans));
      const pl = st.planner || {};
      h += row("planner runs / fails", `${pl.runs ?? "-"} / ${pl.failures ?? "-"}`);
      h += row("planner mean / max", `${fmt((pl.mean_time_s ?? NaN) * 1000, 0)} / ${fmt((pl.max_time_s ?? NaN) * 1000, 0)} ms`);
      if (pl.last_error) h += row("last error", esc(pl.last_error), "bad");
      if (pl.discarded) h += row("discarded", `${pl.discarded}` + (pl.last_discard ? ` (last: ${esc(pl.last_discard)})` : ""));
    }
    const vh = st && st.vehicle;
    if (vh && typeof vh === "object" && vh.link !== undefined) {
      // the commander's view of the autopilot (MAVLink): mode, mission, holds and joins
      h += "</table><h2>vehicle</h2><table>";
      h += row("link / mode", `${esc(vh.link ?? "-")} / ${esc(vh.mode ?? "-")}${vh.armed ? ", armed" : ""}`,
               vh.link === "up" ? "" : "bad");
      if (vh.mission_state) h += row("mission", `${esc(vh.mission_state)} item ${vh.mission_seq ?? "-"} of ${vh.mission_total ?? "-"}` +
                                     (vh.plan_id ? ` (${esc(vh.plan_id)})` : ""));
      if (vh.holding) h += row("holding", esc(vh.hold_reason || "yes"), "warn");
      if (vh.join_slow || vh.join_holds) h += row("joins slowed / held", `${vh.join_slow ?? 0} / ${vh.join_holds ?? 0}`, "warn");
      if (vh.last_join) h += row("last join", esc(vh.last_join), "warn");
      if (vh.last_error && vh.last_error !== vh.last_join) h += row("vehicle error", esc(vh.last_error), "bad");
    }
    h += "</table><h2>own ship</h2><table>";
    const o = v.ownship;
    if (o) {
      h += row("position E / N", `${fmt(o.east_m, 1)} / ${fmt(o.north_m, 1)} m`);
      h += row("heading / course", `${fmt(o.heading_rad * 180 / Math.PI, 0)}° / ${fmt(o.course_rad * 180 / Math.PI, 0)}°`);
      h += row("speed", fmt(o.speed_mps, 2, " m/s")) + row("state age", fmt(o.age_s, 1, " s"));
    } else h += row("state", '<span class="muted">none</span>');
    h += `</table><h2>targets (${v.targets.length})</h2>`;
    if (v.targets.length) {
      h += '<table class="grid"><tr class="head"><td>id</td><td>range</td><td>DCPA</td><td>TCPA</td><td>kn</td></tr>';
      for (const t of v.targets) {
        h += `<tr><td>${esc(t.id)}</td><td>${fmt(t.range_m, 0)}</td><td>${t.cpa ? fmt(t.cpa.dcpa_m, 0) : "-"}</td>` +
             `<td>${t.cpa ? fmt(t.cpa.tcpa_s, 0) : "-"}</td><td>${fmt(t.speed_mps * 1.943844, 1)}</td></tr>`;
      }
      h += "</table>";
    }
    h += "<h2>messages</h2><table>";
    if (st) {
      h += row("node received", counters(st.received));
      h += row("node rejected", counters(st.rejected), Object.values(st.rejected).some((n) => n > 0) ? "bad" : "");
      h += row("tracks ais / radar / fused", `${st.tracks.ais} / ${st.tracks.radar} / ${st.tracks.fused}`);
    }
    h += row("monitor rejected", counters(v.monitor_rejected));
    h += "</table>";
    el.innerHTML = h;
  }

  // ---------------------------------------------------------------- operator commands
  // Only when the server has an operator key (/api/session); every request carries the
  // session's CSRF token, and the server signs it for the node.
  const cmd = { enabled: false, token: null, picking: false, last: null, sent: 0 };
  dbg.commands = cmd;
  function commandVessel() {
    const ids = S.live ? Object.keys(S.live.vessels).sort() : [];
    return $("vessel").value || (ids.length === 1 ? ids[0] : null);
  }
  function showResult(text, ok) {
    const el = $("cmd-result");
    el.textContent = text; el.className = ok ? "good" : "bad";
  }
  async function sendCommand(body) {
    const vid = commandVessel();
    if (!vid) { showResult("choose a vessel first", false); return; }
    cmd.sent++;
    showResult(body.action + "...", true);
    try {
      const r = await fetch("/api/command", {
        method: "POST", headers: { "Content-Type": "application/json", "X-CSRF-Token": cmd.token },
        body: JSON.stringify({ ...body, vessel_id: vid }),
      });
      const d = await r.json();
      cmd.last = { status: r.status, ...d };
      if (r.ok) showResult(`${body.action} ${d.accepted ? "accepted" : "refused"}: ${d.reason}`, d.accepted);
      else showResult(`${body.action}: ${d.error}`, false);
    } catch (err) {
      cmd.last = { status: 0, error: String(err) };
      showResult(`${body.action}: ${err}`, false);
    }
  }
  function setPicking(on) {
    cmd.picking = on;
    $("cmd-goal").classList.toggle("armed", on);
    canvas.classList.toggle("picking", on);
    if (on) showResult("click the map where the boat should go", true);
  }
  async function initCommands() {
    try {
      const d = await (await fetch("/api/session")).json();
      if (!d.commands) return;
      cmd.enabled = true; cmd.token = d.csrf_token; cmd.keyId = d.key_id;
      $("commands").className = "";
      $("cmd-goal").addEventListener("click", () => setPicking(!cmd.picking));
      $("cmd-hold").addEventListener("click", () => sendCommand({ action: "hold" }));
      $("cmd-resume").addEventListener("click", () => sendCommand({ action: "resume" }));
    } catch (err) { errors.push("commands: " + err); }
  }
  function pickGoal(x, y) {
    setPicking(false);
    const datum = S.chart && S.chart.datum;
    if (!datum) { showResult("no map datum yet", false); return; }
    const [e, n] = s2w(x, y);
    sendCommand({ action: "goal", east_m: e, north_m: n, datum });
  }

  // ---------------------------------------------------------------- interaction
  let drag = null, downAt = null;
  canvas.addEventListener("mousedown", (e) => { drag = [e.offsetX, e.offsetY, view.cx, view.cy]; downAt = [e.offsetX, e.offsetY]; });
  window.addEventListener("mouseup", () => { drag = null; });
  canvas.addEventListener("click", (e) => {
    // a click, not the end of a drag, while "set goal" is armed
    const still = downAt && Math.abs(e.offsetX - downAt[0]) + Math.abs(e.offsetY - downAt[1]) < 5;
    if (cmd.picking && still) pickGoal(e.offsetX, e.offsetY);
  });
  canvas.addEventListener("mousemove", (e) => {
    const [we, wn] = s2w(e.offsetX, e.offsetY);
    $("cursor").textContent = `E ${we.toFixed(1)} m  N ${wn.toFixed(1)} m`;
    if (!drag) return;
    view.cx = drag[2] - (e.offsetX - drag[0]) / view.scale;
    view.cy = drag[3] + (e.offsetY - drag[1]) / view.scale;
    view.userMoved = true; dirty = true;
  });
  canvas.addEventListener("wheel", (e) => {
    e.preventDefault();
    const [we, wn] = s2w(e.offsetX, e.offsetY);
    view.scale *= Math.exp(-e.deltaY * 0.0015);
    view.scale = Math.min(Math.max(view.scale, 0.01), 200);
    const [we2, wn2] = s2w(e.offsetX, e.offsetY);
    view.cx += we - we2; view.cy += wn - wn2;
    view.userMoved = true; dirty = true;
  }, { passive: false });
  const refit = () => { view.userMoved = false; view.fitted = false; dirty = true; };
  canvas.addEventListener("dblclick", refit);
  $("fit").addEventListener("click", refit);
  for (const id of ["vessel", "layer", "show-key", "show-trail", "show-targets", "show-plan", "show-previous", "show-waypoints"]) {
    $(id).addEventListener("change", () => { if (id === "vessel" || id === "show-key") refit(); dirty = true; });
  }
  window.addEventListener("resize", () => { dirty = true; });

  function frame() {
    if (dirty) {
      dirty = false;
      try { render(); } catch (err) { errors.push("render: " + (err && err.stack || err)); }
    }
    requestAnimationFrame(frame);
  }
  // rAF pauses in background tabs; a timer keeps the debug state fresh there too
  setInterval(() => { if (dirty) { dirty = false; try { render(); } catch (err) { errors.push("render: " + err); } } }, 500);
  connect();
  initCommands();
  requestAnimationFrame(frame);
})();
