// Alarms: a CF over the limit turns the `alarm` element on (red, flashing, saying which contact,
// how much and since when) and beeps through WebAudio (mutable); a CF that only may exceed it
// (the upper bound of a contact's 90 % interval is over the limit: the cf_limit alarm's
// "amber" level) turns it on amber, steady and silent; a lost connection or a device fault
// shows the connection banner, saying what and since when.

import { clock, elapsed, newtons } from "./format.js";

const FRAME_FRESH_MS = 1500;   // a frame older than this no longer proves an over-limit force
const STALE_AFTER_S = 1.0;     // shown data older than this is alarmed as not live

class Beeper {
  constructor() {
    this.ctx = null;
    this.muted = false;
    this.timer = null;
    // browsers allow audio only after a user gesture: create the context on the first one
    const unlock = () => {
      if (!this.ctx) {
        const AC = window.AudioContext || window.webkitAudioContext;
        if (AC) this.ctx = new AC();
      }
      if (this.ctx && this.ctx.state === "suspended") this.ctx.resume().catch(() => {});
    };
    for (const type of ["pointerdown", "keydown"]) window.addEventListener(type, unlock, { capture: true });
  }

  /** Beep while `on` (two short tones every 0.7 s). */
  set(on) {
    if (on && !this.timer) {
      this._beep();
      this.timer = setInterval(() => this._beep(), 700);
    } else if (!on && this.timer) {
      clearInterval(this.timer);
      this.timer = null;
    }
  }

  _beep() {
    if (this.muted || !this.ctx || this.ctx.state !== "running") return;
    const t0 = this.ctx.currentTime;
    for (const [dt, hz] of [[0, 880], [0.18, 1175]]) {
      const osc = this.ctx.createOscillator();
      const gain = this.ctx.createGain();
      osc.type = "square";
      osc.frequency.value = hz;
      gain.gain.setValueAtTime(0.0001, t0 + dt);
      gain.gain.exponentialRampToValueAtTime(0.25, t0 + dt + 0.01);
      gain.gain.exponentialRampToValueAtTime(0.0001, t0 + dt + 0.14);
      osc.connect(gain).connect(this.ctx.destination);
      osc.start(t0 + dt);
      osc.stop(t0 + dt + 0.15);
    }
  }
}

export class Alarms {
  constructor({ alarmEl, bannerEl, muteBtn, readoutEl }) {
    this.alarmEl = alarmEl;
    this.bannerEl = bannerEl;
    this.muteBtn = muteBtn;
    this.readoutEl = readoutEl;
    this.beeper = new Beeper();
    this.alarms = new Map();   // "kind:device" -> {kind, device, active, message, since_unix_s}
    this.frame = null;
    this.limit = null;
    this.conn = null;          // LiveSocket status
    this.loopDown = null;      // message when the service's loop reports not running
    this.cfSince = null;
    this.cfLevel = null;       // "red" | "amber" while the CF alarm element is on
    this.dirty = true;
    muteBtn.addEventListener("click", () => this.setMuted(!this.beeper.muted));
    try { this.setMuted(localStorage.getItem("lumenforce.muted") === "1"); } catch { this.setMuted(false); }
    setInterval(() => { this.dirty = true; }, 250);   // the "since" times and the data's age
  }

  setMuted(muted) {
    this.beeper.muted = muted;
    this.muteBtn.setAttribute("aria-pressed", String(muted));
    this.muteBtn.textContent = muted ? "Sound: muted" : "Sound: on";
    try { localStorage.setItem("lumenforce.muted", muted ? "1" : "0"); } catch { /* not kept */ }
  }

  setLimit(limit) { this.limit = limit; this.dirty = true; }
  /** ageFn() -> the shown frame's age (s) on the service's clock, or null. */
  setAge(ageFn) { this.ageFn = ageFn; }
  setFrame(frame) { this.frame = frame; this.dirty = true; }
  setConnection(status) { this.conn = status; this.dirty = true; }

  /** An alarm message, or an alarm of GET /api/health's list. */
  setAlarm(a) {
    const key = `${a.kind}:${a.device || ""}`;
    this.alarms.set(key, { ...a });
    this.dirty = true;
  }

  setHealth(health) {
    const running = health && health.loop ? health.loop.running !== false : true;
    this.loopDown = running ? null : `the analysis loop is not running${health.loop.last_error ? `: ${health.loop.last_error}` : ""}`;
    if (health && Array.isArray(health.alarms)) for (const a of health.alarms) this.setAlarm(a);
    this.dirty = true;
  }

  /** The contact of the fresh frame whose 90 % upper bound passes the limit the most, or null. */
  _mayExceed(f) {
    if (this.limit == null) return null;
    return (f.contacts || []).reduce((a, c) => (c.f_hi_N != null && c.f_hi_N > this.limit && (!a || c.f_hi_N > a.f_hi_N) ? c : a), null);
  }

