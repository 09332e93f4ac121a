"""Trial config: every calibration kind, profiles (built-in and CSV), errors naming file + key."""

import json

import numpy as np
import pytest

from lumenforce.analysis.config import TrialConfigError, load_trial_config
from lumenforce.core.profiles import get_profile
from lumenforce.core.segmentation.types import SegmentationParams
from lumenforce.errors import LumenForceError

FULL = """\
[calibration]
{calibration}
[base]
point_px = [960, 1070]
[guidewire]
profile = "{profile}"
diameter_mm = 0.89
[segmentation]
wire_polarity = "dark"
wire_threshold = {threshold}
contact_distance_px = 3.0
roadmap = "{roadmap}"
[model]
contact = "wall"
[notes]
operator = "extra sections are allowed"
"""


def _toml(tmp_path, calibration="mm_per_px = 0.2", profile="stiff-035", threshold='"otsu"',
          roadmap="first_frame", text=None, name="trial.toml"):
    p = tmp_path / name
    p.write_text(text if text is not None else FULL.format(
        calibration=calibration, profile=profile, threshold=threshold, roadmap=roadmap),
        encoding="utf-8")
    return p


def _error(path) -> str:
    with pytest.raises(TrialConfigError) as info:
        load_trial_config(path)
    assert isinstance(info.value, LumenForceError)
    assert str(path) in str(info.value)
    return str(info.value)


def test_contract_example_loads(tmp_path):
    cfg = load_trial_config(_toml(tmp_path))
    assert cfg.calibration.kind == "scale"
    np.testing.assert_array_equal(cfg.calibration.matrix(), np.diag([0.2, 0.2, 1.0]))
    assert cfg.base.point_px == [960.0, 1070.0]
    assert cfg.segmentation.wire_polarity == "dark"
    assert cfg.segmentation.wire_threshold == "otsu"
    assert cfg.segmentation.roadmap == "first_frame"
    assert cfg.model.contact == "wall" and cfg.model.elements is None
    assert cfg.video.fps is None
    assert cfg.model_extra == {"notes": {"operator": "extra sections are allowed"}}
    assert cfg.segmentation.params() == SegmentationParams()


def test_optional_sections_default(tmp_path):
    text = ('[calibration]\nmm_per_px = 0.1\n[base]\npoint_px = [1.5, 2]\n'
            '[guidewire]\nprofile = "straight-014"\n')
    cfg = load_trial_config(_toml(tmp_path, text=text))
    assert cfg.guidewire.diameter_mm == 0.89
    assert cfg.segmentation.contact_distance_px == 3.0 and cfg.model.contact == "wall"


def test_homography_and_tuning(tmp_path):
    h = "homography = [[0.2, 0, 5], [0, -0.2, 100], [0, 0, 1]]"
    text = FULL.format(calibration=h, profile="stiff-035", threshold=120, roadmap="first_frame")
    text += "[video]\nfps = 12.5\n"
    text = text.replace("contact_distance_px = 3.0",
                        "contact_distance_px = 2.5\nstep_px = 1.5\nblur_ksize = 7")
    cfg = load_trial_config(_toml(tmp_path, text=text))
    assert cfg.calibration.kind == "homography"
    np.testing.assert_array_equal(cfg.calibration.matrix(),
                                  [[0.2, 0, 5], [0, -0.2, 100], [0, 0, 1]])
    assert cfg.video.fps == 12.5
    params = cfg.segmentation.params()
    assert (params.wire_threshold, params.contact_distance_px, params.step_px,
            params.blur_ksize) == (120, 2.5, 1.5, 7)


def test_calibration_file_and_roadmap_resolve_against_toml_folder(tmp_path, monkeypatch):
    folder = tmp_path / "trial"
    folder.mkdir()
    (folder / "calib.json").write_text(json.dumps({"mm_per_px": 0.2}), encoding="utf-8")
    (folder / "empty.png").write_bytes(b"not checked here")
    path = _toml(folder, calibration='file = "calib.json"', roadmap="empty.png")
    monkeypatch.chdir(tmp_path)  # not the TOML's folder
    cfg = load_trial_config(path)
    assert cfg.calibration.kind == "file" and cfg.calibration.matrix() is None
    assert cfg.calibration.file == (folder / "calib.json").resolve()
    assert cfg.segmentation.roadmap == (folder / "empty.png").resolve()


