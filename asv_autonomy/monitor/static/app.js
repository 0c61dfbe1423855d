// asv-autonomy live monitor: draws the parts the server streams over SSE.
// Everything arrives in metres in one local ENU frame; the map is north-up.
// Headings are radians from north, clockwise.  No external assets.
"use strict";

(function () {
  const errors = [];
  window.__monitorErrors = errors;
  window.addEventListener("error", (e) => errors.push(String(e.message || e)));
  window.addEventListener("unhandledrejection", (e) => errors.push("unhandled rejection: " + String(e.reason)));

  const LINK_LOST_S = 3.5;          // no event for this long: the page says the link is lost (server: >= 1 Hz)
  const S = {                       // everything received, by part
    chart: null, live: null, status: {}, trail: {}, plan: {}, risk: {}, hello: null, link: null,
    events: { chart: 0, live: 0, status: 0, trail: 0, plan: 0, risk: 0, tick: 0 },
    connected: false, everConnected: false, liveAt: 0, lastEventAt: 0, linkLost: false, lostSince: null,
  };
  const store = (() => { try { return window.localStorage; } catch (e) { return null; } })();
  const pref = (k, d) => { try { const v = store && store.getItem("asv-monitor." + k); return v === null || v === undefined ? d : v; } catch (e) { return d; } };
  const setPref = (k, v) => { try { if (store) store.setItem("asv-monitor." + k, v); } catch (e) { /* private mode */ } };
  const ui = { units: pref("units", "kn"), follow: false, selected: null, sort: pref("sort", "danger"),
               sortDir: 1, acked: {}, sound: pref("sound", "0") === "1", listHidden: false };
  const view = { scale: 3, cx: 0, cy: 0, fitted: false, userMoved: false };  // px per metre, centre (m)
  const dbg = { connected: false, linkLost: false, events: S.events, frames: 0, vessels: [], selected: "",
                layer: "hazard", drawn: {}, banner: null, alarms: [], selectedTarget: null, follow: false,
                units: ui.units, errors, targetRows: [] };
  window.__monitorState = dbg;
  window.__monitorW2S = (e, n) => w2s(e, n);     // for tests: world metres -> canvas pixels
  window.__monitorENU2LL = (e, n) => enu2ll(e, n);
  window.__monitorTarget = (key) => { const hit = findTarget(key); return hit ? hit[1] : null; };

  const $ = (id) => document.getElementById(id);
  const canvas = $("map");
  const ctx = canvas.getContext("2d");
  const VESSEL_COLOURS = ["#1565c0", "#00897b", "#6a1b9a", "#ef6c00", "#2e7d32", "#ad1457"];
  const OWN_COLOURS = ["#0d1b2a", "#004d40", "#4a148c", "#bf360c", "#1b5e20", "#880e4f"];
  const TARGET_FILL = { alarm: "#e53935", warning: "#ffb300", none: "#7cb342" };
  const riskImages = {};            // vessel -> {layer, canvas, info}
  const KEY_W_PX = 214;
  let cssW = 0, cssH = 0;           // canvas size in CSS pixels (all drawing is in these)
  let dirty = true;                 // draw everything: chart, alert bar, panel
  let chartOnly = false;            // just the chart (ships dead-reckoned between pictures)
  let blinkOn = true;               // dangerous, unacknowledged targets blink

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
  // code c (1..255) on the log scale 1e-4..1: colour and opacity; the legend uses the same
  const codeFrac = (c) => (c - 1) / 254;
  const codeAlpha = (c) => 0.30 + 0.55 * codeFrac(c);
  const codeValue = (c) => (c > 0 ? Math.pow(10, -4 + codeFrac(c) * 4) : 0);
  const valueCode = (p) => (p >= 1e-4 ? Math.max(1, Math.min(255, 1 + Math.round(254 * (Math.log10(Math.min(p, 1)) + 4) / 4))) : 0);

  // ---------------------------------------------------------------- helpers
  const num = (x) => x !== null && x !== undefined && isFinite(x);
  const fmt = (x, d = 1, unit = "") => (num(x) ? x.toFixed(d) + unit : "-");
  const esc = (s) => String(s).replace(/[&<>"]/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;" }[c]));
  const deg = (r) => (num(r) ? ((r * 180 / Math.PI) % 360 + 360) % 360 : null);
  const fmtDeg = (d) => (num(d) ? String(Math.round(d) % 360).padStart(3, "0") + "°" : "-");
  function fmtSpeed(mps, withUnit = true) {
    if (!num(mps)) return "-";
    const v = ui.units === "kn" ? mps * 1.943844 : mps;
    return v.toFixed(1) + (withUnit ? (ui.units === "kn" ? " kn" : " m/s") : "");
  }
  function fmtMMSS(s) {
    if (!num(s)) return "-";
    const t = Math.max(0, Math.round(s));
    return `${Math.floor(t / 60)}:${String(t % 60).padStart(2, "0")}`;
  }
  function fmtUTC(t) {
    if (!num(t)) return "--:--:--";
    const d = new Date(t * 1000);
    return d.toISOString().slice(11, 19);
  }
  function fmtLat(lat) {
    if (!num(lat)) return "-";
    const a = Math.abs(lat), dd = Math.floor(a), mm = (a - dd) * 60;
    return `${String(dd).padStart(2, "0")}°${mm.toFixed(3).padStart(6, "0")}′${lat >= 0 ? "N" : "S"}`;
  }
  function fmtLon(lon) {
    if (!num(lon)) return "-";
    const a = Math.abs(lon), dd = Math.floor(a), mm = (a - dd) * 60;
    return `${String(dd).padStart(3, "0")}°${mm.toFixed(3).padStart(6, "0")}′${lon >= 0 ? "E" : "W"}`;
  }
  // local ENU metres -> WGS84: the datum's azimuthal equidistant frame (geo.py) inverted on the
  // sphere, with east and north scaled by the ellipsoid's radii of curvature at the datum: within
  // a millimetre of the server's at 1 km, 2 cm at 5 km
  function enu2ll(e, n) {
    const d = S.chart && S.chart.datum;
    if (!d) return null;
    const a = 6378137.0, f = 1 / 298.257223563, e2 = f * (2 - f);
    const p0 = d.lat_deg * Math.PI / 180, l0 = d.lon_deg * Math.PI / 180;
    const s2 = Math.sin(p0) ** 2;
    const M = a * (1 - e2) / Math.pow(1 - e2 * s2, 1.5), N = a / Math.sqrt(1 - e2 * s2);
    const x = e / N, y = n / M, c = Math.hypot(x, y);
    if (c < 1e-15) return [d.lat_deg, d.lon_deg];
    const lat = Math.asin(Math.cos(c) * Math.sin(p0) + y * Math.sin(c) * Math.cos(p0) / c);
    const lon = l0 + Math.atan2(x * Math.sin(c), c * Math.cos(p0) * Math.cos(c) - y * Math.sin(p0) * Math.sin(c));
    return [lat * 180 / Math.PI, lon * 180 / Math.PI];
  }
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
  function ownColourOf(vid) {
    const ids = S.live ? Object.keys(S.live.vessels).sort() : [];
    return OWN_COLOURS[Math.max(0, ids.indexOf(vid)) % OWN_COLOURS.length];
  }

  // ---------------------------------------------------------------- the data's clock
  // Ages count up in the page between events, at the data's rate (a demo at --speedup 2: 2 s a second)
  function sinceLive() { return S.liveAt ? (performance.now() - S.liveAt) / 1000 : 0; }
  function dataRate() { const c = S.live && S.live.clock; return c ? (c.rate || 1) * (c.monitor_rate || 1) : 1; }
  function dataNow() { const c = S.live && S.live.clock; return c ? c.data_utc_s + sinceLive() * dataRate() : null; }
  function age(a) { return num(a) ? a + sinceLive() * dataRate() : null; }

  // ---------------------------------------------------------------- data in
  function heard() {
    S.lastEventAt = performance.now();
    if (S.linkLost) { S.linkLost = false; S.lostSince = null; setConn(); }
  }
  function connect() {
    const link = new URLSearchParams(location.search).get("link");
    const es = new EventSource("/events" + (link ? "?link=" + encodeURIComponent(link) : ""));
    es.onopen = () => { S.connected = true; S.everConnected = true; heard(); setConn(); };
    es.onerror = () => { S.connected = false; linkCheck(true); setConn(); dirty = true; };
    const on = (name, fn) => es.addEventListener(name, (ev) => {
      heard();
      try { fn(JSON.parse(ev.data)); } catch (err) { errors.push(`${name}: ${err}`); }
      S.events[name] = (S.events[name] || 0) + 1; dirty = true;
    });
    on("hello", (d) => { S.hello = d; });
    on("tick", (d) => { S.link = d.link; });
    on("chart", (d) => {
      const moved = !S.chart || JSON.stringify(S.chart.datum) !== JSON.stringify(d.datum);
      S.chart = d;
      if (moved) { S.plan = {}; S.trail = {}; for (const k in riskImages) delete riskImages[k]; }
      view.fitted = view.userMoved;
    });
    on("live", (d) => { S.live = d; S.liveAt = performance.now(); updateVesselList(); });
    on("status", (d) => { S.status[d.vessel_id] = d; });
    on("trail", (d) => {
      const t = d.reset ? [] : (S.trail[d.vessel_id] || []);
      for (const p of d.points) t.push(p);
      if (t.length > 6000) t.splice(0, t.length - 6000);
      S.trail[d.vessel_id] = t;
    });
    on("plan", (d) => {
      const cur = S.plan[d.vessel_id];
      let previous = null;
      if (d.previous !== undefined) previous = d.previous;
      else if (cur && cur.plan && cur.plan.plan_id === d.previous_plan_id) previous = { plan_id: cur.plan.plan_id, smoothed: cur.plan.smoothed };
      S.plan[d.vessel_id] = { plan: d.plan, previous };
    });
    on("risk", (d) => { S.risk[d.vessel_id] = d.risk; delete riskImages[d.vessel_id]; });
  }
  function linkCheck(error) {
    const quiet = S.lastEventAt ? (performance.now() - S.lastEventAt) / 1000 : 0;
    const lost = S.everConnected && (error || !S.connected || quiet > LINK_LOST_S);
    if (lost && !S.linkLost) { S.linkLost = true; S.lostSince = dataNow(); dirty = true; }
    dbg.linkLost = S.linkLost; dbg.connected = S.connected && !S.linkLost;
  }
  function setConn() {
    const c = $("conn");
    if (S.linkLost || !S.connected) {
      c.textContent = S.everConnected ? "LINK LOST - retrying" : "connecting...";
      c.className = "conn off";
    } else {
      const l = S.link;
      c.textContent = "live" + (l ? ` ${(l.Bps / 1000).toFixed(1)} kB/s` + (l.profile !== "default" ? ` ${l.profile}` : "") : "");
      c.className = "conn on";
    }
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

  // ---------------------------------------------------------------- alarms: the server's, and the page's own
  function allAlarms(vids) {
    const out = [];
    if (S.linkLost && S.everConnected) {
      out.push({ id: "monitor_link", level: "alarm", since_utc_s: S.lostSince, vessel: null,
                 text: `MONITOR LINK LOST: nothing heard for ${fmt((performance.now() - S.lastEventAt) / 1000, 0)} s; what is shown is old` });
    }
    if (S.live) for (const vid of vids) {
      for (const a of S.live.vessels[vid].alarms || []) out.push({ ...a, vessel: vid });
    }
    const rank = { alarm: 0, warning: 1, caution: 2 };
    out.forEach((a) => { a.acked = !!ui.acked[ackKey(a)]; });
    out.sort((a, b) => rank[a.level] - rank[b.level] || (a.acked - b.acked));
    return out;
  }
  const ackKey = (a) => `${a.vessel || ""}|${a.id}|${a.since_utc_s}`;
  function acknowledge(list) {
    for (const a of list) ui.acked[ackKey(a)] = true;
    dirty = true;
  }
  function renderAlertBar(alarms, multi) {
    const bar = $("alertbar");
    const shown = alarms.filter((a) => a.level !== "caution");
    const top = shown[0] || null;
    dbg.alarms = alarms.map((a) => ({ id: a.id, level: a.level, text: a.text, acked: a.acked, vessel: a.vessel }));
    dbg.banner = top ? { id: top.id, level: top.level, text: top.text, acked: top.acked } : null;
    // the bar keeps its place when quiet: nothing on the page moves under the operator's pointer
    // when an alarm comes up (a HOLD raises one just as "resume" is clicked)
    if (!top) {
      bar.className = "quiet";
      $("alert-text").textContent = alarms.length ? "no alarms or warnings (cautions in the list)" : "no alarms";
      $("alert-more").textContent = "";
      $("ack").classList.add("hidden");
      return;
    }
    const unacked = shown.filter((a) => !a.acked);
    bar.className = top.level + (unacked.length ? " unacked" : "");
    $("alert-text").textContent = (multi && top.vessel ? top.vessel + ": " : "") + top.text;
    $("alert-more").textContent = [num(top.since_utc_s) ? fmtUTC(top.since_utc_s) : "",
                                   shown.length > 1 ? `+${shown.length - 1} more` : ""].filter((x) => x).join("  ");
    $("ack").classList.toggle("hidden", !unacked.length);
  }
  // an optional sound while an alarm is unacknowledged (needs a click on the page first: browsers)
  let audio = null, lastBeep = 0;
  function beep() {
    if (!ui.sound) return;
    const now = performance.now();
    if (now - lastBeep < 2000) return;
    lastBeep = now;
    try {
      audio = audio || new (window.AudioContext || window.webkitAudioContext)();
      for (const t0 of [0, 0.25]) {
        const o = audio.createOscillator(), g = audio.createGain();
        o.frequency.value = 880; g.gain.value = 0.15;
        o.connect(g); g.connect(audio.destination);
        o.start(audio.currentTime + t0); o.stop(audio.currentTime + t0 + 0.15);
      }
    } catch (err) { /* no audio here */ }
  }

  // ---------------------------------------------------------------- view fitting
  function extent() {
    const ch = S.chart && S.chart.chart;
    if (ch) { const b = ch.bounds; return [b.east_min_m, b.east_max_m, b.north_min_m, b.north_max_m]; }
    let e0 = Infinity, e1 = -Infinity, n0 = Infinity, n1 = -Infinity;
    const add = (e, n) => { if (!num(e) || !num(n)) return; e0 = Math.min(e0, e); e1 = Math.max(e1, e); n0 = Math.min(n0, n); n1 = Math.max(n1, n); };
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
    const keyW = $("show-key").checked && cssW > 760 ? KEY_W_PX + 16 : 0;
    view.scale = 0.92 * Math.min((cssW - keyW) / Math.max(ex[1] - ex[0], 1), cssH / Math.max(ex[3] - ex[2], 1));
    view.cx = (ex[0] + ex[1]) / 2 - keyW / 2 / view.scale; view.cy = (ex[2] + ex[3]) / 2;
    view.fitted = true;
    return true;
  }
  function centreOn(e, n) { view.cx = e; view.cy = n; view.fitted = true; view.userMoved = true; dirty = true; }

  // ---------------------------------------------------------------- drawing primitives
  function poly(pts, close = true) {
    ctx.beginPath();
    pts.forEach((p, i) => { const [x, y] = w2s(p[0], p[1]); if (i) ctx.lineTo(x, y); else ctx.moveTo(x, y); });
    if (close) ctx.closePath();
  }
  function line(pts, colour, width, dash = []) {
    if (!pts || pts.length < 2) return;
    poly(pts, false);
    ctx.setLineDash(dash); ctx.strokeStyle = colour; ctx.lineWidth = width; ctx.stroke(); ctx.setLineDash([]);
  }
  function hullPts(e, n, heading, length_m, beam_m) {
    const f = [Math.sin(heading), Math.cos(heading)], sb = [Math.cos(heading), -Math.sin(heading)];
    const L = length_m, B = beam_m;
    const loc = [[L / 2, 0], [L / 6, B / 2], [-L / 2, B / 2], [-L / 2, -B / 2], [L / 6, -B / 2]];
    return loc.map(([a, b]) => [e + a * f[0] + b * sb[0], n + a * f[1] + b * sb[1]]);
  }
  function arrowHead(x1, y1, a, colour, size = 8) {
    ctx.fillStyle = colour;
    ctx.beginPath(); ctx.moveTo(x1, y1);
    ctx.lineTo(x1 - size * Math.cos(a - 0.4), y1 - size * Math.sin(a - 0.4));
    ctx.lineTo(x1 - size * Math.cos(a + 0.4), y1 - size * Math.sin(a + 0.4));
    ctx.closePath(); ctx.fill();
  }
  // a course-and-speed vector with a tick every minute (every 10 s when shorter than 2 minutes)
  function vector(e, n, ve, vn, seconds, colour, width, dash = []) {
    const [x0, y0] = w2s(e, n), [x1, y1] = w2s(e + ve * seconds, n + vn * seconds);
    if (Math.hypot(x1 - x0, y1 - y0) < 4) return;
    ctx.strokeStyle = colour; ctx.lineWidth = width; ctx.setLineDash(dash);
    ctx.beginPath(); ctx.moveTo(x0, y0); ctx.lineTo(x1, y1); ctx.stroke(); ctx.setLineDash([]);
    const tick = seconds > 120 ? 60 : 10;
    ctx.fillStyle = colour;
    for (let s = tick; s < seconds - 1e-6; s += tick) {
      const [x, y] = w2s(e + ve * s, n + vn * s);
      ctx.fillRect(x - 1.5, y - 1.5, 3, 3);
    }
    arrowHead(x1, y1, Math.atan2(y1 - y0, x1 - x0), colour, 7);
  }

  // ---------------------------------------------------------------- label placement
  // Every label is placed so it overlaps no other label, no vessel symbol and the own ship:
  // candidate spots around its anchor, nearest first; a label with no free spot is left out
  // (the target list has it).
  let boxes = [];                   // {x0,y0,x1,y1,kind}
  const overlaps = (a, b) => a.x0 < b.x1 && b.x0 < a.x1 && a.y0 < b.y1 && b.y0 < a.y1;
  function reserve(x, y, r, kind) { const b = { x0: x - r, y0: y - r, x1: x + r, y1: y + r, kind }; boxes.push(b); return b; }
  function placeLabel(ax, ay, lines, opts = {}) {
    const fontPx = opts.font || 11, lh = fontPx + 2;
    ctx.font = `${opts.bold ? "bold " : ""}${fontPx}px system-ui, sans-serif`;
    const w = Math.max(...lines.map((s) => ctx.measureText(s).width)) + 6, h = lines.length * lh + 2;
    const gap = opts.gap || 10;
    const spots = [[gap, -h / 2], [gap, -h - 2], [gap, 2], [-w / 2, -h - gap], [-w / 2, gap],
                   [-w - gap, -h / 2], [-w - gap, -h - 2], [-w - gap, 2]];
    for (const ring of [1, 2.4, 4]) {
      for (const [dx, dy] of spots) {
        const ox = dx >= 0 ? dx * ring : dx - (ring - 1) * gap, oy = dy >= 0 ? dy + (ring - 1) * gap : dy - (ring - 1) * gap;
        const b = { x0: ax + ox, y0: ay + oy, x1: ax + ox + w, y1: ay + oy + h, kind: "label" };
        if (b.x0 < 2 || b.y0 < 2 || b.x1 > cssW - 2 || b.y1 > cssH - 2) continue;
        if (boxes.some((o) => overlaps(o, b))) continue;
        boxes.push(b);
        if (ring > 1) {      // a leader line back to its vessel
          ctx.strokeStyle = "rgba(20,30,40,.55)"; ctx.lineWidth = 1;
          ctx.beginPath(); ctx.moveTo(ax, ay); ctx.lineTo(Math.max(b.x0, Math.min(ax, b.x1)), Math.max(b.y0, Math.min(ay, b.y1))); ctx.stroke();
        }
        ctx.fillStyle = opts.bg || "rgba(255,255,255,.86)"; ctx.fillRect(b.x0, b.y0, w, h);
        ctx.fillStyle = opts.colour || "#1a1a1a"; ctx.textAlign = "left";
        lines.forEach((s, i) => ctx.fillText(s, b.x0 + 3, b.y0 + (i + 1) * lh - 2));
        return b;
      }
    }
    return null;
  }

  // ---------------------------------------------------------------- chart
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
    ctx.font = "11px system-ui, sans-serif";
    if (ch.labels === false) {       // a chart from ENC / coastline files: say which, not area names
      ctx.fillStyle = "#41657c"; ctx.textAlign = "left";
      (ch.sources || []).forEach((s, i) => ctx.fillText(s, 8, cssH - 60 - 14 * i));
      return;
    }
    ctx.fillStyle = "#5d4d2e"; ctx.textAlign = "center";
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

  // ---------------------------------------------------------------- risk layer
  // Codes: 0 = below 1e-4; 1..255 log10 scale to 1.  The most common code, when it covers most
  // of the map, is the map's background level (e.g. the network's floor over open water): it is
  // drawn transparent too, and the legend says so.  The legend shows the levels that occur, in the
  // colours and opacity the map uses.
  function decode(b64) { const raw = atob(b64), a = new Uint8Array(raw.length); for (let i = 0; i < raw.length; i++) a[i] = raw.charCodeAt(i); return a; }
  function riskImage(vid, layer) {
    const r = S.risk[vid];
    if (!r) return null;
    const hit = riskImages[vid];
    if (hit && hit.layer === layer) return hit;
    let codes;
    if (layer === "hazard") {
      if (r.layers.hazard) codes = decode(r.layers.hazard);
      else {
        const pc = decode(r.layers.p_collision), pg = decode(r.layers.p_grounding);
        codes = new Uint8Array(pc.length);
        for (let i = 0; i < pc.length; i++) codes[i] = valueCode(codeValue(pc[i]) + codeValue(pg[i]));
      }
    } else codes = decode(r.layers[layer]);
    const hist = new Uint32Array(256);
    for (const c of codes) hist[c]++;
    let mode = 0; for (let c = 1; c < 256; c++) if (hist[c] > hist[mode]) mode = c;
    const bg = hist[mode] > 0.4 * codes.length ? mode : 0;
    const off = document.createElement("canvas");
    off.width = r.nx; off.height = r.ny;
    const octx = off.getContext("2d");
    const img = octx.createImageData(r.nx, r.ny);
    let nonzero = 0;
    for (let j = 0; j < r.ny; j++) {          // row 0 is the southmost: flip into image rows
      for (let i = 0; i < r.nx; i++) {
        const c = codes[j * r.nx + i];
        if (c === 0 || c <= bg) continue;
        const rgb = rampRGB(codeFrac(c)), k = ((r.ny - 1 - j) * r.nx + i) * 4;
        img.data[k] = rgb[0]; img.data[k + 1] = rgb[1]; img.data[k + 2] = rgb[2]; img.data[k + 3] = Math.round(255 * codeAlpha(c));
        nonzero++;
      }
    }
    octx.putImageData(img, 0, 0);
    const levels = [];
    for (let c = 255; c > bg; c--) if (hist[c]) levels.push([c, hist[c] / codes.length]);
    let maxCode = 0; for (let c = 255; c > 0; c--) if (hist[c]) { maxCode = c; break; }
    const info = { layer, nonzero, background: bg, backgroundShare: bg ? hist[bg] / codes.length : hist[0] / codes.length,
                   levels, max: codeValue(maxCode), cells: codes.length, level: r.level || 0, res: r.resolution_m };
    riskImages[vid] = { layer, canvas: off, info };
    return riskImages[vid];
  }
  function drawRisk(vid, layer) {
    if (layer === "none") return null;
    const im = riskImage(vid, layer);
    if (!im) return null;
    const r = S.risk[vid], h = r.resolution_m / 2;
    const [x0, y0] = w2s(r.east_min_m - h, r.north_min_m + (r.ny - 1) * r.resolution_m + h);
    const [x1, y1] = w2s(r.east_min_m + (r.nx - 1) * r.resolution_m + h, r.north_min_m - h);
    ctx.imageSmoothingEnabled = false;
    ctx.drawImage(im.canvas, x0, y0, x1 - x0, y1 - y0);
    ctx.imageSmoothingEnabled = true;
    return { ...im.info, levels: im.info.levels.length };
  }

  // ---------------------------------------------------------------- plan, targets, own ship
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
    if ($("show-waypoints").checked && p.waypoints && p.waypoints.length) {
      line(p.waypoints, "rgba(40,40,40,.45)", 1, [2, 3]);
      ctx.fillStyle = "#263238";
      for (const q of p.waypoints) { const [x, y] = w2s(q[0], q[1]); ctx.fillRect(x - 2, y - 2, 4, 4); }
    }
    line(p.smoothed, "rgba(255,255,255,.8)", 5);
    const hzOk = p.hazard && p.hazard.length === p.smoothed.length;
    for (let i = 1; i < p.smoothed.length; i++) {
      const hz = hzOk ? p.hazard[i - 1] : 0;
      ctx.strokeStyle = hz > 0.1 ? `rgb(${rampRGB(codeFrac(valueCode(hz))).join(",")})` : colour;
      ctx.lineWidth = 2.5;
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
  function drawScheduled(v, colour) {
    const s = v.scheduled;
    if (!s || !v.ownship || !(s.off_m > 2)) return;
    const [x, y] = w2s(s.east_m, s.north_m), [ox, oy] = w2s(v.ownship.east_m, v.ownship.north_m);
    ctx.setLineDash([2, 3]); ctx.strokeStyle = colour; ctx.lineWidth = 1;
    ctx.beginPath(); ctx.moveTo(ox, oy); ctx.lineTo(x, y); ctx.stroke(); ctx.setLineDash([]);
    ctx.beginPath(); ctx.moveTo(x, y - 6); ctx.lineTo(x + 6, y); ctx.lineTo(x, y + 6); ctx.lineTo(x - 6, y); ctx.closePath();
    ctx.fillStyle = "rgba(255,255,255,.85)"; ctx.fill(); ctx.strokeStyle = colour; ctx.lineWidth = 1.5; ctx.stroke();
  }
  function targetName(t) { return t.name || (t.mmsi !== null && t.mmsi !== undefined ? String(t.mmsi) : `radar ${t.radar_id || t.id}`); }
  function drawTargetSymbols(v, vecS, drawn) {
    if (!$("show-targets").checked) return;
    for (const t of v.targets) {
      const col = t.danger === "alarm" ? "#c62828" : (t.danger === "warning" ? "#ef8f00" : "#33691e");
      vector(t.east_m, t.north_m, t.ve_mps, t.vn_mps, vecS, col, 1.6, [5, 3]);
      const c = t.cpa;
      const selected = ui.selected === t.key;
      if (c && (t.danger || selected)) {
        line([[c.own_east_m, c.own_north_m], [c.east_m, c.north_m]], "#d81b60", 1.2, [2, 2]);
        const [x, y] = w2s(c.east_m, c.north_m);
        ctx.strokeStyle = "#d81b60"; ctx.lineWidth = 2;
        ctx.beginPath(); ctx.moveTo(x - 5, y - 5); ctx.lineTo(x + 5, y + 5); ctx.moveTo(x + 5, y - 5); ctx.lineTo(x - 5, y + 5); ctx.stroke();
      } else if (c) {
        const [x, y] = w2s(c.east_m, c.north_m);
        ctx.strokeStyle = "rgba(136,14,79,.5)"; ctx.lineWidth = 1.2;
        ctx.beginPath(); ctx.moveTo(x - 3, y - 3); ctx.lineTo(x + 3, y + 3); ctx.moveTo(x + 3, y - 3); ctx.lineTo(x - 3, y + 3); ctx.stroke();
      }
    }
    for (const t of v.targets) {
      const acked = !t.danger || !!ui.acked[`${v.vessel_id}|cpa:${t.key}|${(v.alarms.find((a) => a.id === "cpa:" + t.key) || {}).since_utc_s}`];
      const fill = TARGET_FILL[t.danger || "none"];
      const [x, y] = w2s(t.east_m, t.north_m);
      const L = t.length_m || 10, B = t.beam_m || 3;
      ctx.lineWidth = t.danger === "alarm" && !acked && !blinkOn ? 3.5 : 1.3;
      ctx.strokeStyle = t.danger === "alarm" ? "#5d0000" : "#1b2a10";
      if (t.kind === "radar") {                 // radar-only: a circle (ARPA)
        ctx.beginPath(); ctx.arc(x, y, 6.5, 0, 2 * Math.PI); ctx.fillStyle = fill; ctx.fill(); ctx.stroke();
      } else if (L * view.scale >= 16) {         // big enough: the hull to scale
        poly(hullPts(t.east_m, t.north_m, t.heading_rad, L, B)); ctx.fillStyle = fill; ctx.fill(); ctx.stroke();
      } else {                                  // AIS: a triangle along its heading
        const h = t.heading_rad, f = [Math.sin(h), -Math.cos(h)], s = [Math.cos(h), Math.sin(h)];
        ctx.beginPath();
        ctx.moveTo(x + 11 * f[0], y + 11 * f[1]);
        ctx.lineTo(x - 6 * f[0] + 6 * s[0], y - 6 * f[1] + 6 * s[1]);
        ctx.lineTo(x - 6 * f[0] - 6 * s[0], y - 6 * f[1] - 6 * s[1]);
        ctx.closePath(); ctx.fillStyle = fill; ctx.fill(); ctx.stroke();
      }
      reserve(x, y, 10, "target");
      if (dbg.drawn.targetXY) dbg.drawn.targetXY[t.key] = [x, y];
      if (ui.selected === t.key) {              // ECDIS selection: four corners
        const r = 15; ctx.strokeStyle = "#000"; ctx.lineWidth = 2;
        for (const [sx, sy] of [[-1, -1], [1, -1], [1, 1], [-1, 1]]) {
          ctx.beginPath(); ctx.moveTo(x + sx * r, y + sy * (r - 6)); ctx.lineTo(x + sx * r, y + sy * r); ctx.lineTo(x + sx * (r - 6), y + sy * r); ctx.stroke();
        }
      }
      drawn.push(t.key);
    }
  }
  function drawTargetLabels(v) {
    if (!$("show-targets").checked) return;
    // dangerous and selected targets first: they get the best spots
    const order = [...v.targets].sort((a, b) => (b.key === ui.selected) - (a.key === ui.selected) ||
      ({ alarm: 0, warning: 1 }[a.danger] ?? 2) - ({ alarm: 0, warning: 1 }[b.danger] ?? 2));
    for (const t of order) {
      const [x, y] = w2s(t.east_m, t.north_m);
      const lines = [targetName(t)];
      if (t.cpa && (t.danger || t.key === ui.selected)) lines.push(`CPA ${fmt(t.cpa.dcpa_m, 0)} m ${fmtMMSS(t.cpa.tcpa_s)}`);
      const b = placeLabel(x, y, lines, { bold: !!t.danger, colour: t.danger === "alarm" ? "#8b0000" : "#1a1a1a" });
      if (b) dbg.drawn.labels.push({ key: t.key, x0: b.x0, y0: b.y0, x1: b.x1, y1: b.y1 });
    }
  }
  function drawTrailAndGoal(vid, v, colour) {
    const tr = S.trail[vid];
    if ($("show-trail").checked && tr && tr.length > 1) line(tr, colour + "99", 2);
    const g = v.goal;
    if (g && g.waypoints.length) {
      g.waypoints.forEach((q, i) => {
        const [x, y] = w2s(q[0], q[1]);
        ctx.strokeStyle = "#1b5e20"; ctx.lineWidth = 2;
        ctx.beginPath(); ctx.arc(x, y, Math.max(5, (g.radius_m || 3) * view.scale), 0, 2 * Math.PI); ctx.stroke();
        ctx.fillStyle = "#1b5e20"; ctx.font = "bold 11px system-ui"; ctx.fillText(`WP${i + 1}`, x + 8, y + 4);
      });
    }
  }
  function drawOwnship(vid, v, vecS) {
    const o = v.ownship;
    if (!o) return null;
    const dims = (S.chart && S.chart.chart && S.chart.chart.ownship) || { length_m: 2, beam_m: 1 };
    const colour = ownColourOf(vid);
    const ve = o.speed_mps * Math.sin(o.course_rad), vn = o.speed_mps * Math.cos(o.course_rad);
    const stale = num(o.age_s) && age(o.age_s) > ((S.chart && S.chart.limits && S.chart.limits.own_stale_s) || 3);
    // white halo under everything of the own ship: it stays readable over its plan and the risk map
    vector(o.east_m, o.north_m, ve, vn, vecS, "rgba(255,255,255,.9)", 4.5);
    vector(o.east_m, o.north_m, ve, vn, vecS, colour, 2);
    const [x, y] = w2s(o.east_m, o.north_m);
    // heading line
    const hx = x + 34 * Math.sin(o.heading_rad), hy = y - 34 * Math.cos(o.heading_rad);
    ctx.strokeStyle = "rgba(255,255,255,.9)"; ctx.lineWidth = 4; ctx.beginPath(); ctx.moveTo(x, y); ctx.lineTo(hx, hy); ctx.stroke();
    ctx.strokeStyle = colour; ctx.lineWidth = 1.5; ctx.beginPath(); ctx.moveTo(x, y); ctx.lineTo(hx, hy); ctx.stroke();
    if (dims.length_m * view.scale >= 14) {
      poly(hullPts(o.east_m, o.north_m, o.heading_rad, dims.length_m, dims.beam_m));
      ctx.fillStyle = stale ? "#9e9e9e" : colour; ctx.fill(); ctx.strokeStyle = "#fff"; ctx.lineWidth = 2; ctx.stroke();
    } else {                                   // ECDIS own ship: two circles
      ctx.lineWidth = 4; ctx.strokeStyle = "rgba(255,255,255,.9)";
      ctx.beginPath(); ctx.arc(x, y, 9, 0, 2 * Math.PI); ctx.stroke();
      ctx.lineWidth = 2; ctx.strokeStyle = stale ? "#9e9e9e" : colour;
      ctx.beginPath(); ctx.arc(x, y, 9, 0, 2 * Math.PI); ctx.stroke();
      ctx.beginPath(); ctx.arc(x, y, 4.5, 0, 2 * Math.PI); ctx.fillStyle = stale ? "#9e9e9e" : colour; ctx.fill();
    }
    reserve(x, y, 14, "own");
    return [o.east_m, o.north_m, o.heading_rad];
  }
  function drawScenarioGoal() {
    const ch = S.chart && S.chart.chart;
    if (!ch || !ch.goal) return;
    const [x, y] = w2s(ch.goal.east_m, ch.goal.north_m);
    ctx.strokeStyle = "rgba(27,94,32,.6)"; ctx.setLineDash([3, 3]); ctx.lineWidth = 1.5;
    ctx.beginPath(); ctx.arc(x, y, Math.max(5, ch.goal.radius_m * view.scale), 0, 2 * Math.PI); ctx.stroke(); ctx.setLineDash([]);
  }
  function drawPicks() {
    if (!cmd.points.length) return;
    const pts = cmd.points;
    if (pts.length > 1) line(pts, "#2e7d32", 2, [6, 3]);
    pts.forEach((q, i) => {
      const [x, y] = w2s(q[0], q[1]);
      ctx.beginPath(); ctx.arc(x, y, 7, 0, 2 * Math.PI); ctx.fillStyle = "rgba(255,255,255,.9)"; ctx.fill();
      ctx.strokeStyle = "#2e7d32"; ctx.lineWidth = 2; ctx.stroke();
      ctx.fillStyle = "#1b5e20"; ctx.font = "bold 10px system-ui"; ctx.textAlign = "center"; ctx.fillText(String(i + 1), x, y + 3.5); ctx.textAlign = "left";
    });
  }

  // ---------------------------------------------------------------- overlays: scale, north, legend, key
  function niceLength(m) {
    const p = Math.pow(10, Math.floor(Math.log10(m)));
    for (const k of [5, 2, 1]) if (k * p <= m) return k * p;
    return p;
  }
  function drawOverlay(layer, riskInfo) {
    const W = cssW, H = cssH;
    const len = niceLength(120 / view.scale), px = len * view.scale;
    const x0 = 16, y0 = H - 22;
    ctx.fillStyle = "rgba(255,255,255,.8)"; ctx.fillRect(x0 - 8, y0 - 20, px + 16, 32);
    ctx.fillStyle = "#111"; ctx.fillRect(x0, y0, px / 2, 5); ctx.strokeStyle = "#111"; ctx.lineWidth = 1; ctx.strokeRect(x0, y0, px, 5);
    ctx.font = "11px system-ui, sans-serif"; ctx.textAlign = "center";
    ctx.fillText("0", x0, y0 - 4); ctx.fillText(len >= 1000 ? `${len / 1000} km` : `${len} m`, x0 + px, y0 - 4);
    ctx.textAlign = "left";
    boxes.push({ x0: x0 - 8, y0: y0 - 20, x1: x0 + px + 8, y1: H, kind: "scale" });
    const nx = W - 30, ny = 30;                // north arrow: the chart is always north-up
    ctx.fillStyle = "rgba(255,255,255,.8)"; ctx.beginPath(); ctx.arc(nx, ny, 20, 0, 2 * Math.PI); ctx.fill();
    ctx.fillStyle = "#b71c1c"; ctx.beginPath(); ctx.moveTo(nx, ny - 15); ctx.lineTo(nx + 6, ny + 4); ctx.lineTo(nx, ny); ctx.closePath(); ctx.fill();
    ctx.fillStyle = "#333"; ctx.beginPath(); ctx.moveTo(nx, ny - 15); ctx.lineTo(nx - 6, ny + 4); ctx.lineTo(nx, ny); ctx.closePath(); ctx.fill();
    ctx.font = "bold 11px system-ui, sans-serif"; ctx.textAlign = "center"; ctx.fillText("N", nx, ny + 16); ctx.textAlign = "left";
    if (layer !== "none" && W > 420) drawLegend(layer, riskInfo);
  }
  function drawLegend(layer, info) {
    const W = cssW, H = cssH;
    const title = { hazard: "risk: hazard h = P(col) + P(gr)", p_collision: "risk: P(collision)", p_grounding: "risk: P(grounding)" }[layer];
    const rowH = 13, lw = 190;
    const levels = info ? info.levels : [];
    const discrete = info && levels.length <= 10;
    const rows = !info ? 1 : (discrete ? Math.max(levels.length, 1) : 2) + 2;
    const bh = 20 + rows * rowH + 6, bx = W - lw - 20, by = H - bh - 10;
    ctx.fillStyle = "rgba(255,255,255,.9)"; ctx.fillRect(bx, by, lw + 12, bh);
    boxes.push({ x0: bx, y0: by, x1: bx + lw + 12, y1: by + bh, kind: "legend" });
    ctx.fillStyle = "#111"; ctx.font = "bold 11px system-ui, sans-serif"; ctx.fillText(title, bx + 6, by + 14);
    ctx.font = "10.5px system-ui, sans-serif";
    let y = by + 18;
    const swatch = (x, yy, w, c) => {          // the map's colour over the map's water
      ctx.fillStyle = "#b7d8ee"; ctx.fillRect(x, yy, w, 10);
      const rgb = rampRGB(codeFrac(c)); ctx.fillStyle = `rgba(${rgb.join(",")},${codeAlpha(c)})`; ctx.fillRect(x, yy, w, 10);
      ctx.strokeStyle = "#777"; ctx.lineWidth = 0.6; ctx.strokeRect(x, yy, w, 10);
    };
    if (!info) { ctx.fillStyle = "#333"; ctx.fillText("no risk map received", bx + 6, y + 10); return; }
    if (discrete) {
      if (!levels.length) { ctx.fillStyle = "#333"; ctx.fillText("nothing above the background", bx + 6, y + 10); y += rowH; }
      for (const [c, share] of levels) {
        swatch(bx + 6, y + 1, 22, c);
        ctx.fillStyle = "#111"; ctx.fillText(`${codeValue(c).toPrecision(2)}   ${(100 * share).toFixed(share < 0.01 ? 1 : 0)} % of the map`, bx + 34, y + 10);
        y += rowH;
      }
    } else {
      for (let i = 0; i < lw - 12; i++) swatch(bx + 6 + i, y + 1, 1.5, 1 + Math.round(254 * i / (lw - 12)));
      y += rowH;
      ctx.fillStyle = "#111"; ["1e-4", "1e-3", "0.01", "0.1", "1"].forEach((s, i) => ctx.fillText(s, bx + 2 + i * (lw - 24) / 4, y + 10));
      y += rowH;
    }
    ctx.fillStyle = "#333";
    const bg = info.background ? `≤ ${codeValue(info.background).toPrecision(2)} (background)` : "< 1e-4";
    ctx.fillText(`clear: ${bg}, ${(100 * info.backgroundShare).toFixed(0)} %`, bx + 6, y + 10); y += rowH;
    const r = S.risk[riskVid()];
    ctx.fillText(`max ${info.max.toPrecision(2)}   cells ${fmt(info.res, 0)} m${info.level ? " (coarse)" : ""}` +
                 (r && S.live ? `   ${fmt(age(S.live.vessels[riskVid()].risk_age_s), 0)} s old` : ""), bx + 6, y + 10);
  }
  function riskVid() { return selectedVessels().find((v) => S.risk[v]); }
  function drawKey(vecS) {
    const items = [
      ["own", "#0d1b2a", `own ship, heading line, vector ${vecS >= 60 ? vecS / 60 + " min" : vecS + " s"}`],
      ["tri", TARGET_FILL.none, "AIS target (to scale when large)"], ["circ", TARGET_FILL.none, "radar-only target"],
      ["tri", TARGET_FILL.warning, "close: CPA < 2 x limit"], ["tri", TARGET_FILL.alarm, "dangerous: CPA < limit"],
      ["x", "#d81b60", "CPA (closest point of approach)"], ["line", "#1565c0", "plan (warm: hazard > 0.1)"],
      ["dia", "#1565c0", "where the plan has the boat now"],
      ["dash", "#90a4ae", "previous plan"], ["fill", "#d9c9a3", "land"], ["fill", "#e7d9a8", "shallower than draught"],
    ];
    const x0 = 10, y0 = cmd.enabled ? 50 : 22, lh = 14;
    const lim = S.chart && S.chart.limits;
    const limText = lim ? `limit ${lim.cpa_m ? lim.cpa_m + " m" : "safety domain"} within ${fmtMMSS(lim.tcpa_s)}` : "";
    const h = items.length * lh + 22;
    ctx.fillStyle = "rgba(255,255,255,.86)"; ctx.fillRect(x0 - 4, y0 - 12, KEY_W_PX, h);
    boxes.push({ x0: x0 - 4, y0: y0 - 12, x1: x0 - 4 + KEY_W_PX, y1: y0 - 12 + h, kind: "key" });
    ctx.font = "10.5px system-ui, sans-serif";
    items.forEach(([kind, col, text], i) => {
      const y = y0 + i * lh;
      ctx.fillStyle = col; ctx.strokeStyle = col; ctx.lineWidth = 2; ctx.setLineDash(kind === "dash" ? [4, 3] : []);
      if (kind === "own") { ctx.beginPath(); ctx.arc(x0 + 7, y - 3, 5, 0, 2 * Math.PI); ctx.stroke(); ctx.beginPath(); ctx.arc(x0 + 7, y - 3, 2, 0, 2 * Math.PI); ctx.fill(); }
      else if (kind === "tri") { ctx.beginPath(); ctx.moveTo(x0 + 7, y - 9); ctx.lineTo(x0 + 12, y + 1); ctx.lineTo(x0 + 2, y + 1); ctx.closePath(); ctx.fill(); }
      else if (kind === "circ") { ctx.beginPath(); ctx.arc(x0 + 7, y - 3, 5, 0, 2 * Math.PI); ctx.fill(); }
      else if (kind === "dia") { ctx.beginPath(); ctx.moveTo(x0 + 7, y - 8); ctx.lineTo(x0 + 12, y - 3); ctx.lineTo(x0 + 7, y + 2); ctx.lineTo(x0 + 2, y - 3); ctx.closePath(); ctx.stroke(); }
      else if (kind === "line" || kind === "dash") { ctx.beginPath(); ctx.moveTo(x0, y - 3); ctx.lineTo(x0 + 16, y - 3); ctx.stroke(); }
      else if (kind === "x") { ctx.beginPath(); ctx.moveTo(x0 + 3, y - 7); ctx.lineTo(x0 + 10, y); ctx.moveTo(x0 + 10, y - 7); ctx.lineTo(x0 + 3, y); ctx.stroke(); }
      else { ctx.fillRect(x0, y - 8, 16, 9); ctx.strokeStyle = "#7d6a45"; ctx.lineWidth = 0.8; ctx.strokeRect(x0, y - 8, 16, 9); }
      ctx.setLineDash([]);
      ctx.fillStyle = "#1d2b38"; ctx.fillText(text, x0 + 22, y);
    });
    ctx.fillStyle = "#455a64";
    ctx.fillText(limText, x0, y0 + items.length * lh + 4);
  }

  // ---------------------------------------------------------------- render
  // Between two pictures (every 0.5 s on the default link, 1 s on a radio) the own ship and the
  // targets move on at their course and speed, for at most DR_MAX_S past the last picture: the
  // chart moves smoothly, and freezes (rather than invents) when pictures stop coming.
  const DR_MAX_S = 1.2;
  function deadReckoned(v) {
    if (S.linkLost) return v;
    const el = sinceLive() * dataRate();
    const ahead = (placedAge) => { const d = (placedAge || 0) + el; return d <= DR_MAX_S ? el : 0; };
    const move = (o, ve, vn, dt) => (dt > 0.02 ? { ...o, east_m: o.east_m + ve * dt, north_m: o.north_m + vn * dt } : o);
    const o = v.ownship;
    const own = o && move(o, o.speed_mps * Math.sin(o.course_rad), o.speed_mps * Math.cos(o.course_rad), ahead(o.age_s));
    const dt = ahead(v.targets_placed_age_s);
    return { ...v, ownship: own, targets: v.targets.map((t) => move(t, t.ve_mps || 0, t.vn_mps || 0, dt)) };
  }
  function render(all = true) {
    const r = canvas.getBoundingClientRect();
    // draw in CSS pixels on a device-pixel canvas: sharp on HiDPI screens
    const dpr = window.devicePixelRatio || 1;
    if (cssW !== Math.round(r.width) || cssH !== Math.round(r.height) || canvas.width !== Math.round(r.width * dpr)) {
      cssW = Math.round(r.width); cssH = Math.round(r.height);
      canvas.width = Math.round(cssW * dpr); canvas.height = Math.round(cssH * dpr);
      if (!view.userMoved) view.fitted = false;
    }
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    const vids = S.live ? selectedVessels() : [];
    if (ui.follow && vids.length && S.live.vessels[vids[0]].ownship) {
      const o = deadReckoned(S.live.vessels[vids[0]]).ownship;
      if (!view.fitted) fit();
      view.cx = o.east_m; view.cy = o.north_m;
    } else if (!view.fitted) fit();
    const layer = $("layer").value, vecS = Number($("vector").value) || 60;
    boxes = [];
    const drawn = { ownship: {}, targets: [], targetXY: {}, planId: null, planPoints: 0, previousPoints: 0, risk: null,
                    labels: [], ownBoxes: [] };
    dbg.drawn = drawn;
    drawChart();
    const rv = vids.find((v) => S.risk[v]);
    if (rv) drawn.risk = drawRisk(rv, layer);
    drawLand();
    drawScenarioGoal();
    // overlays first: labels keep clear of them
    drawOverlay(layer, drawn.risk);
    if ($("show-key").checked && cssW > 760) drawKey(vecS);
    for (const vid of vids) {
      const v = S.live.vessels[vid];
      drawTrailAndGoal(vid, v, colourOf(vid));
      const pl = drawPlan(vid, colourOf(vid));
      if (pl.planId) { drawn.planId = pl.planId; drawn.planPoints += pl.planPoints; }
      drawn.previousPoints += pl.previousPoints;
      drawScheduled(v, colourOf(vid));
    }
    const moving = {};                         // own ship and targets dead-reckoned to this frame
    for (const vid of vids) moving[vid] = deadReckoned(S.live.vessels[vid]);
    for (const vid of vids) drawTargetSymbols(moving[vid], vecS, drawn.targets);
    drawPicks();
    for (const vid of vids) {                  // the own ship on top of everything but labels
      const o = drawOwnship(vid, moving[vid], vecS);
      const rep = S.live.vessels[vid].ownship;
      if (o) {
        drawn.ownship[vid] = [rep.east_m, rep.north_m, rep.heading_rad];       // as reported
        drawn.ownshipAt = o;                                                     // as drawn (dead-reckoned)
        const b = boxes[boxes.length - 1]; drawn.ownBoxes.push([b.x0, b.y0, b.x1, b.y1]);
      }
    }
    for (const vid of vids) {
      const v = moving[vid];
      if (v.ownship) {
        const [x, y] = w2s(v.ownship.east_m, v.ownship.north_m);
        const b = placeLabel(x, y, [vid], { bold: true, font: 12, gap: 14, colour: ownColourOf(vid) });
        if (b) drawn.labels.push({ key: "own:" + vid, x0: b.x0, y0: b.y0, x1: b.x1, y1: b.y1 });
      }
    }
    for (const vid of vids) drawTargetLabels(moving[vid]);
    dbg.layer = layer; dbg.selected = $("vessel").value; dbg.frames++; dbg.follow = ui.follow; dbg.units = ui.units;
    dbg.view = [view.cx, view.cy, view.scale];
    if (!all) return;
    const alarms = allAlarms(vids);
    renderAlertBar(alarms, vids.length > 1);
    if (alarms.some((a) => a.level === "alarm" && !a.acked)) beep();
    renderHeader();
    renderPanel(vids, alarms);
  }

  function renderHeader() {
    const c = S.live && S.live.clock;
    $("clock").textContent = c ? `${fmtUTC(dataNow())} UTC` : "--:--:-- UTC";
    const sim = $("sim");
    const rate = c ? dataRate() : 1;
    if (c && (num(c.sim_epoch_utc_s) || Math.abs(rate - 1) > 0.04)) {
      const t = num(c.sim_epoch_utc_s) ? `sim t ${fmt(dataNow() - c.sim_epoch_utc_s, 0)} s` : "sim";
      sim.textContent = `${t}  ×${rate.toFixed(rate < 10 ? 1 : 0)}`;
      sim.className = "sim";
    } else sim.className = "sim hidden";
    $("units").textContent = ui.units === "kn" ? "kn" : "m/s";
    $("follow").classList.toggle("on", ui.follow);
    setConn();
  }

  // ---------------------------------------------------------------- the side panel
  function row(k, v, cls = "") { return `<tr><td class="k">${esc(k)}</td><td class="v ${cls}">${v}</td></tr>`; }
  function counters(obj) {
    const e = Object.entries(obj || {}).filter(([, n]) => n > 0);
    return e.length ? e.map(([k, n]) => `${esc(k)}&nbsp;${n}`).join(", ") : '<span class="muted">none</span>';
  }
  const SORTS = {
    danger: null, name: (t) => targetName(t).toLowerCase(), bearing: (t) => t.bearing_deg, range: (t) => t.range_m,
    course: (t) => t.course_deg, speed: (t) => t.speed_mps,
    cpa: (t) => (t.cpa ? t.cpa.dcpa_m : Infinity), tcpa: (t) => (t.cpa ? t.cpa.tcpa_s : Infinity),
  };
  function sortedTargets(v) {
    const rank = (t) => ({ alarm: 0, warning: 1 }[t.danger] ?? 2);
    const key = SORTS[ui.sort];
    const list = [...v.targets];
    list.sort((a, b) => {
      const r = rank(a) - rank(b);                // dangerous first, whatever the sort
      if (r || !key) return r;
      const ka = key(a), kb = key(b);
      return (ka < kb ? -1 : ka > kb ? 1 : 0) * ui.sortDir;
    });
    return list;
  }
  function targetTable(vid, v) {
    const cols = [["name", "target"], ["bearing", "BRG"], ["range", "RNG"], ["cpa", "CPA"], ["tcpa", "TCPA"],
                  ["speed", "SOG"], ["course", "COG"]];
    let h = `<h2>targets (${v.targets.length}) <span class="muted">m, ${ui.units === "kn" ? "kn" : "m/s"}, min:s</span></h2>`;
    if (!v.targets.length) return h + '<p class="muted">none</p>';
    h += '<table class="tl"><tr>' + cols.map(([k, label]) => `<th data-sort="${k}" class="${ui.sort === k ? "sorted" : ""}">${label}${ui.sort === k ? (ui.sortDir > 0 ? " ▴" : " ▾") : ""}</th>`).join("") + "</tr>";
    const rows = [];
    for (const t of sortedTargets(v)) {
      const badges = t.sources.map((s) => `<span class="badge ${s}">${s === "ais" ? "AIS" : "R"}</span>`).join("");
      h += `<tr data-key="${esc(t.key)}" data-vid="${esc(vid)}" class="${t.danger || ""} ${ui.selected === t.key ? "sel" : ""}">` +
           `<td class="name" title="${esc(targetName(t))}">${esc(targetName(t))}${badges}</td><td>${fmtDeg(t.bearing_deg)}</td>` +
           `<td>${fmt(t.range_m, 0)}</td><td>${t.cpa ? fmt(t.cpa.dcpa_m, 0) : "-"}</td><td>${t.cpa ? fmtMMSS(t.cpa.tcpa_s) : "-"}</td>` +
           `<td>${fmtSpeed(t.speed_mps, false)}</td><td>${fmtDeg(t.course_deg)}</td></tr>`;
      rows.push(t.key);
    }
    dbg.targetRows = rows;
    return h + "</table>";
  }
  function findTarget(key) {
    if (!S.live) return null;
    for (const vid of selectedVessels()) {
      const t = S.live.vessels[vid].targets.find((x) => x.key === key);
      if (t) return [vid, t];
    }
    return null;
  }
  function targetDetails(t) {
    let h = `<h2>selected: ${esc(targetName(t))}</h2><table>`;
    h += row("sources", t.sources.map((s) => `<span class="badge ${s}">${s === "ais" ? "AIS" : "radar"}</span> ${fmt(age(t.ages[s]), 1)} s`).join("  "));
    if (t.mmsi !== null && t.mmsi !== undefined) h += row("MMSI", esc(t.mmsi));
    if (t.name) h += row("name", esc(t.name));
    if (t.radar_id) h += row("radar track", esc(t.radar_id));
    if (num(t.nav_status)) h += row("nav status", esc(NAV_STATUS[t.nav_status] || t.nav_status));
    if (t.length_m) h += row("length / beam", `${fmt(t.length_m, 0)} / ${fmt(t.beam_m, 0)} m`);
    h += row("position", `${fmtLat(t.lat_deg)} ${fmtLon(t.lon_deg)}`);
    h += row("E / N", `${fmt(t.east_m, 1)} / ${fmt(t.north_m, 1)} m`);
    h += row("COG / SOG", `${fmtDeg(t.course_deg)} / ${fmtSpeed(t.speed_mps)}`);
    if (num(t.heading_deg)) h += row("heading", fmtDeg(t.heading_deg));
    h += row("bearing / range", `${fmtDeg(t.bearing_deg)} / ${fmt(t.range_m, 0, " m")}`);
    h += row("CPA / TCPA", t.cpa ? `${fmt(t.cpa.dcpa_m, 0, " m")} / ${fmtMMSS(t.cpa.tcpa_s)}` : "opening", t.danger === "alarm" ? "bad" : (t.danger ? "warn" : ""));
    h += row("safety domain", fmt(t.domain_m, 1, " m") + (t.berth_extra_m ? ` (+${fmt(t.berth_extra_m, 0)} m: manoeuvring)` : ""));
    h += row("track age", fmt(age(t.age_s), 1, " s"), age(t.age_s) > 10 ? "warn" : "");
    return h + "</table>";
  }
  const NAV_STATUS = ["under way using engine", "at anchor", "not under command", "restricted manoeuvrability",
                      "constrained by draught", "moored", "aground", "engaged in fishing", "under way sailing",
                      "", "", "power-driven towing astern", "power-driven pushing", "", "AIS-SART / MOB / EPIRB", "undefined"];
  function alarmList(alarms, multi) {
    if (!alarms.length) return "";
    let h = `<h2>alarms (${alarms.filter((a) => a.level !== "caution").length})</h2><ul class="al">`;
    alarms.forEach((a, i) => {
      h += `<li data-i="${i}" class="${a.acked ? "acked" : ""}"><span class="lvl ${a.level}"></span>${multi && a.vessel ? esc(a.vessel) + ": " : ""}${esc(a.text)}` +
           `<span class="since">${num(a.since_utc_s) ? fmtUTC(a.since_utc_s) : ""}${a.acked ? " ack" : ""}</span></li>`;
    });
    return h + "</ul>";
  }
  let panelAlarms = [];
  function renderPanel(vids, alarms) {
    panelAlarms = alarms;
    $("alarms-box").innerHTML = alarmList(alarms, vids.length > 1);
    const tb = $("targets-box"), db = $("details-box");
    if (!S.live || !vids.length) { tb.innerHTML = '<p class="muted">waiting for data... (no vessel seen yet)</p>'; db.innerHTML = ""; return; }
    if (vids.length > 1) {
      tb.innerHTML = "<h2>vessels</h2>" + vids.map((vid) => {
        const v = S.live.vessels[vid];
        const state = !v.online && v.node_seen ? "offline" : (v.state || "-");
        return `<div class="vcard"><b style="color:${colourOf(vid)}">${esc(vid)}</b> <span class="state ${state}">${state}</span>
          <table>${row("plan age", fmt(age(v.plan_age_s), 1, " s"))}${row("targets", v.targets.length)}
          ${row("alarms", (v.alarms || []).filter((a) => a.level !== "caution").length)}</table></div>`;
      }).join("") + '<p class="muted">choose a vessel above for its target list and details</p>';
      db.innerHTML = "";
      return;
    }
    const vid = vids[0], v = S.live.vessels[vid];
    tb.innerHTML = targetTable(vid, v);
    let h = "";
    const sel = ui.selected && findTarget(ui.selected);
    dbg.selectedTarget = sel ? sel[1].key : null;
    if (sel) h += targetDetails(sel[1]);
    h += ownshipBox(vid, v) + nodeBox(vid, v) + moreBox(vid, v);
    // keep an open "more" section open across re-renders
    const wasOpen = db.querySelector("details.more") && db.querySelector("details.more").open;
    db.innerHTML = h;
    if (wasOpen) db.querySelector("details.more").open = true;
  }
  function ownshipBox(vid, v) {
    const o = v.ownship;
    let h = `<h2>own ship ${esc(vid)}</h2><table>`;
    if (!o) return h + row("state", '<span class="muted">none</span>') + "</table>";
    const a = age(o.age_s);
    const lim = (S.chart && S.chart.limits && S.chart.limits.own_stale_s) || 3;
    h += row("position", `${fmtLat(o.lat_deg)} ${fmtLon(o.lon_deg)}`);
    h += row("E / N", `${fmt(o.east_m, 1)} / ${fmt(o.north_m, 1)} m`);
    h += row("HDG / COG", `${fmtDeg(o.heading_deg)} / ${fmtDeg(o.course_deg)}`);
    h += row("SOG", fmtSpeed(o.speed_mps));
    h += row("fix age", fmt(a, 1, " s") + (o.source ? `, source ${esc(o.source)}` : ""), a > lim ? "stale" : "");
    return h + "</table>";
  }
  function nodeBox(vid, v) {
    const sp = S.status[vid] || {}, st = sp.status;
    const state = !v.online && v.node_seen ? "offline" : (v.state || "unknown");
    let h = `<h2>node</h2><table>`;
    h += row("state", `<span class="state ${state}">${esc(state)}</span>`);
    if (st) h += row("reason", esc(st.reason || "-"));
    const live = S.linkLost ? '<span class="bad">unknown (monitor link lost)</span>' :
      (v.online ? '<span class="good">online</span>' : (v.node_seen ? '<span class="bad">offline</span>' : '<span class="muted">not seen</span>'));
    h += row("liveliness", live);
    const lim = (S.chart && S.chart.limits && S.chart.limits.status_stale_s) || 5;
    if (num(v.status_age_s)) h += row("status age", fmt(age(v.status_age_s), 1, " s"), age(v.status_age_s) > lim ? "stale" : "");
    if (st) h += row("uptime", fmt(st.uptime_s, 0, " s"));
    h += row("plan", v.plan_id ? `${esc(v.plan_id)}, ${fmt(age(v.plan_age_s), 1, " s")} old` : "none");
    const pr = v.progress;
    if (pr) h += row("against the plan", `${esc(pr.state)}, ${fmt(pr.lag_s, 1, " s")} late, ${fmt(pr.xtrack_m, 1, " m")} off`, pr.state === "on_plan" ? "" : "warn");
    const pc = v.plan_check;
    if (pc) h += row("safety check (here)", pc.valid ? `keeps every domain${num(pc.min_margin_m) ? ` (${fmt(pc.min_margin_m, 1, " m")} to spare)` : ""}`
                                                 : `${esc(pc.reason)}${num(pc.in_s) ? ` in ${fmt(pc.in_s, 0)} s` : ""}: ${esc(pc.detail)}`, pc.valid ? "good" : (pc.reason === "expired" ? "muted" : "bad"));
    const vh = v.vehicle;
    if (vh) h += row("autopilot", `${esc(vh.link ?? "-")} / ${esc(vh.mode ?? "-")}${vh.armed ? ", armed" : ""}${vh.holding ? ", holding" : ""}`,
                     vh.link === "up" || vh.link === "none" ? "" : "bad");
    const refused = sp.operator_refused || {};
    h += row("operator requests refused", counters(refused), Object.keys(refused).length ? "warn" : "");
    if (cmd.enabled && cmd.last) h += row("last command", esc(cmd.lastText || ""), cmd.lastOk ? "good" : "bad");
    return h + "</table>";
  }
  function moreBox(vid, v) {
    const sp = S.status[vid] || {}, st = sp.status, p = S.plan[vid] && S.plan[vid].plan;
    let h = '<details class="more"><summary>plan, planner, vehicle, messages</summary><table>';
    if (p) {
      h += row("α (length/risk)", fmt(p.alpha, 2)) + row("β", fmt(p.beta, 1));
      h += row("D length", fmt(p.length_m, 1, " m")) + row("B risk integral", fmt(p.risk_integral, 3, " m"));
      h += row("J cost", fmt(p.cost, 2));
      h += row("max hazard on path", fmt(p.hazard_max, 4), p.hazard_max > 0.3 ? "bad" : "");
      h += row("mean hazard", fmt(p.hazard_mean, 4));
      h += row("max P(col) / P(gr)", `${fmt(p.p_collision_max, 3)} / ${fmt(p.p_grounding_max, 3)}`);
      h += row("min clearance land", fmt(p.min_clearance_land_m, 1, " m"));
      h += row("min dist. target", fmt(p.min_distance_target_m, 1, " m"));
      if (num(p.speed_fraction) && p.speed_fraction < 1)
        h += row("timed at", `${fmt(p.speed_fraction * 100, 0, " %")} of cruise (slowed for traffic)`, "warn");
      if (p.fallbacks && p.fallbacks.length) h += row("found by relaxing", esc(p.fallbacks.join(", ")), "warn");
      h += row("planning time", fmt(p.planning_time_s * 1000, 0, " ms"));
      h += row("iterations", p.iterations) + row("trigger", esc(p.trigger)) + row("smoothing", esc(p.smoothing));
    }
    if (st) {
      h += row("replans", `${st.replan_count}`) + row("by trigger", counters(st.replans));
      const pl = st.planner || {};
      h += row("planner runs / fails", `${pl.runs ?? "-"} / ${pl.failures ?? "-"}`);
      h += row("planner mean / max", `${fmt((pl.mean_time_s ?? NaN) * 1000, 0)} / ${fmt((pl.max_time_s ?? NaN) * 1000, 0)} ms`);
      if (pl.last_error) h += row("last error", esc(pl.last_error), "bad");
      if (pl.discarded) h += row("discarded", `${pl.discarded}` + (pl.last_discard ? ` (last: ${esc(pl.last_discard)})` : ""));
      const vh = st.vehicle;
      if (vh && typeof vh === "object" && vh.link !== undefined) {
        h += row("link / mode", `${esc(vh.link ?? "-")} / ${esc(vh.mode ?? "-")}${vh.armed ? ", armed" : ""}`, vh.link === "up" ? "" : "bad");
        if (vh.mission_state) h += row("mission", `${esc(vh.mission_state)} item ${vh.mission_seq ?? "-"} of ${vh.mission_total ?? "-"}` +
                                       (vh.plan_id ? ` (${esc(vh.plan_id)})` : ""));
        if (vh.holding) h += row("holding", esc(vh.hold_reason || "yes"), "warn");
        if (vh.join_slow || vh.join_holds) h += row("joins slowed / held", `${vh.join_slow ?? 0} / ${vh.join_holds ?? 0}`, "warn");
        if (vh.last_join) h += row("last join", esc(vh.last_join), "warn");
        if (vh.last_error && vh.last_error !== vh.last_join) h += row("vehicle error", esc(vh.last_error), "bad");
      }
      h += row("node received", counters(st.received));
      h += row("node rejected", counters(st.rejected), Object.values(st.rejected).some((n) => n > 0) ? "bad" : "");
      h += row("tracks ais / radar / fused", `${st.tracks.ais} / ${st.tracks.radar} / ${st.tracks.fused}`);
    }
    h += row("node restarts seen", sp.node_restarts ?? 0);
    h += row("processes", esc((sp.processes || []).join(", ") || "-"));
    h += row("monitor rejected", counters(v.monitor_rejected));
    if (S.link) h += row("this link", `${(S.link.Bps / 1000).toFixed(1)} kB/s, profile ${esc(S.link.profile)}${S.link.slow > 1 ? `, slowed ×${S.link.slow}` : ""}`);
    return h + "</table></details>";
  }

  // ---------------------------------------------------------------- selection
  function select(key, centre = true) {
    ui.selected = key;
    const hit = key && findTarget(key);
    if (hit && centre) { ui.follow = false; centreOn(hit[1].east_m, hit[1].north_m); dbg.centredOn = [hit[1].east_m, hit[1].north_m]; }
    dirty = true;
  }
  function cycleTarget(step) {
    const vids = S.live ? selectedVessels() : [];
    if (vids.length !== 1) return;
    const list = sortedTargets(S.live.vessels[vids[0]]).map((t) => t.key);
    if (!list.length) return;
    const i = list.indexOf(ui.selected);
    select(list[(i + step + list.length) % list.length] ?? list[0]);
  }
  function targetAt(x, y) {
    let best = null, bd = 16;
    if (!S.live) return null;
    for (const vid of selectedVessels()) for (const t of S.live.vessels[vid].targets) {
      // where it is drawn (dead-reckoned), else where it was reported
      const [tx, ty] = (dbg.drawn.targetXY && dbg.drawn.targetXY[t.key]) || w2s(t.east_m, t.north_m);
      const d = Math.hypot(tx - x, ty - y);
      if (d < bd) { bd = d; best = t.key; }
    }
    return best;
  }

  // ---------------------------------------------------------------- operator commands
  // Only when the server has an operator key (/api/session); every request carries the
  // session's CSRF token, and the server signs it for the node.
  const cmd = { enabled: false, token: null, mode: null, points: [], last: null, sent: 0, lastText: "", lastOk: false };
  dbg.commands = cmd;
  function commandVessel() {
    const ids = S.live ? Object.keys(S.live.vessels).sort() : [];
    return $("vessel").value || (ids.length === 1 ? ids[0] : null);
  }
  function showResult(text, ok) {
    const el = $("cmd-result");
    el.textContent = text; el.className = ok ? "good" : "bad";
    cmd.lastText = text; cmd.lastOk = ok;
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
      if (r.ok) showResult(`${body.action} ${d.accepted ? "accepted" : "REFUSED"}: ${d.reason}`, d.accepted);
      else showResult(`${body.action}: ${d.error}`, false);
    } catch (err) {
      cmd.last = { status: 0, error: String(err) };
      showResult(`${body.action}: ${err}`, false);
    }
    dirty = true;
  }
  function setMode(mode) {
    cmd.mode = mode; cmd.points = [];
    $("cmd-goal").classList.toggle("armed", mode === "goal");
    $("cmd-route").classList.toggle("armed", mode === "route");
    $("cmd-send").classList.toggle("hidden", !mode);
    $("cmd-cancel").classList.toggle("hidden", !mode);
    canvas.classList.toggle("picking", !!mode);
    if (mode === "goal") showResult("click the chart where the boat should go, then send", true);
    else if (mode === "route") showResult("click the waypoints in order, then send (Enter)", true);
    dirty = true;
  }
  function pick(x, y) {
    const [e, n] = s2w(x, y);
    if (cmd.mode === "goal") cmd.points = [[e, n]];
    else if (cmd.points.length < 50) cmd.points.push([e, n]);
    $("cmd-send").textContent = cmd.mode === "goal" ? "send goal" : `send route (${cmd.points.length})`;
    dirty = true;
  }
  function sendPicked() {
    const datum = S.chart && S.chart.datum;
    if (!datum) { showResult("no chart datum yet", false); return; }
    if (!cmd.points.length) { showResult("pick a point on the chart first", false); return; }
    const cm = (x) => Math.round(x * 100) / 100;      // centimetres: a 50-point route stays a small request
    const pts = cmd.points.map(([e, n]) => ({ east_m: cm(e), north_m: cm(n) }));
    const body = cmd.mode === "goal" ? { action: "goal", east_m: pts[0].east_m, north_m: pts[0].north_m, datum }
                                     : { action: "route", points: pts, datum };
    setMode(null);
    sendCommand(body);
  }
  async function initCommands() {
    try {
      const d = await (await fetch("/api/session")).json();
      if (!d.commands) return;
      cmd.enabled = true; cmd.token = d.csrf_token; cmd.keyId = d.key_id;
      $("commands").className = "";
      $("cmd-goal").addEventListener("click", () => setMode(cmd.mode === "goal" ? null : "goal"));
      $("cmd-route").addEventListener("click", () => setMode(cmd.mode === "route" ? null : "route"));
      $("cmd-send").addEventListener("click", sendPicked);
      $("cmd-cancel").addEventListener("click", () => { setMode(null); showResult("cancelled", true); });
      $("cmd-hold").addEventListener("click", () => sendCommand({ action: "hold" }));
      $("cmd-resume").addEventListener("click", () => sendCommand({ action: "resume" }));
      dirty = true;
    } catch (err) { errors.push("commands: " + err); }
  }

  // ---------------------------------------------------------------- interaction
  let drag = null, downAt = null;
  canvas.addEventListener("mousedown", (e) => { canvas.focus(); drag = [e.offsetX, e.offsetY, view.cx, view.cy]; downAt = [e.offsetX, e.offsetY]; });
  window.addEventListener("mouseup", () => { drag = null; });
  canvas.addEventListener("click", (e) => {
    const still = downAt && Math.abs(e.offsetX - downAt[0]) + Math.abs(e.offsetY - downAt[1]) < 5;
    if (!still) return;                         // the end of a drag
    if (cmd.mode) { pick(e.offsetX, e.offsetY); return; }
    const key = targetAt(e.offsetX, e.offsetY);
    select(key, false);
  });
  canvas.addEventListener("mousemove", (e) => {
    const [we, wn] = s2w(e.offsetX, e.offsetY);
    const ll = enu2ll(we, wn);
    let txt = `E ${we.toFixed(1)} m  N ${wn.toFixed(1)} m` + (ll ? `\n${fmtLat(ll[0])} ${fmtLon(ll[1])}` : "");
    const vids = S.live ? selectedVessels() : [];
    const o = vids.length === 1 && S.live.vessels[vids[0]].ownship;
    if (o) txt += `\nfrom own ship ${fmtDeg((Math.atan2(we - o.east_m, wn - o.north_m) * 180 / Math.PI + 360) % 360)} ${Math.hypot(we - o.east_m, wn - o.north_m).toFixed(0)} m`;
    const near = !drag && targetAt(e.offsetX, e.offsetY), hit = near && findTarget(near);
    if (hit) {                                 // a tooltip for the target under the cursor
      const t = hit[1];
      txt += `\n${targetName(t)} ${t.sources.map((x) => (x === "ais" ? "AIS" : "R")).join("+")}: ${fmtDeg(t.course_deg)} ${fmtSpeed(t.speed_mps)}` +
             (t.cpa ? `, CPA ${fmt(t.cpa.dcpa_m, 0)} m in ${fmtMMSS(t.cpa.tcpa_s)}` : ", opening") + " (click: select)";
    }
    canvas.style.cursor = hit && !cmd.mode ? "pointer" : "";
    $("cursor").textContent = txt;
    if (!drag) return;
    view.cx = drag[2] - (e.offsetX - drag[0]) / view.scale;
    view.cy = drag[3] + (e.offsetY - drag[1]) / view.scale;
    view.userMoved = true; ui.follow = false; dirty = true;
  });
  function zoom(factor, x = cssW / 2, y = cssH / 2) {
    const [we, wn] = s2w(x, y);
    view.scale = Math.min(Math.max(view.scale * factor, 0.01), 200);
    const [we2, wn2] = s2w(x, y);
    view.cx += we - we2; view.cy += wn - wn2;
    view.userMoved = true; view.fitted = true; dirty = true;
  }
  canvas.addEventListener("wheel", (e) => { e.preventDefault(); zoom(Math.exp(-e.deltaY * 0.0015), e.offsetX, e.offsetY); }, { passive: false });
  const refit = () => { view.userMoved = false; view.fitted = false; ui.follow = false; dirty = true; };
  canvas.addEventListener("dblclick", (e) => { if (cmd.mode === "route") { sendPicked(); return; } refit(); });
  $("fit").addEventListener("click", refit);
  $("follow").addEventListener("click", () => { ui.follow = !ui.follow; dirty = true; });
  $("units").addEventListener("click", () => { ui.units = ui.units === "kn" ? "mps" : "kn"; setPref("units", ui.units); dirty = true; });
  $("list").addEventListener("click", toggleList);
  $("help").addEventListener("click", () => { $("helpbox").classList.toggle("hidden"); });
  $("ack").addEventListener("click", () => acknowledge(panelAlarms));
  $("sound").checked = ui.sound;
  $("sound").addEventListener("change", () => { ui.sound = $("sound").checked; setPref("sound", ui.sound ? "1" : "0"); if (ui.sound) { lastBeep = 0; beep(); } });
  function toggleList() {
    const small = window.matchMedia("(max-width: 700px)").matches;
    document.body.classList.toggle(small ? "list-only" : "no-list");
    dirty = true;
  }
  // on press, not click: the panel is redrawn a few times a second, which can swallow a click
  $("targets-box").addEventListener("mousedown", (e) => {
    const th = e.target.closest("th[data-sort]");
    if (th) {
      const k = th.dataset.sort;
      if (ui.sort === k) ui.sortDir = -ui.sortDir; else { ui.sort = k; ui.sortDir = 1; }
      setPref("sort", ui.sort); dirty = true; return;
    }
    const tr = e.target.closest("tr[data-key]");
    if (tr) { document.body.classList.remove("list-only"); select(tr.dataset.key, true); }
  });
  $("alarms-box").addEventListener("mousedown", (e) => {
    const li = e.target.closest("li[data-i]");
    if (!li) return;
    const a = panelAlarms[Number(li.dataset.i)];
    if (!a) return;
    acknowledge([a]);
    if (a.target) select(a.target, true);
  });
  for (const id of ["vessel", "layer", "vector", "show-key", "show-trail", "show-targets", "show-plan", "show-previous", "show-waypoints"]) {
    $(id).addEventListener("change", () => { if (id === "vessel" || id === "show-key") refit(); dirty = true; });
  }
  window.addEventListener("resize", () => { dirty = true; });
  document.addEventListener("keydown", (e) => {
    if (e.target.closest && e.target.closest("input, select, textarea") || e.ctrlKey || e.metaKey || e.altKey) return;
    const k = e.key, step = 60 / view.scale;
    const handled = {
      ArrowLeft: () => { view.cx -= step; view.userMoved = true; ui.follow = false; },
      ArrowRight: () => { view.cx += step; view.userMoved = true; ui.follow = false; },
      ArrowUp: () => { view.cy += step; view.userMoved = true; ui.follow = false; },
      ArrowDown: () => { view.cy -= step; view.userMoved = true; ui.follow = false; },
      "+": () => zoom(1.25), "=": () => zoom(1.25), "-": () => zoom(0.8), "0": refit,
      f: () => { ui.follow = !ui.follow; }, F: () => { ui.follow = !ui.follow; },
      n: () => cycleTarget(1), N: () => cycleTarget(-1),
      a: () => acknowledge(panelAlarms), A: () => acknowledge(panelAlarms),
      u: () => $("units").click(), U: () => $("units").click(), l: toggleList, L: toggleList,
      "?": () => $("helpbox").classList.toggle("hidden"),
      g: () => { if (cmd.enabled) setMode(cmd.mode === "goal" ? null : "goal"); },
      r: () => { if (cmd.enabled) setMode(cmd.mode === "route" ? null : "route"); },
      Enter: () => { if (cmd.mode) sendPicked(); },
      Escape: () => { if (cmd.mode) setMode(null); else select(null, false); $("helpbox").classList.add("hidden"); },
    }[k];
    if (!handled) return;
    e.preventDefault();
    handled(); dirty = true;
  });

  function frame() {
    if (dirty || chartOnly) {
      const all = dirty;
      dirty = false; chartOnly = false;
      try { render(all); } catch (err) { errors.push("render: " + (err && err.stack || err)); }
    }
    requestAnimationFrame(frame);
  }
  // ages count, the link is judged and blinking goes on without any event; rAF pauses in
  // background tabs, the timer keeps the debug state fresh there too
  setInterval(() => { if (S.live && !S.linkLost && sinceLive() < DR_MAX_S + 0.2) chartOnly = true; }, 100);
  setInterval(() => {
    linkCheck(false);
    blinkOn = !blinkOn;
    dirty = true;
    if (document.hidden) { try { dirty = false; render(); } catch (err) { errors.push("render: " + err); } }
  }, 500);
  connect();
  initCommands();
  requestAnimationFrame(frame);
})();
