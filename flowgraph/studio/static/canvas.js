/*
  canvas.js: the node canvas (litegraph), built from the server's messages, turning the user's
  gestures into the protocol's ops.

  The server owns the graph.  Every `graph` message rebuilds the litegraph graph in one pass
  (nodes, then wires, panels, groups; the view's offset and zoom are kept), and every gesture is
  sent as an op, never kept as local truth: litegraph may show a wire or a position at once, but
  the next `graph` message (the accepted edit) or a rebuild from the last one (a refused edit)
  decides.  A `graph` message arriving while the pointer is down waits until it is released, so a
  drag is never cut by a rebuild.

  Gestures -> ops:
    slider / toggle / text widget   `set` throttled to ~30/s while the pointer is down, `save` with
                                    the final value on release (or at once for a typed value)
    node (or panel) dragged          `edit move` (a panel: `edit pin` at its new place) on release
    wire dragged / dropped / moved   `edit connect` / `edit disconnect`, collected per input and sent
                                    once the gesture's connection changes have settled (microtask)
    Delete / Backspace               `edit remove_node` for the selected nodes (`unpin` for panels)
    Ctrl+Z, Ctrl+Shift+Z (Ctrl+Y)    `undo`, `redo`
    double-click on empty canvas     search box -> `edit add_node` with a fresh id
    title button "3D"                `edit preview`
    right-click menu                 preview, pin value, plot, remove, disconnect, undo/redo
    click on a wire's midpoint       `edit disconnect` (instead of litegraph's local link menu)
    click on a value beside a port   plot that port (callback `onPlot`)
  Local-only litegraph actions that would fork the graph (paste, clone, local delete, the
  default node menus) are blocked or replaced.

  Display-only adjustments (never sent): nodes are spread so none overlaps another (`spreadNodes`:
  the server's positions cannot know a node's height with its widgets); a delayed wire from a node
  to itself is drawn as a loop over its title; a refused edit's message stays on its node until
  the error bar is dismissed; collapsed nodes stay collapsed across rebuilds.

  Live data (tick messages, already merged by studio.js) lands in `applyValues`/`applyStatus`,
  which only mutate the nodes' `fg` fields and mark the canvas dirty; litegraph's own
  requestAnimationFrame loop draws at most once per frame, only when dirty.  A pinned port whose
  summary has `images` (the plot nodes' `files`) is an image panel: the image from
  `/image?node=&port=&index=&t=<mtime_ns>`, drawn on the canvas, reloaded when the mtime changes
  (the last loaded image is kept across rebuilds, so an edit does not blank it).
*/
import { LiteGraph, LGraph, LGraphCanvas } from "@comfyorg/litegraph";
import { FlowNode, PanelNode, FlowGroup, registerNodeTypes, typeColor, shorten, TITLE_H } from "./nodes.js";
import { SearchBox, firstLine } from "./search.js";

const SET_INTERVAL_MS = 33;           // `set` at most ~30 per second while dragging
const DELAY_WIRE_COLOR = "#c79bff";
const MIN_NODE_WIDTH = 190;
const GROUP_PAD = 14;
const GROUP_FONT = 16;
const TOOLTIP_DELAY_MS = 300;
const MIN_FIT_SCALE = 0.7;
const SPREAD_GAP_Y = 28;               // between nodes stacked in a column
const SPREAD_GAP_X = 150;              // right of a node: room for its output values
const MESSAGE_ROOM = 56;               // under a node with an error message (three lines)

/* The /image URL of one image of an output (`t`: its mtime, so a rewritten file is a new URL).
   The page's cookie is enough; the token is added too, as the websocket's URL has it. */
export function imageUrl(port, entry) {
  const [node, name] = splitPort(port);
  const q = new URLSearchParams({ node, port: name, index: String(entry.index), t: String(entry.mtime_ns) });
  const token = new URLSearchParams(location.search).get("token");
  if (token) q.set("token", token);
  return `/image?${q}`;
}

export function splitPort(ref) {
  const i = String(ref).indexOf(".");
  return i < 0 ? [String(ref), ""] : [ref.slice(0, i), ref.slice(i + 1)];
}

function configureLiteGraph() {
  LiteGraph.NODE_TITLE_HEIGHT = TITLE_H;
  LiteGraph.release_link_on_empty_shows_menu = false;
  LiteGraph.middle_click_slot_add_default_node = false;
  LiteGraph.alt_drag_do_clone_nodes = false;
  LiteGraph.ctrl_shift_v_paste_connect_unselected_outputs = false;
  LiteGraph.click_do_break_link_to = false;
  LiteGraph.LINK_COLOR = "#8fa3b8";
  LiteGraph.NODE_BOX_OUTLINE_COLOR = "#ffffff";
  LiteGraph.NODE_DEFAULT_BOXCOLOR = "#555";
  LiteGraph.DEFAULT_GROUP_FONT = GROUP_FONT;
  LiteGraph.DEFAULT_GROUP_FONT_SIZE = GROUP_FONT;
  // The server checks types (an int output may feed a float input, anything feeds "any"): litegraph
  // lets every wire through and the refused ones come back as an error message.
  LiteGraph.isValidConnection = () => true;
  registerNodeTypes();
}

const measureCtx = document.createElement("canvas").getContext("2d");
function textWidth(text, font) {
  measureCtx.font = font;
  return measureCtx.measureText(text).width;
}

/* Decimal places that show a step: 0.01 -> 2, 0.0707 -> 2, 5 -> 0 (at most 6). */
export function decimals(step) {
  if (!step || !isFinite(step) || step <= 0) return 3;
  return Math.min(6, Math.max(0, Math.ceil(-Math.log10(step) - 1e-9)));
}

