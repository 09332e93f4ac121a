// The trial manager: create (target, guidewire, operator, notes), the list with its rig, status
// and the summary metrics, start / stop (operator, this rig's trials), CSV downloads (researcher;
// fetched with the bearer header and saved through a Blob URL), and the report by target artery
// in the form of the paper's Table I (researcher). The rig filter (every rig whose trials are on
// the database, this service's marked) narrows the list and the report. Rows are updated in
// place, so buttons never vanish under a click.

import { fixed, isoShort, newtons, setText } from "./format.js";
import { Replay } from "./replay.js";

const CSV_TABLES = ["contacts", "frames", "resultant", "robot"];
const REFRESH_MS = 3000;
const REPORT_COLUMNS = [
  ["max_cf_N", "max CF (N)", newtons], ["mean_cf_N", "mean CF (N)", newtons],
  ["cf_time_integral_Ns", "CF∫ (N·s)", newtons], ["resultant_max_N", "F/T max (N)", newtons],
  ["resultant_mean_N", "F/T mean (N)", newtons], ["resultant_integral_Ns", "F/T∫ (N·s)", newtons],
  ["duration_s", "duration (s)", (v) => fixed(v, 1)], ["max_length_mm", "max length (mm)", (v) => fixed(v, 1)],
  ["mean_deflection_mm", "deflection (mm)", (v) => fixed(v, 2)], ["shape_rmse_mm", "shape RMSE (mm)", (v) => fixed(v, 3)],
  ["consistency_mean_N", "|Σ−F/T| mean (N)", newtons],
];
const TARGET_ORDER = ["RCCA", "RSA", "LCCA", "LSA", "other"];

function el(tag, attrs = {}, text) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (k === "class") e.className = v;
    else if (k === "dataset") Object.assign(e.dataset, v);
    else e.setAttribute(k, v);
  }
  if (text != null) e.textContent = text;
  return e;
}

export class Trials {
  constructor(api, els, toast) {
    this.api = api;
    this.replay = null;   // the replay panel, built at the first Replay click
    this.els = els;
    this.toast = toast;
    this.role = null;
    this.rows = new Map();        // id -> {tr, cells, buttons}
    this.summaries = new Map();   // id -> summary (final for stopped/interrupted trials)
    this.trials = [];             // every rig's trials, newest first
    this.busy = false;
    this.again = false;           // a refresh was asked for while one ran
    this.recording = null;
    this.rig = "";                // the rig filter: "" all rigs, else a rig's name
    this.thisRig = null;          // the rig this service runs as (from the trials' this_rig)
    this.rigOptions = "";         // the filter's options as drawn (redrawn when they change)
    this.reportSeq = 0;           // the newest report asked for (an older answer is dropped)
    // main.js hands over the elements it knows; the filter is found in the trials panel
    this.rigFilter = els.rigFilter || els.list.closest("section").querySelector('[data-testid="trials-rig-filter"]');
    this.rigFilter.addEventListener("change", () => this.setRig(this.rigFilter.value));
    els.form.addEventListener("submit", (e) => { e.preventDefault(); this.create(); });
    els.refresh.addEventListener("click", () => this.refresh());
    els.reportRefresh.addEventListener("click", () => this.refreshReport());
    try { els.operator.value = localStorage.getItem("lumenforce.operator") || ""; } catch { /* none kept */ }
    setInterval(() => { if (!document.hidden) this.refresh(); }, REFRESH_MS);
  }

  setRole(role) {
    this.role = role;
    const operator = role === "operator";
    for (const input of [this.els.target, this.els.guidewire, this.els.operator, this.els.notes, this.els.create]) input.disabled = !operator;
    setText(this.els.note, operator ? "" : `the ${role} role can view; the operator creates and runs trials`);
    for (const row of this.rows.values()) this._updateRow(row, row.trial);
    this.refreshReport();
  }

  async loadDefaults() {
    try {
      const gw = await this.api.get("/api/config/guidewire");
      if (!this.els.guidewire.value) this.els.guidewire.value = gw.profile;
    } catch { /* leave empty */ }
  }

  /** The recording trial changed (frame.recording_trial): refresh at once. */
  setRecording(id) {
    if (id === this.recording) return;
    this.recording = id;
    this.refresh();
  }

