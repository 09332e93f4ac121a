// Trial replay: a stopped (or interrupted) trial played back from what the service recorded:
// the frame messages the live view drew (walls, centerline, contacts with arrows), the camera
// images kept at the live view's rate, the maximal CF over time with a cursor (and the band of
// its 90 % interval where the frames carry one), and the trial's wall force map. Scrub with the slider or play at 0.25-4x; the same LiveView and WallMap as
// the live page draw it, so the replay shows exactly what was seen.
//
// The frames come a page at a time (GET .../replay?offset=&limit=, the header with the first
// page): the first page is shown at once, scrubbing and playing work on what has come, the
// chart fills and a progress bar shows how much of the trial is there.

import { fixed, maxCfIntervalText, newtons, setText } from "./format.js";
import { intervalRuns } from "./charts.js";
import { LiveView } from "./liveview.js";
import { autoSize } from "./view2d.js";
import { WallMap } from "./wallmap.js";

const SPEEDS = [0.25, 0.5, 1, 2, 4];
const PAGE_TIMEOUT_MS = 30000;

/** Frames asked for a page (the service allows 1..2000; 1000 frames are ~3 MB). Tests lower
 * it to page through a short trial. */
export const paging = { pageFrames: 1000 };

/** Index of the last element of sorted `values` that is <= x (0 when none is). */
export function indexAtOrBefore(values, x) {
  let lo = 0, hi = values.length - 1, best = 0;
  while (lo <= hi) {
    const mid = (lo + hi) >> 1;
    if (values[mid] <= x) { best = mid; lo = mid + 1; } else hi = mid - 1;
  }
  return best;
}

/** The replay panel's elements, built once after `anchor` (hidden until a trial opens). */
function buildPanel(anchor) {
  const panel = document.createElement("section");
  panel.className = "panel replay-panel";
  panel.id = "replay-panel";
  panel.setAttribute("data-testid", "replay-panel");
  panel.hidden = true;
  panel.style.gridColumn = "1 / -1";  // the whole width of the page's grid
  panel.innerHTML = `
    <div class="panel-head"><h2 id="replay-title">Replay</h2>
      <span class="hint" style="flex:1">what was recorded: overlay, camera images, maximal CF, wall force map</span>
      <button id="replay-play" data-testid="replay-play" class="btn small" type="button">Play</button>
      <label class="hint">speed <select id="replay-speed" data-testid="replay-speed"></select></label>
      <button id="replay-close" data-testid="replay-close" class="btn small ghost" type="button">Close</button></div>
    <input id="replay-scrub" data-testid="replay-scrub" type="range" min="0" max="0" step="1" value="0"
      aria-label="replay position (frame)" style="width:100%">
    <div id="replay-time" data-testid="replay-time" class="hint">—</div>
    <div id="replay-progress" data-testid="replay-progress" class="hint replay-progress" hidden>
      <progress id="replay-progress-bar" max="1" value="0"></progress><span id="replay-progress-text"></span></div>
    <div style="display:grid;grid-template-columns:minmax(0,2fr) minmax(0,1fr);gap:8px;margin-top:6px">
      <div class="canvas-box" style="height:min(56vh,520px)"><canvas id="replay-canvas" data-testid="replay-canvas"></canvas></div>
      <div style="display:grid;grid-template-rows:1fr 1fr;gap:8px;min-height:0">
        <div class="canvas-box" title="the trial's wall force map"><canvas id="replay-wallmap" data-testid="replay-wallmap"></canvas></div>
        <div class="canvas-box" title="click to jump"><canvas id="replay-chart" data-testid="replay-chart"></canvas></div>
      </div>
    </div>
    <span id="replay-wallmap-note" class="hint">max CF per wall bin over the whole trial</span>`;
  anchor.after(panel);
  const $ = (id) => panel.querySelector(`#${id}`);
  return { panel, title: $("replay-title"), play: $("replay-play"), speed: $("replay-speed"),
    close: $("replay-close"), scrub: $("replay-scrub"), time: $("replay-time"),
    canvas: $("replay-canvas"), wallmap: $("replay-wallmap"), chart: $("replay-chart"),
    wallmapNote: $("replay-wallmap-note"), progress: $("replay-progress"),
    progressBar: $("replay-progress-bar"), progressText: $("replay-progress-text") };
}

export class Replay {
  /** A replay panel placed after `anchor`; it draws on its own animation frames while open. */
  static after(anchor, api, toast) {
    const replay = new Replay(api, buildPanel(anchor), toast);
    const tick = (now) => { replay.render(now); requestAnimationFrame(tick); };
    requestAnimationFrame(tick);
    return replay;
  }

