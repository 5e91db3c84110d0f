"""hosts/compare_csv.py without FMUs: reading CSV and MAT v4 results, fmusim's input interpolation,
the comparison and its command line.

Expected numbers are worked out by hand in each test (linear interpolation, differences of the
values written into the files); the MAT file is written here byte by byte in the MAT v4 layout
(five int32 header words, the name, the data column by column) with the matrices OMSimulator writes
(Aclass, name, dataInfo, data_1, data_2, transposed "binTrans" storage).
"""
import importlib.util
import math
import struct
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
_spec = importlib.util.spec_from_file_location("compare_csv", ROOT / "hosts" / "compare_csv.py")
cc = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(cc)


def write(path, text):
    path.write_text(text)
    return path


# -- reading ---------------------------------------------------------------------------------------
def test_read_csv_quoted_header_booleans_and_numbers(tmp_path):
    f = write(tmp_path / "a.csv", '"time","x","flag"\n0,1.5,0\n0.001,2.5e-3,True\n')
    header, rows = cc.read_csv(f)
    assert header == ["time", "x", "flag"]
    assert rows == [[0.0, 1.5, 0.0], [0.001, 0.0025, 1.0]]


@pytest.mark.parametrize("text, message", [
    ("", "empty file"),
    ("t,x\n0,1\n", "the first column is 't'"),
    ("time,x,x\n0,1,2\n", "duplicate column"),
    ("time,x\n0,1,2\n", "line 2: 3 values, the header has 2"),
    ("time,x\n0,abc\n", "line 2: a value is not a number"),
    ("time,x\n", "no data rows"),
    ("time,x\n1,0\n0,0\n", "non-decreasing"),
])
def test_read_csv_refuses_bad_files_naming_the_problem(tmp_path, text, message):
    f = write(tmp_path / "bad.csv", text)
    with pytest.raises(cc.CsvError, match=message) as error:
        cc.read_csv(f)
    assert str(f) in str(error.value)


def _mat_matrix(name, array, code):
    """One MAT v4 matrix: header (type, rows, cols, imagf, namelen), NUL-ended name, column-major data."""
    array = np.asarray(array)
    rows, cols = array.shape
    raw = name.encode() + b"\0"
    header = struct.pack("<5i", code, rows, cols, 0, len(raw))
    if code == 51:                                   # text: one byte per character
        data = bytes(ord(c) for c in array.flatten(order="F"))
    elif code == 20:
        data = array.astype("<i4").flatten(order="F").tobytes()
    else:
        data = array.astype("<f8").flatten(order="F").tobytes()
    return header + raw + data


def _chars(strings, width):
    """Strings as the columns of a width x len(strings) character matrix (transposed storage)."""
    return np.array([list(s.ljust(width)) for s in strings]).T


def test_read_mat_trajectory_layout(tmp_path):
    # time; x over time (data_2 row 2); y = -(data_2 row 3); p a parameter (data_1 row 1)
    names = ["time", "m.s.x", "m.s.y", "m.s.p"]
    info = np.array([[0, 2, 2, 1], [1, 2, -3, 1], [0, 0, 0, 0], [-1, -1, -1, -1]])
    data_1 = np.array([[7.25, 7.25]])
    data_2 = np.array([[0.0, 0.001, 0.001, 0.002],      # time (the middle point written twice)
                       [1.0, 2.0, 2.5, 3.0],
                       [4.0, 5.0, 5.0, 6.0]])
    aclass = ["Atrajectory", "1.1", "", "binTrans"]
    blob = (_mat_matrix("Aclass", _chars(aclass, 11).T, 51)
            + _mat_matrix("name", _chars(names, 8), 51)
            + _mat_matrix("dataInfo", info, 20)
            + _mat_matrix("data_1", data_1, 0)
            + _mat_matrix("data_2", data_2, 0))
    f = tmp_path / "r.mat"
    f.write_bytes(blob)
    header, rows = cc.read_mat(f)
    assert header == ["time", "m.s.x", "m.s.y", "m.s.p"]
    assert rows == [[0.0, 1.0, -4.0, 7.25], [0.001, 2.0, -5.0, 7.25],
                    [0.001, 2.5, -5.0, 7.25], [0.002, 3.0, -6.0, 7.25]]
    assert cc.read_result(f) == (header, rows)
    stripped, _ = cc.strip_prefix((header, rows), "m.s.")
    assert stripped == ["time", "x", "y", "p"]


def test_read_mat_refuses_other_files(tmp_path):
    f = tmp_path / "x.mat"
    f.write_bytes(_mat_matrix("other", np.array([[1.0]]), 0))
    with pytest.raises(cc.CsvError, match="not a Modelica trajectory result"):
        cc.read_mat(f)


