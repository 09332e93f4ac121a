"""RIG.toml: defaults run the twin, the contract's keys work, env overrides, errors name keys."""

from pathlib import Path

import pytest

from lumenforce.service.config import RigConfigError, load_rig_config

CONTRACT = """
[server]
host = "127.0.0.1"
port = 8000
data_dir = "./lumenforce-data"
database_url = ""
[camera]
driver = "simulated"
fps = 30
[robot]
driver = "simulated"
[ft_sensor]
driver = "simulated"
[simulation]
phantom = "aortic-arch"
[safety]
cf_limit_N = 0.3
stop_on_limit = true
[auth]
viewer_token = ""
operator_token = ""
researcher_token = ""
[lab]
bench = "B2"
"""


def test_no_file_is_the_digital_twin_with_sqlite_in_the_data_dir():
    config = load_rig_config(None, environ={})
    assert config.uses_twin
    assert config.server.host == "127.0.0.1" and config.server.port == 8000
    assert config.database_url().startswith("sqlite:///")
    assert config.database_url().endswith("lumenforce-data/lumenforce.sqlite")


def test_the_contract_keys_work_and_paths_resolve_against_the_file(tmp_path):
    path = tmp_path / "rig.toml"
    path.write_text(CONTRACT + '[segmentation]\ncontact_distance_px = 3.5\n')
    config = load_rig_config(path, environ={})
    assert config.server.data_dir == (tmp_path / "lumenforce-data").resolve()
    assert config.safety.cf_limit_N == 0.3 and config.safety.stop_on_limit
    assert config.camera.fps == 30.0
    assert config.segmentation.contact_distance_px == 3.5
    assert config.model_extra == {"lab": {"bench": "B2"}}  # more keys allowed


def test_environment_overrides_the_file(tmp_path):
    path = tmp_path / "rig.toml"
    path.write_text(CONTRACT)
    config = load_rig_config(path, environ={"LUMENFORCE_SERVER__PORT": "9100",
                                            "LUMENFORCE_SAFETY__STOP_ON_LIMIT": "false",
                                            "LUMENFORCE_SERVER__DATABASE_URL":
                                                "postgresql+psycopg://u@h/db"})
    assert config.server.port == 9100 and config.safety.stop_on_limit is False
    assert config.database_url() == "postgresql+psycopg://u@h/db"


@pytest.mark.parametrize(("text", "message"), [
    ('[server]\nport = "abc"\n', "server.port"),
    ("[server]\nport = 70000\n", "server.port: must be <= 65535"),
    ("[safety]\ncf_limit_N = -1\n", r"safety.cf_limit_N: must be in \[0.001, 10\] N"),
    ("[safety]\ncf_limit_N = 1e-300\n", "safety.cf_limit_N: must be in"),
    ("[safety]\nmonitor_timeout_s = 60\n", r"safety.monitor_timeout_s: must be in \[0.05, 5\] s"),
    ("[robot]\nmax_insertion_mm_s = 1e9\n", "robot.max_insertion_mm_s: must be in"),
    ('[camera]\ndriver = "usb"\n', "camera.driver"),
    ('[calibration]\nmm_per_px = 0.2\nhomography = [[1,0,0],[0,1,0],[0,0,1]]\n',
     "exactly one of"),
    ("[server\n", "invalid TOML"),
])
def test_bad_files_name_the_key(tmp_path, text, message):
    path = tmp_path / "rig.toml"
    path.write_text(text)
    with pytest.raises(RigConfigError, match=message) as info:
        load_rig_config(path, environ={})
    assert str(path) in str(info.value)


def test_a_missing_file_says_so():
    with pytest.raises(RigConfigError, match="cannot read"):
        load_rig_config(Path("/nonexistent/rig.toml"), environ={})
