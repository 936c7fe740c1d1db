"""SAC transfer: frame-pair wrappers, the pair replay buffer, encoder checks and short `learn` runs on the Reacher."""

from __future__ import annotations

import csv
import json
import pickle
import re
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium import spaces
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.vec_env import DummyVecEnv

from srlfd.errors import SrlfdError
from srlfd.nn import ConvEncoder, LinearRecurrentEncoder
from srlfd.registry import load_encoder, save_encoder
from srlfd.transfer import sac
from srlfd.transfer.sac_parts import PairConvExtractor, PairFrameReplayBuffer, replay_buffer_bytes
from srlfd.wrappers import EncoderStateVecEnv, FramePairVecEnv, ShapedReward

SIDE = 36  # smallest image the paper's conv stack accepts


class FakeImageEnv(gym.Env):
    """Random uint8 frames, episodes of 2–6 steps that end by termination or truncation (both kinds of done)."""

    def __init__(self) -> None:
        self.observation_space = spaces.Box(0, 255, shape=(SIDE, SIDE, 3), dtype=np.uint8)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self._len = 0
        self._t = 0

    def _frame(self) -> np.ndarray:
        return self.np_random.integers(0, 256, size=(SIDE, SIDE, 3), dtype=np.uint8)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._t, self._len = 0, int(self.np_random.integers(2, 7))
        return self._frame(), {}

    def step(self, action):
        self._t += 1
        end = self._t >= self._len
        terminated = end and self._len % 2 == 0
        return self._frame(), 1.0, terminated, end and not terminated, {"is_success": terminated}


def _fake_venv(n: int = 3, seed: int = 0) -> DummyVecEnv:
    venv = DummyVecEnv([FakeImageEnv] * n)
    venv.seed(seed)
    return venv


def _rollout(wrapper, steps: int, seed: int = 0):
    """Step ``wrapper`` and its raw twin (same seed) side by side; yield (raw frames, wrapped outputs)."""
    raw = _fake_venv(wrapper.num_envs, seed)
    rng = np.random.default_rng(seed)
    frames = raw.reset()
    out = wrapper.reset()
    yield None, frames, out, None, None
    for _ in range(steps):
        actions = rng.uniform(-1, 1, size=(wrapper.num_envs, 2)).astype(np.float32)
        frames_next, _, dones, raw_infos = raw.step(actions)
        out_next, _, dones_w, infos = wrapper.step(actions)
        assert (dones == dones_w).all()
        yield frames, frames_next, out_next, dones, (raw_infos, infos)
        frames = frames_next


def test_encoder_state_equals_encoder_on_two_frames_across_resets():
    torch.manual_seed(0)
    enc = ConvEncoder(4, obs_shape=(SIDE, SIDE, 3)).eval().requires_grad_(False)
    wrapper = EncoderStateVecEnv(_fake_venv(), enc)
    assert wrapper.observation_space.shape == (8,)
    phi = lambda x: enc(torch.from_numpy(np.asarray(x))).numpy()  # noqa: E731
    n_dones = 0
    prev_raw = None
    for prev, cur, out, dones, infos in _rollout(wrapper, 20):
        if prev is None:  # reset: the pair repeats o_0
            np.testing.assert_allclose(out, np.concatenate([phi(cur), phi(cur)], 1), rtol=1e-5, atol=1e-6)
            prev_raw = cur.copy()
            continue
        raw_infos, w_infos = infos
        for i in range(wrapper.num_envs):
            if dones[i]:  # new episode's o_0 twice; the terminal pair is the old episode's (o_{T-1}, o_T)
                n_dones += 1
                np.testing.assert_allclose(
                    out[i],
                    np.concatenate([phi(cur[i : i + 1]), phi(cur[i : i + 1])], 1)[0],
                    rtol=1e-5,
                    atol=1e-6,
                )
                term = raw_infos[i]["terminal_observation"][None]
                want = np.concatenate([phi(prev_raw[i : i + 1]), phi(term)], 1)[0]
                np.testing.assert_allclose(w_infos[i]["terminal_observation"], want, rtol=1e-5, atol=1e-6)
            else:
                want = np.concatenate([phi(prev_raw[i : i + 1]), phi(cur[i : i + 1])], 1)[0]
                np.testing.assert_allclose(out[i], want, rtol=1e-5, atol=1e-6)
        prev_raw = cur.copy()
    assert n_dones >= 5, "the rollout should cross several episode boundaries"


def test_frame_pairs_and_pair_replay_buffer_match_a_plain_buffer():
    wrapper = FramePairVecEnv(_fake_venv(2))
    assert wrapper.observation_space.shape == (2, SIDE, SIDE, 3)
    space, act = wrapper.observation_space, wrapper.action_space
    ours = PairFrameReplayBuffer(14, space, act, device="cpu", n_envs=2)  # 7 slots per env: wraps around
    plain = ReplayBuffer(14, space, act, device="cpu", n_envs=2)
    obs = None
    for step, (_, _, out, dones, infos) in enumerate(_rollout(wrapper, 25)):
        if step == 0:
            obs = out
            continue
        next_obs = out.copy()
        for i in np.flatnonzero(dones):  # what SB3's off-policy loop stores as next_obs
            next_obs[i] = infos[1][i]["terminal_observation"]
        a = np.zeros((2, 2), dtype=np.float32)
        for buf in (ours, plain):
            buf.add(obs, next_obs, a, np.ones(2), dones, infos[1])
        obs = out
        # Every sampleable slot reconstructs the exact pairs SB3's own buffer stores.
        n = ours.buffer_size if ours.full else ours.pos
        valid = [s for s in range(n) if not (ours.full and s == ours.pos)]
        for e in range(2):
            inds, envs = np.array(valid), np.full(len(valid), e)
            o, no = ours.pairs(inds, envs)
            np.testing.assert_array_equal(o, plain.observations[inds, envs])
            np.testing.assert_array_equal(no, plain.next_observations[inds, envs])
    assert ours.full
    assert replay_buffer_bytes(ours) < 0.55 * replay_buffer_bytes(plain)
    batch = ours.sample(8)
    assert batch.observations.shape == (8, 2, SIDE, SIDE, 3) and batch.dones.shape == (8, 1)


def test_shaped_reward_is_minus_scaled_distance():
    from srlfd.envs import make_env

    env = ShapedReward(make_env("reacher", obs_mode="state", goal=(0.1, 0.0)), scale=0.1)
    env.reset(seed=0)
    _, r, terminated, _, info = env.step(np.zeros(2, dtype=np.float32))
    assert r == pytest.approx(-info["distance"] / 0.1 + float(terminated))
    env.close()


def _save(tmp_path, name, experiment, module=None):
    torch.manual_seed(0)
    save_encoder(
        module or ConvEncoder(8),
        name,
        {"method": name.split("-")[0], "experiment": experiment},
        registry=tmp_path,
    )


