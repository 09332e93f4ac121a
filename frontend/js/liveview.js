// The live view canvas: the newest camera image (JPEG, drawn in mm through its mm_per_px and
// origin), the vessel walls of the hello, the decimated centerline, every contact with a force
// arrow (length ~ sqrt of the force, colour on the shared force scale 0 .. CF limit of
// colors.js, as in the wall map) labelled with its id and value in N, the tip; the maximal CF
// stands out. Along each arrow's shaft a whisker spans the lengths of its 90 % interval
// (f_lo_N .. f_hi_N, the same length scale); an unknown interval (or a frame recorded before
// the intervals) has none. The legend states the colour scale, the arrows' length scale, in
// N, the whisker, and the frame of the arrows (the image's: x right, y down). Newest data wins: messages only
// replace state, render() draws on requestAnimationFrame when something changed.

import { OVER_LIMIT, forceColor, forceScaleMax, scaleGradient } from "./colors.js";
import { newtons } from "./format.js";
import { View2D, autoSize, bounds } from "./view2d.js";

const ARROW_MIN_PX = 14;
const ARROW_LIMIT_PX = 90;   // the arrow of a force at the CF limit

/** An arrow's length in CSS px for a force fN against the CF limit: ARROW_MIN_PX at 0 N,
 * ARROW_LIMIT_PX at the limit, growing with the square root of the force (capped at 2x). */
export function arrowLengthPx(fN, limitN) {
  const t = Math.min(Math.max((fN ?? 0) / forceScaleMax(limitN), 0), 2);
  return ARROW_MIN_PX + (ARROW_LIMIT_PX - ARROW_MIN_PX) * Math.sqrt(t);
}

/** The whisker of a force's 90 % interval along its arrow: [from, to] in CSS px from the
 * arrow's tip (the contact), the arrow lengths of fLo and fHi (arrowLengthPx); null when
 * either bound is unknown (null, undefined, NaN): then no whisker is drawn. */
export function whiskerSpanPx(fLo, fHi, limitN) {
  if (!Number.isFinite(fLo) || !Number.isFinite(fHi)) return null;
  return [arrowLengthPx(Math.min(fLo, fHi), limitN), arrowLengthPx(Math.max(fLo, fHi), limitN)];
}

export class LiveView {
  constructor(canvas) {
    this.canvas = canvas;
    this.ctx = canvas.getContext("2d");
    this.view = new View2D(canvas, () => { this.dirty = true; });
    this.width = 1; this.height = 1; this.dpr = 1;
    this.walls = null;         // Path2D in mm
    this.wallBox = null;
    this.limit = null;         // CF limit (N)
    this.frame = null;         // newest frame message
    this.painted = null;       // the frame message last drawn
    this.image = null;         // {bitmap, x0, y0, w, h} in mm
    this.decoding = false;
    this.pendingImage = null;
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
    for (const line of lines) {
      line.forEach(([x, y], i) => (i ? path.lineTo(x, y) : path.moveTo(x, y)));
    }
    this.walls = lines.length ? path : null;
    this.wallBox = bounds(lines);
    this.dirty = true;
  }

  setConnected(connected) { this.connected = connected; this.dirty = true; }
  setLimit(limit) { this.limit = limit; this.dirty = true; }

  setFrame(frame) { this.frame = frame; this.dirty = true; }

  /** A new image message: decode it off the main path; while one decodes, keep only the newest. */
  setImage(message) {
    if (this.decoding) { this.pendingImage = message; return; }
    this.decoding = true;
    const bytes = Uint8Array.from(atob(message.jpeg_b64), (ch) => ch.charCodeAt(0));
    createImageBitmap(new Blob([bytes], { type: "image/jpeg" }))
      .then((bitmap) => {
        if (this.image) this.image.bitmap.close();
        const [ox, oy] = message.origin_mm || [0, 0];
        this.image = { bitmap, x0: ox || 0, y0: oy || 0,
          w: message.width * message.mm_per_px_x, h: message.height * message.mm_per_px_y };
        this.dirty = true;
      })
      .catch((exc) => console.warn("lumenforce: a camera image could not be decoded", exc))
      .finally(() => {
        this.decoding = false;
        const next = this.pendingImage;
        this.pendingImage = null;
        if (next) this.setImage(next);
      });
  }

  fit() { this.view.reset(); }

  _contentBox() {
    if (this.image) return [this.image.x0, this.image.y0, this.image.x0 + this.image.w, this.image.y0 + this.image.h];
    return this.wallBox || [0, 0, 384, 216];
  }

