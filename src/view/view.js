// The view of a Reforest swarm, live or replayed: the map (layers from /layer/*.png), the
// drones, their radio links, trails, tags and seed drops from the /ws frames, the time scale
// (and, replaying, the playhead) and plots.
// Plain browser JavaScript, no libraries; `window.view` exposes the state for tests.
"use strict";

const $ = (id) => document.getElementById(id);
const canvas = $("map");
const ctx = canvas.getContext("2d");
const PALETTE = ["#1f77b4", "#9467bd", "#17becf", "#e377c2", "#3b3bbd", "#8c564b", "#ff7f0e",
  "#555555", "#bcbd22", "#d62728"];
const TRAIL_POINTS = 3000;
const PLOT_POINTS = 600;

const view = (window.view = {
  static: null, frame: null, control: null, frames: 0, ended: false, connected: false,
  drops: [], trails: [], series: { t: [], drops: [], paying: [], reward: [], battery: [] },
  fps: 0, bytesPerS: 0, layersLoaded: 0, draws: 0,
});
const layers = { terrain: new Image(), value: new Image(), height: new Image() };
let layersVersion = null;
function loadLayers(version) {
  if (version === layersVersion) return;
  layersVersion = version; view.layersLoaded = 0;
  for (const [name, img] of Object.entries(layers)) {
    img.onload = () => { view.layersLoaded += 1; };
    img.src = `/layer/${name}.png?v=${version}`;
  }
}

// ---- camera: world metres (x east, y north) to canvas pixels ----
const cam = { cx: 0, cy: 0, scale: 1, fitted: false };
function resize() {
  const r = canvas.getBoundingClientRect();
  canvas.width = Math.max(1, Math.round(r.width * devicePixelRatio));
  canvas.height = Math.max(1, Math.round(r.height * devicePixelRatio));
  if (!cam.fitted) fit();
}
function fit() {
  if (!view.static) return;
  cam.cx = 0; cam.cy = 0;
  cam.scale = Math.min(canvas.width, canvas.height) / view.static.side_m;
  cam.fitted = true;
}
const toPx = (x, y) => [canvas.width / 2 + (x - cam.cx) * cam.scale,
  canvas.height / 2 - (y - cam.cy) * cam.scale];
window.addEventListener("resize", resize);
canvas.addEventListener("wheel", (e) => {
  e.preventDefault();
  const k = Math.exp(-e.deltaY * 0.0015);
  cam.scale = Math.min(40, Math.max(0.1, cam.scale * k));
});
let drag = null;
canvas.addEventListener("mousedown", (e) => { drag = [e.clientX, e.clientY]; canvas.style.cursor = "grabbing"; });
window.addEventListener("mouseup", () => { drag = null; canvas.style.cursor = "grab"; });
window.addEventListener("mousemove", (e) => {
  if (!drag) return;
  const d = devicePixelRatio / cam.scale;
  cam.cx -= (e.clientX - drag[0]) * d; cam.cy += (e.clientY - drag[1]) * d;
  drag = [e.clientX, e.clientY];
  $("follow").value = "";
});
$("fit").onclick = () => { $("follow").value = ""; fit(); };

// ---- controls ----
const speedOf = (v) => 0.25 * Math.pow(400, v / 100);           // slider 0..100 -> x0.25..x100
const sliderOf = (s) => Math.round(100 * Math.log(s / 0.25) / Math.log(400));
let speedTimer = null;
$("speed").addEventListener("input", () => {
  const s = speedOf(+$("speed").value);
  $("speed-label").textContent = "×" + (s < 10 ? s.toFixed(2) : s.toFixed(0));
  clearTimeout(speedTimer);
  speedTimer = setTimeout(() => post({ speedup: +s.toFixed(3) }), 120);
});
$("pause").onclick = () => post({ paused: !(view.control && view.control.paused) });
let seeking = false;
$("seek").addEventListener("pointerdown", () => { seeking = true; });
$("seek").addEventListener("change", () => { seeking = false; post({ seek: +$("seek").value }); });
$("seek").addEventListener("input", () => showStep(+$("seek").value));
function showStep(step) {
  const r = view.replay;
  if (r) $("seek-label").textContent = `step ${step} of ${r.last_step}`;
}
let worldTimer = null;
function newWorld() {
  const seed = Math.max(0, Math.floor(+$("seed").value || 0)), difficulty = +$("difficulty").value;
  $("difficulty-label").textContent = difficulty;
  clearTimeout(worldTimer);
  worldTimer = setTimeout(async () => {
    banner("Generating the world…", true);
    const r = await fetch("/world", { method: "POST", headers: { "content-type": "application/json" },
      body: JSON.stringify({ seed, difficulty }) });
    if (r.ok) { hello(await r.json()); banner(null); } else banner(await r.text());
  }, 250);
}
$("seed").addEventListener("change", newWorld);
$("difficulty").addEventListener("input", newWorld);
async function post(body) {
  const r = await fetch("/control", { method: "POST", headers: { "content-type": "application/json" },
    body: JSON.stringify(body) });
  if (r.ok) showControl(await r.json());
}
function showControl(c) {
  view.control = c;
  $("pause").textContent = c.paused ? (view.replay ? "Play" : "Resume") : "Pause";
  $("speed").disabled = c.lockstep;
  if (c.lockstep) $("speed-label").textContent = "lockstep (agents set the pace)";
  else if (document.activeElement !== $("speed")) {
    $("speed").value = sliderOf(c.speedup);
    $("speed-label").textContent = "×" + (c.speedup < 10 ? c.speedup.toFixed(2) : c.speedup.toFixed(0));
  }
}