  async create() {
    const body = { target: this.els.target.value, guidewire: this.els.guidewire.value.trim(),
      operator: this.els.operator.value.trim(), notes: this.els.notes.value };
    this._error("");
    try {
      const trial = await this.api.post("/api/trials", body);
      try { localStorage.setItem("lumenforce.operator", body.operator); } catch { /* not kept */ }
      this.els.notes.value = "";
      this.toast(`Trial ${trial.id} created (${trial.target}).`);
      await this.refresh();
    } catch (exc) {
      this._error(`Could not create the trial: ${exc.message}`);
    }
  }

  async action(id, what) {
    this._error("");
    try {
      await this.api.post(`/api/trials/${id}/${what}`);
      this.toast(what === "start" ? `Trial ${id} recording; the wall force map starts afresh.` : `Trial ${id} stopped.`);
    } catch (exc) {
      this._error(`Could not ${what} trial ${id}: ${exc.message}`);
    }
    this.summaries.delete(id);
    await this.refresh();
    if (what === "stop") this.refreshReport();
  }

  /** Delete a trial and all it recorded, after the operator confirms. */
  async remove(id) {
    const t = this.rows.get(id)?.trial;
    const what = t ? `trial ${id} (${t.target}, ${t.status}, ${t.frames} frames)` : `trial ${id}`;
    if (!window.confirm(`Delete ${what} and everything it recorded? This cannot be undone.`)) return;
    this._error("");
    try {
      await this.api.request("DELETE", `/api/trials/${id}`);
      this.summaries.delete(id);
      this.toast(`Trial ${id} deleted.`);
    } catch (exc) {
      this._error(`Could not delete trial ${id}: ${exc.message}`);
    }
    await this.refresh();
    this.refreshReport();
  }

  async download(id, table) {
    const path = table === "archive" ? `/api/trials/${id}/archive.zip` : `/api/trials/${id}/${table}.csv`;
    const name = table === "archive" ? `trial-${id}.zip` : `trial-${id}-${table}.csv`;
    try {
      const bytes = await this.api.download(path, name);
      this.toast(`${name} saved (${(bytes / 1024).toFixed(1)} kB).`);
    } catch (exc) {
      this.toast(`Download failed: ${exc.message}`, true);
    }
  }

  /** Show one rig's trials and report ("" every rig's). */
  setRig(rig) {
    if (rig === this.rig) return;
    this.rig = rig;
    if (this.rigFilter.value !== rig) this.rigFilter.value = rig;
    this._renderList();
    this.refresh();        // the summaries of the rows now shown
    this.refreshReport();
  }

  /** The trials the filter lets through, newest first. */
  shown() {
    return this.rig ? this.trials.filter((t) => t.rig === this.rig) : this.trials;
  }

  async refresh() {
    if (this.busy) { this.again = true; return; }
    this.busy = true;
    try {
      const trials = await this.api.get("/api/trials");
      trials.sort((a, b) => b.id - a.id);
      this.trials = trials;
      this._renderRigs();
      const want = this.shown().filter((t) => t.status !== "created"
        && (!this.summaries.has(t.id) || t.status === "recording")).slice(0, 40);
      await Promise.all(want.map(async (t) => {
        try { this.summaries.set(t.id, await this.api.get(`/api/trials/${t.id}/summary`)); } catch { /* shown as — */ }
      }));
      this._renderList();
    } catch (exc) {
      setText(this.els.note, `trial list unavailable: ${exc.message}`);
    } finally {
      this.busy = false;
      if (this.again) { this.again = false; this.refresh(); }
    }
  }

  /** The filter's options: all rigs, then every rig with trials on the database (and the one
   * chosen, while it has none), this service's rig marked. */
  _renderRigs() {
    const here = this.trials.find((t) => t.this_rig);
    if (here) this.thisRig = here.rig;
    const rigs = [...new Set(this.trials.map((t) => t.rig))];
    if (this.rig && !rigs.includes(this.rig)) rigs.push(this.rig);
    rigs.sort();
    const key = JSON.stringify([rigs, this.thisRig]);
    if (key === this.rigOptions) return;   // unchanged: an open <select> stays open
    this.rigOptions = key;
    const options = [el("option", { value: "" }, "all rigs")];
    for (const rig of rigs) {
      const mine = rig === this.thisRig;
      options.push(el("option", mine ? { value: rig, "data-this-rig": "true" } : { value: rig },
        mine ? `${rig} (this rig)` : rig));
    }
    this.rigFilter.replaceChildren(...options);
    this.rigFilter.value = this.rig;
  }