def test_mismatched_encoders_are_refused_before_training(tmp_path):
    _save(tmp_path, "srlfd-reacher-s16", "reacher")
    _save(tmp_path, "srlfd-reacher-noisy-s16", "reacher-noisy")
    _save(tmp_path, "srlfd-ballistic-s4", "ballistic", LinearRecurrentEncoder(4))
    enc = load_encoder("srlfd-reacher-s16", registry=tmp_path)
    with pytest.raises(
        SrlfdError,
        match="srlfd-reacher-s16 was trained on reacher; use --experiment reacher or srlfd-reacher-noisy-s16",
    ):
        sac.check_encoder(enc, "srlfd-reacher-s16", "reacher-noisy", registry=tmp_path)
    rec = load_encoder("srlfd-ballistic-s4", registry=tmp_path)
    with pytest.raises(SrlfdError, match="trained on ballistic"):
        sac.check_encoder(rec, "srlfd-ballistic-s4", "reacher", registry=tmp_path)
    rec.card["experiment"] = "reacher"
    with pytest.raises(SrlfdError, match="recurrent"):
        sac.check_encoder(rec, "srlfd-ballistic-s4", "reacher", registry=tmp_path)
    cfg = sac.SacConfig(
        encoder="srlfd-reacher-noisy-s16",
        experiment="reacher",
        out=str(tmp_path / "runs"),
        registry=str(tmp_path),
    )
    with pytest.raises(SrlfdError, match="use --experiment reacher-noisy or srlfd-reacher-s16"):
        sac.train(cfg)
    assert not (tmp_path / "runs").exists(), "nothing may be written before the checks pass"
    with pytest.raises(SrlfdError, match="experiment"):
        sac.SacConfig(experiment="ballistic")


@pytest.mark.parametrize(
    "flags, match",
    [
        (["--seed", "-1"], r"--seed must be an integer in \[0, 2147483647\], got -1"),
        (["--seed", str(2**40)], "--seed must be an integer"),
        (["--seed", str(2**64)], "--seed must be an integer"),
        (["--learning-rate", "nan"], r"--learning-rate must be in \(0, 1\], got nan"),
        (["--learning-rate", "inf"], r"--learning-rate must be in \(0, 1\]"),
        (["--gamma", "2"], r"--gamma must be in \[0, 1\], got 2.0"),
        (["--tau", "0"], r"--tau must be in \(0, 1\]"),
        (["--timesteps", str(10**20)], r"--timesteps must be an integer in \[1, 1000000000\]"),
        (["--timesteps", "1e20"], r"--timesteps must be an integer in \[1, 1000000000\]"),
        (["--buffer-size", "-5"], "--buffer-size must be an integer in"),
        (["--ent-coef", "nan"], "--ent-coef must be auto or a finite number"),
    ],
)
def test_sac_flags_are_refused_before_anything_is_written(tmp_path, capsys, flags, match):
    """Issue 16 item 13: one line, exit 2, and no run folder."""
    from srlfd.cli import main

    out = tmp_path / "runs"
    assert main(["transfer", "sac", "--encoder", "ground-truth", "--out", str(out), *flags]) == 2
    err = capsys.readouterr().err
    assert re.search(match, err) and len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert not out.exists()