  constructor(api, els, toast) {
    this.api = api; this.els = els; this.toast = toast;
    this.live = new LiveView(els.canvas);
    this.live.setConnected(true);
    this.wall = new WallMap(els.wallmap, els.wallmapNote);
    this.wall.setConnected(true);
    this.data = null; this.times = []; this.imageFrames = [];
    this.total = 0;           // the trial's frames (frames_total); data.frames holds those loaded
    this.complete = false;    // every page has come
    this.maxF = 0;            // the largest max_f_N (or max_f_hi_N) loaded (the chart's scale)
    this.loadId = 0;          // the newest open(): an older one's pages are dropped
    this.index = 0; this.playing = false; this.speed = 1; this.lastTick = null; this.playT = 0;
    this.images = new Map();   // image id -> message (fetched once)
    this.shownImage = null;
    this.chart = { w: 1, h: 1, dpr: 1, dirty: true };
    autoSize(els.chart, (w, h, dpr) => Object.assign(this.chart, { w, h, dpr, dirty: true }));
    for (const s of SPEEDS) {
      const option = document.createElement("option");
      option.value = String(s); option.textContent = `${s}×`;
      if (s === 1) option.selected = true;
      els.speed.append(option);
    }
    els.speed.addEventListener("change", () => { this.speed = Number(els.speed.value); });
    els.scrub.addEventListener("input", () => { this.pause(); this.seek(Number(els.scrub.value)); });
    els.play.addEventListener("click", () => (this.playing ? this.pause() : this.play()));
    els.close.addEventListener("click", () => this.close());
    els.chart.addEventListener("click", (e) => {
      if (!this.times.length) return;
      const box = els.chart.getBoundingClientRect();
      const [t0, t1] = [this.times[0], this._endTime()];
      this.pause();
      this.seek(indexAtOrBefore(this.times, t0 + ((e.clientX - box.left) / box.width) * (t1 - t0)));
    });
  }

  get isOpen() { return !this.els.panel.hidden; }

  /** Load a trial's replay page by page: show its first frame when the first page is in,
   * then append the others as they come. */
  async open(trialId) {
    this.pause();
    const load = ++this.loadId;
    const page = (offset) => this.api.get(
      `/api/trials/${trialId}/replay?offset=${offset}&limit=${paging.pageFrames}`, { timeoutMs: PAGE_TIMEOUT_MS });
    let first;
    try {
      first = await page(0);
    } catch (exc) {
      if (load !== this.loadId) return;
      this.toast(`Replay of trial ${trialId} unavailable: ${exc.message}`, true);
      // a replay shown before keeps what it had loaded; its loading ended with this open()
      if (this.data && !this.complete) this._progress(`stopped at ${this.data.frames.length} of ${this.total} frames`, true);
      return;
    }
    if (load !== this.loadId) return;   // another trial was opened (or the panel closed)
    this._start(first);
    let next = first.next_offset;
    while (next != null) {
      let more;
      try {
        more = await page(next);
      } catch (exc) {
        if (load !== this.loadId) return;
        this._progress(`stopped at ${this.data.frames.length} of ${this.total} frames: ${exc.message}`, true);
        this.toast(`Replay of trial ${trialId}: the frames from ${next} on did not load (${exc.message})`, true);
        return;
      }
      if (load !== this.loadId) return;
      this._append(more.frames, more.frames_total);
      next = more.next_offset;
    }
    this.complete = true;
    this._progress();
  }

  /** The first page: the header (trial, images, walls, CF limit, CF map) and its frames. */
  _start(first) {
    const data = { ...first, frames: [] };
    this.data = data;
    this.times = []; this.maxF = 0; this.total = 0; this.complete = false; this.index = 0;
    this.imageFrames = data.images.map((i) => i.frame);
    this.images.clear(); this.shownImage = null;
    this.live.setWalls(data.walls_mm); this.wall.setWalls(data.walls_mm);
    if (data.cf_limit_N != null) { this.live.setLimit(data.cf_limit_N); this.wall.limit = data.cf_limit_N; }
    this.wall.setMap(data.cf_map);
    const t = data.trial;
    setText(this.els.title, `Replay · trial ${t.id} · ${t.target} · ${t.guidewire} · ${t.status}`);
    this._append(first.frames, first.frames_total);
    this.els.panel.hidden = false;
    this.els.panel.dataset.trialId = String(t.id);
    this.live.fit(); this.wall.view.reset();
    this.seek(0);
    this.els.panel.scrollIntoView({ block: "nearest" });
    if (!first.frames_total) this.toast(`Trial ${t.id} recorded no frames: nothing to replay.`, true);
  }