/* Which widget a port's constant gets: a slider, a toggle, a number box, a text box, or none. */
export function widgetKind(port) {
  const v = port.value;
  if (port.toggle || typeof v === "boolean") return "toggle";
  if (port.slider && (v == null || typeof v === "number")) return "slider";
  if (typeof v === "number") return "number";
  if (typeof v === "string") return "text";
  return null;
}

/* Nodes never overlap on the canvas.  The positions come from the file or the server's layout,
   which cannot know how tall a node with its widgets is or how wide its value labels are; so,
   for display only, nodes sharing an x (a layout column) are stacked top to bottom with a gap,
   and a column is pushed right (with every column after it) while it would run into the nodes
   or value labels of a column before it at the same height.  Positions that do not overlap are
   kept as they are; the move edit sends where the user dropped a node. */
export function spreadNodes(nodes) {
  const columns = new Map();
  for (const n of nodes) {
    const x = Math.round(n.pos[0]);
    if (!columns.has(x)) columns.set(x, []);
    columns.get(x).push(n);
  }
  const cols = [...columns.entries()].sort((a, b) => a[0] - b[0]).map(([, ns]) => stackColumn(ns));
  let shift = 0;
  for (let i = 0; i < cols.length; i++) {
    const col = cols[i];
    let x = col.x + shift;
    for (let j = 0; j < i; j++) {
      const prev = cols[j];
      if (overlapsVertically(prev, col)) x = Math.max(x, prev.x + prev.width + SPREAD_GAP_X);
    }
    shift = x - col.x;
    col.x = x;
    for (const n of col.nodes) n.pos[0] = x;
  }
}

/* Stack one column's nodes by y; returns its x, width and occupied y intervals. */
function stackColumn(nodes) {
  nodes.sort((a, b) => a.pos[1] - b.pos[1]);
  const spans = [];
  let bottom = -Infinity;
  for (const n of nodes) {
    const top = n.pos[1] - TITLE_H;
    if (top < bottom + SPREAD_GAP_Y) n.pos[1] = bottom + SPREAD_GAP_Y + TITLE_H;
    bottom = n.pos[1] + n.size[1] + (hasMessage(n) ? MESSAGE_ROOM : 0);
    spans.push([n.pos[1] - TITLE_H, bottom]);
  }
  return { x: nodes[0].pos[0], width: Math.max(...nodes.map((n) => n.size[0])), spans, nodes };
}

function hasMessage(n) {
  return !!n.fg && !n.fg.isPanel && !!(n.fg.editError || (n.fg.state === "error" && n.fg.message));
}

function overlapsVertically(a, b) {
  let i = 0, j = 0;
  while (i < a.spans.length && j < b.spans.length) {
    const [a0, a1] = a.spans[i], [b0, b1] = b.spans[j];
    if (a0 < b1 && b0 < a1) return true;
    if (a1 < b1) i++; else j++;
  }
  return false;
}

export class GraphView {
  constructor(canvasEl, { send, onPlot, showError, hideError }) {
    configureLiteGraph();
    this.el = canvasEl;
    this.send = send;
    this.onPlot = onPlot ?? (() => {});
    this.showErrorBar = showError ?? (() => {});
    this.hideErrorBar = hideError ?? (() => {});
    this.graph = new LGraph();
    this.canvas = new LGraphCanvas(canvasEl, this.graph);
    this.registry = new Map();            // type name -> registry entry
    this.state = null;                    // the last graph message
    this.pendingGraph = null;             // a graph message waiting for the pointer's release
    this.values = {};                     // "node.port" -> SUMMARY, newest
    this.status = {};                     // node id -> {state, message, warnings}
    this.editErrors = new Map();          // node id -> refused edit's message
    this.panels = new Map();              // "node.port" -> PanelNode
    this.panelImages = new Map();         // "node.port" -> {url, img}: an image panel's last loaded image
    this.imageChoice = new Map();         // "node.port" -> index of the image its panel shows (several files)
    this.building = false;
    this.pointerDown = false;
    this.positionsAtDown = null;
    this.activeWidget = null;             // {target, value} while a widget is dragged
    this.setPending = null;
    this.setTimer = 0;
    this.lastSetAt = 0;
    this.wireChanges = new Map();         // "node.input" -> "node.output" | null
    this.fitted = false;
    this.collapsed = new Set();           // ids the user collapsed (a view choice, kept across rebuilds)
    this.search = new SearchBox(document.getElementById("search"));
    this.tooltip = document.getElementById("tooltip");
    this.hover = { key: "", timer: 0, x: 0, y: 0 };
    this.setupCanvas();
    this.bindEvents();
  }

  /* -- set-up ---------------------------------------------------------------------------------- */

  setupCanvas() {
    const c = this.canvas;
    c.allow_searchbox = false;
    c.render_shadows = false;
    c.render_canvas_border = false;
    c.render_connection_arrows = false;
    c.links_render_mode = LiteGraph.SPLINE_LINK;
    c.clear_background_color = "#23272e";
    c.background_image = "";
    c.show_info = false;
    c.getMenuOptions = () => this.canvasMenu();
    c.showLinkMenu = (segment, e) => this.linkMenu(segment, e);
    c.onDrawBackground = (ctx) => { this.drawDelayLoops(ctx); this.drawPanelLeaders(ctx); };
    c.onDrawForeground = (ctx) => this.drawNodeMessages(ctx);
    c.onShowNodePanel = null;
    this.resize();
    new ResizeObserver(() => this.resize()).observe(this.el.parentElement);
  }

