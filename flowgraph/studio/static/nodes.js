/*
  nodes.js: the two litegraph node classes the canvas shows, and how they draw.

  FlowNode is one flowgraph node: title = its id, the type drawn small in the title bar, typed
  input/output slots named as the ports, widgets for unwired constants and params.  It carries no
  logic of its own: canvas.js builds it from the server's `graph` message and feeds it live data
  (`fg.state`, `fg.message`, `fg.values`), and it only draws:
    - its body in the colour of its state, as Grasshopper does (ok light grey, warning orange,
      error red, skipped grey, pending dark grey);
    - the short text of each output's live value beside the port (and records where, so a click
      on it can plot the port);
    - an errored node's message (or a refused edit's) in red under the node (`drawMessages`,
      called by canvas.js over all nodes).
  litegraph reads its text colours from globals (LiteGraph.NODE_TEXT_COLOR, WIDGET_*) when it
  draws a slot or widget, so `onDrawBackground`, called for each node before its slots and
  widgets, sets them to the node's state theme: dark text on light bodies, light on dark.

  PanelNode is a pinned value (Grasshopper's panel): a read-only yellow box titled by its port
  that shows the port's live value text; canvas.js draws a dotted line from the port to it.  A
  port whose value names image files (its summary has `images`: the plot nodes' `files`) is
  shown as the image itself, 320 wide, reloaded from the server's /image whenever the file's
  mtime changes (`setImage`, called by canvas.js).

  Slots carry the flowgraph type name (litegraph's own type check is switched off in canvas.js:
  the server does the real one); `slot.fgType` keeps it for colours and tooltips.
*/
import { LiteGraph, LGraphNode, LGraphGroup } from "@comfyorg/litegraph";

export const TITLE_H = 30;          // LiteGraph.NODE_TITLE_HEIGHT (set in canvas.js)
const VALUE_FONT = "10px 'DejaVu Sans Mono', monospace";
const TYPE_FONT = "11px 'DejaVu Sans', Arial, sans-serif";
const TITLE_FONT = "bold 13px 'DejaVu Sans', Arial, sans-serif";
const VALUE_CHARS = 20;              // beside a port: at most this many characters
const MESSAGE_LINES = 3;
const IMAGE_W = 320;                 // an image panel's width (canvas units)
const IMAGE_MAX_H = 480;
const IMAGE_CAPTION = 16;            // the file's name under the image

/* Per state: title bar, body, text, dim text, widget background, widget outline. */
export const STATE_THEME = {
  ok:      { title: "#c4c7cc", body: "#eceef0", text: "#15171a", dim: "#555b63", wbg: "#d6d9dd", wline: "#a7adb5" },
  warning: { title: "#d27d12", body: "#f4a63d", text: "#211300", dim: "#5b3a08", wbg: "#e69a34", wline: "#9c5f10" },
  error:   { title: "#a61d15", body: "#dd4036", text: "#ffffff", dim: "#ffd3cf", wbg: "#c0352c", wline: "#ff9e97" },
  skipped: { title: "#7d8187", body: "#a0a4aa", text: "#1e2023", dim: "#3d4146", wbg: "#92969c", wline: "#6e7278" },
  pending: { title: "#34373c", body: "#4a4e55", text: "#e2e4e7", dim: "#a2a8b0", wbg: "#3d4147", wline: "#6a7079" },
};

/* A stable colour per flowgraph type name, for slots and wires. */
const TYPE_COLORS = { float: "#7fb2ff", int: "#6fd3c4", bool: "#e6c25a", str: "#c49cff", array: "#ff9a6b",
  any: "#b8c0cc", Structure: "#9be07a", TendonRobot: "#f07ab8", dict: "#d0a080" };
export function typeColor(name) {
  if (!name) return TYPE_COLORS.any;
  if (TYPE_COLORS[name]) return TYPE_COLORS[name];
  let h = 0;
  for (const c of name) h = (h * 31 + c.charCodeAt(0)) % 360;
  return `hsl(${h}, 55%, 68%)`;
}

/* The short form of a value's text beside its port: an array's numbers without its header
   ("array (3,) float64 [1, 2, 3]" -> "[1, 2, 3]"), cut to n characters. */