// ---- the link ----
let bytes = 0, bytesAt = performance.now();
function connect() {
  const ws = new WebSocket(`ws://${location.host}/ws`);
  ws.onopen = () => { view.connected = true; if (!view.ended) banner(null); };
  ws.onmessage = (e) => {
    bytes += e.data.length;
    const m = JSON.parse(e.data);
    if (m.type === "hello") hello(m);
    else if (m.type === "frame") frame(m);
    else if (m.type === "end") { view.ended = true; banner(`Simulation ended at step ${view.frame ? view.frame.step : 0}`, true); }
  };
  ws.onclose = () => {
    view.connected = false;
    if (!view.ended) banner("Connection to the simulation lost — reconnecting…");
    setTimeout(connect, 1000);
  };
}
function banner(text, ended) {
  const b = $("banner");
  b.style.display = text ? "block" : "none";
  b.textContent = text || "";
  b.className = ended ? "ended" : "";
}
function hello(m) {
  const first = !view.static;
  if (view.ended) { view.ended = false; banner(null); } // a new run on the same address
  view.static = m.static; view.standalone = m.standalone; view.replay = m.replay;
  loadLayers(m.version);
  showControl(m.control);
  $("world").hidden = !m.standalone; $("time").hidden = m.standalone;
  if (m.standalone) {
    $("title").textContent = `· seed ${m.static.seed} · difficulty ${m.static.difficulty}`;
    $("seed").value = m.static.seed; $("difficulty").value = m.static.difficulty;
    $("difficulty-label").textContent = m.static.difficulty;
    $("perftext").textContent = "A generated world, no swarm flying: `reforest sim --view` or `reforest sitl --view` shows one.";
    return;
  }
  $("title").textContent = `${m.replay ? `· replay of ${m.replay.name} ` : ""}· seed ${m.static.seed} · difficulty ${m.static.difficulty} · ${m.static.drones} drones`;
  $("seekbox").hidden = !m.replay;
  if (m.replay) {
    $("seek").min = m.replay.first_step; $("seek").max = m.replay.last_step;
    $("cap-reward").textContent = "reward paid for drops (swarm; the tlog carries no other term)";
  }
  if (first) {
    const f = $("follow");
    for (let i = 0; i < m.static.drones; i++) f.add(new Option(`drone ${i + 1}`, String(i)));
    resize();
  }
}
function frame(m) {
  if (view.standalone) return;
  const f = m.frame;
  if (!f.drones.length) return;
  const sought = view.replay && m.control.seeks !== view.seeks;
  if (sought || (view.frame && f.step < view.frame.step)) { // a seek, or a new run behind the page
    view.trails = []; for (const k in view.series) view.series[k] = [];
  }
  view.seeks = m.control.seeks;
  view.frame = f; view.frames += 1; showControl(m.control);
  if (m.drops_from === 0) view.drops = [];
  view.drops.push(...m.drops);
  f.drones.forEach((d, i) => {
    const tr = (view.trails[i] = view.trails[i] || []);
    const last = tr[tr.length - 1];
    if (!last || Math.hypot(last[0] - d.x, last[1] - d.y) > 1) tr.push([d.x, d.y]);
    if (tr.length > TRAIL_POINTS) tr.splice(0, tr.length - TRAIL_POINTS);
  });
  const s = view.series;
  s.t.push(f.t); s.drops.push(f.totals.drops); s.paying.push(f.totals.paying);
  s.reward.push(f.totals.reward); s.battery.push(f.drones.map((d) => d.battery));
  for (const k in s) if (s[k].length > PLOT_POINTS) s[k].shift();
  const t = f.totals, r = view.replay;
  const reward = r ? `drop reward ${t.reward.toFixed(1)}` : `cumulative reward ${t.reward.toFixed(1)}`;
  $("perftext").textContent = `t ${f.t.toFixed(0)} s · ${reward} · drops ${t.drops} (${t.paying} paying) · recharges ${t.recharges} · flat ${t.out_of_energy} · crashes ${t.crashes}`;
  if (r) {
    if (r.totals) $("perftext").textContent += ` — the whole run (metrics.json): cumulative reward ${r.totals.cumulative_reward.toFixed(1)}, drops ${r.totals.drops}`;
    if (!seeking) { $("seek").value = f.step; showStep(f.step); }
    const atEnd = f.step >= r.last_step && m.control.paused;
    if (atEnd) banner(`Replay at its end: step ${f.step} — press Play to watch it again`, true);
    else if (view.connected) banner(null);
  }
  view.perfScale = Math.max(view.perfScale || 50, t.reward * 1.25);
  $("perffill").style.width = `${Math.max(0, Math.min(100, 100 * t.reward / view.perfScale))}%`;
}