  _renderList() {
    const body = this.els.list;
    const seen = new Set();
    const shown = this.shown();
    body.dataset.rig = this.rig;
    let before = null;
    for (let i = shown.length - 1; i >= 0; i--) {   // oldest last in the table
      const t = shown[i];
      seen.add(t.id);
      let row = this.rows.get(t.id);
      if (!row) { row = this._makeRow(t); this.rows.set(t.id, row); }
      this._updateRow(row, t);
      if (row.tr.nextSibling !== before || row.tr.parentNode !== body) body.insertBefore(row.tr, before);
      before = row.tr;
    }
    for (const [id, row] of this.rows) if (!seen.has(id)) { row.tr.remove(); this.rows.delete(id); }
    let empty = body.querySelector("tr.empty-row");
    if (!shown.length) {
      if (!empty) {
        empty = el("tr", { class: "empty-row" });
        empty.append(el("td", { class: "empty", colspan: "13" }));
        body.append(empty);
      }
      setText(empty.firstChild, !this.rig ? "No trials yet. Create one above, then start it to record."
        : `No trials of rig ${this.rig}${this.rig === this.thisRig ? " (this rig)" : ""}. Choose “all rigs” to see the others.`);
    } else if (empty) empty.remove();
  }

  _makeRow(t) {
    const tr = el("tr", { "data-testid": "trial-row", "data-trial-id": String(t.id) });
    const cells = {};
    for (const key of ["id", "rig", "target", "who", "status", "frames", "duration", "maxcf", "meancf", "cfint", "ftmax", "consistency"]) {
      const td = el("td", ["frames", "duration", "maxcf", "meancf", "cfint", "ftmax", "consistency"].includes(key) ? { class: "num" } : {});
      tr.append(td);
      cells[key] = td;
    }
    cells.status.append(el("span", { class: "status" }));
    cells.rig.setAttribute("data-testid", "trial-rig");
    cells.who.append(el("div"), el("div", { class: "sub" }));
    const actions = el("td", { class: "actions" });
    const start = el("button", { type: "button", class: "btn small", "data-testid": "trial-start" }, "Start");
    const stop = el("button", { type: "button", class: "btn small", "data-testid": "trial-stop" }, "Stop");
    const remove = el("button", { type: "button", class: "btn small danger-ghost", "data-testid": "trial-delete" }, "Delete");
    const replay = el("button", { type: "button", class: "btn small", "data-testid": "replay-open" }, "Replay");
    replay.addEventListener("click", () => {
      this.replay ??= Replay.after(this.els.list.closest("section"), this.api, this.toast);
      this.replay.open(t.id);
    });
    start.addEventListener("click", () => this.action(t.id, "start"));
    stop.addEventListener("click", () => this.action(t.id, "stop"));
    remove.addEventListener("click", () => this.remove(t.id));
    const csv = el("div", { class: "csv" });
    actions.append(start, stop, replay, remove, csv);
    const links = [];
    for (const table of CSV_TABLES) {
      const a = el("a", { href: `/api/trials/${t.id}/${table}.csv`, download: `trial-${t.id}-${table}.csv`,
        "data-testid": `trial-csv-${table}` }, table);
      a.addEventListener("click", (e) => { e.preventDefault(); this.download(t.id, table); });
      csv.append(a);
      links.push(a);
    }
    const archive = el("a", { href: `/api/trials/${t.id}/archive.zip`, download: `trial-${t.id}.zip`,
      "data-testid": "trial-archive", class: "archive" }, "archive");
    archive.addEventListener("click", (e) => { e.preventDefault(); this.download(t.id, "archive"); });
    csv.append(archive);
    links.push(archive);
    tr.append(actions);
    return { tr, cells, start, stop, replay, remove, links, trial: t };
  }

