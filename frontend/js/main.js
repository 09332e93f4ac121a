// The dashboard's entry point: sign in, open the live socket, hand each message type to its
// component, and draw everything on requestAnimationFrame (newest state wins; nothing queues).

import { Alarms } from "./alarms.js";
import { Api } from "./api.js";
import { Charts } from "./charts.js";
import { fixed, maxCfIntervalText, maxCfText, megapascals, newtons, setText } from "./format.js";
import { JogPad } from "./jogpad.js";
import { LiveView } from "./liveview.js";
import { RobotPanel } from "./robot.js";
import { SetupPanel } from "./setup.js";
import { askForToken, checkToken, forgetToken, storeToken, storedToken, takeTokenFromUrl } from "./session.js";
import { LiveSocket } from "./socket.js";
import { recordPaint, stats } from "./stats.js";
import { Trials } from "./trials.js";
import { WallMap } from "./wallmap.js";

const $ = (id) => document.getElementById(id);

function toaster() {
  const box = $("toast");
  let timer = null;
  return (text, bad = false) => {
    box.textContent = text;
    box.classList.toggle("bad", bad);
    box.hidden = false;
    clearTimeout(timer);
    timer = setTimeout(() => { box.hidden = true; }, bad ? 6000 : 3500);
  };
}

/** How many of the camera's frames are analysed (health.loop), and what limits it when the
 * analysis falls behind: the newest frame is always the one shown. */
function showThroughput(el, loop) {
  if (!loop || loop.loop_fps == null || loop.camera_fps == null) { el.hidden = true; return; }
  const rate = `analysing ${fixed(loop.loop_fps, 1)} of ${fixed(loop.camera_fps, 0)} FPS`;
  const behind = loop.keeping_up === false;
  let text = rate;
  if (behind) {
    const why = loop.limited_by === "analysis"
      ? `the analysis (${fixed(loop.analyze_p50_ms, 0)} ms a frame)` : "the loop (publishing, recording)";
    text = `Behind the camera: ${rate}, limited by ${why}; the newest frame is shown`;
  }
  el.textContent = text;
  el.title = text;  // the line is cut to one line on narrow screens
  el.classList.toggle("behind", behind);
  el.hidden = false;
}

const STALE_S = 1.0;   // data older than this is not live: greyed and alarmed

/** When the F/T bias was taken and how large it is, with the raw magnitude beside. */
function tareText(ft) {
  if (ft.tared_unix_s == null) return `not tared (raw ${newtons(ft.raw_f_N)} N)`;
  const at = new Date(ft.tared_unix_s * 1000).toLocaleTimeString([], { hour12: false });
  return `at ${at}, bias ${newtons(ft.bias_f_N)} N (raw ${newtons(ft.raw_f_N)} N)`;
}