  /* The canvas bitmap is devicePixelRatio times its CSS size, as litegraph expects. */
  resize() {
    const box = this.el.parentElement.getBoundingClientRect();
    const dpr = window.devicePixelRatio || 1;
    const w = Math.max(1, Math.round(box.width * dpr)), h = Math.max(1, Math.round(box.height * dpr));
    if (this.el.width === w && this.el.height === h) return;
    this.canvas.resize(w, h);
    this.canvas.setDirty(true, true);
  }

  bindEvents() {
    const pane = this.el.parentElement;
    pane.addEventListener("pointerdown", (e) => this.onPointerDown(e), true);
    // litegraph stops pointerup from bubbling, so listen in the capture phase and act once its own
    // handler (which may still change a widget: a click on a toggle) has run
    const up = () => setTimeout(() => this.onPointerUp(), 0);
    window.addEventListener("pointerup", up, true);
    window.addEventListener("pointercancel", up, true);
    window.addEventListener("keydown", (e) => this.onKeyDown(e), true);
    this.el.addEventListener("pointermove", (e) => this.onHoverMove(e));
    this.el.addEventListener("pointerleave", () => this.hideTooltip());
    this.el.addEventListener("wheel", () => this.hideTooltip(), { passive: true });
    this.el.addEventListener("litegraph:canvas", (e) => this.onCanvasEvent(e.detail));
    this.el.addEventListener("litegraph:node-title-button-clicked", (e) => this.onTitleButton(e.detail));
  }

  /* -- building from a graph message ----------------------------------------------------------- */

  setRegistry(types) {
    this.registry = new Map(types.map((t) => [t.type, t]));
    this.search.setTypes(types);
  }

  setGraph(msg) {
    // the message's node states are newer than the ticks before it (and older than those after),
    // so they are recorded now even when the rebuild itself has to wait
    for (const spec of msg.nodes ?? []) this.status[spec.id] = { state: spec.state, message: spec.message ?? "", warnings: [] };
    if (this.isInteracting()) { this.pendingGraph = msg; return; }
    this.pendingGraph = null;
    this.build(msg);
  }

  isInteracting() {
    return this.pointerDown || !!this.canvas.linkConnector?.isConnecting;
  }

  build(msg) {
    this.state = msg;
    const selected = [...this.canvas.selectedItems].map((n) => n.id);
    for (const n of this.graph._nodes) if (n.fg && !n.fg.isPanel) this.collapsed[n.flags.collapsed ? "add" : "delete"](n.id);
    this.canvas.deselectAll();
    this.building = true;
    try {
      this.graph.clear();
      this.panels.clear();
      const byId = new Map();
      for (const spec of msg.nodes ?? []) {
        const node = this.makeNode(spec);
        if (this.collapsed.has(spec.id)) node.flags.collapsed = true;
        this.graph.add(node, true);
        byId.set(spec.id, node);
      }
      spreadNodes([...byId.values()]);
      for (const wire of msg.wires ?? []) this.makeWire(wire, byId);
      for (const panel of msg.panels ?? []) this.makePanel(panel);
      for (const group of msg.groups ?? []) this.makeGroup(group, byId);
    } finally {
      this.building = false;
    }
    for (const id of selected) {
      const n = this.graph.getNodeById(id);
      if (n) this.canvas.select(n);
    }
    if (!this.fitted && msg.nodes?.length) this.fitView();
    this.canvas.setDirty(true, true);
  }

  makeNode(spec) {
    const node = new FlowNode(spec.id);
    node.id = spec.id;
    const status = this.status[spec.id] ?? { state: spec.state, message: spec.message ?? "", warnings: [] };
    Object.assign(node.fg, {
      id: spec.id, type: spec.type ?? "", doc: spec.doc ?? "", preview: !!spec.preview,
      message: status.message ?? "", warnings: status.warnings ?? [], values: {}, editError: this.editErrors.get(spec.id) ?? "",
    });
    for (const input of spec.inputs ?? []) this.addInputSlot(node, spec.id, input);
    for (const param of spec.params ?? []) this.addPortWidget(node, spec.id, param);
    for (const output of spec.outputs ?? []) {
      const c = typeColor(output.type);
      node.addOutput(output.name, output.type || "any", { fgType: output.type, color_on: c, color_off: c });
      const summary = this.values[`${spec.id}.${output.name}`];
      if (summary) node.fg.values[output.name] = summary;
    }
    node.addTitleButton({ name: "preview", text: "3D", fontSize: 10, height: 16, xOffset: -10 });
    node.setState(status.state);
    node.onConnectionsChange = (type, index, connected, link) => this.noteWire(node, type, index, connected, link);
    node.getMenuOptions = () => this.nodeMenu(node);
    node.getSlotMenuOptions = (slot) => this.slotMenu(node, slot);
    const [w, h] = node.computeSize();
    node.size = [Math.max(w, MIN_NODE_WIDTH, this.titleWidth(spec)), h];
    node.pos = [spec.pos?.[0] ?? 0, spec.pos?.[1] ?? 0];
    return node;
  }

  titleWidth(spec) {
    return TITLE_H + textWidth(spec.id, "bold 13px 'DejaVu Sans', Arial") + 10
      + textWidth(spec.type ?? "", "11px 'DejaVu Sans', Arial") + 40;
  }

  addInputSlot(node, nodeId, input) {
    const c = typeColor(input.type);
    const extra = { fgType: input.type, color_on: c, color_off: c };
    const widget = input.wired ? null : this.addPortWidget(node, nodeId, input);
    if (widget) extra.widget = { name: widget.name };
    node.addInput(input.name, input.type || "any", extra);
  }