export function compactValue(text, n) {
  const m = /^array \([^)]*\) \w+ (\[.*)$/s.exec(String(text ?? ""));
  return shorten(m ? m[1] : text, n);
}

export function shorten(text, n) {
  const s = String(text ?? "");
  return s.length <= n ? s : s.slice(0, n - 1) + "\u2026";
}

/* Split text into at most `maxLines` lines no wider than `width` px (ctx.font already set). */
export function wrapText(ctx, text, width, maxLines) {
  const lines = [];
  for (const para of String(text).split("\n")) {
    let line = "";
    for (const word of para.split(/\s+/)) {
      const next = line ? `${line} ${word}` : word;
      if (line && ctx.measureText(next).width > width) { lines.push(...hardSplit(ctx, line, width)); line = word; }
      else line = next;
    }
    lines.push(...hardSplit(ctx, line, width));
  }
  if (lines.length > maxLines) {
    lines.length = maxLines;
    lines[maxLines - 1] += " \u2026";
  }
  return lines;
}

/* A line too wide even for one word (a long path): cut it by characters. */
function hardSplit(ctx, line, width) {
  if (ctx.measureText(line).width <= width) return [line];
  const out = [];
  let rest = line;
  while (rest && ctx.measureText(rest).width > width) {
    const n = Math.max(1, Math.floor(rest.length * width / ctx.measureText(rest).width));
    out.push(rest.slice(0, n));
    rest = rest.slice(n);
  }
  if (rest) out.push(rest);
  return out;
}

function applyTheme(theme) {
  LiteGraph.NODE_TEXT_COLOR = theme.text;
  LiteGraph.WIDGET_BGCOLOR = theme.wbg;
  LiteGraph.WIDGET_OUTLINE_COLOR = theme.wline;
  LiteGraph.WIDGET_TEXT_COLOR = theme.text;
  LiteGraph.WIDGET_SECONDARY_TEXT_COLOR = theme.dim;
}

export class FlowNode extends LGraphNode {
  static title = "flowgraph node";
  static type = "flowgraph/node";

  constructor(title) {
    super(title ?? "node");
    this.serialize_widgets = false;
    /* Everything the studio knows of this node; canvas.js fills it in. */
    this.fg = { id: title, type: "", doc: "", state: "pending", message: "", warnings: [], preview: false,
      values: {}, editError: "", valueBoxes: [] };
  }

  setState(state) {
    this.fg.state = state in STATE_THEME ? state : "pending";
    const theme = this.theme;
    this.color = theme.title;
    this.bgcolor = theme.body;
    this.boxcolor = this.fg.preview ? "#41a3ff" : theme.dim;
  }

  /* A refused edit shows as an error on its node (red, as a failed component is in Grasshopper)
     until the next accepted edit; otherwise the node's own state. */
  get theme() {
    if (this.fg.editError) return STATE_THEME.error;
    return STATE_THEME[this.fg.state] ?? STATE_THEME.pending;
  }

  onDrawBackground() { applyTheme(this.theme); }

  /* Title: the id in bold, the type after it in small dim text (cut to fit). */
  onDrawTitleText(ctx, titleHeight, size) {
    const theme = this.theme;
    const right = size[0] - 6 - this.titleButtonsWidth(ctx);
    ctx.textAlign = "left";
    ctx.font = TITLE_FONT;
    ctx.fillStyle = theme.text;
    const x = titleHeight - 6;
    const y = -titleHeight / 2 + 5;
    const title = shorten(this.title, 40);
    ctx.fillText(title, x, y);
    const typeX = x + ctx.measureText(title).width + 8;
    ctx.font = TYPE_FONT;
    ctx.fillStyle = theme.dim;
    const room = right - typeX;
    if (room > 20) ctx.fillText(fitText(ctx, this.fg.type, room), typeX, y);
  }

  /* The "3D" preview button: litegraph draws only its text (in the current fillStyle), so the
     pill behind it is drawn here, just before, and the fillStyle left for its text. */
  onDrawTitle(ctx) {
    const button = this.title_buttons?.find((b) => b.name === "preview");
    if (!button) return;
    const w = button.getWidth(ctx);
    const x = this.size[0] - w + button.xOffset;
    const y = -TITLE_H + (TITLE_H - button.height) / 2;
    ctx.fillStyle = this.fg.preview ? "#2f7fd8" : "rgba(0, 0, 0, 0.14)";
    ctx.beginPath();
    ctx.roundRect(x - 4, y, w + 8, button.height, 3);
    ctx.fill();
    ctx.fillStyle = this.fg.preview ? "#ffffff" : this.theme.dim;
  }

