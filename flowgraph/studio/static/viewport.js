/*
  viewport.js: the 3-D preview (three.js), z up as in the robot's frame, orbit/zoom/pan with the
  mouse (OrbitControls), a grid on the z = 0 plane.

  Each node with preview on gets one PreviewItem, a THREE.Group of parts drawn from its GEOMETRY
  (see the protocol): struts as instanced cylinders, cables and tendons as line segments, fixed
  nodes as small instanced cubes, plates as translucent polygons, rays as yellow lines, loads as
  orange lines along their force, meshes as grey translucent meshes, points as dots.  Segments with a `value` are coloured on one scale over
  every previewed value: blue-white-red when the values straddle zero, else viridis; the legend
  names `value_name` and the range.

  Per tick a part whose counts are unchanged is updated in place (its typed arrays rewritten, the
  attribute or instance matrix flagged for upload); only a change of counts rebuilds that part.
  Nothing renders per tick by itself: `update` and the controls set a dirty flag and ask studio.js
  for a frame; `render` draws once if dirty.
*/
import * as THREE from "three";
import { OrbitControls } from "three/addons/controls/OrbitControls.js";

const STRUT_COLOR = new THREE.Color("#c9d3df");
const CABLE_COLOR = new THREE.Color("#ff9a5c");
const TENDON_COLOR = new THREE.Color("#ffd35c");
const RAY_COLOR = new THREE.Color("#ffe14a");
const LOAD_COLOR = new THREE.Color("#ff8a3d");
const VIRIDIS = ["#440154", "#414487", "#2a788e", "#22a884", "#7ad151", "#fde725"].map((c) => new THREE.Color(c));
const DIVERGING = ["#2166ac", "#92c5de", "#f7f7f7", "#f4a582", "#b2182b"].map((c) => new THREE.Color(c));

/* -- colour scale ------------------------------------------------------------------------------- */

export class ColorScale {
  constructor() { this.reset(); }
  reset() { this.min = Infinity; this.max = -Infinity; this.name = ""; this.units = ""; }
  include(geometry) {
    for (const s of geometry.segments ?? []) {
      if (s.value == null || !isFinite(s.value)) continue;
      if (s.value < this.min) this.min = s.value;
      if (s.value > this.max) this.max = s.value;
    }
    if (!this.name && geometry.value_name) { this.name = geometry.value_name; this.units = geometry.units ?? ""; }
  }
  get valid() { return this.min <= this.max; }
  get diverging() { return this.min < 0 && this.max > 0; }
  /* Write the colour of `v` into `out` (a THREE.Color). */
  color(v, out) {
    if (this.diverging) {
      const m = Math.max(-this.min, this.max);
      return ramp(DIVERGING, (v / m + 1) / 2, out);
    }
    const span = this.max - this.min;
    return ramp(VIRIDIS, span > 0 ? (v - this.min) / span : 0.5, out);
  }
  cssGradient() {
    const stops = this.diverging ? DIVERGING : VIRIDIS;
    return `linear-gradient(to right, ${stops.map((c) => "#" + c.getHexString()).join(", ")})`;
  }
}

function ramp(stops, t, out) {
  const x = Math.min(1, Math.max(0, t)) * (stops.length - 1);
  const i = Math.min(stops.length - 2, Math.floor(x));
  return out.copy(stops[i]).lerp(stops[i + 1], x - i);
}

/* -- one part: an object rebuilt only when its count changes ------------------------------------ */

function disposeObject(obj) {
  obj.traverse((o) => {
    o.geometry?.dispose();
    if (o.material) [].concat(o.material).forEach((m) => m.dispose());
  });
}

class Part {
  constructor(group, make) { this.group = group; this.make = make; this.count = -1; this.object = null; }
  /* Ensure an object for `count` elements (rebuilt if the count changed); null when count is 0. */
  ensure(count) {
    if (count === this.count) return this.object;
    this.clear();
    this.count = count;
    if (count > 0) { this.object = this.make(count); this.group.add(this.object); }
    return this.object;
  }
  clear() {
    if (this.object) { this.group.remove(this.object); disposeObject(this.object); }
    this.object = null;
    this.count = -1;
  }
}

