// The one module that owns the websocket /ws/live: connect, heartbeat, reconnect with backoff,
// dispatch by message type. Components subscribe with on(type, fn) and read `status`.
// Every message gets `_arrived` = performance.now() at receipt (for frame-to-paint times);
// `clock` tells the age of a message's captured_unix_s on the service's clock.

import { ServerClock } from "./clock.js";

const BACKOFF_MS = [500, 1000, 2000, 4000, 8000, 10000];
const SILENCE_MS = 4000;      // no message for this long while open: the link is dead
const PING_MS = 10000;        // keep-alive text (the service reads and ignores it)

export class LiveSocket {
  constructor(token) {
    this.token = token;
    this.handlers = new Map();
    this.statusHandlers = [];
    this.ws = null;
    this.attempt = 0;
    this.retryTimer = null;
    this.stopped = false;
    this.lastMessageAt = 0;
    this.clock = new ServerClock();
    this.status = {
      connected: false,        // hello received on the current socket
      state: "connecting",     // connecting | open | down
      since: new Date(),       // when the current state began
      reason: "",
      retryAt: null,           // Date of the next attempt while down
      attempt: 0,
    };
    this.watchdog = setInterval(() => this._checkSilence(), 1000);
    this.pinger = setInterval(() => this._ping(), PING_MS);
  }

  /** Call fn(message) for every message of `type` ("*" for all). */
  on(type, fn) {
    if (!this.handlers.has(type)) this.handlers.set(type, []);
    this.handlers.get(type).push(fn);
  }

  /** Call fn(status) whenever the connection state changes. */
  onStatus(fn) { this.statusHandlers.push(fn); }

  /** Called with the close reason when the service refuses the token (code 1008). */
  set onAuthFailed(fn) { this._onAuthFailed = fn; }

  connect() {
    if (this.stopped) return;
    clearTimeout(this.retryTimer);
    const scheme = window.location.protocol === "https:" ? "wss" : "ws";
    const url = `${scheme}://${window.location.host}/ws/live?token=${encodeURIComponent(this.token)}`;
    let ws;
    try {
      ws = new WebSocket(url);
    } catch (exc) {
      this._down(`cannot open the websocket: ${exc.message}`);
      return;
    }
    this.ws = ws;
    this.lastMessageAt = performance.now();
    ws.onmessage = (event) => this._message(ws, event);
    ws.onclose = (event) => this._closed(ws, event);
    ws.onerror = () => { /* onclose follows with the code */ };
  }

  close() {
    this.stopped = true;
    clearTimeout(this.retryTimer);
    clearInterval(this.watchdog);
    clearInterval(this.pinger);
    if (this.ws) this.ws.close(1000, "signed out");
  }

  _message(ws, event) {
    if (ws !== this.ws) return;
    const arrived = performance.now();
    this.lastMessageAt = arrived;
    let message;
    try {
      message = JSON.parse(event.data);
    } catch {
      console.warn("lumenforce: a websocket message that is not JSON was ignored");
      return;
    }
    message._arrived = arrived;
    if (message.type === "hello") {
      this.clock.reset();
      this.clock.observe(message.server_unix_s);
    }
    this.clock.observe(message.captured_unix_s);
    if (message.type === "hello") {
      this.attempt = 0;
      this._set({ connected: true, state: "open", since: new Date(), reason: "", retryAt: null, attempt: 0 });
    }
    this._dispatch(message.type, message);
    this._dispatch("*", message);
  }

  _dispatch(type, message) {
    const list = this.handlers.get(type);
    if (!list) return;
    for (const fn of list) {
      try { fn(message); } catch (exc) { console.error(`lumenforce: ${type} handler failed`, exc); }
    }
  }

  _closed(ws, event) {
    if (ws !== this.ws) return;
    this.ws = null;
    if (event.code === 1008) {
      this._set({ connected: false, state: "down", since: new Date(), reason: "the service refused the token", retryAt: null });
      if (this._onAuthFailed) this._onAuthFailed(event.reason || "unknown token");
      return;
    }
    const why = event.code === 1000 ? "closed by the service" : `connection lost (code ${event.code}${event.reason ? `: ${event.reason}` : ""})`;
    this._down(why);
  }

  _down(reason) {
    if (this.stopped) return;
    const delay = BACKOFF_MS[Math.min(this.attempt, BACKOFF_MS.length - 1)] * (0.8 + 0.4 * Math.random());
    this.attempt += 1;
    const since = this.status.state === "down" ? this.status.since : new Date();
    this._set({ connected: false, state: "down", since, reason, retryAt: new Date(Date.now() + delay), attempt: this.attempt });
    this.retryTimer = setTimeout(() => this.connect(), delay);
  }

  _checkSilence() {
    if (!this.ws || this.ws.readyState !== WebSocket.OPEN) return;
    if (performance.now() - this.lastMessageAt > SILENCE_MS) {
      const ws = this.ws;
      this.ws = null;
      try { ws.close(4000, "silent"); } catch { /* already closing */ }
      this._down(`no data from the service for ${SILENCE_MS / 1000} s`);
    }
  }

  _ping() {
    if (this.ws && this.ws.readyState === WebSocket.OPEN) {
      try { this.ws.send('{"type":"ping"}'); } catch { /* the close handler reconnects */ }
    }
  }

  _set(patch) {
    Object.assign(this.status, patch);
    for (const fn of this.statusHandlers) {
      try { fn(this.status); } catch (exc) { console.error("lumenforce: status handler failed", exc); }
    }
  }
}