  titleButtonsWidth(ctx) {
    let w = 0;
    for (const b of this.title_buttons ?? []) if (b.visible) w += b.getWidth(ctx) - b.xOffset + 6;
    return w;
  }

  onDrawForeground(ctx) {
    this.drawValues(ctx);
  }

  /* Each output's value text beside its port, right of the node, above the wire's start. */
  drawValues(ctx) {
    const boxes = this.fg.valueBoxes;
    boxes.length = 0;
    if (!this.outputs?.length || this.flags.collapsed) return;
    ctx.font = VALUE_FONT;
    ctx.textAlign = "left";
    for (let i = 0; i < this.outputs.length; i++) {
      const port = this.outputs[i].name;
      const summary = this.fg.values[port];
      if (!summary) continue;
      const text = compactValue(summary.text, VALUE_CHARS);
      const [sx, sy] = this.getOutputPos(i);
      const x = sx - this.pos[0] + 9;
      const y = sy - this.pos[1] - 7;
      const w = ctx.measureText(text).width + 6;
      ctx.fillStyle = "rgba(14, 17, 21, 0.78)";
      ctx.fillRect(x - 3, y - 8, w, 12);
      ctx.fillStyle = summary.number == null ? "#d8dde4" : "#9fd0ff";
      ctx.fillText(text, x, y + 1);
      boxes.push([this.pos[0] + x - 3, this.pos[1] + y - 8, w, 12, port]);
    }
  }

  /* An error's message, or a refused edit's, in red under the node (ctx at the node's origin;
     canvas.js calls this after all nodes are drawn, so no neighbour covers it). */
  drawMessages(ctx) {
    const parts = [];
    if (this.fg.state === "error" && this.fg.message) parts.push(this.fg.message);
    if (this.fg.editError) parts.push("refused: " + this.fg.editError);
    if (!parts.length || this.flags.collapsed) return;
    ctx.font = "11px 'DejaVu Sans', Arial, sans-serif";
    ctx.textAlign = "left";
    const width = Math.max(this.size[0], 220);
    const lines = wrapText(ctx, parts.join("\n"), width - 8, MESSAGE_LINES * parts.length);
    const top = this.size[1] + 6;
    ctx.fillStyle = "rgba(60, 10, 8, 0.88)";
    ctx.fillRect(0, top, width, lines.length * 14 + 6);
    ctx.fillStyle = "#ff8d84";
    lines.forEach((line, k) => ctx.fillText(line, 4, top + 14 + k * 14));
  }
}

function fitText(ctx, text, width) {
  if (ctx.measureText(text).width <= width) return text;
  let s = text;
  while (s.length > 1 && ctx.measureText(s + "\u2026").width > width) s = s.slice(0, -1);
  return s + "\u2026";
}

export class PanelNode extends LGraphNode {
  static title = "panel";
  static type = "flowgraph/panel";

  constructor(port) {
    super(port ?? "panel");
    this.serialize_widgets = false;
    this.fg = { port, text: "", isPanel: true };
    this.color = "#c9b84a";
    this.bgcolor = "#fff6b8";
    this.boxcolor = "#8a7a1a";
    this.size = [210, 46];
    this.resizable = false;
  }

  onDrawBackground() { applyTheme(STATE_THEME.ok); }

  onDrawTitleText(ctx, titleHeight) {
    ctx.font = "bold 12px 'DejaVu Sans Mono', monospace";
    ctx.textAlign = "left";
    ctx.fillStyle = "#2b2606";
    ctx.fillText(fitText(ctx, this.fg.port, this.size[0] - titleHeight), titleHeight - 6, -titleHeight / 2 + 5);
  }

