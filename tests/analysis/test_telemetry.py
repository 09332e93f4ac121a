"""robot.csv telemetry: read, interpolated at frame times, bad files named."""

import pytest

from lumenforce.analysis.telemetry import TelemetryError, load_robot_track


def test_rotation_and_insertion_between_samples(tmp_path):
    path = tmp_path / "robot.csv"
    path.write_text("t_s,insertion_mm,rotation_deg,state\n0,0,0,x\n1,10,90,x\n2,10,180,x\n")
    track = load_robot_track(path)
    assert track.rotation_at(0.5) == pytest.approx(45.0)
    assert track.insertion_at(1.5) == pytest.approx(10.0)
    assert track.rotation_at(5.0) == pytest.approx(180.0)  # held beyond the end


@pytest.mark.parametrize(("text", "message"), [
    ("t_s,insertion_mm\n0,0\n", "missing column"),
    ("t_s,insertion_mm,rotation_deg\n0,0,abc\n", "line 2: rotation_deg"),
    ("t_s,insertion_mm,rotation_deg\n0,0,nan\n", "not finite"),
    ("t_s,insertion_mm,rotation_deg\n1,0,0\n0.5,0,0\n", "line 3: t_s goes back"),
    ("t_s,insertion_mm,rotation_deg\n", "no telemetry rows"),
])
def test_bad_files_name_the_problem(tmp_path, text, message):
    path = tmp_path / "robot.csv"
    path.write_text(text)
    with pytest.raises(TelemetryError, match=message):
        load_robot_track(path)