// ---- drawing ----
const on = (id) => $(id).checked;
function valueColour(v) { return `hsl(${Math.round(120 * v)}, 85%, 42%)`; }
function draw(now) {
  view.draws += 1;
  const st = view.static, f = view.frame;
  ctx.setTransform(1, 0, 0, 1, 0, 0);
  ctx.fillStyle = "#b9b3a3"; ctx.fillRect(0, 0, canvas.width, canvas.height);
  if (st) {
    const follow = $("follow").value;
    if (f && follow !== "" && f.drones[+follow]) { cam.cx = f.drones[+follow].x; cam.cy = f.drones[+follow].y; }
    const [left, top] = toPx(-st.side_m / 2, st.side_m / 2), w = st.side_m * cam.scale;
    ctx.imageSmoothingEnabled = cam.scale < 1.5;
    if (layers.terrain.complete) ctx.drawImage(layers.terrain, left, top, w, w);
    if (on("t-height") && layers.height.complete) { ctx.globalAlpha = 0.85; ctx.drawImage(layers.height, left, top, w, w); }
    if (on("t-value") && layers.value.complete) { ctx.globalAlpha = 0.8; ctx.drawImage(layers.value, left, top, w, w); }
    ctx.globalAlpha = 1;
    const [sx, sy] = toPx(st.station[0], st.station[1]);
    ctx.fillStyle = "#fff"; ctx.strokeStyle = "#b3261e"; ctx.lineWidth = 3;
    ctx.beginPath(); ctx.arc(sx, sy, Math.max(6, st.service_radius_m * cam.scale), 0, 7); ctx.fill(); ctx.stroke();
  }
  if (st && f) {
    const px = devicePixelRatio;
    if (on("t-trails")) {
      ctx.lineWidth = 1.5 * px; ctx.globalAlpha = 0.75;
      view.trails.forEach((tr, i) => {
        if (tr.length < 2) return;
        ctx.strokeStyle = PALETTE[i % PALETTE.length]; ctx.beginPath();
        tr.forEach(([x, y], k) => { const [a, b] = toPx(x, y); k ? ctx.lineTo(a, b) : ctx.moveTo(a, b); });
        ctx.stroke();
      });
      ctx.globalAlpha = 1;
    }
    if (on("t-drops")) {
      for (const d of view.drops) {
        const [a, b] = toPx(d.x, d.y);
        ctx.fillStyle = valueColour(d.value); ctx.strokeStyle = "#111"; ctx.lineWidth = px;
        ctx.beginPath(); ctx.arc(a, b, (4.5 + 3 * d.value) * px, 0, 7); ctx.fill(); ctx.stroke();
      }
    }
    if (on("t-comms")) {
      for (const [from, to, msg] of f.edges) {
        const p = f.drones[from], q = f.drones[to];
        const [a, b] = toPx(p.x, p.y), [c, d] = toPx(q.x, q.y);
        ctx.strokeStyle = msg ? "rgba(0,200,230,0.95)" : "rgba(0,200,230,0.35)";
        ctx.lineWidth = (msg ? 2 : 1) * px;
        ctx.beginPath(); ctx.moveTo(a, b); ctx.lineTo(c, d); ctx.stroke();
        if (msg) { // a message on its way, sender to hearer
          const k = (now / 900 + from * 0.13) % 1;
          ctx.fillStyle = "#e0fbff";
          ctx.beginPath(); ctx.arc(a + (c - a) * k, b + (d - b) * k, 2.5 * px, 0, 7); ctx.fill();
        }
      }
    }
    f.drones.forEach((d, i) => {
      const [a, b] = toPx(d.x, d.y), r = 7 * px, yaw = d.yaw * Math.PI / 180;
      ctx.save(); ctx.translate(a, b); ctx.rotate(yaw);
      ctx.fillStyle = d.down ? "#777" : PALETTE[i % PALETTE.length]; ctx.strokeStyle = "#fff"; ctx.lineWidth = 1.5 * px;
      ctx.beginPath(); ctx.moveTo(0, -r); ctx.lineTo(r * 0.7, r * 0.8); ctx.lineTo(0, r * 0.4); ctx.lineTo(-r * 0.7, r * 0.8);
      ctx.closePath(); ctx.fill(); ctx.stroke(); ctx.restore();
      if (on("t-tags")) {
        const lines = [`#${d.id} ${d.mode}${d.armed ? "" : " (disarmed)"}`,
          `bat ${(100 * d.battery).toFixed(0)}% ${d.seed ? "seed" : "no seed"}`,
          `${d.speed.toFixed(1)} m/s ${d.climb >= 0 ? "+" : ""}${d.climb.toFixed(1)} · ${d.agl.toFixed(0)} m agl`];
        ctx.font = `${11 * px}px system-ui, sans-serif`;
        const w = Math.max(...lines.map((l) => ctx.measureText(l).width)) + 8 * px, h = 13 * px * lines.length + 4 * px;
        ctx.fillStyle = "rgba(255,253,246,0.88)"; ctx.fillRect(a + 10 * px, b - h / 2, w, h);
        ctx.fillStyle = "#1d2a24";
        lines.forEach((l, k) => ctx.fillText(l, a + 14 * px, b - h / 2 + 13 * px * (k + 1) - 2 * px));
      }
    });
  }
  plots();
  requestAnimationFrame(draw);
}

