// History and plots: a Gantt chart of the run's steps per device (from the journal when the
// daemon keeps one, then live from the events), each device's utilisation and each workpiece's
// cycle time, the journal browsed with filters and pages (journal.query), and a robot's joint
// positions over the last minute (from the device.status the page polls anyway).
const SVG = "http://www.w3.org/2000/svg";
const PAGE = 25;
const PLOT_WINDOW_MS = 60000;

function el(tag, attrs = {}, text) {
  const e = document.createElementNS(SVG, tag);
  for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
  if (text !== undefined) e.textContent = text;
  return e;
}

function html(tag, attrs = {}, text) {
  const e = document.createElement(tag);
  Object.assign(e, attrs);
  if (text !== undefined) e.textContent = text;
  return e;
}

export class History {
  // `boxes`: the elements it draws into (gantt, stats, journal, plot); `rpc` reads the journal.
  constructor(boxes, rpc, describeEvent) {
    this.boxes = boxes;
    this.rpc = rpc;
    this.describeEvent = describeEvent;
    this.steps = new Map();   // step id -> {device, transition, instruction, workpiece, start, end, failed}
    this.devices = [];
    this.now = 0;
    this.source = "live";
    this.renderTimer = null;
    this.joints = new Map();  // device -> [{t, q}]
    this.plotted = "";
    this.journal = { until: null, pages: [], available: null };
    this.generation = 0;
    this.run = null;
    this.buildJournalControls();
  }

  // A new cell or run, or a new link: the steps are read again from the journal (all of this
  // run), else they come from the events from now on. Read into a map of their own and swapped
  // in whole, so a chart is never drawn half read; steps that came live meanwhile are kept, and
  // only the newest of overlapping reads counts.
  async reset(devices) {
    const generation = ++this.generation;
    this.devices = devices.map((d) => d.name);
    const loaded = new Map();
    let source = "live", run = null, available = null;
    try {
      let since = 0;
      for (let page = 0; page < 20; ++page) {
        const r = await this.rpc.call("journal.query", { kinds: ["step"], since, limit: 5000 });
        for (const e of r.events) this.apply(loaded, e);
        source = `journal (run ${r.run.id})`;
        run = r.run.id;
        if (!r.more || r.events.length === 0) break;
        since = r.events[r.events.length - 1].seq;
      }
      available = true;
    } catch (e) {
      if (e.code !== -32020 && e.code !== -32001) throw e;
      available = e.code === -32020 ? false : null;
    }
    if (generation !== this.generation) return;
    if (run === null || run === this.run)
      for (const [id, s] of this.steps) if (!loaded.has(id) || s.end !== null) loaded.set(id, s);
    this.steps = loaded;
    this.run = run;
    this.source = source;
    this.journal.available = available;
    this.render();
    await this.browse(null);
  }

  // One step event applied to `steps`.
  apply(steps, e) {
    if (typeof e.time === "number") this.now = Math.max(this.now, e.time);
    if (e.kind === "step.start") {
      steps.set(e.id, { device: e.device, transition: e.transition || "manual", instruction: e.instruction,
        workpiece: e.workpiece, start: e.time, end: null, failed: false });
    } else if (e.kind === "step.complete" || e.kind === "step.fail") {
      const st = steps.get(e.id);
      if (st) {
        st.end = e.time;
        st.failed = e.kind === "step.fail";
      }
    }
  }

  onEvent(e) {
    if (e.kind === "run" || e.kind === "cell.reloaded") {
      this.steps.clear();
      this.run = null;
    }
    this.apply(this.steps, e);
    this.renderSoon();
    // The journal's newest page follows the events (a second at most behind).
    if (this.journal.available && this.journal.pages.length === 1 && this.journal.pages[0] === null &&
        !this.browseTimer)
      this.browseTimer = setTimeout(() => { this.browseTimer = null; this.browse(null); }, 1000);
  }

  renderSoon() {
    if (this.renderTimer) return;
    this.renderTimer = setTimeout(() => { this.renderTimer = null; this.render(); }, 200);
  }

  // Busy time per device (time inside its steps, running ones up to now), and per workpiece
  // the time from its first step's start to its last step's end.
  statistics() {
    const busy = new Map(this.devices.map((d) => [d, 0]));
    const counts = new Map(this.devices.map((d) => [d, 0]));
    const pieces = new Map();
    let first = Infinity;
    for (const s of this.steps.values()) {
      const end = s.end ?? this.now;
      first = Math.min(first, s.start);
      busy.set(s.device, (busy.get(s.device) || 0) + (end - s.start));
      counts.set(s.device, (counts.get(s.device) || 0) + 1);
      if (s.workpiece) {
        const p = pieces.get(s.workpiece) || { start: s.start, end };
        p.start = Math.min(p.start, s.start);
        p.end = Math.max(p.end, end);
        pieces.set(s.workpiece, p);
      }
    }
    const span = Number.isFinite(first) ? Math.max(this.now - first, 1e-9) : 0;
    const utilisation = {};
    for (const [d, b] of busy) utilisation[d] = { steps: counts.get(d), busy_s: b, utilisation: span ? b / span : 0 };
    const cycles = {};
    for (const [wp, p] of [...pieces].sort((a, b) => a[0] - b[0])) cycles[wp] = p.end - p.start;
    return { span, utilisation, cycles };
  }

