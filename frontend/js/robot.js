// Robot telemetry (insertion, rotation, velocities, state, jog / insert_blocked / e-stop flags,
// each shown only while it holds)
// and the e-stop (any role, always visible) and its reset (operator).

import { fixed, setText } from "./format.js";

export class RobotPanel {
  constructor(api, els, { onEstop, toast }) {
    this.api = api;
    this.els = els;
    this.toast = toast;
    this.robot = null;
    this.role = null;
    this.dirty = false;
    els.estop.addEventListener("click", async () => {
      onEstop();
      try {
        this.setRobot(await this.api.post("/api/robot/estop", undefined, { timeoutMs: 3000, keepalive: true }));
        toast("Emergency stop latched: the robot refuses jogs until Reset e-stop.", true);
      } catch (exc) {
        toast(`E-STOP request failed: ${exc.message}`, true);
      }
    });
    els.reset.addEventListener("click", async () => {
      try {
        this.setRobot(await this.api.post("/api/robot/reset"));
        toast("Emergency stop released.");
      } catch (exc) {
        toast(`Reset failed: ${exc.message}`, true);
      }
    });
  }

  setRole(role) {
    this.role = role;
    this.els.reset.disabled = role !== "operator";
    this.els.reset.title = role === "operator" ? "Release the emergency stop" : "Only the operator can release the e-stop";
  }

  setRobot(robot) { this.robot = robot; this.dirty = true; }

  render() {
    if (!this.dirty) return;
    this.dirty = false;
    const r = this.robot, e = this.els;
    setText(e.insertion, fixed(r.insertion_mm, 1));
    setText(e.rotation, fixed(r.rotation_deg, 1));
    setText(e.insertionV, fixed(r.insertion_mm_s, 1));
    setText(e.rotationV, fixed(r.rotation_deg_s, 0));
    const state = r.estop ? "e-stop" : r.state || "—";
    setText(e.state, state);
    e.state.className = `pill ${r.estop ? "estop" : r.state || ""}`;
    // the chips show only while their condition holds (a greyed chip read as active)
    e.flagJog.hidden = !r.jog_active;
    e.flagBlocked.hidden = !r.insert_blocked;
    e.flagEstop.hidden = !r.estop;
    e.flagJog.classList.toggle("on", Boolean(r.jog_active));
    e.flagBlocked.classList.toggle("on", Boolean(r.insert_blocked));
    e.flagBlocked.classList.toggle("bad", Boolean(r.insert_blocked));
    e.flagEstop.classList.toggle("on", Boolean(r.estop));
    e.flagEstop.classList.toggle("bad", Boolean(r.estop));
    e.estop.classList.toggle("latched", Boolean(r.estop));
    setText(e.message, r.insert_blocked ? `Insertion blocked by the CF limit: retract or rotate. ${r.message || ""}` : r.message || "");
  }
}
