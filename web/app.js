// The cellvisor dashboard: a JSON-RPC 2.0 client of cellvisord over the WebSocket at /api.
// It uses only the public API (docs/api.md); every figure on the page comes from a reply or
// an event notification.
"use strict";

const $ = (sel) => document.querySelector(sel);
const MAX_EVENTS = 500;

const rpc = {
  ws: null,
  nextId: 1,
  pending: new Map(),
  call(method, params) {
    return new Promise((resolve, reject) => {
      if (!this.ws || this.ws.readyState !== WebSocket.OPEN) return reject({ code: 0, message: "not connected" });
      const id = this.nextId++;
      this.pending.set(id, { resolve, reject });
      const msg = { jsonrpc: "2.0", id, method };
      if (params !== undefined) msg.params = params;
      this.ws.send(JSON.stringify(msg));
    });
  },
};

const view = { kinds: {}, commands: [], mode: "", retry: 500, refreshTimer: null };

function text(el, s) { el.textContent = s; }

function showError(e) {
  if (!e) return text($("#error"), "");
  const detail = e.data && e.data.state ? ` (state ${e.data.state})` : "";
  text($("#error"), `${e.message || "error"}${detail}`);
}

function connect() {
  const url = (location.protocol === "https:" ? "wss://" : "ws://") + location.host + "/api";
  const ws = new WebSocket(url);
  rpc.ws = ws;
  text($("#link"), "connecting…");
  ws.onopen = async () => {
    view.retry = 500;
    text($("#link"), "connected");
    const token = sessionStorage.getItem("cellvisor-token");
    if (token) await login(token, true);
    await start();
  };
  ws.onmessage = (m) => {
    let msg;
    try { msg = JSON.parse(m.data); } catch { return; }
    if (msg.id !== undefined && msg.id !== null && rpc.pending.has(msg.id)) {
      const p = rpc.pending.get(msg.id);
      rpc.pending.delete(msg.id);
      if (msg.error) p.reject(msg.error); else p.resolve(msg.result);
    } else if (msg.method === "event") {
      onEvent(msg.params);
    } else if (msg.method === "lagged") {
      logLine(`events from seq ${msg.params.first_missed} were missed; refreshing`, "fault");
      refreshSoon();
    }
  };
  ws.onclose = () => {
    for (const p of rpc.pending.values()) p.reject({ code: 0, message: "connection closed" });
    rpc.pending.clear();
    text($("#link"), `disconnected; retrying in ${(view.retry / 1000).toFixed(1)} s`);
    setTimeout(connect, view.retry);
    view.retry = Math.min(view.retry * 2, 10000);
  };
}

async function login(token, quiet) {
  try {
    const r = await rpc.call("session.login", { token });
    sessionStorage.setItem("cellvisor-token", token);
    text($("#role"), `logged in as ${r.role}`);
    return true;
  } catch (e) {
    sessionStorage.removeItem("cellvisor-token");
    text($("#role"), quiet ? "" : `login refused: ${e.message}`);
    return false;
  }
}

async function start() {
  try {
    await refresh();
    await rpc.call("events.subscribe", {});
  } catch (e) {
    if (e.code === -32001) text($("#role"), "this server needs a token to read the cell");
    else showError(e);
  }
}

async function refresh() {
  const [describe, state, marking, devices] = await Promise.all([
    rpc.call("cell.describe"), rpc.call("cell.state"), rpc.call("net.marking"), rpc.call("device.list"),
  ]);
  text($("#cell-name"), describe.cell);
  document.title = `${describe.cell} — cellvisor`;
  view.kinds = {};
  for (const p of describe.net.places) view.kinds[p.name] = p.kind;
  showState(state);
  showMarking(marking);
  showDevices(devices);
  showProperties(describe.properties || []);
}

// One row per stated property: its formula, the start-up analysis' verdict (with the firing
// sequence of a violation on hover) and, for a watched invariant, what the run has shown.
function showProperties(list) {
  const body = $("#properties tbody");
  body.replaceChildren();
  view.propertyRows = {};
  for (const p of list) {
    const tr = document.createElement("tr");
    tr.dataset.property = p.name;
    const cells = [p.name, p.text, p.verdict, p.watched ? "watched" : "proved before start only"];
    cells.forEach((v, i) => {
      const td = document.createElement("td");
      td.textContent = v;
      if (i === 2) {
        td.className = `verdict ${String(p.verdict).replace(/\s+/g, "-")}`;
        if (p.counterexample) td.title = `counterexample: ${p.counterexample.join(" → ")}`;
      }
      if (i === 3) td.className = "subtle";
      tr.append(td);
    });
    body.append(tr);
    view.propertyRows[p.name] = tr;
  }
  if (list.length === 0) {
    const tr = document.createElement("tr");
    const td = document.createElement("td");
    td.colSpan = 4;
    td.className = "subtle";
    td.textContent = "this cell states no properties";
    tr.append(td);
    body.append(tr);
  }
}

function showViolation(e) {
  const tr = view.propertyRows && view.propertyRows[e.property];
  if (!tr) return;
  const td = tr.cells[3];
  td.textContent = `violated after ${e.after}`;
  td.className = "fault";
}

