import json

import pytest

from jacquard.errors import DataError
from jacquard.grasp import Grasp
from jacquard.sgt.predictions import Prediction, read_predictions, write_jacquard_output


def test_peer_jacquard_output_format(tmp_path):
    p = tmp_path / "preds.txt"
    # As GG-CNN writes it: name line, then x;y;theta;w;h with 2 decimals.
    p.write_text("0_abc\n470.15;253.90;68.26;25.50;25.62\n3_abc\n1.00;2.00;-3.00;4.00;5.00\n")
    preds = read_predictions(p)
    assert [x.scene for x in preds] == ["0_abc", "3_abc"]
    assert preds[0].grasp == Grasp(470.15, 253.9, 68.26, 25.5, 25.62)
    out = tmp_path / "back.txt"
    write_jacquard_output(preds, out)
    assert [x.grasp for x in read_predictions(out)] == [x.grasp for x in preds]


def test_csv_and_json_formats(tmp_path):
    c = tmp_path / "p.csv"
    c.write_text("x,y,theta,opening,jaw,scene,score\n1,2,3,4,5,/data/abc/0_abc_RGB.png,0.9\n")
    assert read_predictions(c) == [Prediction("0_abc", Grasp(1, 2, 3, 4, 5), 0)]
    j = tmp_path / "p.json"
    j.write_text(json.dumps({"0_abc": [[1, 2, 3, 4, 5], [6, 7, 8, 9, 10]]}))
    assert [x.grasp.x for x in read_predictions(j)] == [1, 6]
    j.write_text(json.dumps([{"scene": "1_x", "x": 1, "y": 2, "theta": 3, "opening": 4, "jaw": 5}]))
    assert read_predictions(j)[0].scene == "1_x"


@pytest.mark.parametrize(
    ("name", "text", "match"),
    [
        ("a.txt", "0_abc\n1;2;3;4;5\n0_abc\n", "odd number of lines"),
        ("a.txt", "0_abc\n1;2;3;4\n", ":2: expected 5 values"),
        ("a.txt", "abc\n1;2;3;4;5\n", ":1: not a scene name"),
        ("a.csv", "scene,x,y\n0_a,1,2\n", "lacks column"),
        ("a.csv", "scene,x,y,theta,opening,jaw\n0_a,1,2,zz,4,5\n", ":2: not a number"),
        ("a.json", "[{\"scene\": \"0_a\", \"x\": 1}]", "lacks key"),
        ("a.json", "{not json", "invalid JSON"),
        ("a.txt", "\n\n", "no predictions"),
    ],
)
def test_bad_prediction_files_name_file_and_line(tmp_path, name, text, match):
    p = tmp_path / name
    p.write_text(text)
    with pytest.raises(DataError, match=match) as e:
        read_predictions(p)
    assert str(p) in str(e.value)
