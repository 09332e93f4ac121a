// The wall force map: the vessel wall of the hello, and per wall bin the maximal contact force
// seen this trial (cf_map messages), coloured on the live view's force scale (colors.js
// forceColor: 0 N to the CF limit, magenta above), with a legend in N. "Clear" hides what has been seen so far on this screen (bins show again
// when their force rises above the value they had); the service itself starts the map afresh
// when a trial starts (an emptier map drops the local baseline).

import { OVER_LIMIT, forceColor, forceScaleMax, scaleGradient } from "./colors.js";
import { newtons } from "./format.js";
import { View2D, autoSize, bounds } from "./view2d.js";

function niceCeil(x) {
  if (!(x > 0)) return 0.01;
  const p = 10 ** Math.floor(Math.log10(x));
  return [1, 2, 2.5, 5, 10].map((m) => m * p).find((m) => m >= x * 0.999);
}

export class WallMap {
  constructor(canvas, note) {
    this.canvas = canvas;
    this.note = note;
    this.ctx = canvas.getContext("2d");
    this.view = new View2D(canvas, () => { this.dirty = true; });
    this.width = 1; this.height = 1; this.dpr = 1;
    this.walls = null; this.box = null; this.limit = null;
    this.map = null;          // newest cf_map message
    this.baseline = null;     // Map "x,y" -> f_N at the last Clear
    this.connected = false;
    this.dirty = true;
    autoSize(canvas, (w, h, dpr) => { this.width = w; this.height = h; this.dpr = dpr; this.dirty = true; });
  }

  setHello(hello) {
    this.setWalls(hello.wall_mm);
    this.limit = hello.cf_limit_N;
  }

  /** The vessel walls: polylines [[x, y], ...] in mm (hello, or a recaptured roadmap). */
  setWalls(wallMm) {
    const lines = wallMm || [];
    const path = new Path2D();
    for (const line of lines) line.forEach(([x, y], i) => (i ? path.lineTo(x, y) : path.moveTo(x, y)));
    this.walls = lines.length ? path : null;
    this.box = bounds(lines);
    this.dirty = true;
  }

  setConnected(connected) { this.connected = connected; this.dirty = true; }

  setMap(message) {
    const n = (message.points_mm || []).length;
    if (this.baseline && this.map && n < (this.map.points_mm || []).length) this.baseline = null; // reset by the service
    this.map = message;
    this.dirty = true;
  }

  /** Clear the view: hide the forces seen so far and fit the view again. */
  clear() {
    const base = new Map();
    if (this.map) this.map.points_mm.forEach(([x, y], i) => base.set(`${x},${y}`, this.map.f_N[i] ?? 0));
    this.baseline = base;
    this.view.reset();
    this.dirty = true;
  }

  _bins() {
    if (!this.map) return [];
    const out = [];
    const { points_mm: pts, f_N: f } = this.map;
    for (let i = 0; i < pts.length; i++) {
      const v = f[i];
      if (v == null || !(v > 0)) continue;
      if (this.baseline) {
        const b = this.baseline.get(`${pts[i][0]},${pts[i][1]}`);
        if (b != null && v <= b) continue;
      }
      out.push([pts[i][0], pts[i][1], v]);
    }
    return out;
  }