/** The big maximal-CF readout and its key values, with the age of the frame they come from. */
class Readout {
  constructor(clock) {
    this.clock = clock; this.frame = null; this.ft = null; this.limit = null; this.dirty = true;
    this.stale = false;
  }
  /** The newest frame's age (s) on the service's clock, or null; marks the page stale. */
  age() {
    const f = this.frame;
    return f ? this.clock.ageS(f.captured_unix_s) : null;
  }
  render() {
    const age = this.age();
    const stale = age == null || age > STALE_S;
    setText($("frame-age"), age == null ? "—" : `${fixed(age * 1000, 0)} ms`);
    stats.lastFrameAgeMs = age == null ? null : age * 1000;
    if (stale !== this.stale) {
      this.stale = stale;
      document.body.classList.toggle("stale", stale && this.frame != null);
    }
    if (!this.dirty) return;
    this.dirty = false;
    const f = this.frame;
    // an ok frame without contacts says so: "0.0000 N" in large type read as a measured zero
    const cfText = maxCfText(f);
    const noContact = cfText === "no contact";
    setText($("max-cf-value"), cfText);
    $("max-cf").classList.toggle("no-contact", noContact);
    // how sure: the 90 % interval beside it ("interval unknown" when null, nothing without a force)
    const interval = maxCfIntervalText(f);
    setText($("max-cf-interval"), interval);
    $("max-cf-interval").classList.toggle("unknown", interval === "interval unknown");
    setText($("cf-limit"), this.limit != null ? `${newtons(this.limit)} N` : "—");
    setText($("n-contacts"), f ? (f.status === "ok" ? String(f.contacts.length) : f.status.replace("_", " ")) : "—");
    setText($("ft-f"), this.ft ? `${newtons(this.ft.f_N)} N` : "—");
    setText($("ft-tare-info"), this.ft ? tareText(this.ft) : "—");
    const sum = f && f.sum_fx_N != null ? Math.hypot(f.sum_fx_N, f.sum_fy_N) : null;
    setText($("sum-f"), sum != null ? `${newtons(sum)} N` : "—");
    setText($("max-stress"), f && f.max_stress_MPa != null ? `${megapascals(f.max_stress_MPa)} MPa` : "—");
    setText($("latency"), f && f.latency_ms != null ? `${fixed(f.latency_ms, 0)} ms` : "—");
    // the bar spans 0 .. 1.25 x limit; the white mark is the limit
    const frac = f && this.limit ? Math.min(1, (f.max_f_N || 0) / (1.25 * this.limit)) : 0;
    $("max-cf-bar").style.width = `${(frac * 100).toFixed(1)}%`;
  }
}

async function signIn() {
  let token = takeTokenFromUrl() || storedToken();
  // a sign-out leaves its reason in the hash
  const why = window.location.hash.length > 1 ? decodeURIComponent(window.location.hash.slice(1)) : "";
  if (why) window.history.replaceState(window.history.state, "", window.location.pathname + window.location.search);
  if (token) {
    const verdict = await checkToken(token);
    if (verdict === "unauthorized") token = await askForToken("That token is not valid for this service; sign in again.");
  } else {
    token = await askForToken(why);
  }
  storeToken(token);
  return token;
}

/** Keep --sticky-h at the height of the sticky top bar (with its banner and alarm lines), so
 * the first row of the grid (live view, readout, robot, jog) fills the rest of the window. */
function trackStickyHeight() {
  const sticky = document.querySelector(".sticky");
  const apply = () => document.documentElement.style.setProperty(
    "--sticky-h", `${Math.ceil(sticky.getBoundingClientRect().height)}px`);
  new ResizeObserver(apply).observe(sticky);
  apply();
}

