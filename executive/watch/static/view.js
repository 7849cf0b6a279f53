// compservo view: the tree as executive/render.py draws it, coloured by BT.CPP status; plan, parts, blackboard,
// wrist image. Live: server-sent events from /events. Replay: the whole timeline arrives once; the slider steps it.
"use strict";
const FILL = {1: "#ffd54f", 2: "#81c784", 3: "#e57373", 4: "#b0bec5"};
const NAME = {0: "IDLE", 1: "RUNNING", 2: "SUCCESS", 3: "FAILURE", 4: "SKIPPED"};
const COL = 178, ROW = 78, BOX_W = 160, BOX_H = 44;
let tree = null, replay = null;
const $ = (id) => document.getElementById(id);
const esc = (s) => String(s).replace(/[&<>"]/g, (c) => ({"&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;"}[c]));

function drawTree(t) {
  tree = t;
  $("title").textContent = t.title || "";
  const svg = $("svg"), W = Math.max(1, t.columns) * COL + 20, H = t.depth * ROW + 20;
  svg.setAttribute("width", W); svg.setAttribute("height", H); svg.setAttribute("viewBox", `0 0 ${W} ${H}`);
  const at = {};
  for (const n of t.nodes) at[n.uid] = [10 + n.x * COL + COL / 2, 10 + n.depth * ROW + BOX_H / 2];
  let out = "";
  for (const n of t.nodes) if (n.parent !== null && at[n.parent]) {
    const [x0, y0] = at[n.parent], [x1, y1] = at[n.uid];
    out += `<line x1="${x0}" y1="${y0 + BOX_H / 2}" x2="${x1}" y2="${y1 - BOX_H / 2}" stroke="#555"/>`;
  }
  for (const n of t.nodes) {
    const [x, y] = at[n.uid];
    const lines = n.label.map((l, i) => `<text x="${x}" y="${y - 6 * (n.label.length - 1) + 12 * i + 4}" ` +
      `text-anchor="middle">${esc(l)}</text>`).join("");
    out += `<g class="node" id="n${n.uid}" data-uid="${n.uid}" data-status="0"><title>${esc(n.path)} (uid ${n.uid})</title>` +
      `<rect x="${x - BOX_W / 2}" y="${y - BOX_H / 2}" width="${BOX_W}" height="${BOX_H}" rx="8" ` +
      `fill="${n.fill}" stroke="#333"/>${lines}</g>`;
  }
  svg.innerHTML = out;
}

function colour(shown) {  // shown: per uid - 1, BT.CPP's buffer values (10 + previous when back to IDLE)
  if (!tree) return;
  for (const n of tree.nodes) {
    const g = $("n" + n.uid), s = shown[n.uid - 1] || 0, rect = g.firstElementChild.nextElementSibling;
    g.dataset.status = s;
    const raw = s >= 10 ? 0 : s, before = s >= 10 ? s - 10 : 0;
    rect.setAttribute("fill", FILL[raw] || n.fill);
    rect.setAttribute("stroke", before ? FILL[before] : "#333");
    rect.setAttribute("stroke-width", raw ? 2.5 : before ? 3 : 1);
    rect.setAttribute("stroke-dasharray", before ? "5 3" : "");
    g.querySelector("title").textContent = `${n.path} (uid ${n.uid}): ${NAME[raw]}` + (before ? ` after ${NAME[before]}` : "");
  }
  // What the page showed after each update (uid -> fill), for whoever checks the page (the browser test).
  const fills = {};
  for (const n of tree.nodes) fills[n.uid] = $("n" + n.uid).firstElementChild.nextElementSibling.getAttribute("fill");
  shownLog.push(fills);
  if (shownLog.length > 2000) shownLog.shift();
}
const shownLog = window.compservoHistory = [];

function showPlan(p) {
  if (!p) return;
  const plan = p.plan;
  $("plan").innerHTML = !plan ? "no plan yet" :
    `<div>tick ${plan.tick} (${esc(plan.why)}), cost ${plan.cost === null ? "random choice" : Number(plan.cost).toFixed(3)}</div><ol>` +
    plan.parts.map((q, i) => `<li>${esc(q)}${plan.scores[i] !== undefined && plan.scores[i] !== null ?
      " &nbsp;edge score " + Number(plan.scores[i]).toFixed(3) : ""}</li>`).join("") + "</ol>" +
    (plan.goal_score !== null && plan.goal_score !== undefined ? `<div>goal edge score ${Number(plan.goal_score).toFixed(3)}</div>` : "");
  $("parts").innerHTML = !p.parts.length ? "none done yet" : "<table>" + p.parts.map((q) =>
    `<tr><td>tick ${q.tick}</td><td>${esc(q.part)} ${q.done ? "done" : "FAILED: " + esc(q.reason)}</td></tr>`).join("") + "</table>";
}

function showBlackboard(bb) {
  const rows = [];
  for (const [inst, entries] of Object.entries(bb)) for (const [k, v] of Object.entries(entries))
    rows.push(`<tr><td>${esc(inst)}/${esc(k)}</td><td>${esc(v)}</td></tr>`);
  $("blackboard").innerHTML = rows.length ? "<table>" + rows.join("") + "</table>" : "-";
}

function clock(tick, t_us) {  // a log BT.CPP wrote has wall-clock times and no ticks: frames and seconds then
  $("clock").textContent = replay && !replay.per_tick ? `${(t_us / 1e6).toFixed(3)} s after the first timestamp` :
    `tick ${tick}, ${(t_us / 1e6).toFixed(2)} s robot time`;
}

function replayAt(i) {  // statuses after frame i, from the transitions of frames 0..i
  const raw = [], shown = [];
  for (let k = 0; k <= i && k < replay.frames.length; k++)
    for (const [uid, s] of replay.frames[k][1]) {
      const before = raw[uid - 1] || 0;
      shown[uid - 1] = s === 0 && before !== 0 ? 10 + before : s;
      raw[uid - 1] = s;
    }
  colour(shown);
  const t = replay.frames.length ? replay.frames[Math.min(i, replay.frames.length - 1)][0] : 0;
  clock(replay.per_tick ? i + 1 : i, t);
  let entry = null;
  for (const e of replay.timeline) if (e.t_us <= t) entry = e;
  showPlan(entry || {plan: null, parts: []});
  let image = null;
  for (const im of replay.images) if (im[0] <= t) image = im;
  if (image && $("wrist").dataset.name !== image[1]) {
    $("wrist").dataset.name = image[1]; $("wrist").src = "replay-image/" + image[1];
    $("wrist").alt = `wrist camera at ${(image[0] / 1e6).toFixed(2)} s`;
  }
  $("slidertext").textContent = `frame ${i + 1} of ${replay.frames.length}` +
    (replay.result ? ` - episode ${replay.result.success ? "succeeded" : "failed"} after ${replay.result.ticks} ticks` : "");
}

function setupReplay(r) {
  replay = r;
  $("timeline").style.display = "block";
  const s = $("slider");
  s.max = Math.max(0, r.frames.length - 1);
  const wanted = new URLSearchParams(location.search).get("frame");   // ?frame=N opens the replay at frame N
  s.value = wanted !== null && Number.isFinite(Number(wanted)) ? Math.min(Math.max(0, Number(wanted)), s.max) : s.max;
  s.oninput = () => replayAt(Number(s.value));
  replayAt(Number(s.value));
  $("state").textContent = "replay"; $("state").className = "ended";
  if (!r.images.length) {
    $("wrist").alt = "the log keeps no images"; $("wrist").style.display = "none";
    $("wrist").insertAdjacentText("afterend", "the log keeps no images (run --btlog-images keeps them)");
  }
}

function connect() {
  const es = new EventSource("events");
  const on = (kind, f) => es.addEventListener(kind, (e) => f(JSON.parse(e.data)));
  es.onopen = () => { $("state").textContent = replay ? "replay" : "live"; $("state").className = "live"; };
  es.onerror = () => { $("state").textContent = "connection lost, reconnecting"; $("state").className = "lost"; };
  on("tree", drawTree);
  on("status", (s) => { if (!replay) { colour(s.shown); clock(s.tick, s.t_us); } });
  on("plan", (p) => { if (!replay) showPlan(p); });
  on("blackboard", showBlackboard);
  on("image", (m) => { $("wrist").src = `image.png?tick=${m.tick}`; $("wrist").alt = `wrist camera, tick ${m.tick}`; });
  on("end", (m) => { $("state").textContent = `run ended (${m.status}) after tick ${m.tick}`; $("state").className = "ended"; });
  on("replay", setupReplay);
}
connect();