function lineObject(count, vertexColors, color) {
  const g = new THREE.BufferGeometry();
  g.setAttribute("position", new THREE.BufferAttribute(new Float32Array(count * 6), 3).setUsage(THREE.DynamicDrawUsage));
  if (vertexColors) g.setAttribute("color", new THREE.BufferAttribute(new Float32Array(count * 6), 3).setUsage(THREE.DynamicDrawUsage));
  const m = new THREE.LineBasicMaterial(vertexColors ? { vertexColors: true } : { color });
  const obj = new THREE.LineSegments(g, m);
  obj.frustumCulled = false;
  return obj;
}

function instanced(geometry, material, count) {
  const obj = new THREE.InstancedMesh(geometry, material, count);
  obj.instanceMatrix.setUsage(THREE.DynamicDrawUsage);
  obj.frustumCulled = false;
  return obj;
}

function trianglesObject(count, material) {
  const g = new THREE.BufferGeometry();
  g.setAttribute("position", new THREE.BufferAttribute(new Float32Array(count * 9), 3).setUsage(THREE.DynamicDrawUsage));
  const obj = new THREE.Mesh(g, material);
  obj.frustumCulled = false;
  return obj;
}

/* -- one previewed node ------------------------------------------------------------------------- */

const _m = new THREE.Matrix4(), _q = new THREE.Quaternion(), _s = new THREE.Vector3(), _c = new THREE.Color();
const _a = new THREE.Vector3(), _b = new THREE.Vector3(), _d = new THREE.Vector3(), _up = new THREE.Vector3(0, 1, 0);

class PreviewItem {
  constructor(scene) {
    this.group = new THREE.Group();
    scene.add(this.group);
    const g = this.group;
    this.struts = new Part(g, (n) => instanced(new THREE.CylinderGeometry(1, 1, 1, 10),
      new THREE.MeshStandardMaterial({ roughness: 0.55, metalness: 0.1 }), n));
    this.lines = new Part(g, (n) => lineObject(n, true));
    this.fixed = new Part(g, (n) => instanced(new THREE.BoxGeometry(1, 1, 1),
      new THREE.MeshStandardMaterial({ color: "#7fb0ff" }), n));
    this.plates = new Part(g, (n) => trianglesObject(n, new THREE.MeshStandardMaterial({ color: "#79c0ff",
      transparent: true, opacity: 0.3, side: THREE.DoubleSide, depthWrite: false })));
    this.rays = new Part(g, (n) => lineObject(n, false, RAY_COLOR));
    this.loads = new Part(g, (n) => lineObject(n, false, LOAD_COLOR));
    this.meshes = new Part(g, (n) => trianglesObject(n, new THREE.MeshStandardMaterial({ color: "#9aa0a8",
      transparent: true, opacity: 0.4, side: THREE.DoubleSide, depthWrite: false })));
    this.points = new Part(g, (n) => {
      const geo = new THREE.BufferGeometry();
      geo.setAttribute("position", new THREE.BufferAttribute(new Float32Array(n * 3), 3).setUsage(THREE.DynamicDrawUsage));
      const obj = new THREE.Points(geo, new THREE.PointsMaterial({ color: "#e8eef5", size: 4, sizeAttenuation: false }));
      obj.frustumCulled = false;
      return obj;
    });
    this.parts = [this.struts, this.lines, this.fixed, this.plates, this.rays, this.loads, this.meshes, this.points];
  }

  dispose() {
    for (const p of this.parts) p.clear();
    this.group.removeFromParent();
  }

  update(geo, scale, radius) {
    const pts = geo.points ?? [];
    const segs = geo.segments ?? [];
    const struts = segs.filter((s) => s.kind === "strut");
    const lines = segs.filter((s) => s.kind !== "strut");
    this.updateStruts(pts, struts, scale, radius);
    this.updateLines(pts, lines, scale);
    this.updateFixed(pts, geo.fixed ?? [], radius * 3);
    this.updatePlates(pts, geo.plates ?? []);
    this.updateRays(geo.rays ?? []);
    this.updateRays(geo.loads ?? [], this.loads);
    this.updateMeshes(geo.meshes ?? []);
    this.updatePoints(pts);
  }