function plot(id, series, colours, fixedMax) {
  const c = $(id), g = c.getContext("2d");
  const w = (c.width = c.clientWidth * devicePixelRatio), h = (c.height = c.clientHeight * devicePixelRatio);
  g.clearRect(0, 0, w, h);
  const n = series[0] ? series[0].length : 0;
  if (n < 2) return;
  let max = fixedMax || Math.max(1e-9, ...series.flat());
  let min = fixedMax ? 0 : Math.min(0, ...series.flat());
  series.forEach((s, k) => {
    g.strokeStyle = colours[k % colours.length]; g.lineWidth = devicePixelRatio; g.beginPath();
    s.forEach((v, i) => { const x = i / (n - 1) * w, y = h - 2 - (v - min) / (max - min || 1) * (h - 4); i ? g.lineTo(x, y) : g.moveTo(x, y); });
    g.stroke();
  });
  g.fillStyle = "#555"; g.font = `${10 * devicePixelRatio}px system-ui`;
  g.fillText(fixedMax ? `${fixedMax * 100}%` : max.toFixed(max < 10 ? 1 : 0), 3, 11 * devicePixelRatio);
}
let plotAt = 0;
function plots() {
  const now = performance.now();
  if (now - plotAt < 250) return;
  const dt = (now - bytesAt) / 1000;
  view.bytesPerS = bytes / dt; bytes = 0; bytesAt = now;
  view.fps = view.draws / ((now - plotAt) / 1000 || 1); view.draws = 0; plotAt = now;
  const s = view.series;
  plot("plot-drops", [s.drops, s.paying], ["#333", "#2f7d4f"]);
  plot("plot-reward", [s.reward], ["#2f7d4f"]);
  const n = s.battery.length ? s.battery[s.battery.length - 1].length : 0;
  plot("plot-battery", Array.from({ length: n }, (_, i) => s.battery.map((b) => b[i])), PALETTE, 1);
  const f = view.frame;
  $("stats").textContent = f ? `step ${f.step}  sim ${f.t.toFixed(1)} s\nframes ${view.frames}  ${view.fps.toFixed(0)} fps  ${(view.bytesPerS / 1024).toFixed(1)} kB/s` : "";
}

connect();
requestAnimationFrame(draw);