  render() {
    const box = this.boxes.gantt;
    const rows = this.devices.length ? this.devices : [...new Set([...this.steps.values()].map((s) => s.device))];
    const steps = [...this.steps.values()];
    const t0 = steps.length ? Math.min(...steps.map((s) => s.start)) : 0;
    const t1 = Math.max(this.now, t0 + 1e-6);
    const W = 900, left = 110, rowH = 22, top = 18, H = top + rows.length * rowH + 8;
    const x = (t) => left + ((t - t0) / (t1 - t0)) * (W - left - 10);
    const svg = el("svg", { viewBox: `0 0 ${W} ${H}`, class: "gantt", role: "img",
      "aria-label": `steps per device over time, from the ${this.source}` });
    const decimals = t1 - t0 < 1 ? 3 : t1 - t0 < 10 ? 2 : t1 - t0 < 100 ? 1 : 0;
    for (let i = 0; i <= 4; ++i) {
      const t = t0 + ((t1 - t0) * i) / 4;
      svg.append(el("line", { x1: x(t), x2: x(t), y1: top - 4, y2: H - 6, class: "grid" }));
      svg.append(el("text", { x: x(t), y: 12, class: "tick", "text-anchor": i === 4 ? "end" : "start" },
        `${t.toFixed(decimals)} s`));
    }
    rows.forEach((d, i) => {
      const y = top + i * rowH;
      svg.append(el("text", { x: 4, y: y + 15, class: "row-label" }, d));
      for (const s of steps) {
        if (s.device !== d) continue;
        const end = s.end ?? this.now;
        const r = el("rect", { x: x(s.start), y: y + 3, width: Math.max(x(end) - x(s.start), 1.5), height: rowH - 6,
          class: `bar ${s.failed ? "failed" : s.end === null ? "running" : "done"}`,
          "data-device": d, "data-transition": s.transition });
        r.append(el("title", {}, `${s.transition}: ${d}.${s.instruction}${s.workpiece ? ` workpiece ${s.workpiece}` : ""}, ` +
          `${s.start.toFixed(2)}–${s.end === null ? "running" : `${end.toFixed(2)} s`}${s.failed ? " (failed)" : ""}`));
        svg.append(r);
      }
    });
    box.replaceChildren(svg);
    const st = this.statistics();
    const table = html("table", { id: "utilisation" });
    table.createTHead().insertRow().append(html("th", {}, "device"), html("th", {}, "steps"), html("th", {}, "busy"),
      html("th", {}, "utilisation"));
    const body = table.createTBody();
    for (const [d, u] of Object.entries(st.utilisation)) {
      const tr = body.insertRow();
      tr.dataset.device = d;
      for (const v of [d, u.steps, `${u.busy_s.toFixed(1)} s`, `${(100 * u.utilisation).toFixed(1)} %`]) tr.insertCell().textContent = v;
    }
    const cycles = Object.entries(st.cycles);
    const mean = cycles.length ? cycles.reduce((a, [, c]) => a + c, 0) / cycles.length : 0;
    const cyc = html("p", { id: "cycles", className: "subtle" }, cycles.length
      ? `cycle time per workpiece (first step's start to last step's end): ${cycles.map(([wp, c]) => `${wp}: ${c.toFixed(1)} s`).join(", ")}; mean ${mean.toFixed(1)} s`
      : "no workpiece has been worked on yet");
    const src = html("p", { className: "subtle" }, `from the ${this.source}, over ${st.span.toFixed(1)} s of the cell clock`);
    this.boxes.stats.replaceChildren(table, cyc, src);
  }

  // --- the journal -------------------------------------------------------------------------
  buildJournalControls() {
    const box = this.boxes.journal;
    this.kindSel = html("select", { id: "journal-kind", title: "events of this kind" });
    for (const k of ["", "state", "step", "device", "handover", "estop", "property"])
      this.kindSel.append(html("option", { value: k }, k || "all kinds"));
    this.deviceSel = html("select", { id: "journal-device", title: "events naming this device" });
    this.newest = html("button", { id: "journal-newest" }, "Newest");
    this.older = html("button", { id: "journal-older" }, "Older");
    this.newer = html("button", { id: "journal-newer" }, "Newer");
    this.note = html("span", { id: "journal-note", className: "subtle" });
    this.table = html("table", { id: "journal" });
    const head = this.table.createTHead().insertRow();
    for (const h of ["seq", "time", "event"]) head.append(html("th", {}, h));
    this.table.createTBody();
    const bar = html("div", { className: "buttons" });
    bar.append(this.kindSel, this.deviceSel, this.newest, this.older, this.newer, this.note);
    box.replaceChildren(bar, this.table);
    this.kindSel.onchange = this.deviceSel.onchange = () => this.browse(null);
    this.newest.onclick = () => this.browse(null);
    this.older.onclick = () => this.browse(this.journal.oldest - 1);
    this.newer.onclick = () => {
      this.journal.pages.pop();
      this.browse(this.journal.pages.length ? this.journal.pages.pop() : null);
    };
  }