  updateStruts(pts, struts, scale, radius) {
    const obj = this.struts.ensure(struts.length);
    if (!obj) return;
    struts.forEach((s, i) => {
      _a.fromArray(pts[s.a] ?? [0, 0, 0]);
      _b.fromArray(pts[s.b] ?? [0, 0, 0]);
      _d.subVectors(_b, _a);
      const len = _d.length();
      _q.setFromUnitVectors(_up, len > 0 ? _d.divideScalar(len) : _up);
      _m.compose(_a.add(_b).multiplyScalar(0.5), _q, _s.set(radius, len, radius));
      obj.setMatrixAt(i, _m);
      obj.setColorAt(i, s.value != null && scale.valid ? scale.color(s.value, _c) : STRUT_COLOR);
    });
    obj.instanceMatrix.needsUpdate = true;
    if (obj.instanceColor) obj.instanceColor.needsUpdate = true;
  }

  updateLines(pts, lines, scale) {
    const obj = this.lines.ensure(lines.length);
    if (!obj) return;
    const pos = obj.geometry.attributes.position, col = obj.geometry.attributes.color;
    lines.forEach((s, i) => {
      const a = pts[s.a] ?? [0, 0, 0], b = pts[s.b] ?? [0, 0, 0];
      pos.array.set(a, i * 6);
      pos.array.set(b, i * 6 + 3);
      const c = s.value != null && scale.valid ? scale.color(s.value, _c) : (s.kind === "tendon" ? TENDON_COLOR : CABLE_COLOR);
      col.array.set([c.r, c.g, c.b, c.r, c.g, c.b], i * 6);
    });
    pos.needsUpdate = true;
    col.needsUpdate = true;
  }

  updateFixed(pts, fixed, size) {
    const obj = this.fixed.ensure(fixed.length);
    if (!obj) return;
    fixed.forEach((k, i) => {
      _m.compose(_a.fromArray(pts[k] ?? [0, 0, 0]), _q.identity(), _s.set(size, size, size));
      obj.setMatrixAt(i, _m);
    });
    obj.instanceMatrix.needsUpdate = true;
  }

  /* Plates: each polygon as a triangle fan from its first corner. */
  updatePlates(pts, plates) {
    const n = plates.reduce((acc, p) => acc + Math.max(0, p.length - 2), 0);
    const obj = this.plates.ensure(n);
    if (!obj) return;
    const arr = obj.geometry.attributes.position.array;
    let k = 0;
    for (const p of plates) {
      for (let j = 1; j + 1 < p.length; j++) {
        for (const idx of [p[0], p[j], p[j + 1]]) { arr.set(pts[idx] ?? [0, 0, 0], k); k += 3; }
      }
    }
    obj.geometry.attributes.position.needsUpdate = true;
    obj.geometry.computeVertexNormals();
  }

  /* Rays (the IR sensor's, yellow) and loads (orange, from the loaded node along its force): segments. */
  updateRays(rays, part = this.rays) {
    const obj = part.ensure(rays.length);
    if (!obj) return;
    const arr = obj.geometry.attributes.position.array;
    rays.forEach((r, i) => { arr.set(r.from, i * 6); arr.set(r.to, i * 6 + 3); });
    obj.geometry.attributes.position.needsUpdate = true;
  }

  /* Meshes: vertices [[x,y,z]...] (or flat), faces [[i,j,k]...] (or flat triples); all in one object. */
  updateMeshes(meshes) {
    const tris = meshes.map((m) => ({ v: nested(m.vertices), f: nested(m.faces) }));
    const n = tris.reduce((acc, t) => acc + t.f.length, 0);
    const obj = this.meshes.ensure(n);
    if (!obj) return;
    const arr = obj.geometry.attributes.position.array;
    let k = 0;
    for (const t of tris) {
      for (const face of t.f) {
        for (let j = 0; j < 3; j++) { arr.set(t.v[face[j]] ?? [0, 0, 0], k); k += 3; }
      }
    }
    obj.geometry.attributes.position.needsUpdate = true;
    obj.geometry.computeVertexNormals();
  }

