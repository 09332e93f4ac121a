// The jog pad (operator only; disabled for the other roles): press-and-hold buttons (pointer
// events with pointer capture), the arrow keys while held, a gamepad's axes and d-pad (Gamepad
// API, with a deadzone), velocity sliders. While anything is held the jog is renewed every
// 100 ms (POST /api/robot/jog; the service's deadman lapses 300 ms after the last one); on
// release, window blur, a hidden page or a dropped websocket a stop is sent at once.

const RENEW_MS = 100;
const DEADZONE = 0.15;
const KEYS = { ArrowUp: "insert", ArrowDown: "retract", ArrowLeft: "ccw", ArrowRight: "cw" };
const TEXT_INPUTS = new Set(["text", "password", "search", "email", "number", "url", "tel"]);

function axisValue(a) {
  if (!Number.isFinite(a) || Math.abs(a) < DEADZONE) return 0;
  return Math.sign(a) * (Math.abs(a) - DEADZONE) / (1 - DEADZONE);
}

function typingIn(target) {
  if (!target || !target.tagName) return false;
  const tag = target.tagName;
  if (tag === "TEXTAREA" || tag === "SELECT" || target.isContentEditable) return true;
  return tag === "INPUT" && TEXT_INPUTS.has((target.type || "text").toLowerCase());
}

export class JogPad {
  constructor(api, { panel, buttons, speedIns, speedRot, speedInsOut, speedRotOut, cmdEl, noteEl, gamepadEl, errorEl }) {
    this.api = api;
    this.panel = panel;
    this.buttons = buttons;             // {insert, retract, cw, ccw}: elements
    this.speedIns = speedIns; this.speedRot = speedRot;
    this.speedInsOut = speedInsOut; this.speedRotOut = speedRotOut;
    this.cmdEl = cmdEl; this.noteEl = noteEl; this.gamepadEl = gamepadEl; this.errorEl = errorEl;
    this.held = new Set();              // "btn:insert", "key:cw", ...
    this.pad = { ins: 0, rot: 0 };      // gamepad command in [-1, 1]
    this.padLatched = false;            // after blur: the stick must come back to neutral
    this.enabled = false;
    this.connected = false;
    this.role = null;
    this.inFlight = false;
    this.lastSent = { ins: 0, rot: 0 };
    this.errorTimer = null;

    for (const [dir, el] of Object.entries(buttons)) this._bindButton(dir, el);
    window.addEventListener("keydown", (e) => this._key(e, true));
    window.addEventListener("keyup", (e) => this._key(e, false));
    window.addEventListener("blur", () => this.releaseAll("the window lost focus"));
    document.addEventListener("visibilitychange", () => { if (document.hidden) this.releaseAll("the page was hidden"); });
    window.addEventListener("pagehide", () => this.releaseAll("the page was closed"));
    window.addEventListener("gamepadconnected", () => this._gamepadText());
    window.addEventListener("gamepaddisconnected", () => { this.pad = { ins: 0, rot: 0 }; this._gamepadText(); this._changed(); });
    for (const [input, out, fmt] of [[speedIns, speedInsOut, (v) => `${v.toFixed(1)} mm/s`], [speedRot, speedRotOut, (v) => `${v.toFixed(0)} °/s`]]) {
      const show = () => { out.textContent = fmt(Number(input.value)); this._showCommand(); };
      input.addEventListener("input", show);
      show();
    }
    setInterval(() => this._tick(), RENEW_MS);
    this._apply();
  }

  setRole(role) { this.role = role; this._apply(); }

  /** The robot's latched e-stop (robot messages): the pad is disabled until the reset. */
  setEstop(latched) {
    if (Boolean(latched) === Boolean(this.estop)) return;
    this.estop = Boolean(latched);
    this._apply();
  }

  setConnected(connected) {
    this.connected = connected;
    if (!connected) this.releaseAll("the live connection dropped");
    this._apply();
  }

  _apply() {
    const operator = this.role === "operator";
    this.enabled = operator && this.connected && !this.estop;
    for (const el of Object.values(this.buttons)) el.disabled = !this.enabled;
    this.speedIns.disabled = !operator; this.speedRot.disabled = !operator;
    this.panel.classList.toggle("disabled", !this.enabled);
    let note = "hold to move";
    if (this.role && !operator) note = `view only: the ${this.role} role cannot jog`;
    else if (!this.role) note = "signing in…";
    else if (!this.connected) note = "disabled while the live stream is down";
    else if (this.estop) note = "e-stop latched: press Reset e-stop to jog again";
    if (this.noteEl.textContent !== note) this.noteEl.textContent = note;
    if (!this.enabled) this.releaseAll();
  }

  _bindButton(dir, el) {
    const release = (e) => {
      if (!this.held.has(`btn:${dir}`)) return;
      if (e && el.hasPointerCapture && e.pointerId != null && el.hasPointerCapture(e.pointerId)) el.releasePointerCapture(e.pointerId);
      this.held.delete(`btn:${dir}`);
      this._changed();
    };
    el.addEventListener("pointerdown", (e) => {
      if (!this.enabled || e.button !== 0) return;
      e.preventDefault();
      el.setPointerCapture(e.pointerId);
      this.held.add(`btn:${dir}`);
      this._changed();
    });
    el.addEventListener("pointerup", release);
    el.addEventListener("pointercancel", release);
    el.addEventListener("lostpointercapture", release);
    el.addEventListener("contextmenu", (e) => e.preventDefault());
  }

