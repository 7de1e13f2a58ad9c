// The cell's Petri net as a graph (SVG, laid out by dagre): places as circles with their token
// counts, transitions as bars, arcs as arrows (failure arcs dashed). Classes carry the live
// state: a transition is `enabled`, `running` (a step of it runs), `held` (it runs while the
// cell is held or stopping) or `failed` (its last step failed, until it starts again).
import { Graph, layout } from "@dagrejs/dagre";

const SVG = "http://www.w3.org/2000/svg";

function el(name, attrs = {}, parent = null) {
  const e = document.createElementNS(SVG, name);
  for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, String(v));
  if (parent) parent.append(e);
  return e;
}

export class NetView {
  constructor(container, onSelect) {
    this.container = container;
    this.onSelect = onSelect;
    this.places = new Map();
    this.transitions = new Map();
    this.failed = new Set();
  }

  // Lays out the net of cell.describe.
  setNet(net, descriptions = {}) {
    const g = new Graph({ multigraph: true });
    g.setGraph({ rankdir: "TB", nodesep: 26, ranksep: 34, edgesep: 8, marginx: 12, marginy: 12 });
    g.setDefaultEdgeLabel(() => ({}));
    for (const p of net.places) g.setNode(`p:${p.name}`, { width: 30, height: 30, kind: "place", data: p });
    for (const t of net.transitions)
      g.setNode(`t:${t.name}`, { width: Math.max(60, t.name.length * 6.6 + 12), height: 20, kind: "transition", data: t });
    let n = 0;
    for (const t of net.transitions) {
      for (const [p, w] of Object.entries(t.in || {})) g.setEdge(`p:${p}`, `t:${t.name}`, { w, cls: "arc" }, `e${n++}`);
      for (const [p, w] of Object.entries(t.out || {})) g.setEdge(`t:${t.name}`, `p:${p}`, { w, cls: "arc" }, `e${n++}`);
      for (const [p, w] of Object.entries(t.fail || {})) g.setEdge(`t:${t.name}`, `p:${p}`, { w, cls: "arc fail" }, `e${n++}`);
    }
    layout(g);
    const { width, height } = g.graph();
    // Drawn at its own size, scaled down (never up) to the panel's width.
    const svg = el("svg", { viewBox: `0 0 ${width} ${height}`, width, height, class: "net", role: "img" });
    const defs = el("defs", {}, svg);
    const marker = el("marker", { id: "arrow", viewBox: "0 0 10 10", refX: 9, refY: 5, markerWidth: 7, markerHeight: 7, orient: "auto-start-reverse" }, defs);
    el("path", { d: "M 0 0 L 10 5 L 0 10 z", class: "arrowhead" }, marker);
    const arcs = el("g", {}, svg);
    for (const e of g.edges()) {
      const edge = g.edge(e);
      const d = edge.points.map((p, i) => `${i ? "L" : "M"} ${p.x.toFixed(1)} ${p.y.toFixed(1)}`).join(" ");
      el("path", { d, class: edge.cls, "marker-end": "url(#arrow)" }, arcs);
      if (edge.w > 1) {
        const mid = edge.points[Math.floor(edge.points.length / 2)];
        el("text", { x: mid.x + 4, y: mid.y, class: "weight" }, arcs).textContent = edge.w;
      }
    }
    this.places.clear();
    this.transitions.clear();
    for (const id of g.nodes()) {
      const node = g.node(id);
      if (node.kind === "place") {
        const p = node.data;
        const grp = el("g", { class: `place ${p.kind}`, "data-place": p.name, transform: `translate(${node.x},${node.y})` }, svg);
        el("title", {}, grp).textContent = `${p.name} (${p.kind})${descriptions[p.name] ? `: ${descriptions[p.name]}` : ""}`;
        el("circle", { r: 15 }, grp);
        const tokens = el("text", { class: "tokens", "text-anchor": "middle", dy: "0.35em" }, grp);
        tokens.textContent = p.initial;
        el("text", { class: "name", "text-anchor": "middle", y: 26 }, grp).textContent = p.name;
        this.places.set(p.name, { grp, tokens });
      } else {
        const t = node.data;
        const grp = el("g", { class: "transition", "data-transition": t.name, transform: `translate(${node.x},${node.y})`, tabindex: 0 }, svg);
        el("title", {}, grp).textContent = t.do ? `${t.name}: ${t.do.device}.${t.do.instruction}` : t.name;
        el("rect", { x: -node.width / 2, y: -node.height / 2, width: node.width, height: node.height, rx: 3 }, grp);
        el("text", { "text-anchor": "middle", dy: "0.35em" }, grp).textContent = t.name;
        grp.addEventListener("click", () => this.onSelect(t));
        grp.addEventListener("keydown", (ev) => { if (ev.key === "Enter") this.onSelect(t); });
        this.transitions.set(t.name, grp);
      }
    }
    this.container.replaceChildren(svg);
  }

  // net.marking, and whether the cell is held (a running step is then shown in red).
  showMarking(marking, held) {
    for (const [name, tokens] of Object.entries(marking.places)) {
      const p = this.places.get(name);
      if (!p) continue;
      p.tokens.textContent = tokens === 0 ? "" : tokens;
      p.grp.classList.toggle("marked", tokens > 0);
    }
    const enabled = new Set(marking.enabled);
    const running = new Map();
    for (const s of marking.running) if (s.transition) running.set(s.transition, s);
    for (const [name, grp] of this.transitions) {
      grp.classList.toggle("enabled", enabled.has(name));
      grp.classList.toggle("running", running.has(name) && !held);
      grp.classList.toggle("held", running.has(name) && held);
      grp.classList.toggle("failed", this.failed.has(name));
      const s = running.get(name);
      grp.dataset.workpiece = s && s.workpiece ? s.workpiece : "";
    }
  }

  stepStarted(transition) {
    this.failed.delete(transition);
  }

  stepFailed(transition) {
    this.failed.add(transition);
    const grp = this.transitions.get(transition);
    if (grp) grp.classList.add("failed");
  }
}
