// uPlot charts: CF per contact vs time with the maximal CF shaded and, around each contact's
// line, a translucent band of its 90 % interval (f_lo_N .. f_hi_N; a gap where the interval is
// unknown, and in frames recorded before the intervals), the F/T resultant |F| vs the
// maximal CF vs |sum of the estimated contact forces|, and the stress along the wire. Messages
// append to buffers (windowed to the last 30 s); render() hands the newest data to uPlot on
// requestAnimationFrame, at most once per frame and only when something changed.

import { PALETTE } from "./colors.js";
import { megapascals, newtons } from "./format.js";

const WINDOW_S = 30;
const MAX_CONTACT_SERIES = 10;
const AXIS = { stroke: "#c9d3df", grid: { stroke: "rgba(255,255,255,0.08)", width: 1 },
  ticks: { stroke: "rgba(255,255,255,0.25)", width: 1 }, font: "12px system-ui, sans-serif",
  labelFont: "600 12px system-ui, sans-serif" };

const BAND_ALPHA = 0.22;

/** The runs [first, last] of indices where both lo[i] and hi[i] are finite numbers (an
 * interval is known): the CF chart fills a band over each run, a gap between them. */
export function intervalRuns(lo, hi) {
  const runs = [];
  let start = -1;
  const n = Math.min(lo.length, hi.length);
  for (let i = 0; i <= n; i++) {
    const known = i < n && Number.isFinite(lo[i]) && Number.isFinite(hi[i]);
    if (known && start < 0) start = i;
    if (!known && start >= 0) { runs.push([start, i - 1]); start = -1; }
  }
  return runs;
}

function axis(label, extra = {}) { return { ...AXIS, label, labelSize: 18, size: 48, ...extra }; }

function sized(container) {
  const r = container.getBoundingClientRect();
  return { width: Math.max(200, Math.floor(r.width)), height: Math.max(140, Math.floor(r.height) - 30) };
}

function makePlot(container, opts, data) {
  const plot = new uPlot({ ...sized(container), ...opts }, data, container);
  new ResizeObserver(() => plot.setSize(sized(container))).observe(container);
  return plot;
}

function timeRange(u, min, max) { return [Math.max(min, max - WINDOW_S), Math.max(max, min + 1)]; }

function yRange(floor) {
  return (u, min, max) => [0, Math.max(floor, (max || 0) * 1.15)];
}

/** Trim the leading samples of parallel arrays older than t - WINDOW_S. */
function trim(arrays) {
  const t = arrays[0];
  if (!t.length) return;
  const cut = t[t.length - 1] - WINDOW_S - 1;
  let n = 0;
  while (n < t.length && t[n] < cut) n++;
  if (n > 64 || (n > 0 && t.length > 4000)) for (const a of arrays) a.splice(0, n);
}