  /** A page's frames come in: after those loaded, in time order. */
  _append(frames, total) {
    for (const f of frames) {
      this.data.frames.push(f);
      this.times.push(f.t_s);
      // the chart's scale holds the line and its interval band
      const peak = Math.max(f.max_f_N ?? 0, f.max_f_hi_N ?? 0);
      if (peak > this.maxF) this.maxF = peak;
    }
    const loaded = this.data.frames.length;
    this.total = Math.max(total, loaded);
    // the slider spans the whole trial; a position not yet loaded shows the newest loaded frame
    this.els.scrub.max = String(Math.max(0, this.total - 1));
    this.els.scrub.disabled = loaded === 0;
    this.els.play.disabled = loaded < 2;
    this._progress();
    if (loaded && frames.length) this._showTime();
    this.chart.dirty = true;
  }

  /** How much of the trial is loaded (the bar and its line; hidden once all is). */
  _progress(problem = "", bad = false) {
    const loaded = this.data ? this.data.frames.length : 0;
    const done = this.complete || (loaded >= this.total && !problem);
    const ds = this.els.panel.dataset;
    ds.framesLoaded = String(loaded); ds.framesTotal = String(this.total);
    ds.loaded = String(this.complete);
    this.els.progress.hidden = done;
    this.els.progress.classList.toggle("bad", bad);
    this.els.progressBar.max = Math.max(1, this.total);
    this.els.progressBar.value = loaded;
    setText(this.els.progressText, problem || `loading frames: ${loaded} of ${this.total}`);
  }

  close() {
    this.loadId++;   // its pages still on the way are dropped
    this.pause();
    this.els.panel.hidden = true;
    this.data = null;
  }

  /** Show frame `index` (its overlay, the newest image at or before it, the cursor); an index
   * not loaded yet shows the newest loaded frame. */
  seek(index) {
    const frames = this.data ? this.data.frames : [];
    if (!frames.length) { setText(this.els.time, "no frames"); return; }
    this.index = Math.max(0, Math.min(frames.length - 1, Math.round(index)));
    const frame = frames[this.index];
    this.live.setFrame(frame);
    this.els.scrub.value = String(this.index);
    this._showTime();
    this.els.panel.dataset.frame = String(frame.frame);
    this._showImageFor(frame.frame);
    this.chart.dirty = true;
  }

  /** The time line: where the shown frame is in the trial (so far, while it loads). */
  _showTime() {
    const frame = this.data.frames[this.index];
    const t0 = this.times[0];
    const cf = frame.status === "ok" && !frame.contacts?.length ? "no contact"
      : frame.max_f_N != null ? `max CF ${newtons(frame.max_f_N)} N ${maxCfIntervalText(frame)}` : frame.status.replace("_", " ");
    const loading = this.data.frames.length < this.total ? " loaded so far" : "";
    setText(this.els.time, `t ${fixed(frame.t_s - t0, 2)} s of ${fixed(this.times[this.times.length - 1] - t0, 2)} s${loading} · frame ${frame.frame} · ${cf}`);
  }

  async _showImageFor(frameNo) {
    if (!this.imageFrames.length || frameNo < this.imageFrames[0]) return;
    const image = this.data.images[indexAtOrBefore(this.imageFrames, frameNo)];
    if (this.shownImage === image.id) return;
    this.shownImage = image.id;
    let message = this.images.get(image.id);
    if (!message) {
      try {
        message = await this.api.get(`/api/trials/${this.data.trial.id}/replay/images/${image.id}`);
      } catch { this.shownImage = null; return; }
      this.images.set(image.id, message);
    }
    if (this.shownImage === image.id) this.live.setImage(message);
  }

  play() {
    if (!this.data || this.data.frames.length < 2) return;
    if (this.index >= this.data.frames.length - 1 && this.complete) this.seek(0);
    this.playT = this.times[this.index];
    this.playing = true; this.lastTick = null;
    setText(this.els.play, "Pause");
  }

  pause() {
    this.playing = false;
    setText(this.els.play, "Play");
  }

  /** Advance playback (trial time runs at `speed` x wall time) and draw. */
  render(nowMs) {
    if (!this.isOpen) return;
    if (this.playing) {
      if (this.lastTick != null) {
        this.playT += ((nowMs - this.lastTick) / 1000) * this.speed;
        const last = this.times[this.times.length - 1];
        // at the end of what is loaded: the end of the trial stops, a page still to come waits
        if (this.playT >= last && !this.complete) this.playT = last;
        const next = indexAtOrBefore(this.times, this.playT);
        if (next !== this.index) this.seek(next);
        if (this.playT >= last && this.complete) this.pause();
      }
      this.lastTick = nowMs;
    }
    this._draw();
  }

