/*
  plots.js: time series of chosen output ports (uPlot), fed from the tick messages.

  Every tick message is one sample: its time (seconds on the page's clock when it arrived) and, for each
  plotted port, SUMMARY.number from that message, or the port's last number when the message
  does not carry it (ticks send only what changed).  The last MAX_POINTS samples are kept in
  plain arrays (x plus one array per series, uPlot's aligned data).  All series share one chart;
  the legend above it is ours (a chip per series: colour, name, latest value, a close button;
  clicking a chip removes its series too).  Adding or removing a series rebuilds the chart (rare);
  a sample only marks it dirty, and `render` (called once per animation frame by studio.js) does
  one setData.
*/
import uPlot from "uplot";

export const MAX_POINTS = 600;

/* y tick labels with as many decimals as the tick spacing needs (0.3205, 0.321, ... not 0.321 twice). */
function tickLabels(u, splits, axisIdx, space, incr) {
  const dec = Math.min(8, Math.max(0, Math.ceil(-Math.log10(incr || 1) - 1e-9)));
  return splits.map((v) => (Math.abs(v) >= 1e5 || (v !== 0 && Math.abs(v) < 1e-4) ? v.toExponential(2) : v.toFixed(dec)));
}
const PALETTE = ["#4fc3f7", "#ffb74d", "#81c784", "#e57373", "#ba68c8", "#fff176", "#4db6ac", "#f06292", "#90a4ae", "#aed581"];

export class Plots {
  constructor(container, { legend, empty, requestFrame }) {
    this.container = container;
    this.legendEl = legend;
    this.emptyEl = empty;
    this.requestFrame = requestFrame ?? (() => {});
    this.ports = [];                 // plotted "node.port", in order
    this.colors = new Map();         // port -> colour
    this.latest = new Map();         // port -> last number seen (every port, plotted or not)
    this.x = [];
    this.ys = new Map();             // port -> number[] aligned with x
    this.chart = null;
    this.dirty = false;
    this.legendDirty = true;
    new ResizeObserver(() => this.resize()).observe(container);
  }

  has(port) { return this.ports.includes(port); }

  add(port) {
    if (this.has(port)) return;
    this.ports.push(port);
    this.colors.set(port, this.freeColor());
    this.ys.set(port, this.x.map(() => null));
    this.rebuild();
  }

  remove(port) {
    if (!this.has(port)) return;
    this.ports = this.ports.filter((p) => p !== port);
    this.colors.delete(port);
    this.ys.delete(port);
    this.rebuild();
  }

  freeColor() {
    const used = new Set(this.colors.values());
    return PALETTE.find((c) => !used.has(c)) ?? PALETTE[this.colors.size % PALETTE.length];
  }

  /* One tick message -> one sample (the newest numbers of every port are kept either way). */
  sample(tick) {
    for (const [port, s] of Object.entries(tick.values ?? {})) {
      this.latest.set(port, s && typeof s.number === "number" && isFinite(s.number) ? s.number : null);
    }
    if (!this.ports.length) return;
    this.x.push(performance.now() / 1000);
    for (const port of this.ports) this.ys.get(port).push(this.latest.get(port) ?? null);
    if (this.x.length > MAX_POINTS) {
      const drop = this.x.length - MAX_POINTS;
      this.x.splice(0, drop);
      for (const y of this.ys.values()) y.splice(0, drop);
    }
    this.dirty = true;
    this.legendDirty = true;
    this.requestFrame();
  }

  data() { return [this.x, ...this.ports.map((p) => this.ys.get(p))]; }

  rebuild() {
    this.chart?.destroy();
    this.chart = null;
    this.emptyEl.classList.toggle("hidden", this.ports.length > 0);
    if (this.ports.length) this.chart = new uPlot(this.options(), this.data(), this.container);
    this.legendDirty = true;
    this.renderLegend();
  }

  /* Each series has its own y scale (ports differ in units and size): the first two get an
     axis in their colour (left, right), the others are read from their legend chip. */
  options() {
    const { width, height } = this.size();
    const grid = { stroke: "#333a44", width: 1 };
    const axes = [{ stroke: "#8b94a1", grid, ticks: grid, values: (u, ticks) => ticks.map((t) => `${Number(t.toFixed(1))} s`) }];
    this.ports.slice(0, 2).forEach((p, i) => axes.push({ scale: `y${i}`, side: i === 0 ? 3 : 1, size: 64,
      stroke: this.colors.get(p), grid: i === 0 ? grid : { show: false }, ticks: grid, values: tickLabels }));
    return {
      width, height,
      legend: { show: false },
      cursor: { drag: { x: false, y: false } },
      scales: { x: { time: false }, ...Object.fromEntries(this.ports.map((p, i) => [`y${i}`, { auto: true }])) },
      axes,
      series: [{}, ...this.ports.map((p, i) => ({ label: p, scale: `y${i}`, stroke: this.colors.get(p), width: 1.5,
        spanGaps: true, points: { show: false } }))],
    };
  }

  size() {
    return { width: Math.max(100, this.container.clientWidth), height: Math.max(60, this.container.clientHeight) };
  }

  resize() {
    this.chart?.setSize(this.size());
  }

  render() {
    if (this.legendDirty) this.renderLegend();
    if (!this.dirty || !this.chart) return false;
    this.dirty = false;
    this.chart.setData(this.data());
    return true;
  }

  renderLegend() {
    this.legendDirty = false;
    const chips = this.ports.map((port) => this.chip(port));
    if (chips.length !== this.legendEl.children.length || chips.some((c, i) => c.dataset.port !== this.legendEl.children[i].dataset.port)) {
      this.legendEl.replaceChildren(...chips);
      return;
    }
    chips.forEach((c, i) => {   // same series: only the values change
      const v = this.legendEl.children[i].querySelector(".value");
      const text = c.querySelector(".value").textContent;
      if (v.textContent !== text) v.textContent = text;
    });
  }

  chip(port) {
    const el = document.createElement("span");
    el.className = "plot-chip";
    el.dataset.port = port;
    el.title = "click to remove from the plot";
    const sw = document.createElement("span");
    sw.className = "swatch";
    sw.style.background = this.colors.get(port);
    const name = document.createElement("span");
    name.textContent = port;
    const value = document.createElement("span");
    value.className = "value";
    const v = this.latest.get(port);
    value.textContent = v == null ? "\u2013" : Number(v.toPrecision(4)).toString();
    const close = document.createElement("button");
    close.className = "close";
    close.textContent = "\u00d7";
    close.title = "remove";
    el.append(sw, name, value, close);
    el.addEventListener("click", () => this.remove(port));
    return el;
  }
}
