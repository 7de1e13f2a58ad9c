// The cellvisor dashboard: a JSON-RPC 2.0 client of cellvisord over the WebSocket at /api.
// It uses only the public API (docs/api.md); every figure on the page comes from a reply or an
// event notification. docs/dashboard.md says what each view shows.
import "./style.css";
import { Rpc } from "./rpc.js";
import { CellScene } from "./scene.js";
import { NetView } from "./net.js";
import { DeviceCards } from "./devices.js";
import { History } from "./history.js";

const $ = (sel) => document.querySelector(sel);
const MAX_EVENTS = 500;
// How often the page asks device.status: a drawn robot while it moves, and every device else.
const MOVING_STATUS_MS = 40;
const IDLE_STATUS_MS = 500;
const OPERATOR_ROLES = new Set(["operator", "admin"]);

const view = {
  role: "none",
  state: null,
  mode: "",
  held: false,
  describe: null,
  transitions: new Map(),
  models: new Map(),
  devices: [],
  running: new Set(),   // devices with a step running
  pollers: new Map(),
  generation: 0,        // bumped at every (re)connect: pollers of an old link stop
  refreshTimer: null,
  selected: null,
  eventsSeen: 0,
};

const rpc = new Rpc({
  onOpen: () => {
    view.generation += 1;
    $("#banner").hidden = true;
    text($("#link"), "connected");
    $("#link").className = "badge ok";
    (async () => {
      const token = sessionStorage.getItem("cellvisor-token");
      if (token) await login(token, true);
      await start();
    })();
  },
  onClose: (delay) => {
    view.generation += 1;
    const banner = $("#banner");
    banner.hidden = false;
    banner.textContent = `The link to cellvisord is lost; reconnecting in ${(delay / 1000).toFixed(1)} s. What the page shows may be out of date.`;
    text($("#link"), "disconnected");
    $("#link").className = "badge bad";
    updateButtons();
  },
  onEvent: (e) => onEvent(e),
  onLagged: (p) => {
    logLine(`events from seq ${p.first_missed} were missed; refreshing`, "fault");
    refreshSoon();
  },
});

const scene = new CellScene($("#view3d"), $("#view3d-note"));
const net = new NetView($("#net"), (t) => selectTransition(t));
const cards = new DeviceCards($("#devices"), {
  execute: (device, instruction, args) => rpc.call("device.execute", { device, instruction, args }),
  allowed: () => {
    if (!rpc.connected) return { ok: false, why: "not connected to cellvisord" };
    if (!OPERATOR_ROLES.has(view.role)) return { ok: false, why: "needs the operator role" };
    if (view.mode !== "Manual") return { ok: false, why: "running an instruction by hand needs Manual mode" };
    if (view.state === "Execute") return { ok: false, why: "not while the cell is in Execute" };
    return { ok: true, why: "" };
  },
});
const history = new History({ gantt: $("#gantt"), stats: $("#history-stats"), journal: $("#journal-box"), plot: $("#joint-plot") },
  rpc, (e) => describeEvent(e));

function text(el, s) {
  el.textContent = s;
}

function showError(e) {
  if (!e) return text($("#error"), "");
  const detail = e.data && e.data.state ? ` (state ${e.data.state})` : "";
  text($("#error"), `${e.message || "error"}${detail}`);
}

async function login(token, quiet) {
  try {
    const r = await rpc.call("session.login", { token });
    sessionStorage.setItem("cellvisor-token", token);
    view.role = r.role;
    text($("#role"), `logged in as ${r.role}`);
    updateButtons();
    return true;
  } catch (e) {
    sessionStorage.removeItem("cellvisor-token");
    view.role = "none";
    text($("#role"), quiet ? "" : `login refused: ${e.message}`);
    updateButtons();
    return false;
  }
}

async function start() {
  try {
    await refresh(true);
    await rpc.call("events.subscribe", {});
  } catch (e) {
    if (e.code === -32001) text($("#role"), "this server needs a token to read the cell");
    else showError(e);
  }
}

