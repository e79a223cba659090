"""The fast paths give the same results as the plain ones: prediction threads, on-demand clouds.

Speed itself is measured by benchmarks/bench_loop.py, never asserted here.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest
import torch

from hitld_gym.models import OrientationDiffusionPolicy
from hitld_gym.pretrained import pretrained_path
from tests.conftest import load_script


@pytest.fixture(scope="module")
def policy() -> OrientationDiffusionPolicy:
    return OrientationDiffusionPolicy.load(pretrained_path("HITLD/UnstackCubes-v0"))


def cloud_and_pos() -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(0)
    cloud = np.concatenate([rng.uniform(0.2, 0.6, (2048, 3)), rng.uniform(0, 1, (2048, 3))], axis=1)
    return cloud.astype(np.float32), np.array([0.4, 0.0, 0.2], np.float32)


def test_predict_runs_on_its_own_thread_count_and_restores_the_callers(
    policy: OrientationDiffusionPolicy, monkeypatch: pytest.MonkeyPatch
) -> None:
    seen: list[int] = []  # torch's thread count each time the networks run
    graph_for = policy._sampling_graph

    def recording_graph() -> Callable[..., torch.Tensor]:
        graph = graph_for()

        def run(*inputs: torch.Tensor) -> torch.Tensor:
            seen.append(torch.get_num_threads())
            return graph(*inputs)

        return run

    monkeypatch.setattr(policy, "_sampling_graph", recording_graph)
    cloud, pos = cloud_and_pos()
    previous = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        one = policy.predict(cloud, pos, seed=0)
        assert seen == [1] and torch.get_num_threads() == 2
        monkeypatch.setattr(policy, "num_threads", None)
        np.testing.assert_allclose(policy.predict(cloud, pos, seed=0), one, atol=1e-5)
        assert seen == [1, 2] and torch.get_num_threads() == 2
        monkeypatch.setattr(policy, "num_threads", 0)
        with pytest.raises(ValueError, match="num_threads"):
            policy.predict(cloud, pos, seed=0)
        assert torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(previous)


@pytest.mark.parametrize("env_id", ["HITLD/UnstackCubes-v0", "HITLD/Screwdriver-v0", "HITLD/ShapeMatch-v0"])
def test_culled_camera_gives_the_full_renders_cloud(env_id: str, make_env) -> None:
    from hitld_gym.sim.camera import SimCamera

    env = make_env(env_id).unwrapped
    env.reset(seed=3)
    box = env.task.crop_box
    full = SimCamera(env.world.sim, env.camera.config)
    culled = SimCamera(env.world.sim, env.camera.config, cull_outside=box)
    assert culled.culled_bodies() == [env.world.table]
    table_colour = env.world.sim.getVisualShapeData(env.world.table)[0][7]
    for _ in range(3):  # the arm moves into the box between reads
        a, b = full.read(), culled.read()
        cloud_a = env.pipeline(a.depth, a.rgb, a.intrinsics, a.extrinsics)
        in_box_a = env.pipeline.counts["cropped"]
        cloud_b = env.pipeline(b.depth, b.rgb, b.intrinsics, b.extrinsics)
        assert env.pipeline.counts["cropped"] == in_box_a
        np.testing.assert_array_equal(cloud_a, cloud_b)
        # Fewer pixels to fill and unproject: the table is gone from the culled image only.
        assert np.count_nonzero(b.depth) < np.count_nonzero(a.depth) / 2
        for _ in range(15):
            env.step(np.array([0.6, 0.2, -0.9, 0.0]))
    assert env.world.sim.getVisualShapeData(env.world.table)[0][7] == table_colour


def test_cull_box_is_validated() -> None:
    import pybullet
    from pybullet_utils.bullet_client import BulletClient

    from hitld_gym.sim.camera import SimCamera

    client = BulletClient(connection_mode=pybullet.DIRECT)
    try:
        with pytest.raises(ValueError, match="cull_outside"):
            SimCamera(client, cull_outside=((0.5, 0, 0), (0.2, 1, 1)))
    finally:
        client.disconnect()


def test_bench_loop_json_has_the_breakdown_for_both_rates(capsys: pytest.CaptureFixture[str]) -> None:
    import json

    from hitld_gym.bench.loop import STAGES
    from hitld_gym.cli import main

    assert main(["bench", "loop", "--ticks", "8", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    for key in ("every_1", "every_4"):
        row = result[key]
        assert row["ticks"] == 8 and set(row["ms"]) == set(STAGES)
        # The stages partition each tick's time.
        assert sum(row["ms"].values()) == pytest.approx(1000.0 / row["ticks_per_s"], rel=1e-6)
        assert all(ms >= 0 for stage, ms in row["ms"].items() if stage != "wrappers")
    # One rate: every 4th tick renders and predicts (2 of 8 ticks), the other ticks render nothing.
    assert (result["every_1"]["predictions"], result["every_1"]["camera_reads"]) == (8, 8)
    assert (result["every_4"]["predictions"], result["every_4"]["camera_reads"]) == (2, 2)
    assert result["policy_ms_median"] > 0 and len(result["load_average_before"]) == 3


@pytest.mark.parametrize("env_id", ["HITLD/Reach-v0", "HITLD/UnstackCubes-v0", "HITLD/ShapeMatch-v0"])
def test_reset_from_the_saved_scene_equals_a_fresh_world(env_id: str, make_env) -> None:
    from hitld_gym.experts import make_expert

    fresh = make_env(env_id)
    reused = make_env(env_id)
    # `reused` restores its saved base scene: after another episode with other objects and seeds.
    reused.reset(seed=11)
    for _ in range(30):
        reused.step(np.array([0.3, -0.5, -0.6, 1.0]))
    obs_a, _ = fresh.reset(seed=4)
    obs_b, _ = reused.reset(seed=4)
    expert_a, expert_b = make_expert(fresh.unwrapped), make_expert(reused.unwrapped)
    expert_a.reset()
    expert_b.reset()
    for _ in range(60):
        for key in obs_a:
            np.testing.assert_array_equal(obs_a[key], obs_b[key], err_msg=key)
        obs_a, *_ = fresh.step(expert_a.act().action)
        obs_b, *_ = reused.step(expert_b.act().action)
    assert reused.unwrapped.world.sim.getNumBodies() == fresh.unwrapped.world.sim.getNumBodies()


def test_camera_resolution_keeps_the_view_and_unprojects_onto_the_same_surfaces(make_env) -> None:
    full = make_env("HITLD/UnstackCubes-v0").unwrapped
    low = make_env("HITLD/UnstackCubes-v0", camera_resolution=(128, 96)).unwrapped
    for env in (full, low):
        env.reset(seed=5)
    a, b = full.camera.read(), low.camera.read()
    assert b.depth.shape == (96, 128) and a.depth.shape == (192, 256)
    np.testing.assert_array_equal(a.extrinsics, b.extrinsics)
    # Same pose and vertical field of view: the focal length scales with the pixel count.
    assert b.intrinsics.fy == pytest.approx(a.intrinsics.fy / 2)
    cloud_a = full.point_cloud()
    crop_a = full.pipeline.counts["cropped"]
    cloud_b = low.point_cloud()
    assert low.pipeline.counts["cropped"] < crop_a / 3
    # Every low-resolution point lies on a surface the full render sees: within a full pixel's
    # footprint (about 3 mm here) of its nearest full-resolution point.
    from scipy.spatial import cKDTree

    gap, _ = cKDTree(cloud_a[:, :3]).query(cloud_b[:, :3])
    assert np.percentile(gap, 95) < 0.006
    assert low.observation_space["point_cloud"].shape == full.observation_space["point_cloud"].shape


@pytest.mark.parametrize("bad", [(128,), (128, 96, 3), "128x96", (0, 96), (128.5, 96)])
def test_camera_resolution_is_validated(bad: object) -> None:
    from hitld_gym.sim.camera import CameraConfig

    with pytest.raises(ValueError, match=r"resolution|width and height"):
        CameraConfig().with_resolution(bad)  # type: ignore[arg-type]


def test_eval_and_bench_loop_take_a_camera_resolution(capsys: pytest.CaptureFixture[str]) -> None:
    import json

    from hitld_gym.cli import main

    assert main(["bench", "loop", "--ticks", "4", "--camera-resolution", "128x96", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["every_1"]["camera_resolution"] == [128, 96]
    assert main(["eval", "reach", "--episodes", "1", "--camera-resolution", "96x72", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["env_kwargs"] == {"camera_resolution": [96, 72]}
    with pytest.raises(SystemExit) as exc:
        main(["eval", "reach", "--camera-resolution", "96by72"])
    assert exc.value.code == 2
    assert "WIDTHxHEIGHT" in capsys.readouterr().err


def test_bench_loop_and_eval_take_a_policy_precision(capsys: pytest.CaptureFixture[str]) -> None:
    import json

    from hitld_gym.cli import main

    assert main(["bench", "loop", "--ticks", "4", "--policy-precision", "bfloat16", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["policy_precision"] == "bfloat16"
    with pytest.raises(SystemExit) as exc:
        main(["eval", "screwdriver", "--assist", "hitld", "--policy-precision", "float16"])
    assert exc.value.code == 2
    assert "float32" in capsys.readouterr().err


def test_bench_trial_stages_partition_the_step_and_leave_the_trial_unchanged() -> None:

    bench_trial = load_script("benchmarks/bench_trial.py")
    plain = bench_trial.run(["hitld"], ["Screwdriver"], "P01", 1)
    originals = [getattr(cls, name) for cls, name, _ in bench_trial._TIMED]
    timed = bench_trial.run(["hitld"], ["Screwdriver"], "P01", 1, stages=True)
    assert bench_trial.differences(timed, plain) == []  # timing a stage changes nothing it times
    stages = timed[0]["stage_ms_per_step"]
    assert set(stages) == set(bench_trial.STAGES)
    assert sum(stages.values()) == pytest.approx(timed[0]["ms_per_step"], rel=1e-9)
    # HITL-D renders, perceives and predicts; every stage but the remainder took time.
    assert all(stages[s] > 0 for s in bench_trial.STAGES if s != "rest")
    # The classes are as they were.
    assert [getattr(cls, name) for cls, name, _ in bench_trial._TIMED] == originals


def test_bench_trial_extrapolates_stage_costs_over_a_study(tmp_path) -> None:
    import json

    bench_trial = load_script("benchmarks/bench_trial.py")
    rows = [
        {"method": "a", "steps": 100, "stage_ms_per_step": dict.fromkeys(bench_trial.STAGES, 1.0)},
        {"method": "a", "steps": 300, "stage_ms_per_step": dict.fromkeys(bench_trial.STAGES, 3.0)},
        {"method": "b", "steps": 50, "stage_ms_per_step": dict.fromkeys(bench_trial.STAGES, 2.0)},
    ]
    costs = bench_trial.stage_costs(rows)
    assert costs["a"]["physics"] == pytest.approx(2.5) and costs["b"]["rest"] == pytest.approx(2.0)
    (tmp_path / "trials.csv").write_text("method,steps\na,60000\nb,30000\na,60000\n")
    (tmp_path / "study.json").write_text(json.dumps({"config": {"workers": 2}, "wall_s": 600.0}))
    study = bench_trial.extrapolate(costs, tmp_path)
    # (120000 x 2.5 + 30000 x 2.0) ms on 2 workers = 180 s = 3 minutes per stage.
    assert study["stage_minutes"]["physics"] == pytest.approx(3.0)
    assert study["measured_minutes"] == pytest.approx(10.0) and study["steps"] == {"a": 120000, "b": 30000}