export class Charts {
  constructor({ cf, resultant, stress, stressNote }) {
    this.limit = null;
    this.cfEl = cf;
    this.bandsShown = true;
    this.cfBands = [];         // per contact series as last handed to uPlot: {color, lo, hi}
    this.cfBandsDrawn = 0;     // contacts with a band in the last drawing (data-bands on #cf-chart)
    this.dirty = { cf: false, res: false, stress: false };
    this.stressNote = stressNote;
    // --- CF per contact: data [t, maxCF, ...per contact id]
    this.cfT = []; this.cfMax = []; this.cfById = new Map(); // id -> {values, lo, hi, color, series index}
    this.cfPlot = makePlot(cf, {
      legend: { live: false },
      cursor: { drag: { x: false, y: false } },
      scales: { x: { time: false, range: timeRange }, y: { range: yRange(0.01) } },
      axes: [axis("t (s)"), axis("contact force (N)", { size: 56, values: (u, v) => v.map((x) => newtons(x)) })],
      series: [{ label: "t (s)" },
        { label: "maximal CF", stroke: "rgba(255,255,255,0.75)", width: 2, fill: "rgba(255,255,255,0.13)", points: { show: false } }],
      // the bands under the lines (drawAxes: after the grid, before the series)
      hooks: { drawAxes: [(u) => this._drawBands(u)], draw: [(u) => this._drawLimit(u)] },
    }, [[], []]);
    // --- resultant: [t, F/T |F|, maximal CF, |sum est|]
    this.rT = []; this.rFt = []; this.rMax = []; this.rSum = [];
    this.resPlot = makePlot(resultant, {
      legend: { live: false },
      cursor: { drag: { x: false, y: false } },
      scales: { x: { time: false, range: timeRange }, y: { range: yRange(0.01) } },
      axes: [axis("t (s)"), axis("force (N)", { size: 56, values: (u, v) => v.map((x) => newtons(x)) })],
      series: [{ label: "t (s)" },
        { label: "F/T |F|", stroke: "#ffb020", width: 1.5, spanGaps: true, points: { show: false } },
        { label: "maximal CF", stroke: "#ffffff", width: 2, spanGaps: true, points: { show: false } },
        { label: "|Σ est. CF|", stroke: "#58d1eb", width: 2, spanGaps: true, points: { show: false } }],
    }, [[], [], [], []]);
    // --- stress along the wire: [s_mm, MPa]
    this.stress = [[], []];
    this.stressContacts = [];
    this.stressPlot = makePlot(stress, {
      legend: { live: false },
      cursor: { drag: { x: false, y: false } },
      scales: { x: { time: false }, y: { range: yRange(1) } },
      axes: [axis("arc length from the base s (mm)"), axis("bending stress (MPa)", { size: 52 })],
      series: [{ label: "s (mm)" },
        { label: "stress (MPa)", stroke: "#b58cff", width: 2, fill: "rgba(181,140,255,0.15)", points: { show: false } }],
      hooks: { draw: [(u) => this._drawContactMarks(u)] },
    }, this.stress);
  }

  setLimit(limit) { this.limit = limit; this.dirty.cf = true; }

  /** Show or hide the interval bands (redrawn at once with the same data and scales). */
  setBandsShown(shown) {
    this.bandsShown = Boolean(shown);
    this.cfPlot.redraw(false);
  }

  /** Forget the buffers (the service's clock went back: a restarted service). */
  reset() {
    this.cfT.length = 0; this.cfMax.length = 0;
    for (const { index } of [...this.cfById.values()].sort((a, b) => b.index - a.index)) this.cfPlot.delSeries(index);
    this.cfById.clear();
    for (const a of [this.rT, this.rFt, this.rMax, this.rSum]) a.length = 0;
    this._renderCf();
    this.dirty.res = true;
  }

  addFrame(frame) {
    const t = frame.t_s;
    if (t == null) return;
    if (this.cfT.length && t < this.cfT[this.cfT.length - 1] - 1) this.reset();
    if (this.cfT.length && t <= this.cfT[this.cfT.length - 1]) return; // already have it
    const n = this.cfT.length;
    this.cfT.push(t);
    this.cfMax.push(frame.max_f_N ?? (frame.status === "ok" ? 0 : null));
    const seen = new Set();
    for (const c of frame.contacts || []) {
      let entry = this.cfById.get(c.id);
      if (!entry) entry = this._addContactSeries(c.id, n);
      entry.values.push(c.f_N);
      // the 90 % interval; null (unknown) or absent (a frame recorded before): a gap
      entry.lo.push(c.f_lo_N ?? null); entry.hi.push(c.f_hi_N ?? null);
      seen.add(c.id);
    }
    for (const [id, entry] of this.cfById) {
      if (!seen.has(id)) { entry.values.push(null); entry.lo.push(null); entry.hi.push(null); }
    }
    const arrays = [this.cfT, this.cfMax, ...[...this.cfById.values()].flatMap((e) => [e.values, e.lo, e.hi])];
    trim(arrays);
    this._dropIdleContacts();
    this.dirty.cf = true;
    // a changed series set must meet matching data before uPlot's next commit
    if (this.seriesChanged) { this.seriesChanged = false; this._renderCf(); }

    // resultant chart: maximal CF and |sum| at the frame's time
    const sum = frame.sum_fx_N != null && frame.sum_fy_N != null ? Math.hypot(frame.sum_fx_N, frame.sum_fy_N) : null;
    this._addResultant(t, null, frame.max_f_N ?? null, sum);

    // stress: the newest frame wins
    const st = frame.stress_MPa || [];
    this.stress = [st.map((r) => r[0]), st.map((r) => r[1])];
    this.stressContacts = (frame.contacts || []).map((c) => c.s_mm).filter((s) => s != null);
    if (this.stressNote) {
      const text = frame.max_stress_MPa != null ? `max ${megapascals(frame.max_stress_MPa)} MPa · frame ${frame.frame}` : `frame ${frame.frame}: ${frame.status}`;
      if (this.stressNote.textContent !== text) this.stressNote.textContent = text;
    }
    this.dirty.stress = true;
  }

