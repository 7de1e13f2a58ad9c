// One card per device: its lifecycle state, what it runs, its last fault, and its status in a
// readable form: a robot's joints as bars between their limits (from its model), a stage's
// position along its stroke, any other figures as a list.
function make(tag, cls, text) {
  const e = document.createElement(tag);
  if (cls) e.className = cls;
  if (text !== undefined) e.textContent = text;
  return e;
}

function fmt(v) {
  return typeof v === "number" ? (Math.abs(v) >= 100 ? v.toFixed(1) : v.toFixed(3)) : String(v);
}

// A bar: where `value` lies between `lo` and `hi`.
function bar(name, value, lo, hi, unit) {
  const row = make("div", "bar-row");
  row.dataset.name = name;
  row.append(make("span", "bar-name", name));
  const track = make("span", "bar-track");
  const fill = make("span", "bar-mark");
  const frac = hi > lo ? Math.min(1, Math.max(0, (value - lo) / (hi - lo))) : 0;
  fill.style.left = `${(frac * 100).toFixed(1)}%`;
  track.append(fill);
  track.title = `${fmt(lo)} … ${fmt(hi)} ${unit}`;
  row.append(track);
  const v = make("span", "bar-value", `${fmt(value)} ${unit}`);
  row.append(v);
  row.dataset.value = value;
  return row;
}

export class DeviceCards {
  constructor(container) {
    this.container = container;
    this.cards = new Map();
    this.models = new Map();
    this.lastFault = new Map();
  }

  setDevices(list, models) {
    this.models = models;
    this.container.replaceChildren();
    this.cards.clear();
    for (const d of list) {
      const card = make("article", "device-card");
      card.dataset.device = d.name;
      const head = make("header");
      head.append(make("h3", "", d.name), make("span", "subtle", d.type));
      const state = make("span", "badge lifecycle");
      head.append(state);
      card.append(head);
      const running = make("p", "running subtle");
      const fault = make("p", "fault");
      const body = make("div", "status");
      card.append(running, body, fault);
      this.container.append(card);
      this.cards.set(d.name, { card, state, running, fault, body });
      this.showListed(d);
    }
  }

  // What device.list says of it (state, fault).
  showListed(d) {
    const c = this.cards.get(d.name);
    if (!c) return;
    c.state.textContent = d.state;
    c.state.className = `badge lifecycle ${d.state}`;
    if (d.fault) this.lastFault.set(d.name, d.fault);
    this.showFault(d.name);
  }

  fault(device, f) {
    this.lastFault.set(device, f);
    this.showFault(device);
  }

  showFault(device) {
    const c = this.cards.get(device);
    const f = this.lastFault.get(device);
    if (!c) return;
    c.fault.textContent = f ? `last fault: ${f.code || ""} ${f.message || ""}`.trim() : "";
  }

  // device.status of one device.
  showStatus(s) {
    const c = this.cards.get(s.name);
    if (!c) return;
    c.state.textContent = s.state;
    c.state.className = `badge lifecycle ${s.state}`;
    const st = s.status || {};
    c.running.textContent = st.running ? `running ${st.running}${st.segments ? ` (segment ${st.segment + 1} of ${st.segments})` : ""}` : s.running ? "running a step" : "idle";
    const rows = [];
    const model = this.models.get(s.name);
    if (model && Array.isArray(st.q)) {
      const actuated = model.joints.filter((j) => j.actuated);
      st.q.forEach((q, i) => {
        const j = actuated[i];
        if (j) rows.push(bar(j.name, q, j.limits[0], j.limits[1], j.type === "prismatic" ? "m" : "rad"));
      });
    } else if (typeof st.position_mm === "number" && typeof st.stroke_mm === "number") {
      rows.push(bar("position", st.position_mm, 0, st.stroke_mm, "mm"));
    }
    const figures = make("dl", "figures");
    for (const [k, v] of Object.entries(st)) {
      if (typeof v !== "number" && typeof v !== "boolean" && typeof v !== "string") continue;
      if (k === "running" || k === "segment" || k === "segments") continue;
      const dd = make("dd", "", fmt(v));
      if (typeof v === "string" && v.length > 40) {
        dd.textContent = `${v.slice(0, 38)}…`;  // the whole text on hover
        dd.title = v;
      }
      figures.append(make("dt", "", k), dd);
    }
    if (st.tool && st.tool.xyz) figures.append(make("dt", "", "tool xyz"), make("dd", "", st.tool.xyz.map((v) => v.toFixed(3)).join(", ")));
    if (st.error) figures.append(make("dt", "", "error"), make("dd", "fault", st.error));
    c.body.replaceChildren(...rows, figures);
  }
}
