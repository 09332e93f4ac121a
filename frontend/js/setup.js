// Rig setup in the dashboard (the operator changes it; other roles see it read-only): safety
// (CF limit, stop on limit), guidewire (a library profile, or an EI CSV upload; its EI
// plotted), calibration (a scale, a calibration JSON upload, or checkerboard images the service
// calibrates), the roadmap (capture now, or upload an empty-vessel image) and
// the segmentation parameters. Every change goes through the same REST routes, and so the same
// validation as RIG.toml; the answer (or the error naming the key) is shown beside it. "Write to
// RIG.toml" keeps the settings in use for the next start.

import { fixed, setText } from "./format.js";
import { autoSize } from "./view2d.js";

function el(tag, attrs = {}, text) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
  if (text != null) e.textContent = text;
  return e;
}

function field(label, input) {
  const wrap = el("label", { class: "setup-field" });
  wrap.append(el("span", {}, label), input);
  return wrap;
}

export class SetupPanel {
  /** The panel, built after `anchor`; load() fills it from the service. */
  static after(anchor, api, toast) {
    const panel = new SetupPanel(api, toast);
    anchor.after(panel.root);
    return panel;
  }

  constructor(api, toast) {
    this.api = api; this.toast = toast; this.role = null; this.library = [];
    const root = el("section", { class: "panel setup-panel", id: "setup-panel", "data-testid": "setup-panel" });
    root.style.gridColumn = "1 / -1";
    const head = el("div", { class: "panel-head" });
    head.append(el("h2", {}, "Rig setup"), this.note = el("span", { class: "hint", style: "flex:1" }, "…"));
    this.persist = el("button", { type: "button", class: "btn small", "data-testid": "setup-persist" }, "Write to RIG.toml");
    head.append(this.persist);
    const grid = el("div", { class: "setup-grid", style: "display:grid;grid-template-columns:repeat(auto-fit,minmax(260px,1fr));gap:12px" });
    root.append(head, grid);
    this.root = root;
    this.inputs = [this.persist];

    // safety
    this.cfLimit = el("input", { type: "number", step: "0.01", min: "0.001", max: "10", "data-testid": "setup-cf-limit" });
    this.stopOnLimit = el("input", { type: "checkbox", "data-testid": "setup-stop-on-limit" });
    const safetyApply = el("button", { type: "button", class: "btn small", "data-testid": "setup-safety-apply" }, "Apply");
    this.safetyEffect = el("div", { class: "hint", "data-testid": "setup-safety-effect" });
    grid.append(this._box("Safety", [field("CF limit (N)", this.cfLimit), field("stop insertion above it", this.stopOnLimit), safetyApply, this.safetyEffect]));
    safetyApply.addEventListener("click", () => this._do(this.safetyEffect, async () => {
      const r = await this.api.request("PUT", "/api/config/safety", { cf_limit_N: Number(this.cfLimit.value), stop_on_limit: this.stopOnLimit.checked });
      return `CF limit ${r.cf_limit_N} N; above it insertion ${r.stop_on_limit ? "stops" : "goes on (alarm only)"}`;
    }));

    // guidewire
    this.profile = el("select", { "data-testid": "setup-guidewire-select" });
    this.diameter = el("input", { type: "number", step: "0.001", min: "0.1", max: "5", "data-testid": "setup-guidewire-diameter" });
    const gwApply = el("button", { type: "button", class: "btn small", "data-testid": "setup-guidewire-apply" }, "Use profile");
    this.eiFile = el("input", { type: "file", accept: ".csv,text/csv", "data-testid": "setup-guidewire-file" });
    this.eiPlot = el("canvas", { "data-testid": "setup-ei-plot" });
    const plotBox = el("div", { class: "canvas-box", style: "height:150px" });
    plotBox.append(this.eiPlot);
    this.gwEffect = el("div", { class: "hint", "data-testid": "setup-guidewire-effect" });
    grid.append(this._box("Guidewire", [field("library profile", this.profile), field("outer diameter (mm)", this.diameter), gwApply,
      field("or upload an EI CSV (distance_from_tip_mm, ei_Nmm2)", this.eiFile), plotBox, this.gwEffect]));
    this.plot = { w: 1, h: 1, dpr: 1, rows: null };
    autoSize(this.eiPlot, (w, h, dpr) => { Object.assign(this.plot, { w, h, dpr }); this._drawEi(); });
    this.profile.addEventListener("change", () => this._plotChoice());
    gwApply.addEventListener("click", () => this._do(this.gwEffect, async () => {
      const r = await this.api.request("PUT", "/api/config/guidewire", { profile: this.profile.value, diameter_mm: Number(this.diameter.value) || undefined });
      this._showGuidewire(r);
      return `in use: ${r.profile} (${r.source})`;
    }));
    this.eiFile.addEventListener("change", () => this._do(this.gwEffect, async () => {
      const file = this.eiFile.files[0];
      if (!file) return "";
      const r = await this.api.upload("/api/config/guidewire", await file.text(), "text/csv", `?name=${encodeURIComponent(file.name)}`);
      this._showGuidewire(r);
      return `in use: the uploaded ${file.name}`;
    }));

    // calibration and roadmap
    this.mmPerPx = el("input", { type: "number", step: "0.001", min: "0.001", "data-testid": "setup-calibration-mm" });
    const calApply = el("button", { type: "button", class: "btn small", "data-testid": "setup-calibration-apply" }, "Apply scale");
    this.calFile = el("input", { type: "file", accept: ".json,application/json", "data-testid": "setup-calibration-file" });
    this.boardImages = el("input", { type: "file", accept: "image/*", multiple: "", "data-testid": "setup-checkerboard-files" });
    this.board = el("input", { type: "text", value: "9x6", pattern: "\\d+x\\d+", "data-testid": "setup-checkerboard-board" });
    this.squareMm = el("input", { type: "number", step: "0.01", min: "0.05", max: "200", value: "10", "data-testid": "setup-checkerboard-square" });
    const calibrate = el("button", { type: "button", class: "btn small", "data-testid": "setup-checkerboard-run" }, "Calibrate from images");
    this.calEffect = el("div", { class: "hint", "data-testid": "setup-calibration-effect" });
    const capture = el("button", { type: "button", class: "btn small", "data-testid": "setup-roadmap-capture" }, "Capture roadmap now");
    this.roadmapFile = el("input", { type: "file", accept: "image/png,image/jpeg,image/bmp,image/tiff", "data-testid": "setup-roadmap-file" });
    this.roadmapEffect = el("div", { class: "hint", "data-testid": "setup-roadmap-effect" });
    this.roadmapImage = el("img", { alt: "the roadmap in use", "data-testid": "setup-roadmap-image", style: "width:100%;max-height:140px;object-fit:contain;background:#000;border-radius:6px" });
    grid.append(this._box("Calibration", [field("scale (mm per px)", this.mmPerPx), calApply,
      field("or upload a calibration JSON (lumenforce calibrate's, or {\"mm_per_px\"} / {\"homography\"})", this.calFile),
      field("or checkerboard images (the first lies on the phantom plane; ≥ 3 for the lens)", this.boardImages),
      field("inner corners (cols x rows)", this.board), field("square (mm)", this.squareMm), calibrate, this.calEffect]));
    grid.append(this._box("Roadmap (the empty vessel)", [this.roadmapImage, capture,
      field("or upload an image at the camera's size", this.roadmapFile), this.roadmapEffect]));
    calApply.addEventListener("click", () => this._do(this.calEffect, async () => {
      const r = await this.api.request("PUT", "/api/config/calibration", { mm_per_px: Number(this.mmPerPx.value) });
      return this._calibrationText(r);
    }));
    this.calFile.addEventListener("change", () => this._do(this.calEffect, async () => {
      const file = this.calFile.files[0];
      if (!file) return "";
      const text = await file.text();
      let body;
      try { body = JSON.parse(text); } catch (exc) { throw new Error(`${file.name}: not JSON (${exc.message})`); }
      const r = body && typeof body === "object" && "homography_px_to_mm" in body
        ? await this.api.upload("/api/config/calibration/file", text, "application/json", `?name=${encodeURIComponent(file.name)}`)
        : await this.api.request("PUT", "/api/config/calibration", body);
      return `from ${file.name}: ${this._calibrationText(r)}`;
    }));
    calibrate.addEventListener("click", () => this._do(this.calEffect, async () => {
      const files = [...this.boardImages.files];
      if (!files.length) throw new Error("choose one or more checkerboard images first");
      const form = new FormData();
      for (const f of files) form.append("images", f, f.name);
      setText(this.calEffect, `calibrating from ${files.length} image${files.length > 1 ? "s" : ""}…`);
      const query = `?board=${encodeURIComponent(this.board.value.trim())}&square_mm=${encodeURIComponent(this.squareMm.value)}`;
      const r = await this.api.form("/api/config/calibration/checkerboard", form, query);
      return `calibrated from ${r.images} image${r.images > 1 ? "s" : ""}: reprojection RMS ${fixed(r.rms_px, 3)} px, `
        + `plane ${fixed(r.plane_rms_mm, 3)} mm, ${r.lens_model ? "lens model fitted" : "no lens model (< 3 images)"}; ${this._calibrationText(r)}`;
    }));
    capture.addEventListener("click", () => this._do(this.roadmapEffect, async () => {
      if (!window.confirm("Take the live camera's next frame as the roadmap (the empty vessel)? Retract the wire first.")) return "";
      const r = await this.api.post("/api/config/roadmap", undefined, { timeoutMs: 10000 });
      this._showRoadmapImage();
      return this._roadmapText("captured", r);
    }));
    this.roadmapFile.addEventListener("change", () => this._do(this.roadmapEffect, async () => {
      const file = this.roadmapFile.files[0];
      if (!file) return "";
      const r = await this.api.upload("/api/config/roadmap", file, file.type || "application/octet-stream", `?name=${encodeURIComponent(file.name)}`, { timeoutMs: 30000 });
      this._showRoadmapImage();
      return this._roadmapText(`uploaded ${file.name}`, r);
    }));

    // segmentation
    this.segBox = el("div", { style: "display:grid;grid-template-columns:1fr 1fr;gap:4px 8px" });
    const segApply = el("button", { type: "button", class: "btn small", "data-testid": "setup-segmentation-apply" }, "Apply");
    this.segEffect = el("div", { class: "hint", "data-testid": "setup-segmentation-effect" });
    this.segInputs = new Map();
    grid.append(this._box("Segmentation", [this.segBox, segApply, this.segEffect]));
    segApply.addEventListener("click", () => this._do(this.segEffect, async () => {
      const changes = {};
      for (const [key, { input, value }] of this.segInputs) {
        const now = input.type === "checkbox" ? input.checked : input.value === "" ? null : input.type === "number" ? Number(input.value) : input.value;
        if (now !== value) changes[key] = now;
      }
      if (!Object.keys(changes).length) return "nothing changed";
      const r = await this.api.request("PUT", "/api/config/segmentation", changes);
      this._showSegmentation(r);
      return `applied: ${Object.keys(changes).join(", ")}`;
    }));

    this.persist.addEventListener("click", () => this._do(this.note, async () => {
      const r = await this.api.post("/api/config/persist");
      this.toast(`Written to ${r.path}${r.note ? ` (${r.note})` : ""}`);
      return `written to ${r.path}: ${r.written.length} settings`;
    }));
  }