  _key(e, down) {
    const dir = KEYS[e.key];
    if (!dir) return;
    if (down && typingIn(e.target)) return;
    if (!down) {
      if (this.held.delete(`key:${dir}`)) { e.preventDefault(); this._changed(); }
      return;
    }
    e.preventDefault();   // no page scroll, no slider change
    if (!this.enabled || e.repeat || e.altKey || e.ctrlKey || e.metaKey) return;
    this.held.add(`key:${dir}`);
    this._changed();
  }

  /** Stop every jog at once (release, blur, hidden page, lost connection, e-stop). */
  releaseAll(why = "") {
    const wasMoving = this.held.size > 0 || this.pad.ins !== 0 || this.pad.rot !== 0
      || this.lastSent.ins !== 0 || this.lastSent.rot !== 0;
    this.held.clear();
    if (this.pad.ins || this.pad.rot) this.padLatched = true;
    this.pad = { ins: 0, rot: 0 };
    if (wasMoving) {
      this._sendStop();
      if (why) console.info(`lumenforce: jog released (${why})`);
    }
    this._showCommand();
  }

  /** The velocities wanted now: {ins mm/s, rot deg/s}. */
  command() {
    const has = (dir) => this.held.has(`btn:${dir}`) || this.held.has(`key:${dir}`);
    const vIns = Number(this.speedIns.value), vRot = Number(this.speedRot.value);
    let ins = (has("insert") ? 1 : 0) - (has("retract") ? 1 : 0);
    let rot = (has("cw") ? 1 : 0) - (has("ccw") ? 1 : 0);
    if (!ins) ins = this.pad.ins;
    if (!rot) rot = this.pad.rot;
    return { ins: Math.max(-1, Math.min(1, ins)) * vIns, rot: Math.max(-1, Math.min(1, rot)) * vRot };
  }

  _pollGamepad() {
    const pads = navigator.getGamepads ? [...navigator.getGamepads()].filter(Boolean) : [];
    if (!pads.length) { this.pad = { ins: 0, rot: 0 }; return; }
    const g = pads[0];
    const pressed = (i) => Boolean(g.buttons[i] && g.buttons[i].pressed);
    let ins = -axisValue(g.axes[1] ?? 0);                    // stick up = insert
    let rot = axisValue(g.axes[0] ?? 0) || axisValue(g.axes[2] ?? 0);  // right = CW
    if (pressed(12)) ins = 1; if (pressed(13)) ins = -1;   // d-pad (standard mapping)
    if (pressed(15)) rot = 1; if (pressed(14)) rot = -1;
    if (this.padLatched) {
      if (ins === 0 && rot === 0) this.padLatched = false;
      ins = 0; rot = 0;
    }
    if (!this.enabled) { ins = 0; rot = 0; }
    const changed = ins !== this.pad.ins || rot !== this.pad.rot;
    this.pad = { ins, rot };
    if (changed) this._changed(false);
  }

  _gamepadText() {
    const pads = navigator.getGamepads ? [...navigator.getGamepads()].filter(Boolean) : [];
    this.gamepadEl.textContent = `Keys: ↑ insert · ↓ retract · ← CCW · → CW (while held). `
      + (pads.length ? `Gamepad: ${pads[0].id.slice(0, 40)} (left stick / d-pad).` : "No gamepad.");
  }

  _changed(poll = true) {
    if (poll) this._pollGamepad();
    this._showCommand();
    this._pump();
  }

  _tick() {
    this._pollGamepad();
    this._pump();
  }

  _showCommand() {
    const { ins, rot } = this.command();
    const text = `${ins >= 0 ? "" : "−"}${Math.abs(ins).toFixed(1)} mm/s\n${rot >= 0 ? "" : "−"}${Math.abs(rot).toFixed(0)} °/s`;
    if (this.cmdEl.innerText !== text) this.cmdEl.innerText = text;
    for (const [dir, el] of Object.entries(this.buttons)) {
      const on = this.held.has(`btn:${dir}`) || this.held.has(`key:${dir}`);
      el.classList.toggle("held", on);
    }
  }

  /** Send the wanted jog (renewed at each tick while non-zero); never two at once. */
  _pump() {
    const want = this.enabled ? this.command() : { ins: 0, rot: 0 };
    const moving = want.ins !== 0 || want.rot !== 0;
    if (!moving) {   // a stop goes out at once, even with a jog in flight
      if (this.lastSent.ins !== 0 || this.lastSent.rot !== 0) this._sendStop();
      return;
    }
    if (this.inFlight) return;
    this.inFlight = true;
    this.lastSent = want;
    this.api.post("/api/robot/jog", { insertion_mm_s: want.ins, rotation_deg_s: want.rot }, { timeoutMs: 1000 })
      .then((r) => {
        if (r && r.reason) this._error(`jog limited: ${r.reason}`);
        else this._error("");
      })
      .catch((exc) => this._error(`jog refused: ${exc.message}`))
      .finally(() => {
        this.inFlight = false;
        const now = this.enabled ? this.command() : { ins: 0, rot: 0 };
        // released while it was in flight: the stop may have overtaken it, so stop again
        if (now.ins === 0 && now.rot === 0) this._sendStop();
      });
  }

  _sendStop() {
    this.lastSent = { ins: 0, rot: 0 };
    this.api.post("/api/robot/stop", undefined, { timeoutMs: 2000, keepalive: true })
      .catch((exc) => this._error(`stop failed: ${exc.message}`));
  }

  _error(text) {
    if (!text) { if (!this.errorTimer) this.errorEl.hidden = true; return; }
    this.errorEl.textContent = text;
    this.errorEl.hidden = false;
    clearTimeout(this.errorTimer);
    this.errorTimer = setTimeout(() => { this.errorTimer = null; this.errorEl.hidden = true; }, 3000);
  }
}