  onDrawForeground(ctx) {
    if (this.fg.imageUrl !== undefined) { this.drawImage(ctx); return; }
    ctx.font = "11px 'DejaVu Sans Mono', monospace";
    ctx.textAlign = "left";
    ctx.fillStyle = "#1d1a05";
    const lines = wrapText(ctx, this.fg.text || "(no value yet)", this.size[0] - 10, 2);
    lines.forEach((line, k) => ctx.fillText(line, 5, 17 + k * 14));
  }

  /* An image-valued port (its summary has `images`): the panel shows the image, IMAGE_W wide.
     `url` changes when the file's mtime does (null: no file yet); the new image is loaded off
     screen and replaces the old one only once it has loaded, so a rewrite never flickers and a
     failed load keeps the last good image. */
  setImage(url, name) {
    this.fg.imageName = name ?? "";
    if (url === this.fg.imageUrl) return;
    this.fg.imageUrl = url;
    if (!url) { this.fitImage(); return; }
    const img = new Image();
    img.onload = () => {
      if (this.fg.imageUrl !== url) return;     // a newer one is on its way
      this.adoptImage(url, img);
      this.onImageLoaded?.(url, img);
      this.setDirtyCanvas(true, true);
    };
    img.onerror = () => {
      if (this.fg.imageUrl !== url) return;
      this.fg.imageError = "could not load the image";
      this.setDirtyCanvas(true);
    };
    img.src = url;
  }

  /* An image already loaded (by this port's panel before a rebuild): shown at once. */
  adoptImage(url, img) {
    this.fg.imageUrl = url;
    this.fg.image = img;
    this.fg.imageError = "";
    this.fitImage();
  }

  /* Back to a text panel (the port's value is no longer an image path). */
  clearImage() {
    if (this.fg.imageUrl === undefined) return;
    delete this.fg.imageUrl;
    this.fg.image = null;
    this.size = [210, 46];
  }

  fitImage() {
    const img = this.fg.image;
    const w = img?.naturalWidth || img?.width, h = img?.naturalHeight || img?.height;
    const height = w && h ? Math.min(IMAGE_MAX_H, Math.round(IMAGE_W * h / w)) : 46;
    this.size = [IMAGE_W, height + IMAGE_CAPTION];
  }

  drawImage(ctx) {
    const img = this.fg.image;
    const [w, h] = this.size;
    const ih = h - IMAGE_CAPTION;
    if (img) {
      // contain: the panel's box is fitted to the image, but a capped height letterboxes it
      const s = Math.min(w / (img.naturalWidth || w), ih / (img.naturalHeight || ih));
      const dw = (img.naturalWidth || w) * s, dh = (img.naturalHeight || ih) * s;
      ctx.fillStyle = "#ffffff";
      ctx.fillRect(0, 0, w, ih);
      ctx.imageSmoothingEnabled = true;
      ctx.imageSmoothingQuality = "high";
      ctx.drawImage(img, (w - dw) / 2, (ih - dh) / 2, dw, dh);
    }
    ctx.font = "10px 'DejaVu Sans Mono', monospace";
    ctx.textAlign = "left";
    ctx.fillStyle = this.fg.imageError ? "#a61d15" : "#4a4310";
    const note = this.fg.imageError ? `${this.fg.imageName}: ${this.fg.imageError}`
      : img ? this.fg.imageName : `${this.fg.imageName || "image"}: no image yet`;
    ctx.fillText(fitText(ctx, note, w - 10), 5, img ? h - 5 : 17);
  }
}

/* A group from the file's ui: section.  Its colour fills the box; the title is redrawn in a light
   colour over litegraph's (which uses the fill colour, unreadable for the usual dark ones). */
export class FlowGroup extends LGraphGroup {
  draw(graphCanvas, ctx) {
    super.draw(graphCanvas, ctx);
    const size = this.font_size || LiteGraph.DEFAULT_GROUP_FONT_SIZE;
    ctx.font = `bold ${size}px 'DejaVu Sans', Arial, sans-serif`;
    ctx.textAlign = "left";
    ctx.fillStyle = "#dfe5ee";
    ctx.fillText(this.title, this._pos[0] + LGraphGroup.padding, this._pos[1] + size);
  }
}

export function registerNodeTypes() {
  LiteGraph.registerNodeType(FlowNode.type, FlowNode);
  LiteGraph.registerNodeType(PanelNode.type, PanelNode);
}