  updatePoints(pts) {
    const obj = this.points.ensure(pts.length);
    if (!obj) return;
    const arr = obj.geometry.attributes.position.array;
    pts.forEach((p, i) => arr.set(p, i * 3));
    obj.geometry.attributes.position.needsUpdate = true;
  }
}

function nested(a) {
  if (!a?.length) return [];
  if (Array.isArray(a[0])) return a;
  const out = [];
  for (let i = 0; i + 2 < a.length; i += 3) out.push([a[i], a[i + 1], a[i + 2]]);
  return out;
}

/* Bounding box of a GEOMETRY's points, rays and mesh vertices. */
function geometryBox(geo, box) {
  for (const p of geo.points ?? []) box.expandByPoint(_a.fromArray(p));
  for (const r of [...(geo.rays ?? []), ...(geo.loads ?? [])]) {
    box.expandByPoint(_a.fromArray(r.from)); box.expandByPoint(_a.fromArray(r.to));
  }
  for (const m of geo.meshes ?? []) for (const v of nested(m.vertices)) box.expandByPoint(_a.fromArray(v));
  return box;
}

/* -- the viewport ------------------------------------------------------------------------------- */

export class Viewport {
  constructor(container, { legend, empty, requestFrame }) {
    this.container = container;
    this.legendEl = legend;
    this.emptyEl = empty;
    this.requestFrame = requestFrame ?? (() => {});
    this.items = new Map();          // node id -> PreviewItem
    this.geometries = new Map();     // node id -> last GEOMETRY
    this.scale = new ColorScale();
    this.dirty = true;
    this.fitted = false;
    this.radius = 0.002;
    this.legendKey = "";
    this.scene = new THREE.Scene();
    this.ok = this.createRenderer();
    if (!this.ok) return;
    this.createScene();
    this.resize();
    new ResizeObserver(() => this.resize()).observe(container);
    this.renderer.domElement.addEventListener("dblclick", () => this.fit());
  }

  createRenderer() {
    try {
      this.renderer = new THREE.WebGLRenderer({ antialias: true });
    } catch (err) {
      this.emptyEl.textContent = `no WebGL here: the 3-D preview is off (${err.message})`;
      return false;
    }
    this.renderer.setPixelRatio(window.devicePixelRatio || 1);
    this.renderer.setClearColor("#15181c");
    this.container.append(this.renderer.domElement);
    return true;
  }

  createScene() {
    this.camera = new THREE.PerspectiveCamera(40, 1, 0.001, 100);
    this.camera.up.set(0, 0, 1);
    this.camera.position.set(0.35, -0.45, 0.3);
    this.controls = new OrbitControls(this.camera, this.renderer.domElement);
    this.controls.target.set(0, 0, 0.05);
    this.controls.addEventListener("change", () => this.markDirty());
    this.controls.update();
    this.scene.add(new THREE.HemisphereLight("#ffffff", "#404850", 1.6));
    const sun = new THREE.DirectionalLight("#ffffff", 1.6);
    sun.position.set(1, -1.5, 2);
    this.scene.add(sun);
    this.grid = new THREE.GridHelper(1, 20, "#4a5562", "#313842");
    this.grid.rotation.x = Math.PI / 2;              // three's grid lies in x-z; ours in x-y (z up)
    this.scene.add(this.grid);
    this.axes = new THREE.AxesHelper(0.05);
    this.scene.add(this.axes);
  }

  resize() {
    if (!this.ok) return;
    const w = Math.max(1, this.container.clientWidth), h = Math.max(1, this.container.clientHeight);
    this.renderer.setSize(w, h);
    this.camera.aspect = w / h;
    this.camera.updateProjectionMatrix();
    this.markDirty();
  }