  _box(title, children) {
    const box = el("div", { class: "setup-box" });
    box.append(el("h3", {}, title), ...children);
    for (const c of box.querySelectorAll("input, select, button")) this.inputs.push(c);
    return box;
  }

  /** Run a change; its effect (or the error naming the cause) goes into `out`. */
  async _do(out, fn) {
    out.classList.remove("bad");
    try {
      const text = await fn();
      if (text) setText(out, text);
    } catch (exc) {
      out.classList.add("bad");
      setText(out, `not applied: ${exc.message}`);
    }
  }

  setRole(role) {
    this.role = role;
    const operator = role === "operator";
    for (const input of this.inputs) input.disabled = !operator;
    setText(this.note, operator ? "changes apply at once; Write to RIG.toml keeps them for the next start"
      : `read-only for the ${role} role; the operator sets up the rig`);
    this.load();
  }

  async load() {
    try {
      const [safety, gw, library, cal, seg, roadmap] = await Promise.all([
        this.api.get("/api/config/safety"), this.api.get("/api/config/guidewire"),
        this.api.get("/api/config/guidewire/library"), this.api.get("/api/config/calibration"),
        this.api.get("/api/config/segmentation"), this.api.get("/api/config/roadmap")]);
      setText(this.roadmapEffect, this._roadmapText(`from ${this._fileName(roadmap.source)}, ${new Date(roadmap.captured_unix_s * 1000).toLocaleTimeString()}`, roadmap));
      this._showRoadmapImage();
      this.cfLimit.value = String(safety.cf_limit_N);
      this.stopOnLimit.checked = Boolean(safety.stop_on_limit);
      this.library = library;
      this.profile.replaceChildren(...library.map((p) => el("option", { value: p.name, title: p.provenance }, `${p.name}${p.aliases.length ? ` (${p.aliases.join(", ")})` : ""}`)));
      this._showGuidewire(gw);
      this.mmPerPx.value = cal.mm_per_px != null ? String(cal.mm_per_px) : String(cal.mm_per_px_nominal ?? "");
      setText(this.calEffect, this._calibrationText(cal));
      this._showSegmentation(seg);
      setText(this.safetyEffect, `CF limit ${safety.cf_limit_N} N; above it insertion ${safety.stop_on_limit ? "stops" : "goes on (alarm only)"}`);
      this.root.dataset.loaded = "true";
    } catch (exc) {
      setText(this.note, `setup unavailable: ${exc.message}`);
    }
  }

