"""dashvo demo: synth -> run -> evaluate, end to end on a short drive."""

from __future__ import annotations

import json

import pytest

from dashvo.cli.main import build_parser, main


def _has_run() -> bool:
    sub = next(a for a in build_parser()._actions if a.dest == "command")
    return "run" in sub.choices


def test_demo_end_to_end(tmp_path, capsys):
    if not _has_run():
        pytest.skip("dashvo run is not built yet")
    out = tmp_path / "demo"
    rc = main(["demo", "--out", str(out), "--duration", "8", "--fps", "10"])
    text = capsys.readouterr().out
    assert rc == 0, text
    assert "ATE (m)" in text and "plot:" in text
    d = json.loads((out / "evaluation" / "evaluation.json").read_text())
    assert d["pairs"] >= 70
    assert (out / "evaluation" / "trajectories.png").is_file()
    assert (out / "sequence" / "poses.txt").is_file()
    assert (out / "run" / "trajectory.csv").is_file()
    # a sane estimate: the sim3-aligned error is a small part of a ~70 m drive
    assert d["ate_m"]["rmse"] < 5.0


def test_demo_refuses_used_folder(tmp_path, capsys):
    (tmp_path / "used").mkdir()
    (tmp_path / "used" / "keep.txt").write_text("mine")
    assert main(["demo", "--out", str(tmp_path / "used")]) == 2
    assert "not empty" in capsys.readouterr().err
    assert (tmp_path / "used" / "keep.txt").read_text() == "mine"