def test_a_ballistic_encoder_is_refused_without_suggesting_a_ballistic_experiment(tmp_path, capsys):
    """Issue 16 item 13: `--experiment ballistic` is not a choice of `transfer sac`, so it is never suggested."""
    from srlfd.cli import main

    out = tmp_path / "runs"
    assert main(["transfer", "sac", "--encoder", "srlfd-ballistic-s4-k6", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "srlfd-ballistic-s4-k6 is a recurrent encoder trained on ballistic" in err
    assert "--experiment" not in err and "srlfd-reacher-s16" in err and not out.exists()
    _save(tmp_path, "pca-test-s16", "test")  # a frame encoder of a non-Reacher experiment
    enc = load_encoder("pca-test-s16", registry=tmp_path)
    with pytest.raises(SrlfdError, match="trained on test, not on a Reacher experiment") as e:
        sac.check_encoder(enc, "pca-test-s16", "reacher-noisy", registry=tmp_path)
    assert "--experiment" not in str(e.value)


def _short(tmp_path, encoder, **kw):
    cfg = sac.SacConfig(
        encoder=encoder,
        timesteps=120,
        learning_starts=60,
        batch_size=16,
        buffer_size=500,
        eval_every=100,
        eval_episodes=2,
        out=str(tmp_path / "runs"),
        registry=str(tmp_path),
        net_arch=[32, 32],
        seed=3,
        **kw,
    )
    summary = sac.train(cfg)
    folder = sac.run_dir_for(cfg)
    assert summary["status"] == "done" and summary["timesteps_done"] == 120
    assert [e["timesteps"] for e in summary["eval"]] == [100, 120]
    assert all(e["success_rate"] in (0.0, 0.5, 1.0) for e in summary["eval"])  # k successes of 2 episodes
    assert (
        json.loads((folder / "summary.json").read_text())["final_success_rate"]
        == summary["final_success_rate"]
    )
    assert (folder / "agent.zip").is_file() and (folder / "agent_last.zip").is_file()
    assert list(folder.glob("events.out.tfevents.*")), "TensorBoard events must be written in the run folder"
    with open(folder / "progress.csv") as f:
        rows = list(csv.DictReader(f))
    assert (
        "eval/success_rate" in rows[0] and "train/actor_loss" in rows[0]
    )  # rollout/ appears every 4 episodes
    with pytest.raises(SrlfdError, match="already holds a finished run; pass --overwrite"):
        sac.train(cfg)
    return summary


def test_short_learn_ground_truth(tmp_path):
    summary = _short(tmp_path, "ground-truth", reward="sparse")
    assert summary["state_dim"] == 4
    scale = summary["state_scale"]  # (θ1, θ̇1, θ2, θ̇2) over 120 random-ish steps: radians and rad/s move
    assert scale["samples"] == 120 and 0 < scale["std_min"] <= scale["std_median"] <= scale["std_max"]
    goal = np.asarray(summary["goal"])
    assert 0.05 <= np.linalg.norm(goal) <= 0.20, "the task goal follows the env's goal law"
    np.testing.assert_allclose(goal, sac.task_goal(3))
    assert not np.allclose(sac.task_goal(3), sac.task_goal(4)), "each seed is a new task"


def test_short_learn_raw_pixels_trains_phi_end_to_end(tmp_path):
    summary = _short(tmp_path, "raw-pixels", latent_dim=4, n_envs=2)
    assert summary["state_scale"] is None  # frames: no vector state to measure
    assert summary["state_dim"] == 8 and summary["replay_buffer_bytes"] < 500 * 2 * 64 * 64 * 3 * 1.01
    from stable_baselines3 import SAC

    folder = sac.run_dir_for(
        sac.SacConfig(encoder="raw-pixels", seed=3, latent_dim=4, out=str(tmp_path / "runs"))
    )
    agent = SAC.load(folder / "agent.zip", device="cpu")
    assert isinstance(agent.replay_buffer, PairFrameReplayBuffer)
    phi = agent.policy.actor.features_extractor.phi
    assert isinstance(phi, ConvEncoder) and phi.fc.weight.requires_grad


def test_raw_pixels_bf16_extractor_keeps_fp32_features_and_weights():
    space = spaces.Box(0, 255, (2, SIDE, SIDE, 3), np.uint8)
    torch.manual_seed(0)
    fp32 = PairConvExtractor(space, latent_dim=4)
    bf16 = PairConvExtractor(space, latent_dim=4, bf16=True)
    bf16.load_state_dict(fp32.state_dict())
    frames = torch.randint(0, 256, (5, 2, SIDE, SIDE, 3)).float()
    out = bf16(frames)
    assert out.dtype == torch.float32 and out.shape == (5, 8)
    # the conv ran in bf16 (8 mantissa bits): close to fp32, not equal
    want = fp32(frames)
    assert not torch.equal(out, want)
    torch.testing.assert_close(out, want, atol=0.05 * float(want.abs().max()), rtol=0.05)
    out.sum().backward()
    grads = [p.grad for p in bf16.parameters()]
    assert all(g is not None and g.dtype == torch.float32 and torch.isfinite(g).all() for g in grads)
    assert all(p.dtype == torch.float32 for p in bf16.parameters())


def test_raw_pixels_precision_resolves_auto_by_the_device(monkeypatch):
    import srlfd.optim

    for native, want in ((True, "bf16-mixed"), (False, "32-true")):
        monkeypatch.setattr(srlfd.optim, "native_bf16", lambda accelerator="auto", n=native: n)
        assert sac.raw_pixels_precision(sac.SacConfig(encoder="raw-pixels")) == want
    assert sac.raw_pixels_precision(sac.SacConfig(encoder="raw-pixels", precision="32-true")) == "32-true"
    # frozen encoders and the ground truth run fp32 whatever the flag says
    assert (
        sac.raw_pixels_precision(sac.SacConfig(encoder="ground-truth", precision="bf16-mixed")) == "32-true"
    )
    with pytest.raises(SrlfdError, match="--precision 'fp16': use one of auto, 32-true, bf16-mixed"):
        sac.SacConfig(encoder="raw-pixels", precision="fp16")


def test_raw_pixels_precision_checks_the_accelerator_the_device_names(monkeypatch):
    # regression: `--device auto` on a CUDA machine was resolved by the CPU's bf16 flags
    import srlfd.optim

    asked: list[str] = []
    monkeypatch.setattr(
        srlfd.optim, "native_bf16", lambda accelerator="auto": asked.append(accelerator) or True
    )
    for device, want in (("auto", "auto"), ("cuda", "cuda"), ("cuda:1", "cuda"), ("cpu", "cpu")):
        assert sac.raw_pixels_precision(sac.SacConfig(encoder="raw-pixels", device=device)) == "bf16-mixed"
        assert asked.pop() == want


def test_short_learn_raw_pixels_under_bf16_records_it(tmp_path):
    summary = _short(tmp_path, "raw-pixels", latent_dim=4, precision="bf16-mixed")
    assert summary["precision"] == "bf16-mixed" and summary["config"]["precision"] == "bf16-mixed"
    from stable_baselines3 import SAC

    folder = sac.run_dir_for(
        sac.SacConfig(encoder="raw-pixels", seed=3, latent_dim=4, out=str(tmp_path / "runs"))
    )
    agent = SAC.load(folder / "agent.zip", device="cpu")
    assert agent.policy.actor.features_extractor.bf16 and agent.policy.critic.features_extractor.bf16


def test_short_learn_registry_encoder_leaves_it_frozen(tmp_path, monkeypatch):
    _save(tmp_path, "srlfd-reacher-s16", "reacher")
    before = {
        k: v.clone() for k, v in load_encoder("srlfd-reacher-s16", registry=tmp_path).state_dict().items()
    }
    seen = {}
    real_build = sac.build

    def spy(cfg):
        out = real_build(cfg)
        seen["encoder"] = out[3]
        return out

    monkeypatch.setattr(sac, "build", spy)
    summary = _short(tmp_path, "srlfd-reacher-s16")
    assert summary["state_dim"] == 16 and summary["encoder_card"]["name"] == "srlfd-reacher-s16"
    # which file was loaded (issue 16 item 11): the card's path and the sha256 of its weights
    card_path = tmp_path / "srlfd-reacher-s16.json"
    assert summary["encoder_card"]["path"] == str(card_path)
    assert summary["encoder_card"]["sha256"] == json.loads(card_path.read_text())["sha256"]
    after = seen["encoder"].state_dict()
    assert all(torch.equal(before[k], after[k]) for k in before), (
        "the frozen encoder's weights changed in learn()"
    )
    assert not any(p.requires_grad for p in seen["encoder"].parameters())


def _reproduce(argv):
    import argparse

    from srlfd.reproduce import reacher_cli

    parser = argparse.ArgumentParser()
    reacher_cli.add_arguments(parser)
    return reacher_cli.run(parser.parse_args(argv))


def _isolated_registry(tmp_path, monkeypatch):
    """Only tmp_path/reg is searched: the shipped zoo may hold the very encoders these tests expect to be missing."""
    import srlfd.registry
    import srlfd.reproduce.reacher

    (tmp_path / "empty-zoo").mkdir()
    for module in (srlfd.registry, srlfd.reproduce.reacher):  # the reproduction imports the function by name
        monkeypatch.setattr(module, "shipped_zoo", lambda: tmp_path / "empty-zoo")
    monkeypatch.setenv("SRLFD_REGISTRY", str(tmp_path / "reg"))
    monkeypatch.chdir(tmp_path)


def test_reproduce_reacher_plan_skips_what_exists(tmp_path, monkeypatch, capsys):
    _isolated_registry(tmp_path, monkeypatch)
    _save(tmp_path / "reg", "srlfd-reacher-s16", "reacher")
    assert _reproduce(["--budget", "quick", "--dry-run", "--runs", "r", "--registry", "reg"]) == 0
    out = capsys.readouterr().out
    assert "srlfd-reacher-s16: skip, in the registry" in out
    assert "pca-reacher-s16: would run" in out and "configs/reacher/pca-reacher-s16.yaml" in out
    assert "demos reacher: would run" in out and "--train-paths 238 --val-paths 60" in out
    assert "8 SAC runs (0 done already, 8 to run)" in out  # 4 configurations x 2 seeds
    assert "--trainer.max_epochs" not in out  # the configs' own budget (srlfd.budgets), unchanged
    assert "--trainer.logger.init_args.save_dir=r/pretrain" in out  # fit logs stay under the runs root
    # by default a reproduction keeps its own registry under the runs root: the encoder in reg/ is not its own
    assert _reproduce(["--budget", "quick", "--dry-run", "--runs", "r"]) == 0
    assert "srlfd-reacher-s16: would run" in capsys.readouterr().out
    # a run another invocation holds: the plan says so instead of "would run"
    claim = Path("r/logs/sac-reacher-pca-reacher-s16-seed1.claim")
    claim.parent.mkdir(parents=True, exist_ok=True)
    claim.write_text("elsewhere 42")
    assert _reproduce(["--budget", "quick", "--dry-run", "--runs", "r"]) == 0
    assert (
        "sac pca-reacher-s16 reacher seed1: running in another invocation (elsewhere 42)"
        in capsys.readouterr().out
    )


def test_reproduce_reacher_of_another_length_never_writes_among_the_budgets_results(
    tmp_path, monkeypatch, capsys
):
    """Bug: `--budget zoo --timesteps 40000` without --results planned its runs into results/reacher-zoo, where
    the committed 20 000-step summary of each seed is not "done" for 40 000 steps: the run went ahead and its
    summary overwrote the committed one. Runs of another length now default to folders of their own, and
    --sac-args (another SAC) is refused without both folders."""
    from srlfd.reproduce.reacher_cli import folder_tag

    _isolated_registry(tmp_path, monkeypatch)
    assert folder_tag("zoo", 20_000) == "zoo" and folder_tag("zoo", 40_000) == "zoo-40k"
    assert (
        folder_tag("zoo", 40_000, "sac") == "zoo-40k-sac"
        and folder_tag("quick", 12_345) == "quick-12345steps"
        and folder_tag("zoo", 20_000, "analytic") == "zoo-analytic"  # not the zoo's recipes: not its folder
    )
    assert _reproduce(["--budget", "smoke", "--timesteps", "400", "--no-ground-truth", "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert "--timesteps 400 " in out and "--out runs/reproduce-reacher-smoke-400steps " in out
    assert "results/reacher-smoke " not in out
    with pytest.raises(SrlfdError, match="--sac-args changes how SAC learns.*own --results and --runs"):
        _reproduce(["--budget", "smoke", "--sac-args=--normalize-state", "--dry-run"])
    assert _reproduce(["--budget", "smoke", "--sac-args=--normalize-state", "--results", "res", "--runs", "r",
                       "--no-ground-truth", "--dry-run"]) == 0  # fmt: skip
    assert "--normalize-state" in capsys.readouterr().out
    with pytest.raises(SrlfdError, match="--timesteps must be at least 1"):
        _reproduce(["--budget", "smoke", "--timesteps", "-5", "--dry-run"])


def test_reproduce_reacher_on_another_oracle_fits_everything_on_its_own_demonstrations(
    tmp_path, monkeypatch, capsys
):
    """``--oracle sac``: demonstrations of that oracle under their own ids, every encoder refitted on them (the
    shipped zoo's, fitted on the analytic oracle's, are not reused, and SAC looks encoders up in the
    reproduction's registry only), in runs and results folders of their own."""
    from srlfd.reproduce.reacher import BUDGETS, plan
    from srlfd.reproduce.reacher_cli import resolve_budget

    monkeypatch.chdir(tmp_path)
    analytic = plan(BUDGETS["zoo"], 1, tmp_path / "r", 1, [], registry=tmp_path / "reg")
    assert all(f.skip and "shipped in the zoo" in f.skip for f in analytic.fits)  # the real shipped zoo
    sac = resolve_budget("zoo", None, None, oracle="sac")
    p = plan(sac, 1, tmp_path / "r", 1, [], registry=tmp_path / "reg")
    assert not any(f.skip for f in p.fits)
    for f in p.fits:
        dataset = [a for a in f.argv if a.startswith("--data.init_args.dataset=")]
        assert dataset == [f"--data.init_args.dataset=srlfd/{f.experiment}-k16-sac-train-v0"]
    for _label, argv, skip in p.demos:
        assert argv[argv.index("--oracle") + 1] == "sac" and skip is None
    ((_label, argv, _),) = p.oracle
    assert argv[argv.index("--oracle") + 1] == "sac"
    for j in p.sac:
        assert ("--registry" in j.argv) == (j.method not in ("ground-truth", "raw-pixels"))
        if "--registry" in j.argv:
            assert j.argv[j.argv.index("--registry") + 1] == str(tmp_path / "reg")
    assert _reproduce(["--budget", "smoke", "--oracle", "sac", "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert "runs/reproduce-reacher-smoke-sac/pretrain" in out
    assert "--data.init_args.dataset=srlfd/reacher-k16-p2v1-sac-train-v0" in out
    with pytest.raises(SrlfdError, match="must start with a letter"):
        _reproduce(["--budget", "smoke", "--oracle", "p2", "--dry-run"])


def test_reproduce_reacher_fits_each_entry_on_the_demonstrations_of_its_recipe(tmp_path, monkeypatch):
    """The zoo budget runs every config unchanged, so an entry whose recipe names other demonstrations
    (srlfd.budgets.REACHER_PRETRAIN_ENTRIES) gets them: the plan generates and checks each oracle a fit to run
    reads. ``--oracle analytic`` fits every method's own recipe on that oracle's demonstrations alone."""
    from srlfd.budgets import REACHER_PRETRAIN_ENTRIES
    from srlfd.reproduce.reacher import BUDGETS, plan
    from srlfd.reproduce.reacher_cli import resolve_budget

    _isolated_registry(tmp_path, monkeypatch)
    p = plan(BUDGETS["zoo"], 1, tmp_path / "r", 1, [], registry=tmp_path / "reg")
    wanted = {("reacher", "analytic"), ("reacher-noisy", "analytic")}
    for (m, e, s), recipe in REACHER_PRETRAIN_ENTRIES.items():
        wanted |= {(e, o) for o in recipe.oracles}
        (fit,) = [f for f in p.fits if f.label == f"{m}-{e}-s{s}"]
        assert not any(a.startswith(("--data.", "--model.", "--trainer.max_epochs")) for a in fit.argv)
    demos = {
        (argv[argv.index("--experiment") + 1], argv[argv.index("--oracle") + 1]) for _, argv, _ in p.demos
    }
    assert demos == wanted and all(skip is None for _, _, skip in p.demos)
    assert {argv[argv.index("--oracle") + 1] for _, argv, _ in p.oracle} == {o for _, o in wanted}
    analytic = plan(resolve_budget("zoo", ["srlfd"], None, oracle="analytic"), 1, tmp_path / "a", 1, [])
    (noisy,) = [f for f in analytic.fits if f.label == "srlfd-reacher-noisy-s48"]
    for arg in ("--data.init_args.extra_datasets=[]", "--data.init_args.tasks=16", "--model.init_args.tasks=16",
                "--data.init_args.batch_per_task=64", "--model.init_args.lr_schedule=cosine"):  # fmt: skip
        assert arg in noisy.argv
    (clean,) = [f for f in analytic.fits if f.label == "srlfd-reacher-s48"]
    assert "--trainer.max_epochs=24" in clean.argv
    assert "--data.init_args.dataset=srlfd/reacher-k16-train-v0" in clean.argv
    assert {argv[argv.index("--oracle") + 1] for _, argv, _ in analytic.demos} == {"analytic"}


def test_reproduce_reacher_orders_fits_before_their_runs_and_headline_first(tmp_path, monkeypatch):
    from srlfd.reproduce.reacher import BUDGETS, plan

    _isolated_registry(tmp_path, monkeypatch)
    p = plan(BUDGETS["zoo"], 2, tmp_path / "r", 1, [])
    labels = [j.label for j in p.jobs]
    for j in p.sac:  # every SAC run comes after the fit of its encoder
        if j.needs:
            assert labels.index(j.needs) < labels.index(j.label)
    first_48 = min(i for i, j in enumerate(p.jobs) if j.kind == "sac" and j.size == 48)
    assert all(j.size != 48 for j in p.jobs[: first_48 - 1])  # every size-16 job before the first size-48 fit
    assert p.jobs[first_48 - 1].kind == "fit" and p.jobs[first_48 - 1].size == 48
    assert sum(j.kind == "sac" and j.method == "ground-truth" for j in p.jobs) == 2  # clean only
    assert {j.label for j in p.fits} >= {"ae-reacher-noisy-s48", "random-reacher-s48"}  # the whole zoo


def test_reproduce_reacher_smoke_runs_sac_resumes_and_reports_from_results(tmp_path, monkeypatch, capsys):
    _isolated_registry(tmp_path, monkeypatch)
    _save(tmp_path / "reg", "random-reacher-s16", "reacher")  # so oracles, demos and fit are skipped
    argv = [
        "--budget",
        "smoke",
        "--seeds",
        "1",
        "--no-ground-truth",
        "--runs",
        "r",
        "--registry",
        "reg",
        "--results",
        "res",
    ]
    assert _reproduce(argv) == 0
    out = capsys.readouterr().out
    assert "demos reacher: skip" in out and "random-reacher-s16: skip, in the registry" in out
    assert "| random network | 16 | " in out and "| 0.239 ± 0.13 |" in out
    table = (tmp_path / "r" / "report" / "table1.md").read_text()
    assert "random network" in table and "0.239" in table and "(n=1)" in table
    assert (tmp_path / "r" / "report" / "curves.png").is_file()
    result = tmp_path / "res" / "reacher" / "random-reacher-s16" / "seed0.json"
    assert json.loads(result.read_text())["status"] == "done"  # the summary to commit
    card = json.loads((tmp_path / "reg" / "random-reacher-s16.json").read_text())
    assert card["transfer"]["sac"]["seeds"] == [0] and card["transfer"]["sac"]["timesteps"] == 200
    # resume elsewhere: the runs folder is gone, the committed result alone skips the run
    import shutil

    shutil.rmtree(tmp_path / "r")
    assert _reproduce(argv) == 0
    assert "0 to run" in capsys.readouterr().out
    # and the report rebuilds from the results alone
    shutil.rmtree(tmp_path / "r")
    assert _reproduce([*argv, "--report-only"]) == 0
    table = (tmp_path / "r" / "report" / "table1.md").read_text().splitlines()
    assert sum(line.startswith("| random network |") for line in table) == 1  # one Table 1 row


def test_execute_copies_runs_finished_earlier_and_refuses_unfinished_ones(tmp_path, monkeypatch):
    """A run that finished in the runs folder but was not copied among the results (the reproduction was stopped
    in between) is copied by the next invocation; a run that exits 0 with an unfinished summary is a failure, and
    its summary is not copied (it would be committed as a result)."""
    from srlfd.reproduce import reacher

    budget = reacher.BUDGETS["smoke"]
    runs, results = tmp_path / "r", tmp_path / "res"
    jobs = [reacher.sac_job(budget, runs, results, "reacher", "pca", 16, seed, None) for seed in (0, 1)]
    jobs[0].run_dir.mkdir(parents=True)
    (jobs[0].run_dir / "summary.json").write_text(
        json.dumps(_summary(0, [0.2, 0.4], "pca-reacher-s16", "pca") | {"timesteps_done": budget.timesteps})
    )
    jobs = [reacher.sac_job(budget, runs, results, "reacher", "pca", 16, seed, None) for seed in (0, 1)]
    assert jobs[0].skip == "done" and jobs[1].skip is None

    def fake_run(label, argv, log, registry):
        jobs[1].run_dir.mkdir(parents=True)
        interrupted = _summary(1, [0.2], "pca-reacher-s16", "pca") | {
            "status": "interrupted",
            "timesteps_done": 7,
        }
        (jobs[1].run_dir / "summary.json").write_text(json.dumps(interrupted))
        return 1.0

    monkeypatch.setattr(reacher, "_run", fake_run)
    errors = reacher.execute_jobs(jobs, 1, tmp_path / "reg", runs)
    assert json.loads(jobs[0].result.read_text())["eval"][-1]["success_rate"] == 0.4
    assert len(errors) == 1 and "seed1: exited, but its summary says interrupted after 7 of" in errors[0]
    assert not jobs[1].result.exists()


def _summary(seed, rates, encoder="srlfd-reacher-s16", method="srlfd", experiment="reacher", sha="a" * 64):
    return {
        "encoder": encoder,
        "experiment": experiment,
        "seed": seed,
        "state_dim": 16,
        "status": "done",
        "timesteps_done": 200,
        "encoder_card": {"method": method, "sha256": sha} if method != "ground-truth" else None,
        "eval": [{"timesteps": 100 * (i + 1), "success_rate": r} for i, r in enumerate(rates)],
    }


def test_report_compares_with_bootstrap_intervals(tmp_path):
    from srlfd.reproduce.reacher import report

    res = tmp_path / "res"
    for seed in range(5):
        for enc, method, rates in (
            ("srlfd-reacher-s16", "srlfd", [0.5, 0.9 + 0.02 * seed]),
            ("pca-reacher-s16", "pca", [0.3, 0.5 + 0.05 * seed]),
            ("vae-reacher-s16", "vae", [0.3, 0.85 + 0.05 * seed]),
        ):
            path = res / "reacher" / enc / f"seed{seed}.json"
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(json.dumps(_summary(seed, rates, enc, method, sha=method[0] * 64)))
    text = report(res, tmp_path / "out", "zoo", timesteps=200)
    rows = {line.split("|")[2].strip(): line for line in text.splitlines() if line.startswith("| reacher |")}
    assert rows["PCA"].rstrip(" |").endswith("holds")  # 0.94 vs 0.60, no overlap at all
    assert rows["VAE"].rstrip(" |").endswith("tie")  # 0.94 vs 0.95: the interval contains 0
    assert "0.940 ± 0.032" in text  # SRLfD's mean ± sample std of the final evaluations
    assert (tmp_path / "out" / "curves.png").is_file()


def test_report_gives_no_interval_or_verdict_below_three_seeds(tmp_path):
    from srlfd.reproduce.reacher import report

    res = tmp_path / "res"
    for seed in range(2):
        for enc, method, rates in (
            ("srlfd-reacher-s16", "srlfd", [0.5, 0.9]),
            ("pca-reacher-s16", "pca", [0.3, 0.5]),
        ):
            path = res / "reacher" / enc / f"seed{seed}.json"
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(json.dumps(_summary(seed, rates, enc, method, sha=method[0] * 64)))
    text = report(res, tmp_path / "out", "zoo", timesteps=200)
    assert "| 0.900 ± 0.000 (n=2) |" in text and "IQM 0" not in text
    assert "too few seeds (2 vs 2" in text and "| holds |" not in text


def test_report_refuses_seeds_of_one_configuration_with_other_sac_settings(tmp_path):
    """A run made with the authors' update schedule copied beside default-SAC seeds would silently blend two
    experiments into one cell: the report names the runs and the setting instead."""
    from srlfd.errors import SrlfdError
    from srlfd.reproduce.reacher import report

    res = tmp_path / "res"
    for seed, (freq, steps) in enumerate(((1, 1), (1, 1), (100, 64))):
        path = res / "reacher" / "ground-truth" / f"seed{seed}.json"
        path.parent.mkdir(parents=True, exist_ok=True)
        s = _summary(seed, [0.5, 1.0], "ground-truth", "ground-truth")
        s["config"] = {"seed": seed, "out": f"runs/{seed}", "train_freq": freq, "gradient_steps": steps}
        path.write_text(json.dumps(s))
    with pytest.raises(
        SrlfdError, match=r"gradient_steps: 1 vs 64, train_freq: 1 vs 100.*own --results folder"
    ):
        report(res, tmp_path / "out", "zoo", timesteps=200)
    # one setting for every seed (seed and out differ per run): reported, and the header says how SAC differed
    (res / "reacher" / "ground-truth" / "seed2.json").unlink()
    for seed in range(2):
        path = res / "reacher" / "ground-truth" / f"seed{seed}.json"
        s = json.loads(path.read_text())
        s["config"].update(train_freq=100, gradient_steps=64)
        path.write_text(json.dumps(s))
    text = report(res, tmp_path / "out", "zoo", timesteps=200)
    assert (
        "other than `srlfd transfer sac`'s defaults: ground truth: train_freq=100, gradient_steps=64" in text
    )


def test_a_pass_through_value_may_start_with_a_dash(tmp_path, monkeypatch, capsys):
    """Bug: the README's `srlfd reproduce reacher … --sac-args "--normalize-state"` failed with "argument
    --sac-args: expected one argument" (argparse takes a word starting with '-' for an option); only
    `--sac-args=--normalize-state` worked. The word after an option that takes one value is now its value unless
    it is one of the command's own options."""
    from srlfd.cli import main

    _isolated_registry(tmp_path, monkeypatch)
    argv = [
        "reproduce",
        "reacher",
        "--budget",
        "smoke",
        "--no-ground-truth",
        "--results",
        "res",
        "--runs",
        "r",
    ]
    assert (
        main([*argv, "--sac-args", "--normalize-state", "--fit-args", "--trainer.max_steps=3", "--dry-run"])
        == 0
    )
    out = capsys.readouterr().out
    sac_lines = [line for line in out.splitlines() if line.lstrip().startswith("sac ")]
    assert sac_lines and all(line.endswith("--normalize-state") for line in sac_lines)
    assert "--trainer.max_steps=3" in out
    # an option of the command itself is still an option, so a missing value stays argparse's one-line error
    with pytest.raises(SystemExit):
        main([*argv, "--sac-args", "--dry-run"])
    assert "--sac-args: expected one argument" in capsys.readouterr().err


def test_reproduce_reacher_sac_args_reach_every_sac_run(tmp_path, monkeypatch, capsys):
    _isolated_registry(tmp_path, monkeypatch)
    argv = [
        "--budget",
        "quick",
        "--dry-run",
        "--runs",
        "r",
        "--results",
        "res",
        "--sac-args",
        "--train-freq 100 --gradient-steps 64",
    ]
    assert _reproduce(argv) == 0
    sac = [line for line in capsys.readouterr().out.splitlines() if line.lstrip().startswith("sac ")]
    assert len(sac) == 8 and all(line.endswith("--train-freq 100 --gradient-steps 64") for line in sac)


def test_normalize_state_standardises_what_sac_sees_and_saves_the_statistics(tmp_path, monkeypatch):
    """``--normalize-state``: SAC learns from a standardised state, evaluation uses the training statistics
    (frozen), and the statistics are saved beside the agent."""
    from stable_baselines3.common.vec_env import VecNormalize

    _save(tmp_path, "random-reacher-s16", "reacher")
    seen = {}
    real_build = sac.build

    def spy(cfg):
        out = real_build(cfg)
        seen["model"], seen["train"], seen["eval"] = out[0], out[1], out[2]
        return out

    monkeypatch.setattr(sac, "build", spy)
    summary = _short(tmp_path, "random-reacher-s16", normalize_state=True)
    train_env, eval_env = seen["train"], seen["eval"]
    assert isinstance(train_env, VecNormalize) and train_env.training and not train_env.norm_reward
    assert isinstance(eval_env, VecNormalize) and not eval_env.training
    assert train_env.obs_rms.count > 100, "the running statistics must have seen the training steps"
    np.testing.assert_allclose(eval_env.obs_rms.mean, train_env.obs_rms.mean)  # synced before evaluating
    assert "standardised" in summary["state"] and summary["config"]["normalize_state"] is True
    folder = sac.run_dir_for(sac.SacConfig(encoder="random-reacher-s16", seed=3, out=str(tmp_path / "runs")))
    with open(folder / "vecnormalize.pkl", "rb") as f:
        saved = pickle.load(f)
    np.testing.assert_allclose(saved.obs_rms.mean, train_env.obs_rms.mean)
    # SB3 stores the raw features and standardises the mini-batches it samples with the current statistics
    model = seen["model"]
    assert model._vec_normalize_env is train_env
    raw = model.replay_buffer.sample(64).observations.numpy()
    batch = model.replay_buffer.sample(64, env=model._vec_normalize_env).observations.numpy()
    assert float(np.median(raw.std(axis=0))) < 0.3 < float(np.median(batch.std(axis=0))) < 3.0
    assert summary["state_scale"]["std_median"] == pytest.approx(float(np.median(raw.std(axis=0))), rel=0.5)


def test_normalize_state_is_refused_for_raw_pixels(tmp_path):
    with pytest.raises(SrlfdError, match="--normalize-state standardises a vector state"):
        sac.SacConfig(encoder="raw-pixels", normalize_state=True)


@pytest.mark.parametrize(
    "timesteps, config, key",
    [
        (40_000, {}, "sac-40k"),
        (20_000, {"normalize_state": True}, None),
        (20_000, {"train_freq": 100, "gradient_steps": 64}, None),
    ],
)
def test_side_experiments_never_overwrite_the_shipped_cards_transfer_results(
    tmp_path, monkeypatch, timesteps, config, key
):
    """`--report-only --budget zoo` of a side experiment's results (longer SAC, another SAC setting) wrote them
    onto the shipped cards, replacing the zoo's 5-seed results with, e.g., 2 seeds of 40 000 steps. The shipped
    cards' ``sac`` holds the zoo budget's results only; the same SAC run longer goes beside it (``sac-40k``, with
    its own command), other SAC settings stay off the shipped cards; other registries (the side experiment's
    own) still get theirs."""
    import srlfd.reproduce.reacher as rr

    zoo, own = tmp_path / "zoo", tmp_path / "own"
    for folder in (zoo, own):
        _save(folder, "srlfd-reacher-s16", "reacher")
    sha = json.loads((zoo / "srlfd-reacher-s16.json").read_text())["sha256"]
    monkeypatch.setattr(rr, "shipped_zoo", lambda: zoo)
    res = tmp_path / "res"

    def write(steps, cfg):
        for seed in range(3):
            s = _summary(seed, [0.5, 0.9], sha=sha)
            s["timesteps_done"] = steps
            s["eval"] = [
                {"timesteps": steps // 2 * (i + 1), "success_rate": r} for i, r in enumerate([0.5, 0.9])
            ]
            s["config"] = {"seed": seed, **cfg}
            path = res / "reacher" / "srlfd-reacher-s16" / f"seed{seed}.json"
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(json.dumps(s))

    write(20_000, {})  # the zoo budget's own results reach the shipped card
    rr.report(res, tmp_path / "out", "zoo", cards=[zoo])
    zoo_sac = json.loads((zoo / "srlfd-reacher-s16.json").read_text())["transfer"]["sac"]
    assert zoo_sac["seeds"] == [0, 1, 2] and zoo_sac["timesteps"] == 20_000
    write(timesteps, config)
    text = rr.report(res, tmp_path / "out", "zoo", timesteps=timesteps, cards=[own, zoo])
    transfer = json.loads((zoo / "srlfd-reacher-s16.json").read_text())["transfer"]
    assert transfer["sac"] == zoo_sac  # never replaced by a side experiment
    if key is None:
        assert set(transfer) == {"sac"}
        assert "shipped cards left as they are for 1 configuration(s)" in text
    else:
        assert set(transfer) == {"sac", key} and transfer[key]["timesteps"] == timesteps
        assert transfer[key]["command"] == f"srlfd reproduce reacher --budget zoo --timesteps {timesteps}"
        assert "left as they are" not in text
    assert (
        json.loads((own / "srlfd-reacher-s16.json").read_text())["transfer"]["sac"]["timesteps"] == timesteps
    )


def _interrupt_at(monkeypatch, step: int) -> None:
    """Make the next run raise KeyboardInterrupt (Ctrl-C) once it reaches ``step`` env steps."""
    real = sac.SuccessEval._on_step

    def on_step(self):
        if self.num_timesteps >= step:
            raise KeyboardInterrupt
        return real(self)

    monkeypatch.setattr(sac.SuccessEval, "_on_step", on_step)


def _resume_cfg(tmp_path, **kw):
    base = dict(
        encoder="ground-truth",
        timesteps=120,
        learning_starts=20,
        batch_size=16,
        buffer_size=500,
        eval_every=50,
        eval_episodes=2,
        out=str(tmp_path / "runs"),
        net_arch=[32, 32],
        seed=3,
        progress=False,
    )
    return sac.SacConfig(**{**base, **kw})


def test_an_interrupted_sac_run_resumes_from_its_last_evaluation(tmp_path, monkeypatch, capsys):
    """A run killed at 75 of 120 steps lost everything (the buffer was not kept): it now continues from the
    evaluation at 50 with that checkpoint's agent and replay buffer, and keeps the evaluations it had."""
    cfg = _resume_cfg(tmp_path)
    folder = sac.run_dir_for(cfg)
    with monkeypatch.context() as m:
        _interrupt_at(m, 75)
        with pytest.raises(KeyboardInterrupt):
            sac.train(cfg)
    before = json.loads((folder / "summary.json").read_text())
    assert before["status"] == "interrupted" and [e["timesteps"] for e in before["eval"]] == [50]
    # SB3 stores a step's transition after the callbacks ran: the checkpoint at step 50 holds 49
    assert (
        before["checkpoint"] == {"timesteps": 50, "buffer": 49} and (folder / "replay_buffer.pkl").is_file()
    )
    summary = sac.train(cfg)
    assert "resuming the interrupted run at step 50 of 120" in capsys.readouterr().err
    assert (
        summary["status"] == "done" and summary["timesteps_done"] == 120 and summary["resumed_from"] == [50]
    )
    assert [e["timesteps"] for e in summary["eval"]] == [50, 100, 120]
    assert summary["eval"][0] == before["eval"][0]
    # the restored buffer: 49 transitions from before the interruption + 70 after (a fresh one would hold 70)
    assert summary["state_scale"]["samples"] == 119
    assert not (folder / "replay_buffer.pkl").exists() and "checkpoint" not in summary
    assert (folder / "progress-upto50.csv").is_file() and (folder / "progress.csv").is_file()


def test_a_resumed_run_killed_before_its_next_evaluation_resumes_again(tmp_path, monkeypatch, capsys):
    """Bug: the resumed run's summary dropped the checkpoint until its next evaluation, so a second interruption
    in between (a raw-pixels evaluation is ~20 min away) started the run over from step 0."""
    cfg = _resume_cfg(tmp_path)
    folder = sac.run_dir_for(cfg)
    for stop in (75, 90):  # the second stop comes before the evaluation at 100
        with monkeypatch.context() as m:
            _interrupt_at(m, stop)
            with pytest.raises(KeyboardInterrupt):
                sac.train(cfg)
    assert json.loads((folder / "summary.json").read_text())["checkpoint"] == {"timesteps": 50, "buffer": 49}
    summary = sac.train(cfg)
    assert capsys.readouterr().err.count("resuming the interrupted run at step 50 of 120") == 2
    assert summary["resumed_from"] == [50, 50] and summary["timesteps_done"] == 120
    assert [e["timesteps"] for e in summary["eval"]] == [50, 100, 120]


def test_a_run_is_not_resumed_with_other_settings_or_with_no_resume(tmp_path, monkeypatch, capsys):
    cfg = _resume_cfg(tmp_path)
    folder = sac.run_dir_for(cfg)
    with monkeypatch.context() as m:
        _interrupt_at(m, 75)
        with pytest.raises(KeyboardInterrupt):
            sac.train(cfg)
    other = _resume_cfg(tmp_path, learning_rate=3e-4)
    summary = sac.train(other)
    assert "not resuming the unfinished run (its settings differ (learning_rate: 0.001 vs 0.0003))" in (
        capsys.readouterr().err
    )
    assert summary["resumed_from"] == [] and summary["state_scale"]["samples"] == 120
    # --no-resume: no buffer is kept, so nothing is resumed after an interruption
    quiet = _resume_cfg(tmp_path, resume=False, overwrite=True)
    with monkeypatch.context() as m:
        _interrupt_at(m, 75)
        with pytest.raises(KeyboardInterrupt):
            sac.train(quiet)
    assert not (folder / "replay_buffer.pkl").exists()
    assert sac.train(_resume_cfg(tmp_path, resume=False))["resumed_from"] == []


def test_seeds_that_differ_only_in_where_they_ran_share_a_cell(tmp_path):
    """``--no-resume`` (or another --threads / --out) says nothing about how SAC learned: such seeds are one
    configuration, not a mix of SAC settings."""
    from srlfd.reproduce.reacher import load_results

    res = tmp_path / "res"
    for seed, place in enumerate(({"resume": True}, {"resume": False, "threads": 2}, {"out": "elsewhere"})):
        path = res / "reacher" / "ground-truth" / f"seed{seed}.json"
        path.parent.mkdir(parents=True, exist_ok=True)
        s = _summary(seed, [0.5, 1.0], "ground-truth", "ground-truth")
        s["config"] = {"seed": seed, "learning_rate": 1e-3, **place}
        path.write_text(json.dumps(s))
    (cell,) = load_results(res, timesteps=200)
    assert sorted(cell.finals) == [0, 1, 2] and cell.sac_settings == {}


def test_two_invocations_on_one_runs_folder_share_its_jobs(tmp_path, monkeypatch):
    """A job claimed by a live process (another invocation) is skipped, not run twice; a claim left by a dead
    process (a killed invocation) is taken over; a run another invocation finished after this plan was made is not
    rerun; the claims this invocation took are released when its jobs end."""
    import os
    import socket
    import subprocess
    import sys

    from srlfd import claims
    from srlfd.reproduce import reacher

    budget = reacher.BUDGETS["smoke"]
    runs, results = tmp_path / "r", tmp_path / "res"
    jobs = [reacher.sac_job(budget, runs, results, "reacher", "pca", 16, seed, None) for seed in range(3)]
    host = socket.gethostname()
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    jobs[1].log.parent.mkdir(parents=True, exist_ok=True)
    jobs[1].log.with_suffix(".claim").write_text(f"{host} {dead.pid}")  # its lock went with its process
    other = subprocess.Popen(  # another invocation, running seed 0
        [sys.executable, "-c",
         "import sys, time; from pathlib import Path; from srlfd import claims; "
         "print(claims.claim(Path(sys.argv[1])), flush=True); time.sleep(60)", str(jobs[0].log.with_suffix(".claim"))],
        stdout=subprocess.PIPE, text=True,
    )  # fmt: skip
    assert other.stdout.readline().strip() == "None"
    ran: list[str] = []

    def fake_run(label, argv, log, registry):
        ran.append(label)
        assert log.with_suffix(".claim").read_text() == f"{host} {os.getpid()}"  # held while it runs
        job = next(j for j in jobs if j.label == label)
        job.run_dir.mkdir(parents=True)
        done = _summary(job.seed, [0.5], "pca-reacher-s16", "pca") | {"timesteps_done": budget.timesteps}
        (job.run_dir / "summary.json").write_text(json.dumps(done))
        # meanwhile another invocation finishes seed 2
        jobs[2].result.parent.mkdir(parents=True, exist_ok=True)
        jobs[2].result.write_text(json.dumps(done | {"seed": 2}))
        return 1.0

    monkeypatch.setattr(reacher, "_run", fake_run)
    try:
        assert reacher.execute_jobs(jobs, 1, tmp_path / "reg", runs) == []
        assert ran == ["sac pca-reacher-s16 reacher seed1"]
        assert jobs[1].result.is_file() and not jobs[1].log.with_suffix(".claim").exists()
        held = f"{host} {other.pid}"
        assert jobs[0].log.with_suffix(".claim").read_text() == held  # not ours: left alone
        assert claims.held_by(jobs[0].log.with_suffix(".claim")) == held  # what --dry-run says
    finally:
        other.kill()
        other.wait()
    assert claims.held_by(jobs[0].log.with_suffix(".claim")) is None  # killed: its claim is free at once


def test_two_takeovers_of_one_stale_claim_leave_one_holder(tmp_path, monkeypatch):
    """Two invocations that find the same killed process's claim at the same moment: exactly one takes it over.
    The interleaving is forced: while this process judges the stale claim, another process claims the same file
    (it was: both removed the stale file, the second removing the first's fresh claim, and both ran the job)."""
    import socket
    import subprocess
    import sys

    from srlfd import claims

    path = tmp_path / "job.claim"
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    path.write_text(f"{socket.gethostname()} {dead.pid}")
    other: dict[str, Any] = {}
    real_hostname = socket.gethostname

    def judged_while_another_claims():  # the stale claim's host is compared with this one's: the moment it is judged
        if "p" not in other:  # the other invocation claims now, and holds its claim for a while if it got it
            other["p"] = subprocess.Popen(
                [sys.executable, "-c",
                 "import sys, time; from pathlib import Path; from srlfd import claims; "
                 "h = claims.claim(Path(sys.argv[1])); print('held' if h is None else 'refused', flush=True); "
                 "time.sleep(5 if h is None else 0)", str(path)],
                stdout=subprocess.PIPE, text=True,
            )  # fmt: skip
            other["said"] = other["p"].stdout.readline().strip()
        return real_hostname()

    monkeypatch.setattr(socket, "gethostname", judged_while_another_claims)
    mine = claims.claim(path)
    try:
        assert "p" in other, "the stale claim was not judged"
        holders = [mine is None, other["said"] == "held"]
        assert holders.count(True) == 1, f"this process: {mine!r}, the other: {other['said']}"
    finally:
        other["p"].kill()
        other["p"].wait()
        claims.release(path)


def test_claims_on_a_filesystem_without_locks_fall_back_to_the_text(tmp_path, monkeypatch):
    """Where ``flock`` fails with ENOLCK (an NFS mount without a lock daemon), a claim still excludes: the file's
    ``host pid`` of a live process holds it, a dead process's does not."""
    import errno
    import fcntl
    import os
    import socket
    import subprocess
    import sys

    from srlfd import claims

    def no_locks(fd, op):
        raise OSError(errno.ENOLCK, "No locks available")

    monkeypatch.setattr(fcntl, "flock", no_locks)
    path = tmp_path / "job.claim"
    assert claims.claim(path) is None
    me = f"{socket.gethostname()} {os.getpid()}"
    assert claims.claim(path) == me and claims.held_by(path) == me
    claims.release(path)
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    path.write_text(f"{socket.gethostname()} {dead.pid}")
    assert claims.held_by(path) is None and claims.claim(path) is None
    claims.release(path)
    assert not path.exists()


def test_a_claim_is_exclusive_and_released_only_by_its_holder(tmp_path):
    """``claims.claim`` succeeds once; a second claim while the first is held names the holder."""
    import os
    import socket

    from srlfd import claims

    path = tmp_path / "job.claim"
    assert claims.claim(path) is None
    assert claims.claim(path) == f"{socket.gethostname()} {os.getpid()}"
    assert claims.held_by(path) == f"{socket.gethostname()} {os.getpid()}"
    claims.release(path)
    assert not path.exists() and claims.held_by(path) is None
    path.write_text("elsewhere 1")  # another host's claim is trusted
    assert claims.claim(path) == "elsewhere 1"
    claims.release(path)
    assert path.read_text() == "elsewhere 1"