// Everything the page shows, read again; `full` also rebuilds the net, the scene and the cards.
async function refresh(full) {
  const [state, marking, devices] = await Promise.all([
    rpc.call("cell.state"), rpc.call("net.marking"), rpc.call("device.list"),
  ]);
  if (full) {
    const describe = await rpc.call("cell.describe");
    view.describe = describe;
    text($("#cell-name"), describe.cell);
    document.title = `${describe.cell} — cellvisor`;
    view.transitions = new Map(describe.net.transitions.map((t) => [t.name, t]));
    const models = new Map();
    for (const d of devices) {
      try {
        const m = await rpc.call("device.model", { device: d.name });
        if (m.model) models.set(d.name, m.model);
      } catch (e) {
        if (e.code !== -32601) throw e;  // a server without device.model draws no robots
      }
    }
    view.models = models;
    view.devices = devices;
    net.setNet(describe.net);
    cards.setDevices(devices, models);
    cards.updateManual();
    scene.setCell(describe.frames, models);
    if (scene.available)
      $("#view3d-note").textContent = models.size === 0
        ? "No device of this cell describes a model to draw (device.model); the cell's frames are shown."
        : `${[...models.keys()].join(", ")} drawn from the models their devices describe; drag to orbit, right-drag to pan, wheel to zoom.`;
    showProperties(describe.properties || []);
    startPollers(devices);
    history.reset(devices).catch((e) => { if (rpc.connected) showError(e); });
  }
  showState(state);
  showMarking(marking);
  for (const d of devices) cards.showListed(d);
  showDeviceTable(devices);
}

function refreshSoon() {
  if (view.refreshTimer) return;
  view.refreshTimer = setTimeout(async () => {
    view.refreshTimer = null;
    try {
      await refresh(false);
    } catch (e) {
      if (rpc.connected) showError(e);
    }
  }, 80);
}

// device.status of each device, one request at a time per device: a drawn robot often while it
// runs a step, the others (and idle robots) twice a second.
function startPollers(devices) {
  view.generation += 1;  // the pollers of an earlier read stop
  const generation = view.generation;
  for (const d of devices) {
    const poll = async () => {
      if (generation !== view.generation || !rpc.connected) return;
      let delay = IDLE_STATUS_MS;
      try {
        const s = await rpc.call("device.status", { device: d.name });
        cards.showStatus(s);
        scene.update(d.name, s.status);
        if (view.models.has(d.name)) history.addStatus(d.name, s.status);
        if (view.models.has(d.name) && (s.running > 0 || view.running.has(d.name))) delay = MOVING_STATUS_MS;
      } catch (e) {
        if (!rpc.connected) return;
      }
      setTimeout(poll, delay);
    };
    poll();
  }
}

function updateButtons() {
  const may = OPERATOR_ROLES.has(view.role) && rpc.connected;
  const why = !rpc.connected ? "not connected to cellvisord"
    : may ? "" : `needs the operator role (${view.role === "none" ? "not logged in" : `logged in as ${view.role}`})`;
  for (const b of document.querySelectorAll("#commands button")) {
    b.disabled = !may;
    b.title = may ? `send ${b.textContent.toLowerCase()} (valid in ${view.state || "this state"})` : why;
  }
  for (const b of document.querySelectorAll("[data-mode]")) {
    const current = view.mode.toLowerCase() === b.dataset.mode;
    b.disabled = !may || current;
    b.title = current ? `already in ${view.mode} mode` : may ? `switch to ${b.dataset.mode} mode` : why;
  }
  $("#estop").disabled = false;  // an e-stop is always accepted, by any role
  cards.updateManual();
  renderTransitionInfo();
}

function showState(s) {
  const el = $("#state");
  text(el, s.state);
  el.className = `badge state ${s.state}`;
  text($("#mode"), s.mode);
  view.state = s.state;
  view.mode = s.mode;
  view.held = /^(Held|Holding|Suspended|Suspending|Stopping|Stopped|Aborting|Aborted)$/.test(s.state);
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
  updateButtons();
}

function showMarking(m) {
  view.marking = m;
  net.showMarking(m, view.held);
  view.running = new Set(m.running.map((s) => s.device));
  const body = $("#marking tbody");
  body.replaceChildren();
  const kinds = {};
  if (view.describe) for (const p of view.describe.net.places) kinds[p.name] = p.kind;
  for (const [place, tokens] of Object.entries(m.places)) {
    const tr = document.createElement("tr");
    for (const [v, cls] of [[place, ""], [kinds[place] || "", "subtle"], [tokens, "num"]]) {
      const td = document.createElement("td");
      td.textContent = v;
      if (cls) td.className = cls;
      tr.append(td);
    }
    body.append(tr);
  }
  const running = $("#running");
  running.replaceChildren();
  for (const s of m.running) {
    const li = document.createElement("li");
    li.textContent = `${s.transition || "manual"}: ${s.device}.${s.instruction}${s.workpiece ? ` (workpiece ${s.workpiece})` : ""}`;
    running.append(li);
  }
  renderTransitionInfo();
}