  /* A widget for an unwired input's constant or a param; its changes go to `onWidgetValue`. */
  addPortWidget(node, nodeId, port) {
    const kind = widgetKind(port);
    if (!kind) return null;
    const meta = { target: `${nodeId}.${port.name}`, kind, isInt: port.type === "int", step: port.slider?.step };
    const cb = (value) => this.onWidgetValue(widget, meta, value);
    let widget;
    if (kind === "slider") {
      const s = port.slider;
      const value = port.value ?? s.min;
      widget = node.addWidget("slider", port.name, value, cb,
        { min: s.min, max: s.max, step2: s.step, precision: meta.isInt ? 0 : decimals(s.step) });
    } else if (kind === "toggle") {
      widget = node.addWidget("toggle", port.name, !!port.value, cb, { on: "true", off: "false" });
    } else if (kind === "number") {
      widget = node.addWidget("number", port.name, port.value, cb,
        { precision: meta.isInt ? 0 : 4, step2: meta.isInt ? 1 : undefined });
    } else {
      widget = node.addWidget("text", port.name, port.value, cb, {});
    }
    widget.fgTarget = meta.target;
    return widget;
  }

  makeWire(wire, byId) {
    const [fromId, fromPort] = splitPort(wire.from);
    const [toId, toPort] = splitPort(wire.to);
    const src = byId.get(fromId), dst = byId.get(toId);
    if (!src || !dst) return;
    const out = src.findOutputSlot(fromPort), inp = dst.findInputSlot(toPort);
    if (out < 0 || inp < 0) return;
    // connectSlots, not connect: a delayed wire may loop back to its own node (connect refuses that)
    const link = src.connectSlots(src.outputs[out], dst, dst.inputs[inp], undefined);
    if (!link) return;
    link.color = wire.delay ? DELAY_WIRE_COLOR : typeColor(src.outputs[out].fgType);
    link.fgDelay = wire.delay ?? 0;
  }

  makePanel(panel) {
    const node = new PanelNode(panel.port);
    node.id = `panel:${panel.port}`;
    node.pos = [panel.pos?.[0] ?? 0, panel.pos?.[1] ?? 0];
    node.fg.text = this.values[panel.port]?.text ?? "";
    node.getMenuOptions = () => [
      { content: "Unpin", callback: () => this.edit({ kind: "unpin", port: panel.port }) },
      { content: "Plot", callback: () => this.onPlot(panel.port) },
      ...this.imageMenu(panel.port),
    ];
    const cached = this.panelImages.get(panel.port);
    const now = this.values[panel.port];
    if (cached && (now?.images || !now || now.text === "-")) node.adoptImage(cached.url, cached.img);
    node.onImageLoaded = (url, img) => this.panelImages.set(panel.port, { url, img });
    this.panelImage(node, panel.port);
    this.graph.add(node, true);
    this.panels.set(panel.port, node);
  }

  /* A pinned port whose summary has `images` shows one of them (the first, or the one picked in
     the panel's menu), reloaded whenever its mtime changes; any other value is shown as text. */
  panelImage(panel, port) {
    const summary = this.values[port];
    const images = summary?.images;
    if (!images?.length) {
      // no value yet (a rebuilt graph's first ticks: "-"): an image panel keeps its last image
      if (!summary || (summary.text === "-" && summary.shape == null)) return;
      panel.clearImage(); this.panelImages.delete(port); return;
    }
    const entry = images.find((e) => e.index === this.imageChoice.get(port)) ?? images[0];
    panel.setImage(entry.mtime_ns == null ? null : imageUrl(port, entry), entry.name);
  }

  imageMenu(port) {
    const images = this.values[port]?.images ?? [];
    if (images.length < 2) return [];
    return [null, ...images.map((e) => ({
      content: `Show ${e.name}`,
      callback: () => {
        this.imageChoice.set(port, e.index);
        const panel = this.panels.get(port);
        if (panel) { this.panelImage(panel, port); this.canvas.setDirty(true, true); }
      },
    }))];
  }

  /* A group's box is fitted around its nodes (the file names nodes, not a rectangle). */
  makeGroup(spec, byId) {
    const members = (spec.nodes ?? []).map((id) => byId.get(id)).filter(Boolean);
    if (!members.length) return;
    const group = new FlowGroup(spec.name ?? "");
    group.font_size = GROUP_FONT;
    if (spec.color) group.color = spec.color;
    let x0 = Infinity, y0 = Infinity, x1 = -Infinity, y1 = -Infinity;
    for (const n of members) {
      x0 = Math.min(x0, n.pos[0]); y0 = Math.min(y0, n.pos[1] - TITLE_H);
      x1 = Math.max(x1, n.pos[0] + n.size[0]); y1 = Math.max(y1, n.pos[1] + n.size[1]);
    }
    const head = GROUP_FONT * 1.4;
    group.pos = [x0 - GROUP_PAD, y0 - GROUP_PAD - head];
    group.size = [x1 - x0 + 2 * GROUP_PAD, y1 - y0 + 2 * GROUP_PAD + head];
    group.getMenuOptions = () => [{ content: "groups are edited in the file's ui: section", disabled: true }];
    this.graph.add(group);
  }

