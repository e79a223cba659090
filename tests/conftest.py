"""Shared fixtures: every sim env id, built through gym.make as users do; loading a script."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

import gymnasium as gym
import pytest
import torch

import hitld_gym
from hitld_gym.experts import make_expert

SIM_IDS = sorted(hitld_gym.SIM_ENVS)
ROOT = Path(__file__).resolve().parents[1]


def load_script(relative: str, name: str | None = None) -> ModuleType:
    """The repository's script at ``relative`` (e.g. ``"scripts/grip_creep.py"``) as a module named
    ``name`` (default: the file's stem), registered in ``sys.modules`` so that its dataclasses and
    worker processes find it."""
    path = ROOT / relative
    spec = importlib.util.spec_from_file_location(name or path.stem, path)
    assert spec is not None and spec.loader is not None, path
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def one_torch_thread():
    """Run a module's tests on one torch thread (small networks gain nothing from more, and results
    do not depend on the machine's core count); restore the setting for other modules."""
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(previous)


@pytest.fixture
def make_env():
    """Factory that closes every env it made at the end of the test."""
    made: list[gym.Env] = []

    def _make(env_id: str = "HITLD/Reach-v0", **kwargs):
        env = gym.make(env_id, **kwargs)
        made.append(env)
        return env

    yield _make
    for env in made:
        env.close()


def run_expert(env, seed: int, max_steps: int = 3600) -> dict:
    """Reset the unwrapped ``env`` with ``seed``, let its scripted expert act; return the last info."""
    env.reset(seed=seed)
    expert = make_expert(env)
    expert.reset()
    info: dict = {}
    for _ in range(max_steps):
        _, _, terminated, truncated, info = expert.step()
        if terminated or truncated:
            break
    return info


def settle(env, seconds: float = 0.5) -> dict:
    """Step the unwrapped ``env``'s world with the arm holding still; return the task's info."""
    env.task.settle(env.world, seconds)
    return env._info(env.task.evaluate(env.robot))