  _fileName(path) { return String(path).split(/[\\/]/).pop(); }

  /** The roadmap in use, as a thumbnail (fetched with the token header, shown by Blob URL). */
  async _showRoadmapImage() {
    try {
      const url = URL.createObjectURL(await this.api.blob("/api/config/roadmap/image"));
      const old = this.roadmapImage.src;
      this.roadmapImage.src = url;
      this.roadmapImage.dataset.loaded = "true";
      if (old.startsWith("blob:")) URL.revokeObjectURL(old);
    } catch (exc) {
      this.roadmapImage.alt = `the roadmap image is unavailable: ${exc.message}`;
    }
  }

  _calibrationText(cal) {
    const what = cal.kind === "file" ? `file ${this._fileName(cal.file)}` : cal.kind;
    return `calibration in use: ${what}, ${fixed(cal.mm_per_px_nominal, 4)} mm/px (${cal.source})`;
  }

  _roadmapText(how, r) {
    return `roadmap ${how} (${r.width_px}×${r.height_px} px)${r.wire_px > 0 ? `, but it shows a wire (${r.wire_px} px): its walls are hidden there` : "; the walls follow it"}`;
  }

  _showGuidewire(gw) {
    const name = this.library.find((p) => p.name === gw.profile || p.aliases.includes(gw.profile))?.name;
    if (name) this.profile.value = name;
    this.diameter.value = String(gw.diameter_mm ?? "");
    this.plot.rows = gw.ei_profile || this.library.find((p) => p.name === name)?.ei_profile || null;
    this.plot.label = `${gw.profile} (in use)`;
    setText(this.gwEffect, `in use: ${gw.profile} (${gw.source})`);
    this._drawEi();
  }