  markDirty() {
    this.dirty = true;
    this.requestFrame();
  }

  /* previews: {node id: GEOMETRY | null} (changed only); null or missing geometry removes it. */
  update(previews) {
    for (const [id, geo] of Object.entries(previews)) {
      if (geo && typeof geo === "object") this.geometries.set(id, geo);
      else this.geometries.delete(id);
    }
    this.redraw();
  }

  /* Keep only the previews of these node ids (the graph message says which have preview on). */
  keep(ids) {
    let changed = false;
    for (const id of [...this.geometries.keys()]) {
      if (!ids.has(id)) { this.geometries.delete(id); changed = true; }
    }
    if (changed) this.redraw();
  }

  redraw() {
    if (!this.ok) return;
    this.scale.reset();
    for (const geo of this.geometries.values()) this.scale.include(geo);
    for (const [id, item] of this.items) {
      if (!this.geometries.has(id)) { item.dispose(); this.items.delete(id); }
    }
    if (!this.fitted && this.geometries.size) this.fit();
    for (const [id, geo] of this.geometries) {
      let item = this.items.get(id);
      if (!item) { item = new PreviewItem(this.scene); this.items.set(id, item); }
      item.update(geo, this.scale, this.radius);
    }
    this.emptyEl.classList.toggle("hidden", this.geometries.size > 0);
    this.updateLegend();
    this.markDirty();
  }

  /* Frame every previewed geometry; size the struts, grid and axes to it. */
  fit() {
    const box = new THREE.Box3();
    for (const geo of this.geometries.values()) geometryBox(geo, box);
    if (box.isEmpty()) return;
    const size = Math.max(box.getSize(_d).length(), 1e-3);
    const centre = box.getCenter(new THREE.Vector3());
    this.radius = size * 0.008;
    const gridSize = niceStep(size * 4);
    this.grid.scale.setScalar(gridSize);
    this.axes.scale.setScalar(size * 0.3 / 0.05);
    this.controls.target.copy(centre);
    const dir = new THREE.Vector3(0.55, -0.75, 0.45).normalize();
    this.camera.position.copy(centre).addScaledVector(dir, size * 1.9);
    this.camera.near = size / 100;
    this.camera.far = size * 100;
    this.camera.updateProjectionMatrix();
    this.controls.update();
    this.fitted = true;
    this.markDirty();
  }

  updateLegend() {
    const s = this.scale;
    const key = s.valid ? `${s.name}|${fmt(s.min)}|${fmt(s.max)}|${s.diverging}` : "";
    if (key === this.legendKey) return;
    this.legendKey = key;
    this.legendEl.classList.toggle("hidden", !s.valid);
    if (!s.valid) return;
    const units = s.units ? ` (${s.units})` : "";
    this.legendEl.querySelector(".title").textContent = (s.name || "value") + units;
    this.legendEl.querySelector(".ramp").style.background = s.cssGradient();
    const lo = s.diverging ? -Math.max(-s.min, s.max) : s.min;
    const hi = s.diverging ? Math.max(-s.min, s.max) : s.max;
    this.legendEl.querySelector(".min").textContent = fmt(lo);
    this.legendEl.querySelector(".max").textContent = fmt(hi);
  }

  render() {
    if (!this.ok || !this.dirty) return false;
    this.dirty = false;
    this.renderer.render(this.scene, this.camera);
    return true;
  }

  objectCount() {
    let n = 0;
    this.scene.traverse(() => { n++; });
    return n;
  }
}

function niceStep(x) {
  const p = Math.pow(10, Math.floor(Math.log10(x)));
  const m = x / p;
  return (m < 2 ? 2 : m < 5 ? 5 : 10) * p;
}

function fmt(v) {
  if (!isFinite(v)) return String(v);
  const a = Math.abs(v);
  return a !== 0 && (a < 1e-3 || a >= 1e5) ? v.toExponential(2) : Number(v.toPrecision(4)).toString();
}