function start(token) {
  $("signin").hidden = true;
  $("app").hidden = false;
  trackStickyHeight();
  const toast = toaster();
  let socket = null;
  let jog = null;
  const signOut = (message = "") => {
    if (socket) socket.close();
    if (jog) jog.releaseAll("signed out");
    forgetToken();
    window.location.replace(window.location.pathname + (message ? `#${encodeURIComponent(message)}` : ""));
  };
  const api = new Api(token, { onUnauthorized: () => signOut("the service no longer accepts this token") });

  const live = new LiveView($("live-canvas"));
  const wall = new WallMap($("wall-map"), $("wallmap-note"));
  const charts = new Charts({ cf: $("cf-chart"), resultant: $("resultant-chart"), stress: $("stress-chart"), stressNote: $("stress-note") });
  const alarms = new Alarms({ alarmEl: $("alarm"), bannerEl: $("connection-banner"), muteBtn: $("mute"), readoutEl: $("readout") });
  const readout = new Readout(null);
  stats.charts = charts;   // the browser tests hide the CF chart's bands to compare its pixels
  jog = new JogPad(api, {
    panel: $("jog-panel"),
    buttons: { insert: $("jog-insert"), retract: $("jog-retract"), cw: $("jog-rotate-cw"), ccw: $("jog-rotate-ccw") },
    speedIns: $("speed-insertion"), speedRot: $("speed-rotation"),
    speedInsOut: $("speed-insertion-out"), speedRotOut: $("speed-rotation-out"),
    cmdEl: $("jog-cmd"), noteEl: $("jog-note"), gamepadEl: $("gamepad-state"), errorEl: $("jog-error"),
  });
  const robot = new RobotPanel(api, {
    estop: $("estop"), reset: $("estop-reset"), insertion: $("robot-insertion"), rotation: $("robot-rotation"),
    insertionV: $("robot-insertion-v"), rotationV: $("robot-rotation-v"), state: $("robot-state"),
    flagJog: $("flag-jog"), flagBlocked: $("flag-blocked"), flagEstop: $("flag-estop"), message: $("robot-message"),
  }, { onEstop: () => jog.releaseAll("e-stop"), toast });
  const trials = new Trials(api, {
    form: $("trial-form"), target: $("trial-target"), guidewire: $("trial-guidewire"), operator: $("trial-operator"),
    notes: $("trial-notes"), create: $("trial-create"), list: $("trial-list"), refresh: $("trials-refresh"),
    note: $("trials-note"), error: $("trial-error"), report: $("report-by-target"),
    reportRefresh: $("report-refresh"), reportNote: $("report-note"),
  }, toast);
  // the rig's setup, below the trials (the operator changes it; other roles read it)
  const setup = SetupPanel.after($("trial-list").closest("section"), api, toast);

  $("signout").addEventListener("click", () => signOut());
  $("live-fit").addEventListener("click", () => live.fit());
  const capture = $("roadmap-capture");
  capture.addEventListener("click", async () => {
    if (!window.confirm("Take the live camera's next frame as the roadmap (the empty vessel)? Retract the wire out of view first.")) return;
    capture.disabled = true;
    try {
      const r = await api.post("/api/config/roadmap", undefined, { timeoutMs: 10000 });
      toast(r.wire_px > 0
        ? `Roadmap captured (${r.width_px}×${r.height_px} px), but it shows a wire (${r.wire_px} px): walls it covers are not seen`
        : `Roadmap captured (${r.width_px}×${r.height_px} px, from the ${r.source})`, r.wire_px > 0);
    } catch (exc) {
      toast(`Roadmap not captured: ${exc.message}`, true);
    } finally {
      capture.disabled = stats.role !== "operator";
    }
  });
  const tare = $("ft-tare");
  tare.addEventListener("click", async () => {
    tare.disabled = true;
    const ask = async (force) => api.post("/api/ft/tare", { force }, { timeoutMs: 15000 });
    try {
      let r;
      try {
        r = await ask(false);
      } catch (exc) {
        if (exc.status !== 409 || !window.confirm(`${exc.message}\n\nTare anyway? The bias would then include that load.`)) throw exc;
        r = await ask(true);
      }
      toast(r.warning ? `Tared, but ${r.warning}` : `F/T tared: bias ${newtons(Math.hypot(r.bias.fx_N, r.bias.fy_N, r.bias.fz_N))} N from ${r.samples} samples`, Boolean(r.warning));
    } catch (exc) {
      toast(`Not tared: ${exc.message}`, true);
    } finally {
      tare.disabled = stats.role !== "operator";
    }
  });
  $("wallmap-clear").addEventListener("click", () => wall.clear());

  const setLimit = (limit) => {
    if (limit == null || limit === readout.limit) return;
    live.setLimit(limit); charts.setLimit(limit); alarms.setLimit(limit);
    wall.limit = limit; readout.limit = limit; readout.dirty = true;
  };
  const setRole = (role) => {
    stats.role = role;
    setText($("role"), role || "…");
    jog.setRole(role); robot.setRole(role); trials.setRole(role); setup.setRole(role);
    // the report by target is the researcher's: the other roles would only see that it needs
    // the researcher token
    $("report-panel").hidden = role !== "researcher";
    capture.disabled = role !== "operator";
    tare.disabled = role !== "operator";
    tare.title = role === "operator" ? "Average the unloaded F/T sensor for 1 s and subtract it (the wire must not touch the wall)"
      : "Only the operator can tare the F/T sensor";
    capture.title = role === "operator" ? "Take the empty vessel from the live camera as the roadmap (retract the wire first)"
      : "Only the operator can recapture the roadmap";
  };

  // seed what the socket only sends on change: the alarms and the CF limit
  const pollHealth = async () => {
    try { alarms.setHealth(await api.get("/api/health")); } catch { /* the banner shows the socket's state */ }
  };
  let lastSafetyPoll = 0;
  const pollSafety = async () => {
    try { setLimit((await api.get("/api/config/safety")).cf_limit_N); } catch { /* keep the hello's */ }
  };

  socket = new LiveSocket(token);
  readout.clock = socket.clock;
  alarms.setAge(() => readout.age());
  socket.onAuthFailed = (reason) => signOut(`the live stream refused the token: ${reason}`);
  socket.onStatus((status) => {
    stats.connected = status.connected;
    const conn = $("conn-state");
    conn.classList.toggle("up", status.connected);
    conn.classList.toggle("down", status.state === "down");
    setText($("conn-text"), status.connected ? "live" : status.state === "down" ? "offline" : "connecting…");
    live.setConnected(status.connected); wall.setConnected(status.connected);
    jog.setConnected(status.connected);
    alarms.setConnection(status);
    if (status.connected) pollHealth();
  });
  socket.on("hello", (m) => {
    setRole(m.role);
    live.setHello(m); wall.setHello(m);
    readout.limit = null; setLimit(m.cf_limit_N);
  });
  socket.on("frame", (m) => {
    stats.lastFrame = m;
    // a frame that disagrees with the limit we know: the limit was changed (PUT /config/safety)
    if (m.max_f_N != null && readout.limit != null && (m.max_f_N > readout.limit) !== m.over_limit
        && performance.now() - lastSafetyPoll > 1000) { lastSafetyPoll = performance.now(); pollSafety(); }
    live.setFrame(m); charts.addFrame(m); alarms.setFrame(m);
    readout.frame = m; readout.dirty = true;
    const rec = m.recording_trial;
    $("rec-state").hidden = rec == null;
    if (rec != null) setText($("rec-trial"), String(rec));
    trials.setRecording(rec ?? null);
  });
  socket.on("ft", (m) => { charts.addFt(m); readout.ft = m; readout.dirty = true; });
  socket.on("robot", (m) => { robot.setRobot(m); jog.setEstop(m.estop); });
  socket.on("image", (m) => live.setImage(m));
  socket.on("walls", (m) => { live.setWalls(m.wall_mm); wall.setWalls(m.wall_mm); });
  socket.on("cf_map", (m) => wall.setMap(m));
  socket.on("alarm", (m) => { alarms.setAlarm(m); if (m.kind === "cf_limit") pollSafety(); });
  socket.on("health", (m) => { alarms.setHealth(m); showThroughput($("throughput"), m.loop); });
  socket.connect();

  setInterval(pollSafety, 10_000);
  setInterval(() => { if (!document.hidden) pollHealth(); }, 5000);
  trials.loadDefaults();
  trials.refresh();

  // one render loop: each component draws its newest state if it changed
  const frame = () => {
    const painted = live.render();
    if (painted) recordPaint(painted, painted._arrived);
    wall.render();
    readout.render();
    robot.render();
    alarms.render();
    charts.render();
    requestAnimationFrame(frame);
  };
  requestAnimationFrame(frame);
}

signIn().then(start).catch((exc) => {
  console.error("lumenforce: the dashboard failed to start", exc);
  document.body.textContent = `The dashboard failed to start: ${exc.message}`;
});
