// Number and time formatting shared by the components (units always shown by the caller).

/** A force in N with enough digits for the sub-newton forces of a guidewire (null: "—"). */
export function newtons(value) {
  if (value == null || !Number.isFinite(value)) return "—";
  const a = Math.abs(value);
  if (a >= 10) return value.toFixed(1);
  if (a >= 1) return value.toFixed(2);
  if (a >= 0.01) return value.toFixed(3);
  return value.toFixed(4);
}

/** The maximal-CF readout of a frame: "—" without a frame or a force (a frame that is not ok),
 * "no contact" for an ok frame without contacts (not a measured 0 N), else the force in N. */
export function maxCfText(frame) {
  if (!frame) return "—";
  if (frame.status === "ok" && !(frame.contacts && frame.contacts.length)) return "no contact";
  return newtons(frame.max_f_N ?? (frame.status === "ok" ? 0 : null));
}

/** The 90 % interval of the maximal CF beside its readout: "(90 %: 0.100–0.150 N)"; "interval
 * unknown" for a force whose interval is null (or a frame recorded before the intervals);
 * "" where the readout shows no force ("—", "no contact"). */
export function maxCfIntervalText(frame) {
  if (!frame || frame.max_f_N == null) return "";
  if (frame.status === "ok" && !(frame.contacts && frame.contacts.length)) return "";
  const lo = frame.max_f_lo_N, hi = frame.max_f_hi_N;
  if (!Number.isFinite(lo) || !Number.isFinite(hi)) return "interval unknown";
  return `(90 %: ${newtons(Math.min(lo, hi))}–${newtons(Math.max(lo, hi))} N)`;
}

/** A stress in MPa with two significant digits below 10 MPa (0.23, 4.6) and whole MPa above
 * (12, 480), so a small stress does not round to "0" (null: "—"). */
export function megapascals(value) {
  if (value == null || !Number.isFinite(value)) return "—";
  const a = Math.abs(value);
  if (a === 0) return "0";
  if (a >= 10) return value.toFixed(0);
  if (a < 1e-4) return value.toExponential(1);
  return value.toFixed(Math.min(4, Math.max(1, 1 - Math.floor(Math.log10(a)))));
}

/** A number with `digits` decimals, "—" for null/NaN. */
export function fixed(value, digits = 1) {
  if (value == null || !Number.isFinite(value)) return "—";
  return value.toFixed(digits);
}

/** A wall-clock time (HH:MM:SS) of a unix time in seconds or a Date. */
export function clock(when) {
  const d = when instanceof Date ? when : new Date(when * 1000);
  return d.toLocaleTimeString([], { hour: "2-digit", minute: "2-digit", second: "2-digit", hour12: false });
}

/** "for 4 s", "for 3 min 12 s" since a Date or unix seconds. */
export function elapsed(since) {
  const t0 = since instanceof Date ? since.getTime() : since * 1000;
  let s = Math.max(0, Math.round((Date.now() - t0) / 1000));
  if (s < 60) return `${s} s`;
  const m = Math.floor(s / 60); s %= 60;
  if (m < 60) return `${m} min ${s} s`;
  return `${Math.floor(m / 60)} h ${m % 60} min`;
}

/** An ISO time from the API as a short local date+time. */
export function isoShort(iso) {
  if (!iso) return "—";
  const d = new Date(iso);
  if (Number.isNaN(d.getTime())) return iso;
  return d.toLocaleString([], { month: "short", day: "2-digit", hour: "2-digit", minute: "2-digit", hour12: false });
}

/** Set an element's text only when it changed (avoids layout work at 30 FPS). */
export function setText(el, text) {
  if (el && el.textContent !== text) el.textContent = text;
}
