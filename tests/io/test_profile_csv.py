"""CSV adapters: formats, round trips and error reporting (file, line, column)."""

import numpy as np
import pytest

from lumenforce.core.bending import ei_from_bending
from lumenforce.core.fem.profile import ArcProfile
from lumenforce.errors import LumenForceError
from lumenforce.io.profile_csv import (
    CsvFormatError,
    read_bending_csv,
    read_ei_profile_csv,
    run_ei_from_bending,
    write_ei_profile_csv,
)

HEADER = "position_from_tip_mm,span_mm,force_N,deflection_mm,trial\n"


def _write(tmp_path, text, name="t.csv"):
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


def _bending_text():
    # EI = F * 27000 / (48 * delta); delta = 1 mm -> F = EI / 562.5
    rows = []
    for pos, eis in ((0, (7.0, 8.0, 9.0)), (100, (140.0, 150.0, 160.0)), (200, (350.0,))):
        for t, ei in enumerate(eis, start=1):
            rows.append(f"{pos},30,{ei / 562.5!r},1.0,{t}\n")
    return HEADER + "".join(rows)


def test_read_bending_csv_columns(tmp_path):
    p = _write(tmp_path, "# bench run 3\n" + _bending_text() + "\n")
    tests = read_bending_csv(p)
    assert len(tests.position_mm) == 7
    np.testing.assert_array_equal(tests.position_mm, [0, 0, 0, 100, 100, 100, 200])
    np.testing.assert_array_equal(tests.span_mm, [30.0] * 7)
    assert tests.force_N[6] == pytest.approx(350.0 / 562.5)


def test_run_ei_from_bending_and_round_trip(tmp_path):
    src = _write(tmp_path, _bending_text())
    out = tmp_path / "profile.csv"
    prof = run_ei_from_bending(src, out)
    lines = out.read_text(encoding="utf-8").splitlines()
    assert lines[0] == "distance_from_tip_mm,ei_Nmm2,ei_std_Nmm2,n_trials"
    assert len(lines) == 4 and lines[-1].endswith(",1")
    np.testing.assert_allclose(prof.ei_mean_Nmm2, [8.0, 150.0, 350.0], rtol=1e-12)
    np.testing.assert_allclose(prof.ei_std_Nmm2, [1.0, 10.0, 0.0], rtol=1e-9, atol=1e-12)
    assert read_ei_profile_csv(out) == prof.ei_profile()  # exact float round trip


def test_write_read_exact_floats(tmp_path):
    prof = ei_from_bending([0.1, 12.3456789012345], [30.0, 30.0], [1 / 3, 2 / 7], [0.7, 1.1])
    out = tmp_path / "p.csv"
    write_ei_profile_csv(out, prof)
    assert read_ei_profile_csv(out) == prof.ei_profile()


def test_read_ei_profile_minimal_header_case_insensitive_and_sorted(tmp_path):
    p = _write(tmp_path, "Distance_From_Tip_mm,EI_Nmm2\n150,300\n0,8\n50,40\n")
    assert read_ei_profile_csv(p) == [[0.0, 8.0], [50.0, 40.0], [150.0, 300.0]]


def test_read_ei_profile_with_a_step(tmp_path):
    """Two rows at one distance: EI jumps there, the tip side first; the order is kept."""
    p = _write(tmp_path, "distance_from_tip_mm,ei_Nmm2\n0,8\n10,8\n10,300\n150,300\n")
    table = read_ei_profile_csv(p)
    assert table == [[0.0, 8.0], [10.0, 8.0], [10.0, 300.0], [150.0, 300.0]]
    ei = ArcProfile.from_tip_table(np.array(table), 200.0)
    assert ei(np.array([190.0 - 1e-9, 190.0 + 1e-9])) == pytest.approx([300.0, 8.0])


def test_extra_columns_and_bom_allowed(tmp_path):
    p = tmp_path / "b.csv"
    p.write_text("note," + HEADER.replace(",trial", ",trial,operator")
                 + "x,0,30,0.1,1,1,ab\n", encoding="utf-8-sig")
    assert read_bending_csv(p).force_N.tolist() == [0.1]


