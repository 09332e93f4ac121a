"""The robot: jog (with the deadman), stop, latched emergency stop, reset, measured state."""

from __future__ import annotations

from fastapi import APIRouter

from lumenforce.service.routes.deps import Operator, RuntimeDep, Viewer
from lumenforce.service.schemas import JogRequest, JogResult, Problem, RobotPublic

router = APIRouter(prefix="/api/robot", tags=["robot"],
                   responses={401: {"model": Problem}, 403: {"model": Problem}})


@router.get("", response_model=RobotPublic, summary="Measured robot state")
def robot_state(runtime: RuntimeDep, _: Viewer) -> RobotPublic:
    """Measured positions (mm, deg) and velocities (mm/s, deg/s), the robot's state, and the
    jog pad's: a live jog, the latched estop, insertion blocked by the CF limit."""
    return RobotPublic.model_validate(runtime.robot_state())


@router.post("/jog", response_model=JogResult, summary="Jog the robot (deadman 300 ms)",
             responses={409: {"model": Problem, "description": "estop latched or insertion "
                                                           "blocked by the CF limit"},
                        422: {"model": Problem, "description": "velocity out of range"}})
def jog(body: JogRequest, runtime: RuntimeDep, _: Operator) -> JogResult:
    """Move at these velocities until the deadman lapses: send the jog again within 300 ms to
    keep moving. Velocities beyond the robot's limits are refused (422)."""
    command = runtime.jog.jog(body.insertion_mm_s, body.rotation_deg_s)
    return JogResult.model_validate({
        **runtime.robot_state(), "accepted_insertion_mm_s": command.insertion_mm_s,
        "accepted_rotation_deg_s": command.rotation_deg_s, "reason": command.reason,
        "deadman_s": runtime.jog.deadman_s})


@router.post("/stop", response_model=RobotPublic, summary="Stop the robot (ramp to zero)")
async def stop(runtime: RuntimeDep, _: Viewer) -> RobotPublic:
    """Any role may stop the robot (stopping is never a risk); only the operator moves it.
    Served on the event loop itself (no worker thread, no lock another route holds)."""
    runtime.jog.stop()
    return RobotPublic.model_validate(runtime.robot_state())


@router.post("/estop", response_model=RobotPublic, summary="Emergency stop (latched)")
async def estop(runtime: RuntimeDep, _: Viewer) -> RobotPublic:
    """Stop at once; every jog is refused until the operator's POST /api/robot/reset. Any
    role may press it. Served on the event loop itself (no worker thread, no lock another
    route holds), so it answers while every other route is busy or stuck."""
    runtime.jog.estop()
    return RobotPublic.model_validate(runtime.robot_state())


@router.post("/reset", response_model=RobotPublic, summary="Release the emergency stop")
def reset(runtime: RuntimeDep, _: Operator) -> RobotPublic:
    runtime.jog.reset()
    return RobotPublic.model_validate(runtime.robot_state())