  _draw() {
    this.live.render();
    this.wall.render();
    if (this.chart.dirty) this._drawChart();
  }

  /** The trial's last time (s): the last frame's once all are loaded; while pages still come,
   * extrapolated from the loaded ones at their mean frame interval, so the axis stays put. */
  _endTime() {
    const n = this.times.length, t0 = this.times[0], tn = this.times[n - 1];
    if (this.complete || n >= this.total || n < 2) return tn;
    return t0 + ((tn - t0) * (this.total - 1)) / (n - 1);
  }

  /** The maximal CF over the trial (N, trial time s), the CF limit, the cursor; the part of the
   * trial not loaded yet is shaded. */
  _drawChart() {
    this.chart.dirty = false;
    const { w: W, h: H, dpr } = this.chart;
    const ctx = this.els.chart.getContext("2d");
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    ctx.fillStyle = "#0b1016"; ctx.fillRect(0, 0, W, H);
    const frames = this.data ? this.data.frames : [];
    if (frames.length < 1) return;
    const t0 = this.times[0], tl = this.times[this.times.length - 1];
    const t1 = Math.max(this._endTime(), tl, t0 + 1e-6);
    const limit = this.data.cf_limit_N;
    const top = Math.max(limit ?? 0, this.maxF, 1e-3) * 1.1;
    const L = 46, R = 8, T = 8, B = 22;
    const x = (t) => L + ((t - t0) / (t1 - t0)) * (W - L - R);
    const y = (f) => H - B - (f / top) * (H - T - B);
    if (tl < t1) {   // not loaded yet
      ctx.fillStyle = "rgba(154,167,184,0.12)";
      ctx.fillRect(x(tl), T, W - R - x(tl), H - T - B);
    }
    ctx.strokeStyle = "#2a3544"; ctx.lineWidth = 1;
    ctx.strokeRect(L, T, W - L - R, H - T - B);
    ctx.fillStyle = "#9aa7b8"; ctx.font = "11px system-ui, sans-serif";
    ctx.textAlign = "right"; ctx.fillText(`${newtons(top)} N`, L - 4, T + 9); ctx.fillText("0", L - 4, H - B);
    ctx.textAlign = "left"; ctx.fillText(`max CF (N), band: 90 % interval · trial time (s): 0 – ${fixed(t1 - t0, 1)}`, L + 4, H - 6);
    if (limit != null) {
      ctx.strokeStyle = "rgba(255,59,59,0.7)"; ctx.setLineDash([4, 4]);
      ctx.beginPath(); ctx.moveTo(L, y(limit)); ctx.lineTo(W - R, y(limit)); ctx.stroke();
      ctx.setLineDash([]);
    }
    // the 90 % interval of the maximal CF: a band, a gap where unknown (and in frames recorded
    // before the intervals, which have no max_f_lo_N)
    const lo = frames.map((f) => f.max_f_lo_N ?? null), hi = frames.map((f) => f.max_f_hi_N ?? null);
    const runs = intervalRuns(lo, hi);
    ctx.fillStyle = "rgba(255, 209, 102, 0.25)";
    for (const [a, b] of runs) {
      ctx.beginPath();
      if (a === b) ctx.rect(x(frames[a].t_s) - 1.5, y(hi[a]), 3, Math.max(1, y(lo[a]) - y(hi[a])));
      else {
        for (let i = a; i <= b; i++) ctx.lineTo(x(frames[i].t_s), y(hi[i]));
        for (let i = b; i >= a; i--) ctx.lineTo(x(frames[i].t_s), y(lo[i]));
        ctx.closePath();
      }
      ctx.fill();
    }
    this.els.chart.dataset.bands = String(runs.length);
    ctx.strokeStyle = "#ffd166"; ctx.lineWidth = 1.5; ctx.beginPath();
    let pen = false;
    for (const f of frames) {
      if (f.max_f_N == null) { pen = false; continue; }
      if (pen) ctx.lineTo(x(f.t_s), y(f.max_f_N)); else ctx.moveTo(x(f.t_s), y(f.max_f_N));
      pen = true;
    }
    ctx.stroke();
    const cursor = x(frames[this.index].t_s);
    ctx.strokeStyle = "#e6edf3"; ctx.lineWidth = 1.5;
    ctx.beginPath(); ctx.moveTo(cursor, T); ctx.lineTo(cursor, H - B); ctx.stroke();
  }
}
