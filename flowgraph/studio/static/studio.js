/*
  studio.js: the page's entry point.

  - Connection: one websocket to /ws?token=<the page's token>, reconnected with exponential
    backoff (0.25 s doubling to 5 s) when it drops; the status line shows the link.
  - Dispatch: registry -> canvas (types for the search box, docs for tooltips); graph -> canvas
    rebuild, viewport keeps only previewed nodes; tick -> merged into one pending update;
    error -> the canvas (message on the node, the error bar, rebuild from the last graph);
    saved / estop -> a note in the status line.
  - One frame loop: tick messages are only merged as they arrive (the newest value of each key
    wins; plots take a sample per message), and a single requestAnimationFrame callback applies
    the merged update to the canvas, viewport, plots, live bar and status line, so each is drawn
    at most once per frame however fast ticks arrive.
  - window.studio exposes the state and a few helpers for the end-to-end tests (see the bottom).
*/
import { GraphView, splitPort } from "./canvas.js";
import { Viewport } from "./viewport.js";
import { Plots } from "./plots.js";

const TICKS_KEPT = 5000;
const BACKOFF_MIN_MS = 250, BACKOFF_MAX_MS = 5000;
const $ = (sel) => document.querySelector(sel);

/* -- the websocket -------------------------------------------------------------------------------- */

class Connection {
  constructor(url, { onMessage, onState }) {
    this.url = url;
    this.onMessage = onMessage;
    this.onState = onState;
    this.ws = null;
    this.delay = BACKOFF_MIN_MS;
    this.timer = 0;
  }

  connect() {
    clearTimeout(this.timer);
    this.onState("connecting");
    const ws = new WebSocket(this.url);
    this.ws = ws;
    ws.onopen = () => { this.delay = BACKOFF_MIN_MS; this.onState("connected"); };
    ws.onmessage = (e) => this.receive(e.data);
    ws.onclose = () => this.retry(ws);
    ws.onerror = () => {};            // onclose follows and retries
  }

  receive(text) {
    let msg;
    try { msg = JSON.parse(text); } catch (err) { console.error("flowgraph studio: bad message", err, text); return; }
    this.onMessage(msg);
  }

  retry(ws) {
    if (ws !== this.ws) return;
    this.ws = null;
    const delay = this.delay;
    this.delay = Math.min(BACKOFF_MAX_MS, this.delay * 2);
    this.onState("disconnected", delay);
    this.timer = setTimeout(() => this.connect(), delay);
  }

  send(msg) {
    if (this.ws?.readyState !== WebSocket.OPEN) return false;
    this.ws.send(JSON.stringify(msg));
    return true;
  }
}

function socketUrl() {
  const token = new URLSearchParams(location.search).get("token") ?? "";
  const proto = location.protocol === "https:" ? "wss:" : "ws:";
  return `${proto}//${location.host}/ws?token=${encodeURIComponent(token)}`;
}

/* -- merged tick updates ----------------------------------------------------------------------- */

function emptyUpdate() {
  return { status: {}, values: {}, previews: {}, live: {}, meta: null, count: 0 };
}

function mergeTick(into, msg) {
  Object.assign(into.status, msg.status);
  Object.assign(into.values, msg.values);
  Object.assign(into.previews, msg.previews);
  for (const [id, info] of Object.entries(msg.live ?? {})) into.live[id] = { ...(into.live[id] ?? {}), ...info };
  into.meta = msg;
  into.count++;
}

/* -- the live bar and the status line ---------------------------------------------------------- */

const GOOD_STATES = /^(ok|connected|running|ready|open|up)$/i;
const BAD_STATES = /(lost|error|fail|closed|down|stopped|estop|timeout|disconnected)/i;

function fmtValue(v) {
  if (typeof v === "number") return Number.isInteger(v) ? String(v) : Number(v.toPrecision(4)).toString();
  if (Array.isArray(v)) return `[${v.slice(0, 6).map(fmtValue).join(", ")}${v.length > 6 ? ", \u2026" : ""}]`;
  if (v && typeof v === "object") return Object.entries(v).map(([k, x]) => `${k}=${fmtValue(x)}`).join(" ");
  return String(v);
}

function liveHtml(live) {
  return Object.entries(live).map(([id, info]) => {
    const state = info.state != null ? String(info.state) : "";
    const cls = GOOD_STATES.test(state) ? "good" : BAD_STATES.test(state) ? "bad" : "";
    const kvs = Object.entries(info).filter(([k]) => k !== "state")
      .map(([k, v]) => `<span class="kv">${esc(k)} <b>${esc(fmtValue(v))}</b></span>`).join("");
    return `<div class="live-node"><span class="id">${esc(id)}</span>`
      + (state ? `<span class="state ${cls}">${esc(state)}</span>` : "") + `<br>${kvs}</div>`;
  }).join("");
}

