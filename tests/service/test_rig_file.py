"""Writing the dashboard's settings back into RIG.toml: the operator's comments and other
sections kept, the old file kept, and an invalid result refused with the file untouched."""

import tomllib

import pytest

from lumenforce.service.config import load_rig_config
from lumenforce.service.rig_file import RigFileError, write_settings

RIG = """# the cath lab's rig: do not lose this comment
[server]
port = 8123  # its own port

[safety]
cf_limit_N = 0.3  # the clinic's limit
"""


def test_settings_are_written_in_place_keeping_comments_and_other_sections(tmp_path):
    path = tmp_path / "RIG.toml"
    path.write_text(RIG)
    written = write_settings(path, {"safety": {"cf_limit_N": 0.25, "stop_on_limit": False},
                                    "segmentation": {"contact_distance_px": 4.0},
                                    "guidewire": {"profile": "super-stiff-035",
                                                  "diameter_mm": 0.889}})
    assert written == ["safety.cf_limit_N", "safety.stop_on_limit",
                       "segmentation.contact_distance_px", "guidewire.profile",
                       "guidewire.diameter_mm"]
    text = path.read_text()
    assert "# the cath lab's rig: do not lose this comment" in text and "# its own port" in text
    data = tomllib.loads(text)
    assert data["server"]["port"] == 8123
    assert data["safety"] == {"cf_limit_N": 0.25, "stop_on_limit": False}
    assert data["segmentation"]["contact_distance_px"] == 4.0
    rig = load_rig_config(path, environ={})  # what the next start reads
    assert rig.safety.cf_limit_N == 0.25 and rig.guidewire.profile == "super-stiff-035"
    assert (tmp_path / "RIG.toml.bak").read_text() == RIG


def test_an_invalid_result_is_refused_and_the_file_is_left_as_it_was(tmp_path):
    path = tmp_path / "RIG.toml"
    path.write_text(RIG)
    with pytest.raises(RigFileError, match="would not be a valid RIG.toml.*cf_limit_N"):
        write_settings(path, {"safety": {"cf_limit_N": 500.0}})
    assert path.read_text() == RIG and not (tmp_path / "RIG.toml.bak").exists()
    path.write_text("[safety\ncf_limit_N = ")
    with pytest.raises(RigFileError, match="cannot be read as TOML"):
        write_settings(path, {"safety": {"cf_limit_N": 0.2}})


def test_a_missing_file_is_created(tmp_path):
    path = tmp_path / "new" / "RIG.toml"
    write_settings(path, {"safety": {"cf_limit_N": 0.2, "stop_on_limit": True}})
    assert load_rig_config(path, environ={}).safety.cf_limit_N == 0.2
