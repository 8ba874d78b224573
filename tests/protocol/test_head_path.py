"""Head path files read into rows, and rows checked where they arrive as data."""

from __future__ import annotations

import json

import pytest

from protocol import api as A
from protocol.envelope import ProtocolError
from protocol.head_path import check_rows, read_rows


def test_json_and_csv_files_give_the_same_rows(tmp_path):
    j = tmp_path / "p.json"
    j.write_text(json.dumps([{"t": 0, "position": [1, 2, 3], "yaw": 10}, {"t": 1, "position": [4, 5, 6]}]))
    c = tmp_path / "p.csv"
    c.write_text("t,x,y,z,yaw,pitch\n# a comment\n0,1,2,3,10,0\n1,4,5,6,0,0\n")
    assert read_rows(j) == read_rows(c) == [[0, 1, 2, 3, 10, 0], [1, 4, 5, 6, 0, 0]]


def test_a_bad_file_is_one_sentence_naming_it(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("0,1,2,x,0,0\n")
    with pytest.raises(ValueError, match="bad.csv is not a head path"):
        read_rows(bad)
    with pytest.raises(ValueError, match="cannot read the head path"):
        read_rows(tmp_path / "missing.csv")
    empty = tmp_path / "empty.csv"
    empty.write_text("# nothing\n")
    with pytest.raises(ValueError, match="no poses"):
        read_rows(empty)


@pytest.mark.parametrize("keys", [[], [[0, 1, 2]], [[0, 1, 2, 3, 4, float("nan")]], [["0", 1, 2, 3, 4, 5]], "rows"])
def test_path_play_refuses_keys_that_are_not_poses(keys):
    with pytest.raises(ProtocolError, match="path_play 'keys'"):
        A.PathPlay("mine", keys=keys)
    assert check_rows([[0, 1, 2, 3, 4, 5]]) == [[0.0, 1.0, 2.0, 3.0, 4.0, 5.0]]
