"""The bundled one-demo policies: they load from the installed package (no network) and, on a scene
none of them was trained on, predict the scripted demonstrator's orientation better than holding the
initial orientation does, by a wide margin."""

from __future__ import annotations

import numpy as np
import pytest

from hitld_gym.data.datasets import demonstration_arrays, load_demonstrations, record_demonstrations
from hitld_gym.models import OrientationDiffusionPolicy, orientation_error_deg
from hitld_gym.pretrained import pretrained_path

#: Largest median error (degrees) accepted on an unseen seed; the offline evaluation in the README
#: (three held-out seeds) gives mean errors of 15.3 (Screwdriver), 3.9 (UnstackCubes), 4.0 (ShapeMatch).
MEDIAN_LIMIT_DEG = {"HITLD/Screwdriver-v0": 20.0, "HITLD/UnstackCubes-v0": 8.0, "HITLD/ShapeMatch-v0": 8.0}


pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.mark.parametrize("env_id", sorted(MEDIAN_LIMIT_DEG))
def test_bundled_policy_predicts_an_unseen_demonstration(env_id: str, tmp_path) -> None:
    policy = OrientationDiffusionPolicy.load(pretrained_path(env_id))
    path, _ = record_demonstrations(env_id, 1, tmp_path / "demo", seed=100, progress=False)
    data = demonstration_arrays(load_demonstrations(path))
    frames = slice(None, None, 4)  # every 4th frame: the study's 10 Hz policy rate
    pred = policy.predict(data["point_cloud"][frames], data["agent_pos"][frames], seed=0)
    err = orientation_error_deg(pred, data["orientation"][frames])
    held = orientation_error_deg(
        np.repeat(data["agent_rot"][:1], len(err), axis=0), data["orientation"][frames]
    )
    assert np.median(err) < MEDIAN_LIMIT_DEG[env_id], np.percentile(err, [50, 90])
    assert np.mean(err) < 0.5 * np.mean(held)