function selectTransition(t) {
  view.selected = t.name;
  renderTransitionInfo();
}

// The selected transition: its device, instruction and arguments, its arcs, and in Manual mode
// a button that fires it when it is enabled.
function renderTransitionInfo() {
  const box = $("#transition-info");
  const t = view.selected && view.transitions.get(view.selected);
  if (!t) {
    box.replaceChildren(Object.assign(document.createElement("p"), { className: "subtle", textContent: "Click a transition to see its step." }));
    return;
  }
  const dl = document.createElement("dl");
  const add = (k, v) => {
    const dt = document.createElement("dt");
    dt.textContent = k;
    const dd = document.createElement("dd");
    dd.textContent = v;
    dl.append(dt, dd);
  };
  add("transition", t.name);
  if (t.do) {
    add("device", t.do.device);
    add("instruction", t.do.instruction);
    add("args", JSON.stringify(t.do.args || {}));
    if (t.do.timeout_s) add("timeout", `${t.do.timeout_s} s`);
  } else if (t.when) {
    add("fires on", `${t.when.device}.${t.when.event}`);
  } else {
    add("step", "none (fires at once)");
  }
  const arcs = (o) => Object.entries(o || {}).map(([p, w]) => (w > 1 ? `${w}×${p}` : p)).join(", ") || "—";
  add("takes", arcs(t.in));
  add("gives", arcs(t.out));
  if (t.fail) add("on failure", arcs(t.fail));
  const m = view.marking;
  const enabled = m && m.enabled.includes(t.name);
  const step = m && m.running.find((s) => s.transition === t.name);
  add("now", step ? `running${step.workpiece ? ` workpiece ${step.workpiece}` : ""}` : enabled ? "enabled" : "not enabled");
  const fire = document.createElement("button");
  fire.textContent = "Fire";
  fire.id = "fire";
  const manual = view.mode === "Manual";
  const may = OPERATOR_ROLES.has(view.role);
  fire.disabled = !(manual && enabled && may && rpc.connected);
  fire.title = !manual ? "firing by hand needs Manual mode" : !may ? "needs the operator role" : !enabled ? "not enabled now" : "fire this transition";
  fire.onclick = () => rpc.call("net.fire", { transition: t.name }).then(showMarking, showError);
  box.replaceChildren(dl, fire);
}

function showDeviceTable(list) {
  const body = $("#device-table tbody");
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

function describeEvent(d) {
  switch (d.kind) {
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
    case "handover.received": return `handover ${d.place} ← ${d.from ? d.from.cell : ""}: workpiece ${d.workpiece}`;
    case "handover.acked": return `handover ${d.place} → ${d.by}: workpiece ${d.workpiece} acknowledged`;
    default: return `${d.kind} ${JSON.stringify(d)}`;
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
  view.eventsSeen += 1;
  const cls = e.kind === "step.fail" ? "fail"
    : e.kind === "device.fault" || e.kind === "estop" || e.kind === "property.violated" ? "fault" : "";
  if (e.kind === "property.violated") showViolation(e);
  if (e.kind === "step.start" && e.transition) net.stepStarted(e.transition);
  if (e.kind === "step.start") view.running.add(e.device);
  if (e.kind === "step.fail" && e.transition) net.stepFailed(e.transition);
  if (e.kind === "device.fault") cards.fault(e.device, { code: e.code, message: e.message });
  history.onEvent(e);
  if (e.kind === "cell.reloaded" || e.kind === "run") {
    refresh(true).catch(showError);
  }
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
$("#estop").onclick = () => {
  if (!rpc.connected) return showError({ message: "not connected: the e-stop could not be sent; use the cell's hardware e-stop" });
  rpc.call("cell.estop", { reason: "dashboard e-stop" }).then(showState, showError);
};

// What a test (or a person at the console) can read back: the 3D scene's objects as they are,
// and a figure of the view's frame rate.
window.cellvisor = {
  scene: () => scene.snapshot(),
  fps: (ms = 2000) => scene.measure(ms),
  eventsSeen: () => view.eventsSeen,
  history: () => history.snapshot(),
};

updateButtons();
rpc.connect();
