// One card per device: its lifecycle state, what it runs, its last fault, and its status in a
// readable form: a robot's joints as bars between their limits (from its model), a stage's
// position along its stroke, any other figures as a list. In Manual mode an operator runs any of
// its instructions from a form generated from the instruction's JSON Schema (device.execute).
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

// An input for one argument of an instruction, from its schema: a number field (with the
// schema's bounds), a check box, a list for an enum, a text field, or JSON text for anything else.
function field(name, schema, required) {
  const label = make("label", "arg");
  label.append(make("span", "arg-name", `${name}${required ? " *" : ""}`));
  let input;
  if (Array.isArray(schema.enum)) {
    input = make("select");
    if (!required) input.append(Object.assign(make("option", "", "—"), { value: "" }));
    for (const v of schema.enum) input.append(Object.assign(make("option", "", String(v)), { value: JSON.stringify(v) }));
    input.dataset.kind = "enum";
  } else if (schema.type === "number" || schema.type === "integer") {
    input = make("input");
    input.type = "number";
    input.step = schema.type === "integer" ? "1" : "any";
    if (typeof schema.minimum === "number") input.min = schema.minimum;
    if (typeof schema.maximum === "number") input.max = schema.maximum;
    input.dataset.kind = "number";
  } else if (schema.type === "boolean") {
    input = make("input");
    input.type = "checkbox";
    input.dataset.kind = "boolean";
  } else if (schema.type === "string") {
    input = make("input");
    input.type = "text";
    input.dataset.kind = "string";
  } else {
    input = make("textarea");
    input.rows = 2;
    input.placeholder = "JSON";
    input.dataset.kind = "json";
  }
  input.name = name;
  if (schema.description) label.title = schema.description;
  label.append(input);
  return label;
}

// The args object a form's inputs say; throws with words for JSON that does not parse.
function argsOf(form) {
  const args = {};
  for (const input of form.querySelectorAll("[data-kind]")) {
    const kind = input.dataset.kind;
    if (kind === "boolean") {
      args[input.name] = input.checked;
      continue;
    }
    if (input.value === "") continue;
    if (kind === "number") args[input.name] = Number(input.value);
    else if (kind === "string") args[input.name] = input.value;
    else {
      try {
        args[input.name] = JSON.parse(input.value);
      } catch (e) {
        throw new Error(`${input.name}: not JSON (${e.message})`);
      }
    }
  }
  return args;
}

export class DeviceCards {
  // `manual.execute(device, instruction, args)` runs one; `manual.allowed()` says whether the
  // page may now ({ok, why}).
  constructor(container, manual) {
    this.container = container;
    this.manual = manual;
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
      const form = this.manualForm(d);
      if (form) card.append(form);
      this.container.append(card);
      this.cards.set(d.name, { card, state, running, fault, body, form });
      this.showListed(d);
    }
  }

  // "Run by hand": the device's instructions, each with a form of its args.
  manualForm(d) {
    const list = (d.instructions || []).filter((i) => i.name);
    if (!list.length || !this.manual) return null;
    const box = make("details", "manual");
    box.append(make("summary", "", "Run an instruction by hand"));
    const pick = make("select", "instruction");
    for (const i of list) pick.append(Object.assign(make("option", "", i.name), { value: i.name, title: i.description || "" }));
    const form = make("form", "args");
    const run = make("button", "run", "Run");
    run.type = "submit";
    const out = make("p", "outcome subtle");
    const fill = () => {
      const i = list.find((x) => x.name === pick.value);
      const schema = (i && i.args_schema) || {};
      const required = new Set(schema.required || []);
      form.replaceChildren(...Object.entries(schema.properties || {}).map(([n, sch]) => field(n, sch || {}, required.has(n))), run);
    };
    pick.onchange = fill;
    fill();
    form.onsubmit = async (ev) => {
      ev.preventDefault();
      let args;
      try {
        args = argsOf(form);
      } catch (e) {
        out.textContent = e.message;
        out.className = "outcome fault";
        return;
      }
      out.textContent = `running ${pick.value}…`;
      out.className = "outcome subtle";
      try {
        const r = await this.manual.execute(d.name, pick.value, args);
        out.textContent = `done: ${JSON.stringify(r.result ?? {})}`;
        out.className = "outcome ok";
      } catch (e) {
        const at = e.data && e.data.pointer ? ` (at ${e.data.pointer})` : "";
        out.textContent = `refused: ${e.message}${at}`;
        out.className = "outcome fault";
      }
    };
    box.append(pick, form, out);
    return box;
  }

  // Whether the Run buttons may be pressed now, and why not.
  updateManual() {
    if (!this.manual) return;
    const { ok, why } = this.manual.allowed();
    for (const c of this.cards.values()) {
      if (!c.form) continue;
      const run = c.form.querySelector("button.run");
      if (!run) continue;
      run.disabled = !ok;
      run.title = ok ? "run this instruction on the device now" : why;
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