  addFt(ft) {
    if (ft.t_s == null) return;
    this._addResultant(ft.t_s, ft.f_N ?? null, null, null);
  }

  _addResultant(t, ftF, maxCf, sum) {
    const T = this.rT;
    if (T.length && t < T[T.length - 1] - 1) { for (const a of [T, this.rFt, this.rMax, this.rSum]) a.length = 0; }
    // keep the x values sorted (F/T samples and frames interleave)
    let i = T.length;
    while (i > 0 && T[i - 1] > t) i--;
    if (i > 0 && T[i - 1] === t) {   // same instant: merge
      if (ftF != null) this.rFt[i - 1] = ftF;
      if (maxCf != null) this.rMax[i - 1] = maxCf;
      if (sum != null) this.rSum[i - 1] = sum;
    } else {
      T.splice(i, 0, t); this.rFt.splice(i, 0, ftF); this.rMax.splice(i, 0, maxCf); this.rSum.splice(i, 0, sum);
    }
    trim([T, this.rFt, this.rMax, this.rSum]);
    this.dirty.res = true;
  }

  _addContactSeries(id, backfill) {
    const index = this.cfPlot.series.length;
    const color = PALETTE[(id - 1 + PALETTE.length) % PALETTE.length];
    this.cfPlot.addSeries({ label: `#${id}`, stroke: color, width: 1.8, points: { show: false } }, index);
    const entry = { values: new Array(backfill).fill(null), lo: new Array(backfill).fill(null),
      hi: new Array(backfill).fill(null), color, index };
    this.cfById.set(id, entry);
    this.seriesChanged = true;
    if (this.cfById.size > MAX_CONTACT_SERIES) this._dropIdleContacts(true);
    return entry;
  }

  /** Remove the series of contacts with no value in the window (force: also the stalest). */
  _dropIdleContacts(force = false) {
    let victims = [...this.cfById.entries()].filter(([, e]) => !e.values.some((v) => v != null));
    if (!victims.length && force) {
      const last = ([, e]) => { for (let i = e.values.length - 1; i >= 0; i--) if (e.values[i] != null) return i; return -1; };
      victims = [[...this.cfById.entries()].sort((a, b) => last(a) - last(b))[0]];
    }
    if (!victims.length) return;
    for (const [id, entry] of victims.sort((a, b) => b[1].index - a[1].index)) {
      this.cfPlot.delSeries(entry.index);
      this.cfById.delete(id);
      this.seriesChanged = true;
      for (const e of this.cfById.values()) if (e.index > entry.index) e.index -= 1;
    }
  }