  /** The CF alarm now: null, or {level: "red" (over the limit) | "amber" (may exceed it), text}. */
  _cf() {
    const f = this.frame;
    const connected = this.conn && this.conn.connected;
    const fresh = f && connected && performance.now() - f._arrived < FRAME_FRESH_MS;
    const msg = this.alarms.get("cf_limit:");
    const active = msg && msg.active && connected;
    const amberAlarm = active && msg.level === "amber";
    const red = (fresh && f.over_limit) || (active && !amberAlarm);
    const upper = fresh && !f.over_limit ? this._mayExceed(f) : null;
    const level = red ? "red" : upper || amberAlarm ? "amber" : null;
    if (!level) { this.cfSince = null; this.cfLevel = null; return null; }
    if (!this.cfSince || this.cfLevel !== level) {
      const sameLevel = active && (msg.level || "red") === level;
      this.cfSince = sameLevel && msg.since_unix_s ? new Date(msg.since_unix_s * 1000) : new Date();
      this.cfLevel = level;
    }
    let what = active && (msg.level || "red") === level ? msg.message : "";
    if (level === "red" && fresh && f.max_f_N != null) {
      const top = (f.contacts || []).reduce((a, c) => (c.f_N != null && (!a || c.f_N > a.f_N) ? c : a), null);
      what = `CONTACT FORCE ${newtons(f.max_f_N)} N OVER THE ${newtons(this.limit)} N LIMIT${top ? ` at contact #${top.id}` : ""}`;
    } else if (level === "amber" && upper) {
      what = `CF MAY EXCEED THE ${newtons(this.limit)} N LIMIT: ${newtons(upper.f_N)} N, UP TO ${newtons(upper.f_hi_N)} N (90 %) at contact #${upper.id}`;
    }
    const fallback = level === "red" ? "CONTACT FORCE OVER THE LIMIT" : "CONTACT FORCE MAY EXCEED THE LIMIT";
    return { level, text: `⚠ ${what || fallback} — since ${clock(this.cfSince)}` };
  }

  render() {
    if (!this.dirty) return;
    this.dirty = false;
    const alarm = this._cf();
    const cf = alarm ? alarm.text : null;
    this.alarmEl.hidden = !cf;
    if (cf && this.alarmEl.textContent !== cf) this.alarmEl.textContent = cf;
    if (!cf && this.alarmEl.textContent) this.alarmEl.textContent = "";
    this.alarmEl.classList.toggle("amber", Boolean(alarm && alarm.level === "amber"));
    const red = Boolean(alarm && alarm.level === "red");
    this.readoutEl.classList.toggle("over", red);
    this.beeper.set(red);   // the amber level is shown, not sounded

    const lines = [];
    let down = false;
    const c = this.conn;
    if (c && !c.connected) {
      down = true;
      const retry = c.retryAt ? ` · retrying ${Math.max(0, Math.round((c.retryAt - Date.now()) / 1000))} s (attempt ${c.attempt})` : "";
      const what = c.state === "connecting" && !c.reason ? "Connecting to the live stream…" : `Live stream DOWN: ${c.reason || "no connection"}`;
      lines.push(`${what} — since ${clock(c.since)} (${elapsed(c.since)})${retry}. Jogging from this page is stopped; the data shown is stale.`);
    }
    for (const a of this.alarms.values()) {
      if (!a.active || a.kind === "cf_limit") continue;
      const since = a.since_unix_s ? ` — since ${clock(a.since_unix_s)} (${elapsed(a.since_unix_s)})` : "";
      const who = a.device ? `${a.device}: ` : "";
      lines.push(`${a.kind === "device" ? "Device fault" : "Alarm"} — ${who}${a.message}${since}`);
    }
    if (this.loopDown) lines.push(`Service: ${this.loopDown}`);
    const age = this.ageFn ? this.ageFn() : null;
    if (c && c.connected && this.frame && (age == null || age > STALE_AFTER_S)) {
      down = true;
      lines.push(`NOT LIVE: the forces shown are ${age == null ? "of unknown age" : `${age.toFixed(1)} s old`} (the stream is delayed or the analysis has stalled).`);
    }
    this.bannerEl.hidden = lines.length === 0;
    this.bannerEl.classList.toggle("down", down);
    const html = lines.map((l) => `<div class="line">${escapeHtml(l)}</div>`).join("");
    if (this._bannerHtml !== html) { this._bannerHtml = html; this.bannerEl.innerHTML = html; }
  }
}

function escapeHtml(text) {
  return text.replace(/[&<>"']/g, (ch) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;" }[ch]));
}