# -- fmusim's input interpolation and time test ----------------------------------------------------
def test_interpolate_as_fmusim():
    times, values = [0.0, 1.0, 2.0], [0.0, 10.0, 30.0]
    assert cc.interpolate(times, values, 1.5) == 20.0          # 10 + 0.5 * (30 - 10)
    assert cc.interpolate(times, values, 1.0) == 10.0          # a row's own time: that row
    assert cc.interpolate(times, values, 0.25) == 2.5
    assert cc.interpolate(times, values, -1.0) == -10.0        # before the first row: extrapolated
    assert cc.interpolate(times, values, 5.0) == 30.0          # after the last row: held
    assert cc.interpolate([0.0], [4.0], 3.0) == 4.0


def test_is_close_is_fmusims_tolerance():
    assert cc.is_close(1.0, 1.0 + 5e-6)
    assert not cc.is_close(1.0, 1.0 + 2e-5)
    assert cc.is_close(1e6, 1e6 + 5.0)                          # relative 5e-6
    assert not cc.is_close(math.nan, math.nan)


# -- comparison ------------------------------------------------------------------------------------
def test_compare_per_column_and_rounding():
    # y: the plant's omega2 at t = 0 as Python prints it (repr) and as fmusim prints it (%.16g)
    a = (["time", "x", "y"], [[0.0, 1.0, 196.40852974186308], [0.001, 2.0, 0.0]])
    b = (["time", "y", "x", "z"], [[0.0, 196.4085297418631, 1.0, 9.0], [0.001, 0.0, 2.5, 9.0]])
    diffs, n = cc.compare(a, b)
    assert n == 2 and list(diffs) == ["x", "y"]
    assert diffs["x"] == 0.5
    assert diffs["y"] == abs(196.40852974186308 - 196.4085297418631) > 0
    diffs, _ = cc.compare(a, b, digits=16)                     # the same number at 16 digits
    assert diffs == {"x": 0.5, "y": 0.0}
    diffs, _ = cc.compare(a, b, columns=["x"])
    assert diffs == {"x": 0.5}


def test_compare_matches_times_last_row_wins_and_common_times():
    a = (["time", "x"], [[0.0, 1.0], [0.001, 2.0], [0.002, 3.0]])
    b = (["time", "x"], [[0.0, 1.0], [0.001, 9.0], [0.001, 2.0]])  # 0.001 twice: the last counts
    with pytest.raises(cc.CsvError, match="different times"):
        cc.compare(a, b)
    diffs, n = cc.compare(a, b, common_times=True)
    assert (diffs, n) == ({"x": 0.0}, 2)


def test_compare_nan_and_errors():
    a = (["time", "x"], [[0.0, math.nan]])
    assert cc.compare(a, (["time", "x"], [[0.0, math.nan]]))[0] == {"x": 0.0}
    assert cc.compare(a, (["time", "x"], [[0.0, 1.0]]))[0] == {"x": math.inf}
    with pytest.raises(cc.CsvError, match="no column in common"):
        cc.compare(a, (["time", "y"], [[0.0, 1.0]]))
    with pytest.raises(cc.CsvError, match="'q' not in both"):
        cc.compare(a, a, columns=["q"])
    with pytest.raises(cc.CsvError, match="no time in common"):
        cc.compare(a, (["time", "x"], [[1.0, 1.0]]), common_times=True)


def test_pick_columns():
    header, rows = cc.pick_columns(["time", "plant.slip", "u"], [[0.0, 0.1, 5.0]], [("slip", "plant.slip")])
    assert (header, rows) == (["time", "slip"], [[0.0, 0.1]])
    with pytest.raises(cc.CsvError, match="no column 'v'"):
        cc.pick_columns(["time", "u"], [[0.0, 1.0]], [("x", "v")])


# -- command line ----------------------------------------------------------------------------------
def test_cli_compare_tolerance_and_bad_arguments(tmp_path, capsys):
    a = write(tmp_path / "a.csv", "time,x\n0,1\n0.001,2\n")
    b = write(tmp_path / "b.csv", "time,x\n0,1\n0.001,2.25\n")
    assert cc.main(["compare", str(a), str(b)]) == 0
    out = capsys.readouterr().out
    assert "2 rows compared" in out and "0.25" in out
    assert cc.main(["compare", str(a), str(b), "--tolerance", "0.3"]) == 0
    assert cc.main(["compare", str(a), str(b), "--tolerance", "0.2"]) == 1
    assert "exceeds the tolerance" in capsys.readouterr().err
    assert cc.main(["compare", str(a), str(b), "--digits", "0"]) == 2
    assert "--digits 0: must be 1..17" in capsys.readouterr().err
    assert cc.main(["compare", str(a), str(tmp_path / "missing.csv")]) == 2
    assert "missing.csv: cannot be read" in capsys.readouterr().err


def test_cli_columns_writes_round_trip_values(tmp_path):
    src = write(tmp_path / "loop.csv", "time,plant.slip,other\n0.0,0.1234567890123456789,1\n0.001,2,3\n")
    out = tmp_path / "in.csv"
    assert cc.main(["columns", str(src), "slip=plant.slip", "-o", str(out)]) == 0
    assert out.read_text() == "time,slip\n0.0,0.12345678901234568\n0.001,2.0\n"
    assert cc.main(["columns", str(src), "slip", "-o", str(out)]) == 2
