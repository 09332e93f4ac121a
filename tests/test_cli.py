"""The lumenforce command: exit codes, one-line errors, files written."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLE = Path(__file__).parents[1] / "backend" / "lumenforce" / "data" / "example_case.json"


def run(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "lumenforce", *args], capture_output=True,
                          text=True, cwd=cwd, timeout=300)


def test_solve_writes_a_result_file(tmp_path):
    out = tmp_path / "result.json"
    proc = run("solve", str(EXAMPLE), "-o", str(out))
    assert proc.returncode == 0, proc.stderr
    result = json.loads(out.read_text())
    assert len(result["contact_forces"]) == 4 and result["converged"] is True
    assert all(c["f_N"] > 0 for c in result["contact_forces"])


def test_solve_prints_json_to_stdout_without_out():
    proc = run("solve", str(EXAMPLE))
    assert proc.returncode == 0
    assert json.loads(proc.stdout)["iterations"] > 0


@pytest.mark.parametrize(("content", "expected"), [
    ('{"length_mm": 250, "ei_profile": [[0, -8]]}', "ei_profile[0][1]"),
    ('{"length_mm": 250, "ei_profile": [[0, 8]], "loads": [{"s_mm": 300, "fx_N": 0, '
     '"fy_N": 1}]}', "loads[0].s_mm"),
    ('{"length_mm": 250, ', "invalid JSON"),
    ('{"length_mm": 100, "ei_profile": [[0, 8]], "prescribed": [{"s_mm": 50, "x_mm": 90, '
     '"y_mm": 0}]}', "strains the wire"),
])
def test_bad_case_exits_2_with_one_line_naming_the_cause(tmp_path, content, expected):
    case = tmp_path / "case.json"
    case.write_text(content)
    proc = run("solve", str(case))
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and expected in lines[0], proc.stderr
    assert proc.stdout == ""


def test_missing_case_file_exits_2(tmp_path):
    proc = run("solve", str(tmp_path / "nope.json"))
    assert proc.returncode == 2
    assert "cannot read" in proc.stderr


def test_ei_from_bending_round_trip(tmp_path):
    tests = tmp_path / "bending.csv"
    # EI = F S^3 / (48 delta): 30 mm span, EI 100 and 300 N mm^2, three trials each
    rows = ["position_from_tip_mm,span_mm,force_N,deflection_mm,trial"]
    for position, ei in ((10.0, 100.0), (150.0, 300.0)):
        for trial, delta in enumerate((0.50, 0.51, 0.49)):
            rows.append(f"{position},30,{ei * 48 * delta / 30**3},{delta},{trial}")
    tests.write_text("\n".join(rows) + "\n")
    out = tmp_path / "profile.csv"
    proc = run("ei-from-bending", str(tests), "-o", str(out))
    assert proc.returncode == 0, proc.stderr
    lines = out.read_text().splitlines()
    assert lines[0] == "distance_from_tip_mm,ei_Nmm2,ei_std_Nmm2,n_trials"
    assert [round(float(x), 9) for x in lines[1].split(",")] == [10.0, 100.0, 0.0, 3.0]


def test_ei_from_bending_bad_csv_exits_2(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("position_from_tip_mm,span_mm,force_N\n1,30,0.1\n")
    proc = run("ei-from-bending", str(bad), "-o", str(tmp_path / "p.csv"))
    assert proc.returncode == 2
    assert "deflection_mm" in proc.stderr


def test_bench_solver_runs_and_reports_medians():
    proc = run("bench", "solver", "--repeats", "3", "--no-opensees")
    assert proc.returncode == 0, proc.stderr
    assert "wall contacts" in proc.stdout and "warm" in proc.stdout


def test_core_imports_no_web_database_or_cli_libraries():
    code = ("import sys, lumenforce.core.fem, lumenforce.core.profiles, "
            "lumenforce.core.continuum; "
            "bad = [m for m in ('fastapi', 'sqlalchemy', 'typer', 'uvicorn', 'cv2') "
            "if m in sys.modules]; print(bad)")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.stdout.strip() == "[]", proc.stderr


def test_calibrate_writes_a_calibration_the_analysis_can_load(tmp_path):
    import cv2

    from lumenforce.io.calibration_json import load_calibration
    from tests.core.test_calibration import H_MM_TO_PX, render_board_homography

    image = tmp_path / "board.png"
    cv2.imwrite(str(image), render_board_homography())
    out = tmp_path / "calib.json"
    proc = run("calibrate", str(image), "--board", "9x6", "--square-mm", "10", "-o", str(out))
    assert proc.returncode == 0, proc.stderr
    calibration = load_calibration(out)
    corner_px = H_MM_TO_PX @ [20.0, 30.0, 1.0]
    mm = calibration.points_to_mm((corner_px[:2] / corner_px[2])[None, :])[0]
    assert abs(mm[0] - 20.0) < 0.05 and abs(mm[1] - 30.0) < 0.05
    proc = run("calibrate", str(tmp_path / "missing.png"), "-o", str(tmp_path / "c.json"))
    assert proc.returncode == 2 and "missing.png" in proc.stderr


def _commands(group, prefix=()):
    """(path, command) of every leaf command under a click group (typer may vendor click:
    a group is what has subcommands)."""
    for name, command in group.commands.items():
        if hasattr(command, "commands"):
            yield from _commands(command, (*prefix, name))
        else:
            yield (*prefix, name), command


def test_every_help_reads_as_whole_sentences():
    import typer
    from typer.testing import CliRunner

    from lumenforce.cli import app

    root = typer.main.get_command(app)
    runner = CliRunner()
    listing = runner.invoke(app, ["--help"], terminal_width=100).output
    seen = 0
    for path, command in _commands(root):
        result = runner.invoke(app, [*path, "--help"], terminal_width=100)
        assert result.exit_code == 0, (path, result.output)
        text = result.output
        assert "<bool>" not in text, (path, text)
        # the docstring's paragraphs come out reflowed: each one appears with single spaces
        flat = " ".join(text.split())
        for paragraph in (command.help or "").split("\n\n"):
            assert " ".join(paragraph.split()) in flat, (path, paragraph)
        summary = command.get_short_help_str(limit=100)
        assert not summary.endswith("..."), (path, summary)
        seen += 1
        if len(path) == 1:
            assert summary in listing, (path, summary)
    assert seen >= 15