  /* Fit the whole graph in the view, once (later rebuilds keep the user's view); a large graph is
     not shrunk past legibility (MIN_FIT_SCALE): the view then starts at its top-left corner. */
  fitView() {
    const nodes = this.graph._nodes;
    if (!nodes.length) return;
    let x0 = Infinity, y0 = Infinity, x1 = -Infinity, y1 = -Infinity;
    for (const n of nodes) {
      x0 = Math.min(x0, n.pos[0]); y0 = Math.min(y0, n.pos[1] - TITLE_H);
      x1 = Math.max(x1, n.pos[0] + n.size[0] + 120); y1 = Math.max(y1, n.pos[1] + n.size[1]);
    }
    const ds = this.canvas.ds;
    const cw = this.el.width / (window.devicePixelRatio || 1), ch = this.el.height / (window.devicePixelRatio || 1);
    const pad = 30;
    const scale = Math.min(1.0, (cw - 2 * pad) / (x1 - x0), (ch - 2 * pad) / (y1 - y0));
    ds.scale = Math.max(MIN_FIT_SCALE, scale);
    ds.offset = [pad / ds.scale - x0, pad / ds.scale - y0];
    this.fitted = true;
    this.canvas.setDirty(true, true);
  }

  /* -- live data ------------------------------------------------------------------------------- */

  applyValues(values) {
    for (const [port, summary] of Object.entries(values)) {
      this.values[port] = summary;
      const [id, name] = splitPort(port);
      const node = this.graph.getNodeById(id);
      if (node?.fg && !node.fg.isPanel) node.fg.values[name] = summary;
      const panel = this.panels.get(port);
      if (panel) { panel.fg.text = summary?.text ?? ""; this.panelImage(panel, port); }
    }
    this.canvas.setDirty(true);
  }

  applyStatus(status) {
    for (const [id, s] of Object.entries(status)) {
      const merged = Object.assign(this.status[id] ?? {}, s);
      this.status[id] = merged;
      const node = this.graph.getNodeById(id);
      if (!node?.fg || node.fg.isPanel) continue;
      node.fg.message = merged.message ?? "";
      node.fg.warnings = merged.warnings ?? [];
      node.setState(merged.state);
    }
    this.canvas.setDirty(true);
  }

  /* A refused edit: its message on the named node and in the bar; the canvas goes back to the
     last accepted graph (litegraph may already show the refused wire or position). */
  showEditError(msg) {
    if (msg.node) this.editErrors.set(msg.node, msg.message);
    this.showErrorBar(`${msg.op ? msg.op + ": " : ""}${msg.message}`);
    if (this.state) this.setGraph(this.pendingGraph ?? this.state);
  }

  clearEditErrors() {
    this.editErrors.clear();
    for (const n of this.graph._nodes) if (n.fg && !n.fg.isPanel && n.fg.editError) {
      n.fg.editError = "";
      n.setState(n.fg.state);              // back to its own colours
    }
    this.hideErrorBar();
    this.canvas.setDirty(true);
  }

  /* -- gestures -> ops ------------------------------------------------------------------------- */

  edit(edit) { this.send({ op: "edit", edit }); }

  onWidgetValue(widget, meta, raw) {
    const value = this.normalise(raw, meta);
    widget.value = value;
    if (this.pointerDown) {
      this.activeWidget = { target: meta.target, value };
      this.throttledSet(meta.target, value);
    } else {
      this.send({ op: "save", target: meta.target, value });
    }
  }

  normalise(raw, meta) {
    if (meta.kind === "toggle") return !!raw;
    if (meta.kind === "text") return String(raw);
    let v = Number(raw);
    if (!isFinite(v)) return raw;
    if (meta.step) v = Number((Math.round(v / meta.step) * meta.step).toFixed(decimals(meta.step)));
    return meta.isInt ? Math.round(v) : v;
  }

  throttledSet(target, value) {
    this.setPending = { target, value };
    const wait = SET_INTERVAL_MS - (performance.now() - this.lastSetAt);
    if (wait <= 0) this.flushSet();
    else if (!this.setTimer) this.setTimer = setTimeout(() => this.flushSet(), wait);
  }

  flushSet() {
    clearTimeout(this.setTimer);
    this.setTimer = 0;
    if (!this.setPending) return;
    this.send({ op: "set", ...this.setPending });
    this.setPending = null;
    this.lastSetAt = performance.now();
  }

  onPointerDown(e) {
    this.hideTooltip();
    if (e.target !== this.el) return;
    this.el.focus({ preventScroll: true });
    if (e.button === 0 && this.clickValueLabel(e)) return;
    this.pointerDown = true;
    this.positionsAtDown = new Map(this.graph._nodes.map((n) => [n.id, [n.pos[0], n.pos[1]]]));
  }

  onPointerUp() {
    if (!this.pointerDown) return;
    this.pointerDown = false;
    this.finishWidget();
    this.sendMoves();
    if (this.pendingGraph) queueMicrotask(() => { if (this.pendingGraph) this.setGraph(this.pendingGraph); });
  }

  finishWidget() {
    if (!this.activeWidget) return;
    clearTimeout(this.setTimer);
    this.setTimer = 0;
    this.setPending = null;
    const { target, value } = this.activeWidget;
    this.activeWidget = null;
    this.send({ op: "save", target, value });
  }

  sendMoves() {
    const before = this.positionsAtDown;
    this.positionsAtDown = null;
    if (!before) return;
    for (const n of this.graph._nodes) {
      const old = before.get(n.id);
      if (!old || (Math.abs(old[0] - n.pos[0]) < 0.5 && Math.abs(old[1] - n.pos[1]) < 0.5)) continue;
      const pos = [Math.round(n.pos[0]), Math.round(n.pos[1])];
      if (n.fg?.isPanel) this.edit({ kind: "pin", port: n.fg.port, pos });
      else this.edit({ kind: "move", id: n.id, pos });
    }
  }

  /* A click on the value text beside an output port plots that port. */
  clickValueLabel(e) {
    const [x, y] = this.canvas.convertEventToCanvasOffset(e);
    const hit = this.valueLabelAt(x, y);
    if (!hit) return false;
    this.onPlot(hit);
    e.stopPropagation();
    e.preventDefault();
    return true;
  }

