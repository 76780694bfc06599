/*
  search.js: the "add a node" box (double-click on empty canvas).

  A plain DOM box (#search in index.html) over the node types of the server's `registry` message:
  typing filters by substring of the type name or its doc (name matches first), each row shows the
  type and the first line of its doc; arrows move, Enter or a click chooses, Escape or a click
  outside closes.  Choosing calls `onChoose(type)`; the caller sends the add_node edit.
*/
const MAX_ROWS = 60;

export class SearchBox {
  constructor(root) {
    this.root = root;
    this.input = root.querySelector("input");
    this.list = root.querySelector("ul");
    this.types = [];
    this.rows = [];
    this.selected = 0;
    this.onChoose = null;
    this.input.addEventListener("input", () => this.filter());
    this.input.addEventListener("keydown", (e) => this.onKey(e));
    this.list.addEventListener("pointerdown", (e) => this.onListClick(e));
    window.addEventListener("pointerdown", (e) => { if (this.isOpen && !root.contains(e.target)) this.close(); }, true);
  }

  get isOpen() { return !this.root.classList.contains("hidden"); }

  setTypes(types) {
    this.types = [...types].sort((a, b) => a.type.localeCompare(b.type));
  }

  open(clientX, clientY, onChoose) {
    this.onChoose = onChoose;
    this.root.classList.remove("hidden");
    const w = this.root.offsetWidth || 420;
    this.root.style.left = `${Math.max(4, Math.min(clientX, window.innerWidth - w - 4))}px`;
    this.root.style.top = `${Math.max(4, Math.min(clientY, window.innerHeight - 380))}px`;
    this.input.value = "";
    this.filter();
    this.input.focus();
  }

  close() {
    this.root.classList.add("hidden");
    this.onChoose = null;
  }

  filter() {
    const q = this.input.value.trim().toLowerCase();
    const byName = [], byDoc = [];
    for (const t of this.types) {
      if (!q || t.type.toLowerCase().includes(q)) byName.push(t);
      else if ((t.doc || "").toLowerCase().includes(q)) byDoc.push(t);
    }
    this.rows = byName.concat(byDoc).slice(0, MAX_ROWS);
    this.selected = 0;
    this.render();
  }

  render() {
    this.list.replaceChildren(...this.rows.map((t, i) => this.row(t, i)));
    if (!this.rows.length) {
      const li = document.createElement("li");
      li.className = "none";
      li.textContent = this.types.length ? "no type matches" : "no registry yet";
      this.list.append(li);
    }
  }

  row(t, i) {
    const li = document.createElement("li");
    li.dataset.index = i;
    if (i === this.selected) li.className = "sel";
    const name = document.createElement("div");
    name.className = "t";
    name.textContent = t.type;
    const doc = document.createElement("div");
    doc.className = "d";
    doc.textContent = firstLine(t.doc);
    li.title = t.doc || "";
    li.append(name, doc);
    return li;
  }

  onKey(e) {
    if (e.key === "Escape") { this.close(); e.preventDefault(); }
    else if (e.key === "ArrowDown" || e.key === "ArrowUp") {
      const n = this.rows.length;
      if (n) this.selected = (this.selected + (e.key === "ArrowDown" ? 1 : n - 1)) % n;
      this.render();
      this.list.children[this.selected]?.scrollIntoView({ block: "nearest" });
      e.preventDefault();
    } else if (e.key === "Enter") {
      this.choose(this.rows[this.selected]);
      e.preventDefault();
    }
    e.stopPropagation();
  }

  onListClick(e) {
    const li = e.target.closest("li[data-index]");
    if (li) this.choose(this.rows[Number(li.dataset.index)]);
    e.preventDefault();
  }

  choose(t) {
    if (!t) return;
    const cb = this.onChoose;
    this.close();
    cb?.(t.type);
  }
}

export function firstLine(doc) {
  return String(doc || "").split("\n").find((l) => l.trim()) ?? "";
}
