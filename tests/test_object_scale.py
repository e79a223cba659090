"""The ``object_scale`` perturbation: seeded size variants of the movable task objects that keep every
task physically consistent (resting on the table, masses with the volume, success tests and scripted
experts reading the real sizes), and that leave the nominal episode untouched when off."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import ExitStack, contextmanager

import gymnasium as gym
import numpy as np
import pytest

import hitld_gym  # noqa: F401 (registers the envs)
from hitld_gym.envs.perturb import MAX_OBJECT_SCALE, Perturbations
from hitld_gym.envs.screwdriver import ScrewdriverTask
from hitld_gym.envs.shape_match import ShapeMatchTask
from hitld_gym.envs.sim_env import HITLDSimEnv
from hitld_gym.envs.unstack_cubes import UnstackCubesTask
from hitld_gym.evaluation.robustness import level_env_kwargs, parse_sweep
from hitld_gym.experts import make_expert
from hitld_gym.sim.world import TABLE_TOP_Z
from tests.conftest import run_expert

SPREAD = 0.15
#: Each task's movable bodies (the ones a size variant scales), bottom first.
MOVABLE = {
    "HITLD/UnstackCubes-v0": lambda task: list(task.cubes),
    "HITLD/Screwdriver-v0": lambda task: [task.screwdriver],
    "HITLD/ShapeMatch-v0": lambda task: [task.piece],
}
#: Height (m) of each task's first movable body at its nominal size, lying as built.
NOMINAL_HEIGHT = {
    "HITLD/UnstackCubes-v0": UnstackCubesTask.CUBE_SIZE,
    "HITLD/Screwdriver-v0": 2 * ScrewdriverTask.HANDLE_RADIUS,
    "HITLD/ShapeMatch-v0": 2 * ShapeMatchTask.BAR_HALF[2],
}


@contextmanager
def make(env_id: str, spread: float | None = None, **kwargs) -> Iterator[HITLDSimEnv]:
    """The unwrapped env with ``object_scale=spread`` (None: no perturbations at all), closed after."""
    perturbations = None if spread is None else {"object_scale": spread}
    env = gym.make(env_id, perturbations=perturbations, **kwargs).unwrapped
    try:
        yield env
    finally:
        env.close()


def extents(env: HITLDSimEnv) -> np.ndarray:
    """Axis-aligned extents (m) of each movable body, one row per body."""
    sim = env.world.sim
    boxes = [np.asarray(sim.getAABB(body)) for body in MOVABLE[env.spec.id](env.task)]
    return np.array([hi - lo for lo, hi in boxes])


def masses(env: HITLDSimEnv) -> np.ndarray:
    """Mass (kg) of each movable body."""
    return np.array([env.world.sim.getDynamicsInfo(b, -1)[0] for b in MOVABLE[env.spec.id](env.task)])


def test_off_is_the_nominal_episode() -> None:
    """s = 0 gives the default env's observations, bit for bit, at reset and along the expert's run."""
    with ExitStack() as stack:
        envs = [
            stack.enter_context(make("HITLD/UnstackCubes-v0", spread, obs_mode="pointcloud"))
            for spread in (None, 0.0)
        ]
        runs = []
        for env in envs:
            obs, _ = env.reset(seed=4)
            expert = make_expert(env)
            expert.reset()
            frames = [obs]
            for _ in range(60):
                frames.append(expert.step()[0])
            runs.append(frames)
        for a, b in zip(*runs, strict=True):
            for key in a:
                np.testing.assert_array_equal(a[key], b[key])
        assert envs[1].task.cube_sizes == [envs[1].task.CUBE_SIZE] * 3


@pytest.mark.parametrize("env_id", sorted(MOVABLE))
def test_sizes_vary_per_body_within_the_spread_and_per_seed(env_id: str) -> None:
    with make(env_id, obs_mode="state") as nominal, make(env_id, SPREAD, obs_mode="state") as scaled:
        nominal.reset(seed=0)
        reference, reference_mass = extents(nominal), masses(nominal)
        runs = {}
        for seed in (0, 0, 5):
            scaled.reset(seed=seed)
            runs.setdefault(seed, []).append((extents(scaled), masses(scaled)))
        (ext, mass), (again, _) = runs[0]
        # Each body is one size variant: the same factor along every axis (the bodies rest with the
        # nominal scene's orientation), within the spread, with the mass going with the volume.
        factors = ext / reference
        np.testing.assert_allclose(factors, factors[:, :1].repeat(3, axis=1), atol=3e-3)
        assert np.all((factors > 1 - SPREAD - 1e-3) & (factors < 1 + SPREAD + 1e-3))
        np.testing.assert_allclose(mass / reference_mass, factors[:, 2] ** 3, rtol=1e-2)
        assert not np.allclose(factors, 1.0, atol=1e-3)
        # The same seed draws the same sizes; another seed other sizes.
        np.testing.assert_array_equal(ext, again)
        assert not np.allclose(runs[5][0][0][:, 2], ext[:, 2], atol=1e-3)


def test_each_cube_gets_its_own_size() -> None:
    with make("HITLD/UnstackCubes-v0", SPREAD, obs_mode="state") as env:
        env.reset(seed=3)
        sizes = env.task.cube_sizes
        assert len(set(sizes)) == 3
        np.testing.assert_allclose(extents(env)[:, 2], sizes, atol=1e-4)


@pytest.mark.parametrize("env_id", sorted(MOVABLE))
def test_scaled_objects_rest_on_the_table_after_reset(env_id: str) -> None:
    """Neither sunk into the table nor floating; a cube stands on the real top of the cube below."""
    with make(env_id, MAX_OBJECT_SCALE, obs_mode="state") as env:
        for seed in (0, 1, 2):
            env.reset(seed=seed)
            sim = env.world.sim
            support = TABLE_TOP_Z
            for body in MOVABLE[env_id](env.task):
                lo, hi = (np.asarray(c) for c in sim.getAABB(body))
                assert lo[2] == pytest.approx(support, abs=2e-3)
                assert np.linalg.norm(sim.getBaseVelocity(body)[0]) < 5e-3
                support = hi[2]


@pytest.mark.parametrize("env_id", sorted(MOVABLE))
def test_the_expert_solves_size_variants(env_id: str) -> None:
    with make(env_id, SPREAD, obs_mode="state") as env:
        for seed in (0, 5, 9):  # first factors 1.13, 0.97 and 0.93
            info = run_expert(env, seed)
            assert info["is_success"], (seed, info)


@pytest.mark.parametrize("env_id", sorted(MOVABLE))
@pytest.mark.parametrize("factor", [1 - MAX_OBJECT_SCALE, 1 + MAX_OBJECT_SCALE])
def test_the_expert_solves_the_ends_of_the_range(env_id: str, factor: float) -> None:
    """Every movable object at the smallest (or largest) size the perturbation allows."""
    with make(env_id, obs_mode="state") as env:
        env.world.draw_object_scale = lambda: factor  # every draw at one end of the range
        env.reset(seed=5)
        assert extents(env)[0, 2] == pytest.approx(factor * NOMINAL_HEIGHT[env_id], abs=1e-4)
        info = run_expert(env, 5)
        assert info["is_success"], info


@pytest.mark.parametrize("bad", [-0.05, MAX_OBJECT_SCALE + 0.01, float("nan"), "0.1"])
def test_a_bad_spread_is_refused_by_name(bad: object) -> None:
    with pytest.raises(ValueError, match="object_scale"):
        Perturbations(object_scale=bad)


def test_the_robustness_sweep_takes_object_scale() -> None:
    sweep = parse_sweep("object_scale=0,0.1,0.2")
    assert sweep.levels == ("0", "0.1", "0.2")
    assert level_env_kwargs(sweep.names, ["0.1"]) == {"perturbations": Perturbations(object_scale=0.1)}
    with pytest.raises(ValueError, match="object_scale"):
        parse_sweep("object_scale=0.3")
