"""The digital twin as the service runs it: the TwinSpec of a RigConfig ([simulation], the
camera's rate and size, the F/T rate, the robot's limits) and the analysis settings that fit
the twin's camera (its scale, base point and wire, where RIG.toml does not give them)."""

from __future__ import annotations

from typing import Any

from lumenforce.analysis.config import (
    BaseConfig,
    CalibrationConfig,
    GuidewireConfig,
    TrialConfig,
)
from lumenforce.service.config import RigConfig
from lumenforce.sim.truth import TWIN_CONTACT_DISTANCE_PX
from lumenforce.sim.twin import DigitalTwin
from lumenforce.sim.twin_engine import TwinSpec


def twin_spec(config: RigConfig) -> TwinSpec:
    """What the twin of `config` simulates."""
    sim = config.simulation
    return TwinSpec(phantom=sim.phantom, mu=sim.mu, profile=sim.profile,
                    mm_per_px=sim.mm_per_px, height_px=config.camera.height,
                    width_px=config.camera.width, fps=config.camera.fps,
                    ft_rate_hz=config.ft_sensor.rate_hz, limits=config.robot.robot_limits(),
                    seed=sim.seed)


def make_twin(config: RigConfig, **options: Any) -> DigitalTwin:
    """The DigitalTwin of `config` (options: insertion_mm, in_process, sim_factory, clock)."""
    return DigitalTwin(twin_spec(config), **options)


def twin_trial_config(config: RigConfig, twin: DigitalTwin) -> TrialConfig:
    """The analysis settings that fit the twin: scale calibration, the base point and the
    simulated wire, with the rig's [calibration]/[base]/[guidewire]/[segmentation]/[model]
    sections where the rig config gives them."""
    base = twin.base_px()
    segmentation = config.segmentation
    if "contact_distance_px" not in segmentation.model_fields_set:
        segmentation = segmentation.model_copy(
            update={"contact_distance_px": TWIN_CONTACT_DISTANCE_PX})
    return TrialConfig(
        calibration=config.calibration or CalibrationConfig(mm_per_px=twin.mm_per_px),
        base=config.base or BaseConfig(point_px=[base[0], base[1]]),
        # the simulated wire is its profile: its EI is exact (a rig's [guidewire] says its own)
        guidewire=config.guidewire or GuidewireConfig(profile=config.simulation.profile,
                                                      ei_tolerance=0.0),
        segmentation=segmentation, model=config.model)
