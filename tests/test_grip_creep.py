"""scripts/grip_creep.py: how far the Shape Match piece turns in the closed pads while the hand holds still."""

from __future__ import annotations

import json

import pytest

from tests.conftest import load_script


def _script():
    return load_script("scripts/grip_creep.py")


def test_a_piece_held_up_in_the_air_stays_level_and_the_force_is_the_one_asked_for():
    script = _script()
    lifted = script.hold(seed=0, hold_s=3.0, lift_cm=2.0, grip_force=None)
    assert len(lifted["tilt_deg"]) == 3
    assert max(lifted["tilt_deg"]) < 2.0  # nothing under it: the pads hold it as gripped
    assert abs(lifted["rise_mm"]) < 2.0  # and the hand stays where it was
    gentle = script.hold(seed=0, hold_s=1.0, lift_cm=0.0, grip_force=10.0)
    assert gentle["grip_force_n"] == 10.0 and gentle["lift_cm"] == 0.0


def test_the_script_writes_json_and_refuses_bad_arguments(tmp_path, capsys):
    script = _script()
    out = tmp_path / "creep.json"
    script.main(["--seeds", "1", "--hold-s", "1", "--json", str(out)])
    rows = json.loads(out.read_text())
    assert [r["seed"] for r in rows] == [0] and len(rows[0]["tilt_deg"]) == 1
    assert "seed 0: grip 25 N" in capsys.readouterr().out
    for bad in (["--seeds", "0"], ["--hold-s", "0"], ["--grip-force", "-1"]):
        with pytest.raises(SystemExit):
            script.main(bad)