  valueLabelAt(x, y) {
    for (const n of this.canvas.visible_nodes ?? []) {
      for (const [bx, by, bw, bh, port] of n.fg?.valueBoxes ?? []) {
        if (x >= bx && x <= bx + bw && y >= by && y <= by + bh) return `${n.id}.${port}`;
      }
    }
    return null;
  }

  /* litegraph reports each connection change on both ends; the input end names the wire. */
  noteWire(node, type, index, connected, link) {
    if (this.building || type !== LiteGraph.INPUT) return;
    const input = node.inputs[index];
    if (!input) return;
    let from = null;
    if (connected && link) {
      const src = this.graph.getNodeById(link.origin_id);
      const out = src?.outputs?.[link.origin_slot];
      if (out) from = `${src.id}.${out.name}`;
    }
    if (!this.wireChanges.size) queueMicrotask(() => this.flushWires());
    this.wireChanges.set(`${node.id}.${input.name}`, from);
  }

  flushWires() {
    const current = new Map((this.state?.wires ?? []).map((w) => [w.to, w.from]));
    for (const [to, from] of this.wireChanges) {
      if (from && current.get(to) !== from) this.edit({ kind: "connect", from, to });
      else if (!from && current.has(to)) this.edit({ kind: "disconnect", to });
    }
    this.wireChanges.clear();
  }

  onKeyDown(e) {
    const t = e.target;
    if (t && (t.localName === "input" || t.localName === "textarea" || t.isContentEditable)) return;
    if (this.search.isOpen) return;
    const mod = e.ctrlKey || e.metaKey;
    const key = e.key.toLowerCase();
    let handled = true;
    if (mod && key === "z") this.send({ op: e.shiftKey ? "redo" : "undo" });
    else if (mod && key === "y") this.send({ op: "redo" });
    else if ((key === "delete" || key === "backspace") && this.canvasHasFocus()) this.removeSelected();
    else if (mod && (key === "v" || key === "x" || key === "d")) { /* local-only copies: blocked */ }
    else handled = false;
    if (handled) { e.preventDefault(); e.stopImmediatePropagation(); }
  }

  canvasHasFocus() {
    const a = document.activeElement;
    return a === this.el || a === document.body || a == null;
  }

  removeSelected() {
    for (const item of this.canvas.selectedItems) {
      if (item.fg?.isPanel) this.edit({ kind: "unpin", port: item.fg.port });
      else if (item.fg) this.edit({ kind: "remove_node", id: item.id });
    }
  }

  onCanvasEvent(detail) {
    const empty = detail?.subType === "empty-double-click" || detail?.subType === "group-double-click";
    if (empty && detail.originalEvent) this.openSearch(detail.originalEvent);
  }

  onTitleButton({ node, button }) {
    if (button?.name === "preview" && node?.fg) this.edit({ kind: "preview", id: node.id, on: !node.fg.preview });
  }

  openSearch(e) {
    const graphPos = this.canvas.convertEventToCanvasOffset(e);
    this.hideTooltip();
    this.search.open(e.clientX, e.clientY, (type) => {
      const pos = [Math.round(graphPos[0]), Math.round(graphPos[1])];
      this.edit({ kind: "add_node", id: this.freshId(type), type, params: {}, pos });
    });
  }

  /* The type's last part and the first number free: core.value -> value1, value2, ... */
  freshId(type) {
    const base = String(type).split(".").pop().replace(/[^A-Za-z0-9_]/g, "_") || "node";
    const taken = new Set((this.state?.nodes ?? []).map((n) => n.id));
    let k = 1;
    while (taken.has(`${base}${k}`)) k++;
    return `${base}${k}`;
  }

  /* -- menus ----------------------------------------------------------------------------------- */

  canvasMenu() {
    const e = this.lastMenuEvent();
    return [
      { content: "Add node\u2026", callback: () => this.openSearch(e) },
      null,
      { content: "Undo  (Ctrl+Z)", callback: () => this.send({ op: "undo" }) },
      { content: "Redo  (Ctrl+Shift+Z)", callback: () => this.send({ op: "redo" }) },
      null,
      { content: "Fit view", callback: () => this.fitView() },
    ];
  }

  /* A click on a wire's midpoint: litegraph's own menu would add local nodes; ours disconnects. */
  linkMenu(segment, e) {
    const dst = this.graph.getNodeById(segment.target_id);
    const input = dst?.inputs?.[segment.target_slot];
    if (!input) return false;
    const to = `${dst.id}.${input.name}`;
    new LiteGraph.ContextMenu([{ content: `Disconnect ${to}`, callback: () => this.edit({ kind: "disconnect", to }) }],
      { event: e, title: `${segment.fgDelay ? `delay ${segment.fgDelay} ` : ""}wire` });
    return false;
  }

  lastMenuEvent() {
    const [x, y] = this.canvas.last_mouse_position ?? [0, 0];
    const r = this.el.getBoundingClientRect();
    return { clientX: r.left + x, clientY: r.top + y };
  }

  nodeMenu(node) {
    const outs = (node.outputs ?? []).map((o) => o.name);
    const portItems = (label, fn) => ({
      content: label, has_submenu: true,
      submenu: { title: label, options: outs.map((name) => ({ content: name, callback: () => fn(`${node.id}.${name}`) })) },
    });
    const items = [
      { content: node.fg.preview ? "Hide 3-D preview" : "Show 3-D preview",
        callback: () => this.edit({ kind: "preview", id: node.id, on: !node.fg.preview }) },
    ];
    if (outs.length) items.push(portItems("Pin value", (p) => this.pin(p)), portItems("Plot", (p) => this.onPlot(p)));
    items.push(null, { content: "Remove node", callback: () => this.edit({ kind: "remove_node", id: node.id }) });
    return items;
  }