  /** Draw if anything changed; returns the frame message drawn for the first time, or null. */
  render() {
    if (!this.dirty) return null;
    this.dirty = false;
    const { ctx, width: W, height: H, dpr } = this;
    if (!this.view.userMoved) this.view.fit(this._contentBox(), W, H, 0.01);
    const v = this.view;
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    ctx.fillStyle = "#000";
    ctx.fillRect(0, 0, W, H);

    // the camera image and the walls, in mm
    ctx.setTransform(dpr * v.k, 0, 0, dpr * v.k, dpr * v.tx, dpr * v.ty);
    if (this.image) {
      ctx.imageSmoothingEnabled = true;
      ctx.globalAlpha = 0.9;
      ctx.drawImage(this.image.bitmap, this.image.x0, this.image.y0, this.image.w, this.image.h);
      ctx.globalAlpha = 1;
    }
    if (this.walls) {
      ctx.lineJoin = "round";
      ctx.strokeStyle = "rgba(88, 209, 235, 0.85)";
      ctx.lineWidth = 1.6 / v.k;
      ctx.stroke(this.walls);
    }
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);

    const frame = this.frame;
    if (frame) this._drawFrame(frame);
    this._drawHud(frame);
    const fresh = frame && frame !== this.painted ? frame : null;
    this.painted = frame;
    return fresh;
  }

  _drawFrame(frame) {
    const { ctx } = this;
    const v = this.view;
    const line = frame.centerline_mm || [];
    if (line.length > 1) {
      ctx.beginPath();
      line.forEach(([x, y], i) => {
        const [sx, sy] = v.toScreen(x, y);
        i ? ctx.lineTo(sx, sy) : ctx.moveTo(sx, sy);
      });
      ctx.lineJoin = "round"; ctx.lineCap = "round";
      ctx.strokeStyle = "rgba(0, 0, 0, 0.75)"; ctx.lineWidth = 6; ctx.stroke();
      ctx.strokeStyle = "#fff3b0"; ctx.lineWidth = 2.6; ctx.stroke();
    }
    let tip = null;
    if (frame.tip_mm) {
      const [sx, sy] = v.toScreen(frame.tip_mm[0], frame.tip_mm[1]);
      tip = [sx, sy];
      ctx.beginPath(); ctx.arc(sx, sy, 6, 0, 2 * Math.PI);
      ctx.fillStyle = "#fff3b0"; ctx.fill();
      ctx.lineWidth = 2; ctx.strokeStyle = "#000"; ctx.stroke();
    }
    const contacts = (frame.contacts || []).filter((c) => c.x_mm != null && c.y_mm != null);
    let maxC = null;
    for (const c of contacts) if (c.f_N != null && (!maxC || c.f_N > maxC.f_N)) maxC = c;
    const limit = this.limit;
    let whiskers = 0;
    let tipArrow = null;   // the unit direction of the arrow at the contact on the tip, if any
    let tipArrowD = Infinity;
    // the maximal one last, on top
    const order = contacts.filter((c) => c !== maxC);
    if (maxC) order.push(maxC);
    for (const c of order) {
      const f = c.f_N ?? 0;
      const isMax = c === maxC;
      const color = forceColor(f, limit);
      const [sx, sy] = v.toScreen(c.x_mm, c.y_mm);
      const len = arrowLengthPx(f, limit);
      const fx = c.fx_N ?? 0, fy = c.fy_N ?? 0;
      const norm = Math.hypot(fx, fy) || 1;
      const ux = fx / norm, uy = fy / norm;
      if (tip) {
        const d = Math.hypot(sx - tip[0], sy - tip[1]);
        if (d < 24 && d < tipArrowD) { tipArrowD = d; tipArrow = [ux, uy]; }
      }
      // the arrow is the wall's force on the wire, drawn ending at the contact
      const bx = sx - ux * len, by = sy - uy * len;
      if (isMax) {
        ctx.beginPath(); ctx.arc(sx, sy, 13, 0, 2 * Math.PI);
        ctx.lineWidth = 3; ctx.strokeStyle = "#ffffff"; ctx.stroke();
      }
      this._arrow(bx, by, sx, sy, color, isMax ? 6 : 3.5);
      const span = c.f_N != null ? whiskerSpanPx(c.f_lo_N, c.f_hi_N, limit) : null;
      if (span) { this._whisker(sx, sy, ux, uy, span, isMax ? 7 : 5); whiskers += 1; }
      ctx.beginPath(); ctx.arc(sx, sy, isMax ? 5 : 4, 0, 2 * Math.PI);
      ctx.fillStyle = color; ctx.fill(); ctx.lineWidth = 1.5; ctx.strokeStyle = "#000"; ctx.stroke();
      const text = `#${c.id} ${newtons(f)} N${isMax ? "  MAX" : ""}`;
      // the label at the arrow's tail, or beyond the whisker when it reaches further
      const reach = span ? Math.max(len, span[1] + 2) : len;
      const ex = sx - ux * reach, ey = sy - uy * reach;
      const lx = ex + (bx < sx ? -8 : 8), ly = ey + (by < sy ? -6 : 14);
      this._label(lx, ly, text, isMax ? "#ffffff" : color, isMax ? 17 : 13, isMax, bx < sx ? "right" : "left");
    }
    if (tip) this._tipLabel(tip, tipArrow);
    const count = String(whiskers);   // for the browser tests: whiskers in the last drawing
    if (this.canvas.dataset.whiskers !== count) this.canvas.dataset.whiskers = count;
  }

  /** A whisker along the arrow ending at (sx, sy) from direction -u: a thin bar from `from`
   * to `to` px back from the tip, capped at both ends (half-length `cap` px), white on a dark
   * halo so it reads over the shaft, beyond the tail and on the camera image. */
  _whisker(sx, sy, ux, uy, [from, to], cap) {
    const { ctx } = this;
    const px = -uy, py = ux;   // across the shaft
    const ax = sx - ux * from, ay = sy - uy * from, bx = sx - ux * to, by = sy - uy * to;
    ctx.lineCap = "butt";
    for (const [stroke, w] of [["rgba(0,0,0,0.85)", 4], ["#ffffff", 1.8]]) {
      ctx.beginPath();
      ctx.moveTo(ax, ay); ctx.lineTo(bx, by);
      ctx.moveTo(ax + px * cap, ay + py * cap); ctx.lineTo(ax - px * cap, ay - py * cap);
      ctx.moveTo(bx + px * cap, by + py * cap); ctx.lineTo(bx - px * cap, by - py * cap);
      ctx.strokeStyle = stroke; ctx.lineWidth = w; ctx.stroke();
    }
  }

  /** "tip" beside the tip, drawn last; when a contact's arrow ends at the tip, on the far side
   * of the arrow (the arrow comes from -u: the label goes along +u, clear of its shaft and of
   * the contact's label at the arrow's tail). */
  _tipLabel([sx, sy], u) {
    if (!u) { this._label(sx + 9, sy - 9, "tip", "#fff3b0", 13, false); return; }
    const [ux, uy] = u;
    const d = 20;   // clear of the max-CF ring (13 px) and the arrow head
    const x = sx + ux * d, y = sy + uy * d;
    const align = ux < -0.3 ? "right" : "left";
    const lx = align === "right" ? x : ux > 0.3 ? x : x - 10;
    const ly = uy > 0.3 ? y + 13 : uy < -0.3 ? y : y + 5;
    this._label(lx, ly, "tip", "#fff3b0", 13, false, align);
  }

  _arrow(x0, y0, x1, y1, color, width) {
    const { ctx } = this;
    const ang = Math.atan2(y1 - y0, x1 - x0);
    const head = 6 + width * 2;
    const hx = x1 - Math.cos(ang) * head * 0.8, hy = y1 - Math.sin(ang) * head * 0.8;
    ctx.lineCap = "round";
    for (const [stroke, w] of [["rgba(0,0,0,0.8)", width + 3], [color, width]]) {
      ctx.beginPath(); ctx.moveTo(x0, y0); ctx.lineTo(hx, hy);
      ctx.strokeStyle = stroke; ctx.lineWidth = w; ctx.stroke();
    }
    ctx.beginPath();
    ctx.moveTo(x1, y1);
    ctx.lineTo(x1 - Math.cos(ang - 0.45) * head, y1 - Math.sin(ang - 0.45) * head);
    ctx.lineTo(x1 - Math.cos(ang + 0.45) * head, y1 - Math.sin(ang + 0.45) * head);
    ctx.closePath();
    ctx.fillStyle = color; ctx.fill();
    ctx.lineWidth = 1.5; ctx.strokeStyle = "rgba(0,0,0,0.8)"; ctx.stroke();
  }

  _label(x, y, text, color, size, bold, align = "left") {
    const { ctx } = this;
    ctx.font = `${bold ? 800 : 650} ${size}px system-ui, sans-serif`;
    ctx.textAlign = align; ctx.textBaseline = "alphabetic";
    const w = ctx.measureText(text).width;
    const x0 = align === "right" ? x - w - 4 : x - 4;
    ctx.fillStyle = "rgba(0, 0, 0, 0.72)";
    ctx.fillRect(x0, y - size, w + 8, size + 6);
    ctx.fillStyle = color;
    ctx.fillText(text, x, y);
  }

  /** The arrows' legend (top right): the colour scale 0 .. CF limit in N (the wall map's too),
   * magenta above the limit; the length scale (two reference arrows, length ~ sqrt of F); and
   * the frame of the arrows, the image's (x right, y down). */
  _drawLegend() {
    const { ctx, width: W } = this;
    const lim = this.limit;
    const limText = lim != null ? newtons(lim) : "?";
    const lw = 196, ox = 8, lx = W - lw - 16 - ox, ly = 10;
    const boxW = lw + 2 * ox + 4, boxH = 150;
    ctx.fillStyle = "rgba(0,0,0,0.68)"; ctx.fillRect(lx - ox, ly - 4, boxW, boxH);
    ctx.textAlign = "left"; ctx.textBaseline = "alphabetic";
    ctx.fillStyle = "#e6edf3"; ctx.font = "700 12px system-ui, sans-serif";
    ctx.fillText("contact force (N)", lx, ly + 10);
    // colour: 0 .. limit, then the over-limit swatch
    const gy = ly + 16, gw = lw - 22;
    ctx.fillStyle = scaleGradient(ctx, lx, 0, lx + gw, 0); ctx.fillRect(lx, gy, gw, 10);
    ctx.fillStyle = OVER_LIMIT; ctx.fillRect(lx + gw + 4, gy, 18, 10);
    ctx.fillStyle = "#fff"; ctx.font = "600 11px system-ui, sans-serif";
    ctx.fillText("0", lx, gy + 22);
    ctx.textAlign = "right";
    ctx.fillText(`${limText} limit`, lx + gw, gy + 22);
    ctx.fillText(">", lx + lw - 4, gy + 22);
    ctx.textAlign = "left";
    // length: reference arrows at a quarter of the limit and at the limit, one under the other
    const ay = gy + 36;
    const refs = lim != null ? [lim / 4, lim] : [];
    refs.forEach((f, i) => {
      const y = ay + i * 15, len = arrowLengthPx(f, lim);
      this._arrow(lx, y, lx + len, y, forceColor(f, lim), 3);
      ctx.textAlign = "left"; ctx.fillStyle = "#fff"; ctx.font = "600 11px system-ui, sans-serif";
      ctx.fillText(`${newtons(f)} N`, lx + len + 6, y + 4);
    });
    ctx.fillStyle = "#cfd8e3"; ctx.font = "600 11px system-ui, sans-serif";
    ctx.fillText("length ∝ √F · wall force on wire", lx, ay + 36);
    // the whisker: a sample one, then what it means and what its absence means
    const wy = ay + 52;
    this._whisker(lx + 22, wy, 1, 0, [0, 20], 5);
    ctx.fillStyle = "#cfd8e3"; ctx.font = "600 11px system-ui, sans-serif"; ctx.textAlign = "left";
    ctx.fillText("whisker: 90 % interval", lx + 30, wy + 4);
    ctx.fillText("no whisker: interval unknown", lx, wy + 18);
    ctx.fillText("image frame: x →, y ↓", lx, wy + 32);
  }

  _drawHud(frame) {
    const { ctx, width: W, height: H } = this;
    ctx.textAlign = "left"; ctx.textBaseline = "alphabetic";
    // scale bar: the largest of 1/2/5 x 10^n mm that fits in ~120 px
    const k = this.view.k;
    const target = 120 / k;
    const p = 10 ** Math.floor(Math.log10(target));
    const mm = [5, 2, 1].map((m) => m * p).find((m) => m <= target) || p;
    const px = mm * k;
    ctx.fillStyle = "rgba(0,0,0,0.6)"; ctx.fillRect(10, H - 34, px + 70, 26);
    ctx.fillStyle = "#fff"; ctx.fillRect(18, H - 20, px, 4);
    ctx.font = "600 13px system-ui, sans-serif";
    ctx.fillText(`${mm >= 1 ? mm : mm.toFixed(1)} mm`, 24 + px, H - 14);

    this._drawLegend();

    // frame status
    let status = "waiting for frames…";
    let color = "#9aa7b8";
    if (!this.connected) { status = "OFFLINE — no live stream"; color = "#ff6b6b"; }
    else if (frame) {
      status = frame.status === "ok" ? `frame ${frame.frame} · t ${frame.t_s?.toFixed(2)} s · ${frame.contacts.length} contact(s)`
        : `frame ${frame.frame}: ${frame.status.replace("_", " ")}${frame.message ? ` — ${frame.message}` : ""}`;
      color = frame.status === "ok" ? "#e6edf3" : "#ffb020";
    }
    ctx.font = "650 14px system-ui, sans-serif";
    const w = ctx.measureText(status).width;
    ctx.fillStyle = "rgba(0,0,0,0.6)"; ctx.fillRect(10, 10, w + 16, 24);
    ctx.fillStyle = color; ctx.fillText(status, 18, 27);
    if (!this.connected || !frame) {
      ctx.font = "800 28px system-ui, sans-serif"; ctx.textAlign = "center";
      ctx.fillStyle = this.connected ? "rgba(230,237,243,0.5)" : "rgba(255,107,107,0.85)";
      ctx.fillText(this.connected ? "NO FRAME YET" : "OFFLINE", W / 2, H / 2);
      ctx.textAlign = "left";
    }
  }
}