function esc(s) {
  return String(s ?? "").replace(/[&<>"]/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;" })[c]);
}

function setText(el, text) {
  if (el.textContent !== text) el.textContent = text;
}

/* -- the studio -------------------------------------------------------------------------------- */

class Studio {
  constructor() {
    this.state = null;               // the last graph message
    this.ticks = [];                 // tick messages received (the newest TICKS_KEPT)
    this.tickCount = 0;
    this.lastTick = null;
    this.errors = [];                // error messages received
    this.messages = { registry: 0, graph: 0, tick: 0, error: 0, saved: 0, estop: 0 };
    this.registry = null;
    this.live = {};
    this.pending = emptyUpdate();
    this.frameRequested = false;
    this.liveDirty = false;
    this.statusDirty = true;
    this.link = { state: "connecting", retryMs: 0 };
    this.note = "";
    // lastBuildMs: the last rebuild; firstGraphMs: first graph message received -> drawn;
    // firstGraphAt / firstDrawnAt: those moments in ms since the page's navigation started
    this.timings = { lastBuildMs: null, firstGraphMs: null, firstGraphAt: null, firstDrawnAt: null };
    this.ready = new Promise((resolve) => { this.resolveReady = resolve; });

    this.view = new GraphView($("#graph-canvas"), {
      send: (m) => this.send(m),
      onPlot: (port) => this.plots.add(port),
      showError: (text) => this.showErrorBar(text),
      hideError: () => $("#edit-error").classList.add("hidden"),
    });
    const requestFrame = () => this.requestFrame();
    this.viewport = new Viewport($("#viewport"), { legend: $("#viewport-legend"), empty: $("#viewport-empty"), requestFrame });
    this.plots = new Plots($("#plot"), { legend: $("#plot-legend"), empty: $("#plot-empty"), requestFrame });
    $("#edit-error .close").addEventListener("click", () => this.view.clearEditErrors());
    $("#estop").addEventListener("click", () => this.estop());
    $("#canvas-pane").addEventListener("pointerdown", () => $("#canvas-hint").classList.add("hidden"), { capture: true, once: true });
    this.connection = new Connection(socketUrl(), {
      onMessage: (m) => this.dispatch(m),
      onState: (state, retryMs) => { this.link = { state, retryMs }; this.statusDirty = true; this.requestFrame(); },
    });
    this.connection.connect();
  }

  get graph() { return this.view.graph; }
  get canvas() { return this.view.canvas; }

  send(msg) {
    const sent = this.connection.send(msg);
    if (!sent) this.flashNote(`not connected: ${msg.op} not sent`);
    return sent;
  }

  estop() {
    const sent = this.send({ op: "estop" });
    $("#estop").classList.toggle("sent", sent);
    setTimeout(() => $("#estop").classList.remove("sent"), 1500);
  }

  dispatch(msg) {
    this.messages[msg.type] = (this.messages[msg.type] ?? 0) + 1;
    switch (msg.type) {
      case "registry": this.onRegistry(msg); break;
      case "graph": this.onGraph(msg); break;
      case "tick": this.onTick(msg); break;
      case "error": this.onError(msg); break;
      case "saved": this.flashNote(`saved ${msg.file ?? ""} (v${msg.version ?? "?"})`); break;
      case "estop": this.flashNote(`EMERGENCY STOP sent to: ${(msg.stopped ?? []).join(", ") || "no node has one"}`); break;
      default: console.warn("flowgraph studio: unknown message", msg.type);
    }
  }

  onRegistry(msg) {
    this.registry = msg;
    this.view.setRegistry(msg.types ?? []);
  }

  onGraph(msg) {
    const t0 = performance.now();
    this.state = msg;
    document.title = `${msg.name || msg.file || "graph"} \u2014 flowgraph studio`;
    this.view.setGraph(msg);
    this.viewport.keep(new Set((msg.nodes ?? []).filter((n) => n.preview).map((n) => n.id)));
    this.statusDirty = true;
    this.requestFrame();
    const built = performance.now() - t0;
    this.timings.lastBuildMs = built;
    if (this.timings.firstGraphAt == null) {
      this.timings.firstGraphAt = t0;
      // drawn: litegraph draws on its next animation frame; resolve after that one
      requestAnimationFrame(() => requestAnimationFrame(() => {
        this.timings.firstGraphMs = performance.now() - t0;
        this.timings.firstDrawnAt = performance.now();
        this.resolveReady(true);
      }));
    }
  }