  _plotChoice() {
    const p = this.library.find((q) => q.name === this.profile.value);
    if (!p) return;
    this.plot.rows = p.ei_profile; this.plot.label = `${p.name}: ${p.provenance}`;
    this._drawEi();
  }

  _showSegmentation(seg) {
    this.segBox.replaceChildren();
    this.segInputs.clear();
    for (const [key, value] of Object.entries(seg)) {
      if (key === "roadmap") continue;
      let input;
      if (typeof value === "boolean") { input = el("input", { type: "checkbox" }); input.checked = value; }
      else if (typeof value === "number" || value === null) { input = el("input", { type: "number", step: "any", value: value ?? "" }); }
      else { input = el("input", { type: "text", value: String(value) }); }
      input.dataset.key = key;
      input.setAttribute("data-testid", `setup-seg-${key}`);
      input.disabled = this.role !== "operator";
      this.segBox.append(field(key, input));
      this.segInputs.set(key, { input, value });
    }
  }

  /** EI (N mm^2) against the distance from the tip (mm), log scale. */
  _drawEi() {
    const { w: W, h: H, dpr, rows } = this.plot;
    const ctx = this.eiPlot.getContext("2d");
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    ctx.fillStyle = "#0b1016"; ctx.fillRect(0, 0, W, H);
    if (!rows || rows.length < 2) return;
    const L = 44, R = 8, T = 8, B = 30;
    const d1 = Math.max(...rows.map((r) => r[0]), 1);
    const eis = rows.map((r) => Math.max(r[1], 1e-3));
    const lo = Math.log10(Math.min(...eis)), hi = Math.max(Math.log10(Math.max(...eis)), lo + 1e-6);
    const x = (d) => L + (d / d1) * (W - L - R);
    const y = (ei) => H - B - ((Math.log10(Math.max(ei, 1e-3)) - lo) / (hi - lo)) * (H - T - B);
    ctx.strokeStyle = "#2a3544"; ctx.strokeRect(L, T, W - L - R, H - T - B);
    ctx.strokeStyle = "#58d1eb"; ctx.lineWidth = 2; ctx.beginPath();
    rows.forEach(([d, ei], i) => (i ? ctx.lineTo(x(d), y(ei)) : ctx.moveTo(x(d), y(ei))));
    ctx.stroke();
    ctx.fillStyle = "#9aa7b8"; ctx.font = "11px system-ui, sans-serif"; ctx.textAlign = "right";
    ctx.fillText(fixed(10 ** hi, 0), L - 4, T + 9); ctx.fillText(fixed(10 ** lo, 1), L - 4, H - B);
    ctx.textAlign = "left";
    ctx.fillText(`EI (N·mm², log) vs distance from the tip (mm, 0 – ${fixed(d1, 0)})`, L, H - 16);
    ctx.fillText((this.plot.label || "").slice(0, 90), L, H - 4);
  }
}