  _drawLimit(u) {
    if (this.limit == null) return;
    const { ctx } = u;
    const y = u.valToPos(this.limit, "y", true);
    const top = u.bbox.top, bottom = u.bbox.top + u.bbox.height;
    ctx.save();
    ctx.font = `${Math.round(12 * devicePixelRatio)}px system-ui, sans-serif`;
    ctx.fillStyle = "#ff5c5c"; ctx.textAlign = "right";
    const right = u.bbox.left + u.bbox.width - 4;
    if (y >= top && y <= bottom) {
      ctx.strokeStyle = "#ff3b3b"; ctx.lineWidth = 2 * devicePixelRatio;
      ctx.setLineDash([8 * devicePixelRatio, 6 * devicePixelRatio]);
      ctx.beginPath(); ctx.moveTo(u.bbox.left, y); ctx.lineTo(u.bbox.left + u.bbox.width, y); ctx.stroke();
      ctx.fillText(`limit ${newtons(this.limit)} N`, right, y - 4 * devicePixelRatio);
    } else {
      ctx.fillText(`limit ${newtons(this.limit)} N ↑`, right, top + 14 * devicePixelRatio);
    }
    ctx.restore();
  }

  /** Each contact's 90 % interval as a translucent band in its colour, a gap where unknown (a
   * single known sample: a thin bar). Counts the contacts drawn with a band (data-bands). */
  _drawBands(u) {
    let drawn = 0;
    const xs = u.data[0] || [];
    if (this.bandsShown && xs.length) {
      const { ctx } = u;
      const { left, top, width, height } = u.bbox;
      ctx.save();
      ctx.beginPath(); ctx.rect(left, top, width, height); ctx.clip();
      ctx.globalAlpha = BAND_ALPHA;
      const half = 1.5 * devicePixelRatio;
      for (const { color, lo, hi } of this.cfBands) {
        const runs = intervalRuns(lo, hi);
        if (!runs.length) continue;
        ctx.fillStyle = color;
        for (const [a, b] of runs) {
          const x = (i) => u.valToPos(xs[i], "x", true);
          const y = (v) => u.valToPos(v, "y", true);
          ctx.beginPath();
          if (a === b) {
            ctx.rect(x(a) - half, y(hi[a]), 2 * half, Math.max(1, y(lo[a]) - y(hi[a])));
          } else {
            for (let i = a; i <= b; i++) (i === a ? ctx.moveTo : ctx.lineTo).call(ctx, x(i), y(hi[i]));
            for (let i = b; i >= a; i--) ctx.lineTo(x(i), y(lo[i]));
            ctx.closePath();
          }
          ctx.fill();
        }
        drawn += 1;
      }
      ctx.restore();
    }
    this.cfBandsDrawn = drawn;
    const text = String(drawn);
    if (this.cfEl.dataset.bands !== text) this.cfEl.dataset.bands = text;
  }

  _drawContactMarks(u) {
    const { ctx } = u;
    ctx.save();
    ctx.strokeStyle = "rgba(255,176,32,0.8)"; ctx.lineWidth = 1.5 * devicePixelRatio;
    ctx.setLineDash([4 * devicePixelRatio, 4 * devicePixelRatio]);
    for (const s of this.stressContacts) {
      const x = u.valToPos(s, "x", true);
      if (x < u.bbox.left || x > u.bbox.left + u.bbox.width) continue;
      ctx.beginPath(); ctx.moveTo(x, u.bbox.top); ctx.lineTo(x, u.bbox.top + u.bbox.height); ctx.stroke();
    }
    ctx.restore();
  }

  _renderCf() {
    this.dirty.cf = false;
    const data = [this.cfT, this.cfMax];
    const byIndex = [...this.cfById.values()].sort((a, b) => a.index - b.index);
    for (const e of byIndex) data.push(e.values);
    // the bands' data with the lines' (drawn from u.data[0] in the same commit)
    this.cfBands = byIndex.map((e) => ({ color: e.color, lo: e.lo.slice(), hi: e.hi.slice() }));
    this.cfPlot.setData(data.map((a) => a.slice()));
  }

  render() {
    if (this.dirty.cf) this._renderCf();
    if (this.dirty.res) {
      this.dirty.res = false;
      this.resPlot.setData([this.rT, this.rFt, this.rMax, this.rSum].map((a) => a.slice()));
    }
    if (this.dirty.stress) {
      this.dirty.stress = false;
      this.stressPlot.setData(this.stress);
    }
  }
}