  onTick(msg) {
    this.tickCount++;
    this.lastTick = msg;
    this.ticks.push(msg);
    if (this.ticks.length > TICKS_KEPT) this.ticks.splice(0, this.ticks.length - TICKS_KEPT);
    mergeTick(this.pending, msg);
    this.plots.sample(msg);
    this.requestFrame();
  }

  onError(msg) {
    this.errors.push(msg);
    this.view.showEditError(msg);
  }

  showErrorBar(text) {
    const bar = $("#edit-error");
    bar.querySelector(".text").textContent = text;
    bar.classList.remove("hidden");
  }

  flashNote(text) {
    this.note = text;
    this.statusDirty = true;
    this.requestFrame();
    clearTimeout(this.noteTimer);
    this.noteTimer = setTimeout(() => { this.note = ""; this.statusDirty = true; this.requestFrame(); }, 4000);
  }

  /* -- the frame loop -------------------------------------------------------------------------- */

  requestFrame() {
    if (this.frameRequested) return;
    this.frameRequested = true;
    requestAnimationFrame(() => this.frame());
  }

  frame() {
    this.frameRequested = false;
    const u = this.pending;
    if (u.count) {
      this.pending = emptyUpdate();
      this.applyUpdate(u);
    }
    this.viewport.render();
    this.plots.render();
    if (this.liveDirty) { this.liveDirty = false; $("#live").innerHTML = liveHtml(this.live); }
    if (this.statusDirty) { this.statusDirty = false; this.renderStatus(); }
  }

  applyUpdate(u) {
    if (Object.keys(u.status).length) this.view.applyStatus(u.status);
    if (Object.keys(u.values).length) this.view.applyValues(u.values);
    if (Object.keys(u.previews).length) this.viewport.update(u.previews);
    if (Object.keys(u.live).length) {
      for (const [id, info] of Object.entries(u.live)) this.live[id] = { ...(this.live[id] ?? {}), ...info };
      this.liveDirty = true;
    }
    this.statusDirty = true;
  }

  renderStatus() {
    const link = $("#status-link");
    const { state, retryMs } = this.link;
    link.className = `link ${state === "connected" ? "up" : "down"}`;
    setText(link, state === "disconnected" ? `disconnected, retrying in ${(retryMs / 1000).toFixed(1)} s` : state);
    const t = this.lastTick;
    setText($("#status-rate"), t ? `tick ${t.tick} \u00b7 ${fmtNum(t.rate)} Hz \u00b7 p50 ${fmtNum(t.p50_ms)} ms \u00b7 p99 ${fmtNum(t.p99_ms)} ms` : "no ticks yet");
    const g = this.state;
    setText($("#status-graph"), g ? `${g.name ?? ""} \u00b7 ${g.file ?? ""} \u00b7 v${g.version ?? "?"} \u00b7 ${g.nodes?.length ?? 0} nodes` : "");
    setText($("#status-note"), this.note);
  }

  /* -- for the end-to-end tests ---------------------------------------------------------------- */

  nodeScreenPos(id) { return this.view.nodeScreenPos(id); }
  widgetScreenPos(id, name) { return this.view.widgetScreenPos(id, name); }
}

function fmtNum(v) {
  return typeof v === "number" && isFinite(v) ? Number(v.toPrecision(3)).toString() : "\u2013";
}

const studio = new Studio();
window.studio = {
  get graph() { return studio.graph; },
  get canvas() { return studio.canvas; },
  get state() { return studio.state; },
  get ticks() { return studio.ticks; },
  get tickCount() { return studio.tickCount; },
  get lastTick() { return studio.lastTick; },
  get errors() { return studio.errors; },
  get messages() { return studio.messages; },
  get timings() { return studio.timings; },
  get view() { return studio.view; },          // the canvas module's GraphView (for debugging)
  viewport: {
    get scene() { return studio.viewport.scene; },
    objectCount: () => studio.viewport.objectCount(),
    get previewCount() { return studio.viewport.items.size; },
  },
  plots: {
    get ports() { return [...studio.plots.ports]; },
    add: (port) => studio.plots.add(port),
    remove: (port) => studio.plots.remove(port),
  },
  send: (msg) => studio.send(msg),
  nodeScreenPos: (id) => studio.nodeScreenPos(id),
  widgetScreenPos: (id, name) => studio.widgetScreenPos(id, name),
  portScreenPos: (id, name, side) => studio.view.portScreenPos(id, name, side),
  valueScreenPos: (id, name) => studio.view.valueScreenPos(id, name),
  graphToPage: (x, y) => studio.view.graphToPage(x, y),
  focusNode: (id) => studio.view.focusNode(id),
  fitView: () => studio.view.fitView(),
  splitPort,
  ready: studio.ready,
};