function refreshSoon() {
  if (view.refreshTimer) return;
  view.refreshTimer = setTimeout(async () => {
    view.refreshTimer = null;
    try {
      const [state, marking, devices] = await Promise.all([
        rpc.call("cell.state"), rpc.call("net.marking"), rpc.call("device.list"),
      ]);
      showState(state);
      showMarking(marking);
      showDevices(devices);
    } catch (e) { showError(e); }
  }, 100);
}

function showState(s) {
  const el = $("#state");
  text(el, s.state);
  el.className = `badge state ${s.state}`;
  text($("#mode"), s.mode);
  view.mode = s.mode;
  if (typeof s.time === "number") text($("#clock"), `t = ${s.time.toFixed(1)} s${s.virtual_time ? " (virtual)" : ""}`);
  text($("#reason"), s.reason || "");
  const box = $("#commands");
  box.replaceChildren();
  for (const c of s.commands || []) {
    const b = document.createElement("button");
    b.textContent = c;
    b.onclick = () => command({ command: c.toLowerCase() });
    box.append(b);
  }
}

function showMarking(m) {
  const body = $("#marking tbody");
  body.replaceChildren();
  for (const [place, tokens] of Object.entries(m.places)) {
    const tr = document.createElement("tr");
    for (const [v, cls] of [[place, ""], [view.kinds[place] || "", "subtle"], [tokens, "num"]]) {
      const td = document.createElement("td");
      td.textContent = v;
      if (cls) td.className = cls;
      tr.append(td);
    }
    body.append(tr);
  }
  const enabled = $("#enabled");
  enabled.replaceChildren();
  for (const t of m.enabled) {
    const b = document.createElement("button");
    b.textContent = t;
    b.title = view.mode === "Manual" ? "fire this transition" : "firing by hand needs Manual mode";
    b.disabled = view.mode !== "Manual";
    b.onclick = () => rpc.call("net.fire", { transition: t }).then(showMarking, showError);
    enabled.append(b);
  }
  const running = $("#running");
  running.replaceChildren();
  for (const s of m.running) {
    const li = document.createElement("li");
    li.textContent = `${s.transition || "manual"}: ${s.device}.${s.instruction}${s.workpiece ? ` (workpiece ${s.workpiece})` : ""}`;
    running.append(li);
  }
}

function showDevices(list) {
  const body = $("#devices tbody");
  body.replaceChildren();
  for (const d of list) {
    const tr = document.createElement("tr");
    for (const v of [d.name, d.type, d.state, d.fault ? `${d.fault.code || ""} ${d.fault.message || ""}` : ""]) {
      const td = document.createElement("td");
      td.textContent = v;
      tr.append(td);
    }
    body.append(tr);
  }
}

function describeEvent(e) {
  const d = e;  // an event carries its data beside seq, time and kind
  switch (e.kind) {
    case "state": return `state ${d.from || ""} → ${d.state}${d.reason ? ` (${d.reason})` : ""}`;
    case "mode": return `mode ${d.mode}`;
    case "step.start": return `start ${d.transition || "manual"}  ${d.device}.${d.instruction}${d.workpiece ? `  workpiece ${d.workpiece}` : ""}`;
    case "step.complete": return `done  ${d.transition || "manual"}  ${d.device}.${d.instruction}  (${Number(d.duration).toFixed(2)} s)`;
    case "step.fail": return `FAIL  ${d.transition || "manual"}  ${d.device}.${d.instruction}: ${d.error ? d.error.message : ""}`;
    case "fire": return `fire  ${d.transition}${d.event ? ` on ${d.device}.${d.event}` : ""}`;
    case "device.state": return `device ${d.device} ${d.state}${d.detail ? ` (${d.detail})` : ""}`;
    case "device.event": return `event ${d.device}.${d.event}`;
    case "device.fault": return `FAULT ${d.device}: ${d.code} ${d.message}`;
    case "estop": return `E-STOP ${d.reason || ""}`;
    case "property.violated": return `VIOLATED property ${d.property} after ${d.after}: ${d.formula}`;
    default: return `${e.kind} ${JSON.stringify(d)}`;
  }
}

function logLine(s, cls, seq) {
  const ol = $("#events");
  const li = document.createElement("li");
  li.textContent = s;
  if (seq !== undefined) li.value = seq;
  if (cls) li.className = cls;
  ol.append(li);
  while (ol.children.length > MAX_EVENTS) ol.firstElementChild.remove();
  ol.scrollTop = ol.scrollHeight;
}

function onEvent(e) {
  const cls = e.kind === "step.fail" ? "fail"
    : e.kind === "device.fault" || e.kind === "estop" || e.kind === "property.violated" ? "fault" : "";
  if (e.kind === "property.violated") showViolation(e);
  logLine(`${e.time.toFixed(3).padStart(10)}  ${describeEvent(e)}`, cls, e.seq);
  if (typeof e.time === "number") text($("#clock"), `t = ${e.time.toFixed(1)} s`);
  refreshSoon();
}

function command(params) {
  showError(null);
  rpc.call("cell.command", params).then(showState, showError);
}

$("#login").addEventListener("submit", async (ev) => {
  ev.preventDefault();
  if (await login($("#token").value, false)) await start();
  $("#token").value = "";
});
for (const b of document.querySelectorAll("[data-mode]")) b.onclick = () => command({ mode: b.dataset.mode });
$("#estop").onclick = () => rpc.call("cell.estop", { reason: "dashboard e-stop" }).then(showState, showError);

connect();
