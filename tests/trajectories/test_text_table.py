"""The one numeric-table parser of the text importers: headers, delimiters, gzip, malformed rows."""

import gzip

import numpy as np
import pytest

from lurebot_sim.trajectories.text_table import parse_numeric_table


def test_header_lines_are_skipped_and_counted_and_gzip_is_transparent(tmp_path):
    text = "# a comment\nX1 Y1\nunits: px\n1 2\n3,4\n# trailing comment\n5 6\n"
    for name, data in (("t.txt", text.encode()), ("t.txt.gz", gzip.compress(text.encode()))):
        p = tmp_path / name
        p.write_bytes(data)
        counts = {}
        arr = parse_numeric_table(p, delimiter="any", counts=counts)
        np.testing.assert_array_equal(arr, [[1, 2], [3, 4], [5, 6]])
        assert counts == {"header_lines_skipped": 2}


def test_malformed_rows_raise_with_their_line_or_become_missing(tmp_path):
    p = tmp_path / "t.txt"
    p.write_text("x y\n1 2\n3 oops\n5 6 7\n8 9\n")
    with pytest.raises(ValueError, match=r"t\.txt:3: malformed row \(non-numeric"):
        parse_numeric_table(p, skip_header=1)
    counts = {}
    arr = parse_numeric_table(p, skip_header=1, bad_rows="missing", counts=counts)
    assert arr.shape == (4, 2) and np.isnan(arr[1:3]).all() and arr[3].tolist() == [8, 9]
    assert counts == {"bad_rows_marked_missing": 2}
    with pytest.raises(ValueError, match="bad_rows must be"):
        parse_numeric_table(p, bad_rows="skip")


def test_files_without_numbers_or_not_text_are_refused(tmp_path):
    (tmp_path / "h.txt").write_text("X1 Y1\n# nothing else\n")
    with pytest.raises(ValueError, match="no numeric rows"):
        parse_numeric_table(tmp_path / "h.txt")
    (tmp_path / "b.bin").write_bytes(b"\x00\x01\x02binary")
    with pytest.raises(ValueError, match="not a text file"):
        parse_numeric_table(tmp_path / "b.bin")