def _err(func, path):
    with pytest.raises(CsvFormatError) as info:
        func(path)
    assert isinstance(info.value, ValueError)
    assert isinstance(info.value, LumenForceError)
    assert str(path) in str(info.value)
    return info.value


@pytest.mark.parametrize(
    ("text", "line", "column", "needle"),
    [
        ("position_from_tip_mm,span_mm,force_N\n0,30,0.1\n", 1, "deflection_mm", "missing"),
        (HEADER + "0,30,0.1,1,1\n10,30,abc,1,1\n", 3, "force_N", "not a number"),
        (HEADER + "0,30,0.1,,1\n", 2, "deflection_mm", "missing value"),
        (HEADER + "0,30,0.1\n", 2, "deflection_mm", "missing value"),
        (HEADER + "0,30,nan,1,1\n", 2, "force_N", "finite"),
        (HEADER + "0,0,0.1,1,1\n", 2, "span_mm", "> 0"),
        (HEADER + "0,30,-0.1,1,1\n", 2, "force_N", "> 0"),
        (HEADER + "0,30,0.1,0,1\n", 2, "deflection_mm", "> 0"),
        (HEADER + "-5,30,0.1,1,1\n", 2, "position_from_tip_mm", "negative"),
        ("span_mm,span_mm,force_N,deflection_mm\n", 1, "span_mm", "duplicate"),
    ],
)
def test_bending_csv_errors(tmp_path, text, line, column, needle):
    e = _err(read_bending_csv, _write(tmp_path, text))
    assert (e.line, e.column) == (line, column)
    assert needle in str(e) and f":{line}:" in str(e) and column in str(e)


@pytest.mark.parametrize("text", ["", "\n\n# only a comment\n", HEADER])
def test_bending_csv_empty(tmp_path, text):
    e = _err(read_bending_csv, _write(tmp_path, text))
    assert "empty" in str(e) or "no data rows" in str(e)


@pytest.mark.parametrize(
    ("text", "line", "column", "needle"),
    [
        ("distance_from_tip_mm,stiffness\n0,8\n", 1, "ei_Nmm2", "missing"),
        ("distance_from_tip_mm,ei_Nmm2\n0,8\n10,0\n", 3, "ei_Nmm2", "> 0"),
        ("distance_from_tip_mm,ei_Nmm2\n0,8\n10,-3\n", 3, "ei_Nmm2", "> 0"),
        ("distance_from_tip_mm,ei_Nmm2\n-1,8\n", 2, "distance_from_tip_mm", "negative"),
        ("distance_from_tip_mm,ei_Nmm2\n0,8\n50,x\n", 3, "ei_Nmm2", "not a number"),
        ("distance_from_tip_mm,ei_Nmm2\n50,40\n0,8\n50,41\n", 3, "distance_from_tip_mm",
         "a table with a step (at 50.0 mm) must list its rows by non-decreasing distance"),
        ("distance_from_tip_mm,ei_Nmm2\n0,8\n50,40\n50,41\n# c\n50,42\n", 6,
         "distance_from_tip_mm", "a third row at distance 50.0 mm (also line 3 and line 4)"),
        ("distance_from_tip_mm,ei_Nmm2\n0,8\n0,9\n", 3, "distance_from_tip_mm",
         "duplicate distance 0 mm (also line 2)"),
    ],
)
def test_ei_profile_csv_errors(tmp_path, text, line, column, needle):
    e = _err(read_ei_profile_csv, _write(tmp_path, text))
    assert (e.line, e.column) == (line, column)
    assert needle in str(e)


def test_ei_profile_csv_no_rows(tmp_path):
    e = _err(read_ei_profile_csv, _write(tmp_path, "distance_from_tip_mm,ei_Nmm2\n"))
    assert "no data rows" in str(e)


def test_non_utf8_file(tmp_path):
    p = tmp_path / "bin.csv"
    p.write_bytes(b"\xff\xfe\x00\x81garbage")
    assert "UTF-8" in str(_err(read_ei_profile_csv, p))
