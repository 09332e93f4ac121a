"""The twin as the service runs it: the TwinSpec of a RigConfig, and analysis defaults that fit
the twin's camera where RIG.toml leaves them out."""

import numpy as np

from lumenforce.devices.protocols import RobotLimits
from lumenforce.service.config import rig_config_from_dict
from lumenforce.service.twin_rig import make_twin, twin_spec, twin_trial_config
from lumenforce.sim.truth import TWIN_CONTACT_DISTANCE_PX


def test_the_spec_carries_every_setting_the_twin_uses():
    cfg = rig_config_from_dict({
        "simulation": {"phantom": "bovine-arch", "mu": 0.1, "profile": "soft-035",
                       "mm_per_px": 0.5, "seed": 7},
        "camera": {"fps": 12, "width": 640, "height": 360}, "ft_sensor": {"rate_hz": 100},
        "robot": {"max_insertion_mm_s": 8, "insertion_max_mm": 300}}, environ={})
    spec = twin_spec(cfg)
    assert (spec.phantom, spec.mu, spec.profile, spec.mm_per_px, spec.seed) == (
        "bovine-arch", 0.1, "soft-035", 0.5, 7)
    assert spec.size_px == (360, 640) and spec.fps == 12 and spec.ft_rate_hz == 100
    assert spec.limits == RobotLimits(max_insertion_mm_s=8, insertion_max_mm=300)
    # no camera size: the library phantom's 216 x 384 mm frame at the scale
    assert twin_spec(rig_config_from_dict({"simulation": {"mm_per_px": 0.4}}, environ={})
                     ).size_px == (540, 960)


def test_analysis_defaults_fit_the_twin_unless_the_rig_gives_them():
    cfg = rig_config_from_dict({"simulation": {"mm_per_px": 0.8}}, environ={})
    twin = make_twin(cfg, in_process=True)
    try:
        defaults = twin_trial_config(cfg, twin)
        assert defaults.calibration.mm_per_px == 0.8
        np.testing.assert_allclose(defaults.base.point_px, twin.base_px())
        assert defaults.guidewire.profile == cfg.simulation.profile
        assert defaults.segmentation.contact_distance_px == TWIN_CONTACT_DISTANCE_PX
        given = rig_config_from_dict({"simulation": {"mm_per_px": 0.8},
                                      "calibration": {"mm_per_px": 0.81},
                                      "base": {"point_px": [10, 20]},
                                      "segmentation": {"contact_distance_px": 2.0}},
                                     environ={})
        mine = twin_trial_config(given, twin)
        assert mine.calibration.mm_per_px == 0.81 and list(mine.base.point_px) == [10, 20]
        assert mine.segmentation.contact_distance_px == 2.0
    finally:
        twin.close()
