"""scripts/trace_trial.py replays the study's own trial: the same outcome as the runner's row."""

from __future__ import annotations

from hitld_gym.study import runner
from hitld_gym.study.config import StudyConfig
from tests.conftest import load_script


def _load():
    return load_script("scripts/trace_trial.py")


def test_the_trace_is_the_study_trial_and_accounts_for_its_time():
    trace_trial = _load()
    result = trace_trial.trace(trace_trial.Request("png", "Screwdriver", "P05", 1, log_every_s=1.0))
    job = next(
        j
        for j in runner.plan_trials(StudyConfig())
        if (j.method, j.task, j.participant, j.trial) == ("png", "Screwdriver", "P05", 1)
    )
    row = runner.run_trial(job)
    assert (result["success"], result["time_s"]) == (row["success"], row["time_s"])
    assert len(result["attempts"]) == row["resets"] + 1
    ends = [a["ended"] for a in result["attempts"]]
    assert ends[-1] == ("success" if row["success"] else "time limit")
    assert ";".join(ends[:-1]) == row["reset_reasons"]
    spent = sum(g["s"] for a in result["attempts"] for g in a["subgoals"])
    assert abs(spent - row["time_s"]) < 1.0  # every tick but the pauses before the first sub-goal
    assert result["log"] and all("sideways" in line for line in result["log"])