def test_builtin_profile_case_fields(tmp_path):
    cfg = load_trial_config(_toml(tmp_path).parent / "trial.toml")
    fields = cfg.guidewire_case_fields()
    ref = get_profile("zipwire-stiff-035").case_fields()
    assert fields["ei_profile"] == ref["ei_profile"]
    assert fields["ea_N"] == ref["ea_N"] and fields["kga_N"] == ref["kga_N"]
    assert fields["rest_curvature"] == ref["rest_curvature"]
    assert fields["diameter_mm"] == 0.89  # from the config, not the profile's 0.889


def test_csv_profile(tmp_path):
    (tmp_path / "wire.csv").write_text("distance_from_tip_mm,EI_Nmm2\n100,300\n0,5.5\n",
                                       encoding="utf-8")
    cfg = load_trial_config(_toml(tmp_path, profile="wire.csv"))
    assert cfg.guidewire.csv_path == (tmp_path / "wire.csv").resolve()
    assert cfg.guidewire_case_fields() == {"ei_profile": [[0.0, 5.5], [100.0, 300.0]],
                                          "diameter_mm": 0.89}


def test_bad_csv_profile_names_line(tmp_path):
    (tmp_path / "wire.csv").write_text("distance_from_tip_mm,EI_Nmm2\n0,-1\n", encoding="utf-8")
    msg = _error(_toml(tmp_path, profile="wire.csv"))
    assert "guidewire.profile" in msg and "wire.csv:2" in msg and "EI must be > 0" in msg


def test_unknown_profile_lists_names(tmp_path):
    msg = _error(_toml(tmp_path, profile="floppy-99"))
    assert "guidewire.profile" in msg and "'floppy-99'" in msg
    for name in ("stiff-035", "standard-035", "straight-014", "zipwire-stiff-035"):
        assert name in msg


@pytest.mark.parametrize(("old", "new", "key", "reason"), [
    ("mm_per_px = 0.2", "mm_per_px = 0", "calibration.mm_per_px",
     "must be in [0.001, 10] mm/px, got 0"),
    ("mm_per_px = 0.2", "mm_per_px = -0.2", "calibration.mm_per_px", "must be in"),
    ("mm_per_px = 0.2", "mm_per_px = 1e-300", "calibration.mm_per_px", "got 1e-300"),
    ("mm_per_px = 0.2", "mm_per_px = nan", "calibration.mm_per_px", "finite"),
    ("mm_per_px = 0.2", 'mm_per_px = "0.2"', "calibration.mm_per_px", "must be a number"),
    ("mm_per_px = 0.2", "mm_per_px = 0.2\nhomography = [[1,0,0],[0,1,0],[0,0,1]]",
     "calibration", "got mm_per_px and homography"),
    ("mm_per_px = 0.2", "", "calibration", "got none"),
    ("mm_per_px = 0.2", "homography = [[1, 0], [0, 1]]", "calibration.homography", "3x3"),
    ("mm_per_px = 0.2", "homography = [[1,2,0],[2,4,0],[0,0,1]]", "calibration.homography",
     "singular"),
    ("mm_per_px = 0.2", 'file = "missing.json"', "calibration.file", "file not found"),
    ("point_px = [960, 1070]", "", "base.point_px", "field required"),
    ("point_px = [960, 1070]", "point_px = [960]", "base.point_px", "[x, y]"),
    ("point_px = [960, 1070]", 'point_px = [960, "a"]', "base.point_px[1]", "number"),
    ("diameter_mm = 0.89", "diameter_mm = 0", "guidewire.diameter_mm",
     "must be in [0.1, 5] mm"),
    ("diameter_mm = 0.89", "diameter_mm = 1e-300", "guidewire.diameter_mm", "must be in"),
    ('wire_polarity = "dark"', 'wire_polarity = "grey"', "segmentation.wire_polarity",
     "'dark'"),
    ('wire_threshold = "otsu"', "wire_threshold = 256", "segmentation.wire_threshold",
     "0-255"),
    ('wire_threshold = "otsu"', 'wire_threshold = "auto"', "segmentation.wire_threshold",
     "otsu"),
    ("contact_distance_px = 3.0", "contact_distance_px = -1", "segmentation.contact_distance_px",
     "must be in [0.1, 50] px, got -1"),
    ("contact_distance_px = 3.0", "contact_distance_px = 3.0\nblur_ksize = 2001",
     "segmentation.blur_ksize", "must be odd and in [1, 31] px, got 2001"),
    ("contact_distance_px = 3.0", "contact_distance_px = 3.0\nwindow_half_px = 1000000.0",
     "segmentation.window_half_px", "must be in [1, 200] px, got 1e+06"),
    ("contact_distance_px = 3.0", "contact_distance_px = 3.0\nstep_px = 0.001",
     "segmentation.step_px", "must be in"),
    ('roadmap = "first_frame"', 'roadmap = "nowhere.png"', "segmentation.roadmap",
     "file not found"),
    ('contact = "wall"', 'contact = "glue"', "model.contact", "'pinned'"),
    ('contact = "wall"', 'contact = "wall"\nelements = 0', "model.elements", ">= 1"),
])
def test_errors_name_file_and_key(tmp_path, old, new, key, reason):
    text = FULL.format(calibration="mm_per_px = 0.2", profile="stiff-035", threshold='"otsu"',
                       roadmap="first_frame")
    assert old in text
    msg = _error(_toml(tmp_path, text=text.replace(old, new, 1)))
    assert f"trial.toml: {key}: " in msg
    assert reason in msg