  render() {
    if (!this.dirty) return;
    this.dirty = false;
    const { ctx, width: W, height: H, dpr } = this;
    const legendW = 96;
    if (!this.view.userMoved) this.view.fit(this.box || [0, 0, 384, 216], W - legendW, H, 0.04);
    const v = this.view;
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    ctx.fillStyle = "#05070a";
    ctx.fillRect(0, 0, W, H);
    if (this.walls) {
      ctx.setTransform(dpr * v.k, 0, 0, dpr * v.k, dpr * v.tx, dpr * v.ty);
      ctx.lineJoin = "round";
      ctx.strokeStyle = "#5b6878"; ctx.lineWidth = 2.2 / v.k;
      ctx.stroke(this.walls);
      ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    }
    const bins = this._bins();
    let top = 0;
    for (const b of bins) if (b[2] > top) top = b[2];
    // the shared scale: 0 .. the CF limit (before the hello: the largest value shown)
    const fallback = niceCeil(top);
    const scaleMax = forceScaleMax(this.limit, fallback);
    const r = Math.max(3.5, Math.min(9, v.k * 0.9));
    bins.sort((a, b) => a[2] - b[2]);  // strongest drawn last, on top
    for (const [x, y, f] of bins) {
      const [sx, sy] = v.toScreen(x, y);
      ctx.beginPath(); ctx.arc(sx, sy, r, 0, 2 * Math.PI);
      ctx.fillStyle = forceColor(f, this.limit, fallback); ctx.fill();
    }
    const max = this.map && this.map.max;
    if (max && max.f_N > 0 && bins.length) {
      const [sx, sy] = v.toScreen(max.x_mm, max.y_mm);
      ctx.beginPath(); ctx.arc(sx, sy, r + 5, 0, 2 * Math.PI);
      ctx.lineWidth = 2.5; ctx.strokeStyle = "#fff"; ctx.stroke();
      ctx.font = "750 13px system-ui, sans-serif"; ctx.fillStyle = "#fff"; ctx.textAlign = "left";
      const text = `max ${newtons(max.f_N)} N`;
      const tw = ctx.measureText(text).width;
      ctx.fillStyle = "rgba(0,0,0,0.7)"; ctx.fillRect(sx + r + 6, sy - 10, tw + 8, 20);
      ctx.fillStyle = "#fff"; ctx.fillText(text, sx + r + 10, sy + 5);
    }
    this._legend(W - legendW + 16, 32, 16, H - 84, scaleMax, this.limit != null);
    let msg = `${bins.length} bin(s) hit${this.baseline ? " since Clear" : ""}`;
    if (!this.connected) msg = "offline";
    else if (!this.map) msg = "waiting for the map…";
    if (this.limit != null && top > this.limit) msg += ` · over the ${newtons(this.limit)} N limit`;
    if (this.note && this.note.textContent !== msg) this.note.textContent = msg;
    if (!this.connected) {
      ctx.font = "800 24px system-ui, sans-serif"; ctx.textAlign = "center";
      ctx.fillStyle = "rgba(255,107,107,0.85)"; ctx.fillText("OFFLINE", (W - legendW) / 2, H / 2);
    }
  }

  _legend(x, y, w, h, scaleMax, isLimit) {
    const { ctx } = this;
    // above the limit: the magenta swatch over the bar
    ctx.fillStyle = OVER_LIMIT; ctx.fillRect(x, y - 16, w, 10);
    ctx.font = "600 12px system-ui, sans-serif"; ctx.textAlign = "left";
    ctx.fillStyle = "#e6edf3"; ctx.fillText(isLimit ? "> limit" : ">", x + w + 6, y - 7);
    ctx.fillStyle = scaleGradient(ctx, 0, y + h, 0, y);
    ctx.fillRect(x, y, w, h);
    ctx.strokeStyle = "#9aa7b8"; ctx.lineWidth = 1; ctx.strokeRect(x + 0.5, y + 0.5, w - 1, h - 1);
    ctx.font = "600 12px system-ui, sans-serif"; ctx.fillStyle = "#e6edf3"; ctx.textAlign = "left";
    for (let i = 0; i <= 4; i++) {
      const t = i / 4;
      const yy = y + h - t * h;
      ctx.fillRect(x + w, yy - 0.5, 4, 1);
      ctx.fillText(newtons(scaleMax * t), x + w + 6, yy + 4);
    }
    ctx.fillText("CF (N)", x - 4, y + h + 18);
    ctx.fillStyle = "#9aa7b8"; ctx.font = "600 10.5px system-ui, sans-serif";
    ctx.fillText(isLimit ? "0 … CF limit," : "0 … max shown", x - 12, y + h + 32);
    if (isLimit) ctx.fillText("as the live view", x - 12, y + h + 44);
  }
}