  slotMenu(node, slot) {
    if (slot.output) {
      const port = `${node.id}.${slot.output.name}`;
      return [
        { content: "Plot", callback: () => this.onPlot(port) },
        { content: this.values[port]?.images ? "Pin image" : "Pin value", callback: () => this.pin(port) },
      ];
    }
    const to = `${node.id}.${slot.input.name}`;
    const wired = (this.state?.wires ?? []).some((w) => w.to === to);
    return wired ? [{ content: "Disconnect", callback: () => this.edit({ kind: "disconnect", to }) }]
      : [{ content: "(not wired)", disabled: true }];
  }

  /* A new panel goes right of its node, clear of the value labels. */
  pin(port) {
    const [id] = splitPort(port);
    const node = this.graph.getNodeById(id);
    const pos = node ? [Math.round(node.pos[0] + node.size[0] + 200), Math.round(node.pos[1])] : [0, 0];
    this.edit({ kind: "pin", port, pos });
  }

  /* Error and refused-edit messages under their nodes, over everything else. */
  drawNodeMessages(ctx) {
    for (const node of this.canvas.visible_nodes ?? []) {
      if (!hasMessage(node)) continue;
      ctx.save();
      ctx.translate(node.pos[0], node.pos[1]);
      node.drawMessages(ctx);
      ctx.restore();
    }
  }

  /* A delayed wire from a node back to itself: litegraph would draw it hidden behind the node,
     so it is drawn here as a loop over the node's title, labelled with its delay. */
  drawDelayLoops(ctx) {
    ctx.save();
    ctx.strokeStyle = DELAY_WIRE_COLOR;
    ctx.fillStyle = DELAY_WIRE_COLOR;
    ctx.lineWidth = 2.5;
    ctx.font = "11px 'DejaVu Sans Mono', monospace";
    ctx.textAlign = "center";
    for (const link of this.graph.links.values()) {
      if (link.origin_id !== link.target_id) continue;
      const node = this.graph.getNodeById(link.origin_id);
      if (!node) continue;
      const [ox, oy] = node.getOutputPos(link.origin_slot);
      const [ix, iy] = node.getInputPos(link.target_slot);
      const top = node.pos[1] - TITLE_H - 16;
      ctx.beginPath();
      ctx.moveTo(ox, oy);
      ctx.bezierCurveTo(ox + 40, oy, ox + 40, top, ox, top);
      ctx.lineTo(ix, top);
      ctx.bezierCurveTo(ix - 40, top, ix - 40, iy, ix, iy);
      ctx.stroke();
      ctx.fillText(`delay ${link.fgDelay || 1}`, (ox + ix) / 2, top - 4);
    }
    ctx.restore();
  }

  /* Dotted leaders from each pinned port to its panel (drawn behind the nodes). */
  drawPanelLeaders(ctx) {
    if (!this.panels.size) return;
    ctx.save();
    ctx.setLineDash([4, 4]);
    ctx.strokeStyle = "rgba(255, 236, 140, 0.55)";
    ctx.lineWidth = 1.5;
    for (const [port, panel] of this.panels) {
      const [id, name] = splitPort(port);
      const node = this.graph.getNodeById(id);
      const i = node?.findOutputSlot?.(name) ?? -1;
      if (i < 0) continue;
      const [sx, sy] = node.getOutputPos(i);
      ctx.beginPath();
      ctx.moveTo(sx, sy);
      ctx.lineTo(panel.pos[0], panel.pos[1] - TITLE_H / 2);
      ctx.stroke();
    }
    ctx.restore();
  }

  /* -- tooltip --------------------------------------------------------------------------------- */

  onHoverMove(e) {
    if (this.pointerDown || this.search.isOpen) { this.hideTooltip(); return; }
    const [x, y] = this.canvas.convertEventToCanvasOffset(e);
    const hit = this.hitTest(x, y);
    const key = hit ? hit.key : "";
    this.hover.x = e.clientX;
    this.hover.y = e.clientY;
    if (key === this.hover.key) { if (key) this.placeTooltip(); return; }
    this.hideTooltip();
    this.hover.key = key;
    if (hit) this.hover.timer = setTimeout(() => this.showTooltip(hit), TOOLTIP_DELAY_MS);
  }

  hitTest(x, y) {
    const label = this.valueLabelAt(x, y);
    if (label) return { key: `v:${label}`, kind: "value", port: label };
    const node = this.graph.getNodeOnPos(x, y, this.canvas.visible_nodes);
    if (!node?.fg) return null;
    if (node.fg.isPanel) return { key: `p:${node.fg.port}`, kind: "panel", node };
    const slot = node.getSlotOnPos?.([x, y]);
    if (slot) {
      const isInput = node.inputs.includes(slot);
      return { key: `s:${node.id}.${slot.name}:${isInput}`, kind: "slot", node, slot, isInput };
    }
    const widget = node.getWidgetOnPos?.(x, y, true);
    if (widget) return { key: `w:${node.id}.${widget.name}`, kind: "widget", node, widget };
    return { key: `n:${node.id}:${node.fg.state}`, kind: "node", node };
  }

  showTooltip(hit) {
    const html = this.tooltipHtml(hit);
    if (!html) return;
    this.tooltip.innerHTML = html;
    this.tooltip.classList.remove("hidden");
    this.placeTooltip();
  }

