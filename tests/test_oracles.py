"""Oracles: the analytic controller solves the task; the SAC oracle trains, saves (no pickle) and reloads."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from srlfd import oracles
from srlfd.cli import main
from srlfd.errors import SrlfdError


def test_analytic_oracle_succeeds_on_seeded_batch():
    result = oracles.evaluate(oracles.AnalyticOracle(), episodes=64, seed=123)
    assert result["episodes"] == 64
    assert result["success_rate"] >= 0.98
    assert result["mean_steps"] < 30


def test_evaluate_independent_of_parallel_envs():
    a = oracles.evaluate(oracles.AnalyticOracle(), episodes=10, seed=7, n_envs=1)
    b = oracles.evaluate(oracles.AnalyticOracle(), episodes=10, seed=7, n_envs=4)
    assert a == b


def test_act_is_batched_deterministic_and_bounded():
    oracle = oracles.load("analytic")
    rng = np.random.default_rng(0)
    state = np.stack(
        [
            rng.uniform(-np.pi, np.pi, 32),
            rng.normal(0, 20, 32),
            rng.uniform(-2.6, 2.6, 32),
            rng.normal(0, 20, 32),
        ],
        -1,
    )
    goal = rng.uniform(-0.15, 0.15, (32, 2))
    batch = oracle.act(state, goal)
    assert batch.shape == (32, 2) and batch.dtype == np.float32
    assert np.all(np.abs(batch) <= 1.0)
    np.testing.assert_array_equal(batch, oracle.act(state, goal))
    np.testing.assert_array_equal(batch[5], oracle.act(state[5], goal[5]))
    with pytest.raises(ValueError, match="state"):
        oracle.act(state[:, :3], goal)


def test_sac_actor_features_match_featurize():
    actor = oracles.SacActor(hidden=(4,))
    obs = np.random.default_rng(0).normal(0, 2, (5, 6)).astype(np.float32)
    feats = torch.from_numpy(oracles.featurize(obs))
    expected = torch.tanh(actor.mu(actor.latent_pi(feats)))
    torch.testing.assert_close(actor(torch.from_numpy(obs)), expected)


def test_sac_oracle_tiny_train_save_load(tmp_path, monkeypatch):
    monkeypatch.setenv("SRLFD_REGISTRY", str(tmp_path))
    torch.set_num_threads(1)
    out = oracles.train_sac(
        steps=300,
        learning_starts=100,
        batch_size=32,
        eval_episodes=4,
        seed=0,
        registry=str(tmp_path),
        command="pytest",
        device="cpu",
    )
    assert sorted(p.name for p in tmp_path.iterdir()) == ["reacher-sac.json", "reacher-sac.safetensors"]
    card = json.loads((tmp_path / "reacher-sac.json").read_text())
    assert card["method"] == "sac-oracle" and card["metrics"]["train_steps"] == 300
    assert 0.0 <= card["metrics"]["success_rate"] <= 1.0
    assert out["metrics"] == card["metrics"]
    oracle = oracles.load("sac")
    a = oracle.act(np.zeros((3, 4)), np.full((3, 2), 0.1))
    assert a.shape == (3, 2) and np.all(np.abs(a) <= 1)
    np.testing.assert_allclose(a[0], oracle.act(np.zeros(4), np.full(2, 0.1)), atol=1e-6)  # BLAS batch vs row


def test_missing_sac_oracle_says_how_to_train(tmp_path, monkeypatch):
    monkeypatch.setenv("SRLFD_REGISTRY", str(tmp_path))
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SrlfdError, match="srlfd oracle train"):
        oracles.load("reacher-sac-missing", registry=str(tmp_path))


def test_cli_eval(capsys):
    assert main(["oracle", "eval", "--oracle", "analytic", "--episodes", "8", "--seed", "3"]) == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert result["oracle"] == "analytic" and result["episodes"] == 8 and result["success_rate"] >= 0.875