  // One page of the journal, newest first, ending at seq `until` (null: the newest).
  async browse(until) {
    const devices = ["", ...this.devices];
    if (this.deviceSel.options.length !== devices.length) {
      this.deviceSel.replaceChildren(...devices.map((d) => html("option", { value: d }, d || "all devices")));
    }
    if (this.journal.available === false) {
      this.note.textContent = "no journal: cellvisord keeps one with --journal FILE";
      for (const b of [this.newest, this.older, this.newer]) b.disabled = true;
      return;
    }
    const params = { order: "desc", limit: PAGE };
    if (until !== null) params.until = until;
    if (this.kindSel.value) params.kinds = [this.kindSel.value];
    if (this.deviceSel.value) params.devices = [this.deviceSel.value];
    let r;
    try {
      r = await this.rpc.call("journal.query", params);
    } catch (e) {
      this.note.textContent = e.message;
      return;
    }
    if (until === null) this.journal.pages = [];
    this.journal.pages.push(until);
    const body = this.table.tBodies[0];
    body.replaceChildren();
    for (const e of r.events) {
      const tr = body.insertRow();
      tr.dataset.seq = e.seq;
      for (const v of [e.seq, e.time.toFixed(3), this.describeEvent(e)]) tr.insertCell().textContent = v;
    }
    this.journal.oldest = r.events.length ? r.events[r.events.length - 1].seq : 0;
    this.older.disabled = !r.more;
    this.newer.disabled = this.journal.pages.length <= 1;
    this.note.textContent = `run ${r.run.id}, page ${this.journal.pages.length}, ${r.events.length} events${r.more ? ", more older" : ""}`;
  }

  // --- joints over the last minute -----------------------------------------------------------
  addStatus(device, status) {
    const q = status && Array.isArray(status.q) ? status.q : null;
    if (!q) return;
    const now = Date.now();
    const list = this.joints.get(device) || [];
    list.push({ t: now, q: q.slice() });
    while (list.length && list[0].t < now - PLOT_WINDOW_MS) list.shift();
    this.joints.set(device, list);
    if (!this.plotted) this.plotted = device;
    if (device === this.plotted) this.renderPlotSoon();
  }

  renderPlotSoon() {
    if (this.plotTimer) return;
    this.plotTimer = setTimeout(() => { this.plotTimer = null; this.renderPlot(); }, 250);
  }

  renderPlot() {
    const box = this.boxes.plot;
    const names = [...this.joints.keys()];
    let sel = box.querySelector("select");
    if (!sel || sel.options.length !== names.length) {
      sel = html("select", { id: "plot-device", title: "the robot whose joints are plotted" });
      sel.append(...names.map((n) => html("option", { value: n }, n)));
      sel.onchange = () => { this.plotted = sel.value; this.renderPlot(); };
    }
    sel.value = this.plotted;
    const list = this.joints.get(this.plotted) || [];
    const W = 900, H = 200, pad = 30;
    const svg = el("svg", { viewBox: `0 0 ${W} ${H}`, class: "plot", role: "img",
      "aria-label": `${this.plotted}'s joint positions over the last minute` });
    if (list.length > 1) {
      const t1 = list[list.length - 1].t, t0 = t1 - PLOT_WINDOW_MS;
      let lo = Infinity, hi = -Infinity;
      for (const s of list) for (const v of s.q) { lo = Math.min(lo, v); hi = Math.max(hi, v); }
      if (hi - lo < 1e-6) { lo -= 0.5; hi += 0.5; }
      const x = (t) => pad + ((t - t0) / PLOT_WINDOW_MS) * (W - 2 * pad);
      const y = (v) => H - pad + ((v - lo) / (hi - lo)) * (2 * pad - H);
      svg.append(el("text", { x: 2, y: 12, class: "tick" }, hi.toFixed(2)), el("text", { x: 2, y: H - pad, class: "tick" }, lo.toFixed(2)),
        el("text", { x: W - 60, y: H - 8, class: "tick" }, "now"), el("text", { x: pad, y: H - 8, class: "tick" }, "−60 s"));
      const n = list[list.length - 1].q.length;
      for (let j = 0; j < n; ++j) {
        const pts = list.filter((s) => s.q.length === n).map((s) => `${x(s.t).toFixed(1)},${y(s.q[j]).toFixed(1)}`).join(" ");
        svg.append(el("polyline", { points: pts, class: `joint j${j % 8}`, "data-joint": j }));
      }
    }
    box.replaceChildren(sel, svg);
  }

  // What a test reads back: the bars drawn and the figures beside them.
  snapshot() {
    return {
      source: this.source,
      bars: [...this.boxes.gantt.querySelectorAll("rect.bar")].map((r) => ({
        device: r.dataset.device, transition: r.dataset.transition, cls: r.getAttribute("class") })),
      ...this.statistics(),
      plotted: this.plotted,
      samples: (this.joints.get(this.plotted) || []).length,
    };
  }
}
