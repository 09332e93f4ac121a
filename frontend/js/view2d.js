// Pan (drag) and zoom (wheel) of a 2-D canvas view in mm: screen = mm * k + (tx, ty), CSS px.

export class View2D {
  constructor(canvas, onChange) {
    this.canvas = canvas;
    this.onChange = onChange;
    this.k = 1; this.tx = 0; this.ty = 0;
    this.userMoved = false;   // after a pan/zoom the view no longer follows the content
    this._drag = null;
    canvas.addEventListener("pointerdown", (e) => this._down(e));
    canvas.addEventListener("pointermove", (e) => this._move(e));
    canvas.addEventListener("pointerup", (e) => this._up(e));
    canvas.addEventListener("pointercancel", (e) => this._up(e));
    canvas.addEventListener("wheel", (e) => this._wheel(e), { passive: false });
    canvas.addEventListener("dblclick", () => this.reset());
  }

  /** Fit the mm box [x0, y0, x1, y1] into a width x height CSS-px canvas (with a margin). */
  fit(box, width, height, margin = 0.03) {
    const [x0, y0, x1, y1] = box;
    const w = Math.max(x1 - x0, 1e-6), h = Math.max(y1 - y0, 1e-6);
    this.k = Math.min(width / w, height / h) * (1 - 2 * margin);
    this.tx = (width - w * this.k) / 2 - x0 * this.k;
    this.ty = (height - h * this.k) / 2 - y0 * this.k;
  }

  reset() { this.userMoved = false; this.onChange(); }

  toScreen(x, y) { return [x * this.k + this.tx, y * this.k + this.ty]; }
  toMm(sx, sy) { return [(sx - this.tx) / this.k, (sy - this.ty) / this.k]; }

  _down(e) {
    if (e.button !== 0) return;
    this.canvas.setPointerCapture(e.pointerId);
    this._drag = { id: e.pointerId, x: e.clientX, y: e.clientY };
  }
  _move(e) {
    if (!this._drag || this._drag.id !== e.pointerId) return;
    this.tx += e.clientX - this._drag.x; this.ty += e.clientY - this._drag.y;
    this._drag.x = e.clientX; this._drag.y = e.clientY;
    this.userMoved = true; this.onChange();
  }
  _up(e) { if (this._drag && this._drag.id === e.pointerId) this._drag = null; }
  _wheel(e) {
    e.preventDefault();
    const r = this.canvas.getBoundingClientRect();
    const sx = e.clientX - r.left, sy = e.clientY - r.top;
    const [mx, my] = this.toMm(sx, sy);
    const factor = Math.exp(-e.deltaY * (e.deltaMode === 1 ? 0.05 : 0.0015));
    this.k = Math.min(Math.max(this.k * factor, 0.05), 400);
    this.tx = sx - mx * this.k; this.ty = sy - my * this.k;
    this.userMoved = true; this.onChange();
  }
}

/** Keep a canvas's backing store at its CSS size times devicePixelRatio; calls onResize(w, h). */
export function autoSize(canvas, onResize) {
  const apply = () => {
    const r = canvas.getBoundingClientRect();
    const dpr = window.devicePixelRatio || 1;
    const w = Math.max(1, Math.round(r.width * dpr)), h = Math.max(1, Math.round(r.height * dpr));
    if (canvas.width !== w || canvas.height !== h) { canvas.width = w; canvas.height = h; }
    onResize(r.width, r.height, dpr);
  };
  new ResizeObserver(apply).observe(canvas);
  apply();
}

/** The bounding box [x0, y0, x1, y1] of polylines [[x, y], ...][] (null when empty). */
export function bounds(polylines) {
  let x0 = Infinity, y0 = Infinity, x1 = -Infinity, y1 = -Infinity;
  for (const line of polylines) for (const [x, y] of line) {
    if (x < x0) x0 = x; if (x > x1) x1 = x; if (y < y0) y0 = y; if (y > y1) y1 = y;
  }
  return Number.isFinite(x0) ? [x0, y0, x1, y1] : null;
}