  placeTooltip() {
    const t = this.tooltip;
    if (t.classList.contains("hidden")) return;
    const x = Math.min(this.hover.x + 14, window.innerWidth - t.offsetWidth - 6);
    const y = this.hover.y + 18 + t.offsetHeight > window.innerHeight ? this.hover.y - t.offsetHeight - 8 : this.hover.y + 18;
    t.style.left = `${Math.max(4, x)}px`;
    t.style.top = `${Math.max(4, y)}px`;
  }

  hideTooltip() {
    clearTimeout(this.hover.timer);
    this.hover.key = "";
    this.tooltip.classList.add("hidden");
  }

  tooltipHtml(hit) {
    if (hit.kind === "value") {
      const s = this.values[hit.port];
      return `<div class="head">${esc(hit.port)}</div><div class="val">${esc(s?.text ?? "")}</div>`
        + `<div class="type">click to plot${s?.number == null ? " (not a number: plots nothing)" : ""}</div>`;
    }
    if (hit.kind === "panel") return `<div class="head">panel: ${esc(hit.node.fg.port)}</div><div class="val">${esc(hit.node.fg.text)}</div>`
      + `<div class="type">right-click: unpin or plot; Delete: unpin</div>`;
    const fg = hit.node.fg;
    if (hit.kind === "slot") return this.portTooltip(fg, hit.slot.name, hit.isInput ? "inputs" : "outputs", hit.slot.fgType);
    if (hit.kind === "widget") return this.portTooltip(fg, hit.widget.name, null, null);
    return this.nodeTooltip(fg);
  }

  nodeTooltip(fg) {
    const reg = this.registry.get(fg.type);
    const st = this.status[fg.id] ?? {};
    let html = `<div class="head">${esc(fg.id)} <span class="type">${esc(fg.type)}</span></div>`;
    const doc = fg.doc || firstLine(reg?.doc);
    if (doc) html += `<div>${esc(shorten(doc, 400))}</div>`;
    html += `<div class="type">state: ${esc(st.state ?? fg.state)}${fg.preview ? " \u00b7 3-D preview on" : ""}</div>`;
    if (st.message) html += `<div class="${st.state === "error" ? "err" : "warn"}">${esc(st.message)}</div>`;
    for (const w of st.warnings ?? []) html += `<div class="warn">\u26a0 ${esc(w)}</div>`;
    if (fg.editError) html += `<div class="err">refused: ${esc(fg.editError)}</div>`;
    return html;
  }

  portTooltip(fg, name, side, slotType) {
    const reg = this.registry.get(fg.type);
    const lists = side ? [reg?.[side]] : [reg?.inputs, reg?.params];
    const info = lists.flatMap((l) => l ?? []).find((p) => p.name === name);
    const type = slotType ?? info?.type ?? "";
    let html = `<div class="head">${esc(fg.id)}.${esc(name)} <span class="type">${esc(type)}${info?.unit ? " [" + esc(info.unit) + "]" : ""}</span></div>`;
    if (info?.doc) html += `<div>${esc(info.doc)}</div>`;
    const s = this.values[`${fg.id}.${name}`];
    if (s) html += `<div class="val">${esc(s.text)}</div>`;
    const outName = Object.entries(this.state?.outputs ?? {}).find(([, ref]) => ref === `${fg.id}.${name}`)?.[0];
    if (outName) html += `<div class="type">graph output "${esc(outName)}"</div>`;
    if (side === "outputs") html += `<div class="type">right-click: plot or pin</div>`;
    return html;
  }

  /* -- for the end-to-end tests ---------------------------------------------------------------- */

  graphToPage(gx, gy) {
    const [cx, cy] = this.canvas.ds.convertOffsetToCanvas([gx, gy]);
    const r = this.el.getBoundingClientRect();
    return [r.left + cx + window.scrollX, r.top + cy + window.scrollY];
  }

  nodeScreenPos(id) {
    const n = this.graph.getNodeById(id);
    if (!n) return null;
    return this.graphToPage(n.pos[0] + n.size[0] / 2, n.pos[1] - TITLE_H / 2);
  }

  /* Centre the view on a node (keeps the zoom). */
  focusNode(id) {
    const n = this.graph.getNodeById(id);
    if (!n) return false;
    this.canvas.centerOnNode(n);
    this.canvas.setDirty(true, true);
    return true;
  }

  /* [x, y] page coordinates of an input's or output's slot (side: "input" | "output"). */
  portScreenPos(id, name, side = "output") {
    const n = this.graph.getNodeById(id);
    if (!n) return null;
    const i = side === "input" ? n.findInputSlot(name) : n.findOutputSlot(name);
    if (i < 0) return null;
    if (side === "input" && n.inputs[i].widget) n.arrange();
    const [x, y] = side === "input" ? n.getInputPos(i) : n.getOutputPos(i);
    return this.graphToPage(x, y);
  }

  /* [x, y] page coordinates of the middle of the value text beside an output, if drawn. */
  valueScreenPos(id, name) {
    const n = this.graph.getNodeById(id);
    const box = n?.fg?.valueBoxes?.find((b) => b[4] === name);
    return box ? this.graphToPage(box[0] + box[2] / 2, box[1] + box[3] / 2) : null;
  }

  widgetScreenPos(id, name) {
    const n = this.graph.getNodeById(id);
    const w = n?.widgets?.find((x) => x.name === name);
    if (!w) return null;
    if (w.y == null || Number.isNaN(w.y)) n.arrange();
    return this.graphToPage(n.pos[0] + n.size[0] / 2, n.pos[1] + w.y + LiteGraph.NODE_WIDGET_HEIGHT / 2);
  }
}

function esc(s) {
  return String(s ?? "").replace(/[&<>"]/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;" })[c]);
}
