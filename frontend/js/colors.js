// The force colour scale: blue (0) -> cyan -> green -> yellow -> orange -> red (at the CF limit);
// above the limit magenta. Every colour stays visible on the dark background. The live view's
// arrows and the wall map colour contact forces on the same scale (forceColor): one contact
// has one colour in both.

const STOPS = [
  [0.0, [43, 131, 186]],
  [0.25, [0, 196, 214]],
  [0.5, [120, 222, 120]],
  [0.7, [255, 230, 70]],
  [0.85, [253, 150, 60]],
  [1.0, [235, 30, 30]],
];
export const OVER_LIMIT = "rgb(255, 40, 220)";

/** The colour of a fraction t in [0, 1] of the scale (t > 1: the over-limit colour). */
export function scaleColor(t) {
  if (!Number.isFinite(t) || t < 0) t = 0;
  if (t > 1) return OVER_LIMIT;
  for (let i = 1; i < STOPS.length; i++) {
    const [t1, c1] = STOPS[i];
    if (t <= t1) {
      const [t0, c0] = STOPS[i - 1];
      const u = (t - t0) / (t1 - t0);
      const c = c0.map((v, k) => Math.round(v + (c1[k] - v) * u));
      return `rgb(${c[0]}, ${c[1]}, ${c[2]})`;
    }
  }
  return `rgb(${STOPS[STOPS.length - 1][1].join(", ")})`;
}

/** Fill a vertical (bottom = 0) or horizontal gradient of the scale into a canvas rectangle. */
export function scaleGradient(ctx, x0, y0, x1, y1) {
  const g = ctx.createLinearGradient(x0, y0, x1, y1);
  for (const [t, c] of STOPS) g.addColorStop(t, `rgb(${c.join(", ")})`);
  return g;
}

/** The one colour scale of contact force, shared by the live view's arrows and the wall map:
 * 0 N (blue) to the CF limit (red), above the limit magenta. `limitN` null (before the hello):
 * `fallbackN` spans the scale instead. */
export function forceScaleMax(limitN, fallbackN = 1) {
  return limitN != null && limitN > 0 ? limitN : fallbackN > 0 ? fallbackN : 1;
}

/** The colour of a contact force (N) on the shared scale (0 .. forceScaleMax). */
export function forceColor(fN, limitN, fallbackN) {
  return scaleColor((fN ?? 0) / forceScaleMax(limitN, fallbackN));
}

/** Distinct series colours for the per-contact CF tracks. */
export const PALETTE = ["#58d1eb", "#ffb020", "#b58cff", "#3fdc7e", "#ff7eb6", "#f4f47a",
  "#7aa7ff", "#ff8a4c", "#9ef0c9", "#e0a0ff", "#c0e060", "#ffa0a0"];