def test_missing_section(tmp_path):
    text = "[calibration]\nmm_per_px = 0.2\n[base]\npoint_px = [1, 2]\n"
    assert _error(_toml(tmp_path, text=text)).endswith("trial.toml: guidewire: section required")


def test_section_not_a_table(tmp_path):
    text = "base = 5\n[calibration]\nmm_per_px = 0.2\n[guidewire]\nprofile = \"stiff-035\"\n"
    assert _error(_toml(tmp_path, text=text)).endswith("trial.toml: base: must be a table "
                                                        "[section], got int 5")


def test_exact_message_of_the_contract(tmp_path):
    msg = _error(_toml(tmp_path, calibration="mm_per_px = -1"))
    assert msg == (f"{tmp_path / 'trial.toml'}: calibration.mm_per_px: must be in "
                   "[0.001, 10] mm/px, got -1")


def test_invalid_toml_reports_line_and_column(tmp_path):
    msg = _error(_toml(tmp_path, text="[calibration]\nmm_per_px = \n"))
    assert "invalid TOML" in msg and "line 2" in msg and "column" in msg


def test_unreadable_file(tmp_path):
    msg = _error(tmp_path / "absent.toml")
    assert "cannot read" in msg


def test_the_ei_tolerance_is_the_key_s_else_a_bending_test_s_spread_else_the_default(tmp_path):
    import math

    from lumenforce.analysis.config import DEFAULT_EI_TOLERANCE, GuidewireConfig

    measured = tmp_path / "measured.csv"
    # what `lumenforce ei-from-bending` writes: the mean EI, its spread and the tests per point
    measured.write_text("distance_from_tip_mm,ei_Nmm2,ei_std_Nmm2,n_trials\n"
                        "0,10,1,4\n50,200,10,4\n300,400,40,16\n")
    spread = 1.6448536269514722 * max(1 / 2 / 10, 10 / 2 / 200, 40 / 4 / 400)
    context = {"base_dir": tmp_path}
    from_test = GuidewireConfig.model_validate({"profile": str(measured)}, context=context)
    assert from_test.tolerance == pytest.approx(spread)
    assert math.isclose(spread, 0.08224, rel_tol=1e-3)
    stated = GuidewireConfig.model_validate({"profile": str(measured), "ei_tolerance": 0.05},
                                            context=context)
    assert stated.tolerance == 0.05
    assert GuidewireConfig(profile="stiff-035").tolerance == DEFAULT_EI_TOLERANCE == 0.15
    assert GuidewireConfig(profile="stiff-035", ei_tolerance=0.0).tolerance == 0.0
    with pytest.raises(ValueError, match="ei_tolerance"):
        GuidewireConfig(profile="stiff-035", ei_tolerance=1.5)
