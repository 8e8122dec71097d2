"""The one CSV writer (igen_cli.serialize.write_csv): every CSV igen writes goes through it."""

import csv

import numpy as np

from igen_cli.serialize import write_csv


def test_matrix_round_trips_bit_exact(tmp_path):
    rng = np.random.default_rng(3)
    m = rng.normal(size=(50, 4)) * np.logspace(-300, 300, 4)
    m[0, 0], m[1, 1], m[2, 2] = np.nan, np.inf, 2.0
    write_csv(tmp_path / "a" / "m.csv", ["t", "x", "y", "z"], m)
    text = (tmp_path / "a" / "m.csv").read_text()
    assert text.splitlines()[0] == "t,x,y,z" and "\r" not in text
    back = np.loadtxt(tmp_path / "a" / "m.csv", delimiter=",", skiprows=1)
    np.testing.assert_array_equal(back, m)            # nan == nan here: equal_nan by default
    assert text.splitlines()[3].split(",")[2] == "2.0"   # repr: the shortest exact text


def test_rows_of_cells(tmp_path):
    rows = [["dgg", 0.1, None, "singular, at q = [90, 0] deg", 3], ["fw", np.float64(1 / 3), 2.5, "ok", True]]
    write_csv(tmp_path / "r.csv", ["device", "ratio", "x", "status", "n"], rows)
    back = list(csv.reader((tmp_path / "r.csv").open()))
    assert back[1] == ["dgg", "0.1", "", "singular, at q = [90, 0] deg", "3"]
    assert float(back[2][1]) == 1 / 3 and back[2][1] == repr(1 / 3)
    assert back[2][4] == "True"


def test_one_column_and_empty(tmp_path):
    write_csv(tmp_path / "c.csv", ["t"], np.array([0.0, 0.5]))
    assert (tmp_path / "c.csv").read_text() == "t\n0.0\n0.5\n"
    write_csv(tmp_path / "e.csv", ["a", "b"], np.zeros((0, 2)))
    assert (tmp_path / "e.csv").read_text() == "a,b\n"


def test_rows_holding_nan_or_inf_are_written_as_csv_writer_writes_them(tmp_path):
    m = np.array([[0.1, -2.0, np.nan], [1e-300, np.inf, 3.0]])
    write_csv(tmp_path / "a.csv", ["a", "b", "c"], m)
    write_csv(tmp_path / "b.csv", ["a", "b", "c"], m.tolist())          # the generic path
    assert (tmp_path / "a.csv").read_text() == (tmp_path / "b.csv").read_text()
    assert (tmp_path / "a.csv").read_text() == "a,b,c\n0.1,-2.0,nan\n1e-300,inf,3.0\n"


def test_compiled_writer_round_trips_every_magnitude_and_keeps_nan_rows(tmp_path):
    """The orjson fast path (finite rows) and its repr rows (nan, inf) read back bit for bit, in order."""
    rng = np.random.default_rng(7)
    m = rng.normal(size=(2000, 5)) * 10.0 ** rng.integers(-320, 308, size=(2000, 5))
    m[:, 0] = np.arange(2000) * 1e-3                     # a time column: 0.001 steps
    m[5, 1], m[17, 4], m[1999, 2] = np.nan, -np.inf, np.inf
    m[3] = [0.0, -0.0, 5e-324, 1.7976931348623157e308, 1e-5]
    write_csv(tmp_path / "m.csv", list("abcde"), m)
    lines = (tmp_path / "m.csv").read_text().splitlines()
    assert len(lines) == 2001 and "null" not in "".join(lines)
    assert lines[6].split(",")[1] == "nan" and lines[18].split(",")[4] == "-inf"
    back = np.array([[float(x) for x in line.split(",")] for line in lines[1:]])
    np.testing.assert_array_equal(back, m)
    assert np.signbit(back[3, 1]) and back[3, 2] == 5e-324