  _updateRow(row, t) {
    row.trial = t;
    const s = this.summaries.get(t.id) || {};
    const c = row.cells;
    setText(c.id, String(t.id));
    setText(c.rig, t.rig);
    c.rig.className = t.this_rig ? "rig this-rig" : "rig";
    c.rig.title = t.this_rig ? `${t.rig}: this service's rig` : `recorded by rig ${t.rig}`;
    if (t.this_rig) c.rig.dataset.thisRig = "true"; else delete c.rig.dataset.thisRig;
    setText(c.target, t.target);
    setText(c.who.firstChild, `${t.guidewire} · ${t.operator}`);
    setText(c.who.lastChild, isoShort(t.created_at));
    const badge = c.status.firstChild;
    setText(badge, t.status);
    badge.className = `status ${t.status}`;
    setText(c.frames, String(t.frames));
    setText(c.duration, fixed(s.duration_s, 1));
    setText(c.maxcf, newtons(s.max_cf_N));
    setText(c.meancf, newtons(s.mean_cf_N));
    setText(c.cfint, newtons(s.cf_time_integral_Ns));
    setText(c.ftmax, newtons(s.resultant_max_N));
    setText(c.consistency, newtons(s.consistency_mean_N));
    row.tr.classList.toggle("recording", t.status === "recording");
    if (t.notes) row.tr.title = `notes: ${t.notes}`;
    const operator = this.role === "operator";
    // only the rig that created a trial records it (the service refuses the others' with 409)
    const other = !t.this_rig;
    row.start.disabled = !operator || other || t.status !== "created";
    row.stop.disabled = !operator || other || t.status !== "recording";
    const otherRig = `a trial of rig ${t.rig}: only that rig's service starts and stops it`;
    row.start.title = other ? otherRig : "";
    row.stop.title = other ? otherRig : "";
    row.remove.disabled = !operator || t.status === "recording";
    row.replay.disabled = t.status !== "stopped" && t.status !== "interrupted";
    row.replay.title = row.replay.disabled ? "A trial replays once it is stopped" : "Replay what was recorded";
    row.remove.title = !operator ? "Only the operator can delete a trial"
      : t.status === "recording" ? "Stop the trial before deleting it" : "Delete this trial and its data";
    const researcher = this.role === "researcher";
    for (const a of row.links) {
      a.setAttribute("aria-disabled", String(!researcher));
      a.title = !researcher ? "downloads need the researcher token"
        : a.textContent === "archive" ? "the whole trial: CSVs, summary, the settings it was recorded with (zip)"
          : `download ${a.textContent}.csv`;
    }
  }

  async refreshReport() {
    const table = this.els.report;
    if (this.role !== "researcher") {
      table.innerHTML = "";
      const tr = el("tr");
      tr.append(el("td", { class: "empty" }, this.role ? `The report by target needs the researcher token (signed in as ${this.role}).` : "…"));
      table.append(tr);
      return;
    }
    const seq = ++this.reportSeq;
    const rig = this.rig;
    let reports;
    try {
      reports = await this.api.get(`/api/reports/by-target${rig ? `?rig=${encodeURIComponent(rig)}` : ""}`);
    } catch (exc) {
      if (seq === this.reportSeq) setText(this.els.reportNote, `report unavailable: ${exc.message}`);
      return;
    }
    if (seq !== this.reportSeq) return;   // the filter changed meanwhile: a newer report comes
    setText(this.els.reportNote, `mean ± STD over the stopped or interrupted trials of each target (Table I) · ${rig ? `rig ${rig}` : "all rigs"}`);
    reports.sort((a, b) => TARGET_ORDER.indexOf(a.target) - TARGET_ORDER.indexOf(b.target));
    table.innerHTML = "";
    const head = el("thead");
    const hr = el("tr");
    hr.append(el("th", { class: "target" }, "target"), el("th", { class: "num" }, "trials"));
    for (const [, label] of REPORT_COLUMNS) hr.append(el("th", { class: "num" }, label));
    head.append(hr);
    const body = el("tbody");
    for (const r of reports) {
      const tr = el("tr", { "data-target": r.target });
      tr.append(el("td", { class: "target" }, r.target), el("td", { class: "num", title: `trials ${r.trial_ids.join(", ")}` }, String(r.n_trials)));
      for (const [key, , fmt] of REPORT_COLUMNS) {
        const m = (r.metrics || {})[key];
        const td = el("td", { class: "num" });
        if (!m || m.mean == null) td.textContent = "—";
        else {
          td.append(document.createTextNode(fmt(m.mean)));
          td.append(el("span", { class: "sd" }, ` ± ${m.std == null ? "—" : fmt(m.std)}`));
          if (m.n !== r.n_trials) td.append(el("span", { class: "n" }, ` (n=${m.n})`));
        }
        tr.append(td);
      }
      body.append(tr);
    }
    if (!reports.length) {
      const tr = el("tr");
      tr.append(el("td", { class: "empty", colspan: String(REPORT_COLUMNS.length + 2) },
        rig ? `No stopped trials of rig ${rig} yet.` : "No stopped trials yet."));
      body.append(tr);
    }
    table.append(head, body);
    table.dataset.rig = rig;   // whose report this is ("": all rigs)
  }

  _error(text) {
    this.els.error.hidden = !text;
    this.els.error.textContent = text;
  }
}
