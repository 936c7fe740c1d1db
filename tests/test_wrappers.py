"""Frozen-encoder wrappers (gymnasium, vector, SB3), numpy inputs to encoders, and the README's SAC example."""

from __future__ import annotations

import re
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium import spaces
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import AutoresetMode, SyncVectorEnv
from gymnasium.wrappers import FrameStackObservation

import srlfd
from srlfd.errors import SrlfdError
from srlfd.nn import ConvEncoder, LinearRecurrentEncoder, PCAEncoder
from srlfd.registry import load_encoder, save_encoder
from srlfd.wrappers import FrozenEncoder, FrozenEncoderVector

SIDE = 36  # smallest image the paper's conv stack accepts
ROOT = Path(__file__).resolve().parent.parent
EXAMPLE = ROOT / "docs" / "examples" / "sac_on_zoo_encoder.py"
TOL = {"rtol": 1e-5, "atol": 1e-6}


class FakeImageEnv(gym.Env):
    """Random uint8 frames; episodes of 2–6 steps end by termination (even lengths) or truncation (odd)."""

    metadata = {"render_modes": []}

    def __init__(self) -> None:
        self.observation_space = spaces.Box(0, 255, shape=(SIDE, SIDE, 3), dtype=np.uint8)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self._t = self._len = 0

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
        return self._frame(), 1.0, terminated, end and not terminated, {}


class FakeBallisticEnv(gym.Env):
    """Float (x, y) measurements in m, 4–8 steps per episode: what a recurrent (ballistic) encoder reads."""

    def __init__(self) -> None:
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(2,), dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
        self._t = self._len = 0

    def _obs(self) -> np.ndarray:
        return self.np_random.normal(size=2).astype(np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._t, self._len = 0, int(self.np_random.integers(4, 9))
        return self._obs(), {}

    def step(self, action):
        self._t += 1
        return self._obs(), 0.0, False, self._t >= self._len, {}


class RecordFrames(gym.ObservationWrapper):
    """Keeps every raw observation the wrapped env emits, in order (reset ones included)."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.frames: list[np.ndarray] = []

    def observation(self, observation):
        self.frames.append(np.array(observation))
        return observation


def _conv(latent: int = 4, seed: int = 0) -> ConvEncoder:
    torch.manual_seed(seed)
    return ConvEncoder(latent, obs_shape=(SIDE, SIDE, 3)).eval().requires_grad_(False)


def _phi(enc, frame: np.ndarray) -> np.ndarray:
    with torch.no_grad():
        return enc(torch.from_numpy(np.asarray(frame)[None])).numpy()[0]


# ------------------------------------------------------------------------------------------- FrozenEncoder
def test_frozen_encoder_states_are_phi_of_the_two_frames_across_terminations_truncations_and_resets():
    enc = _conv()
    raw = RecordFrames(FakeImageEnv())
    env = FrozenEncoder(raw, enc)
    assert env.observation_space == spaces.Box(-np.inf, np.inf, (8,), np.float32)
    rng = np.random.default_rng(0)
    ends = {"terminated": 0, "truncated": 0}
    obs, _ = env.reset(seed=0)
    for _episode in range(12):
        first = raw.frames[-1]
        np.testing.assert_allclose(obs, np.concatenate([_phi(enc, first), _phi(enc, first)]), **TOL)
        assert obs.dtype == np.float32 and obs in env.observation_space
        done = False
        while not done:
            prev = raw.frames[-1]
            obs, _, terminated, truncated, _ = env.step(rng.uniform(-1, 1, 2).astype(np.float32))
            np.testing.assert_allclose(
                obs, np.concatenate([_phi(enc, prev), _phi(enc, raw.frames[-1])]), **TOL
            )
            ends["terminated"] += terminated
            ends["truncated"] += truncated
            done = terminated or truncated
        obs, _ = env.reset()
    assert ends["terminated"] >= 2 and ends["truncated"] >= 2, ends


@pytest.mark.filterwarnings("ignore:.*(infinity|unwrapped):UserWarning")  # the state is unbounded; a wrapper
def test_frozen_encoder_passes_gymnasium_check_env():
    check_env(FrozenEncoder(FakeImageEnv(), _conv()), skip_render_check=True)
    check_env(
        FrozenEncoder(FakeBallisticEnv(), LinearRecurrentEncoder(3, seed=0, init_std=0.5)),
        skip_render_check=True,
    )


def test_recurrent_encoder_state_is_s_t_from_a_fresh_seeded_initial_state():
    enc = LinearRecurrentEncoder(3, init_std=0.5, seed=1).eval().requires_grad_(False)
    raw = RecordFrames(FakeBallisticEnv())
    env = FrozenEncoder(raw, enc)
    assert env.observation_space.shape == (3,)
    for seed in (5, 5, 6):
        obs, _ = env.reset(seed=seed)
        states = [obs]
        done = False
        while not done:
            obs, _, terminated, truncated, _ = env.step(np.zeros(1, np.float32))
            states.append(obs)
            done = terminated or truncated
        s0 = enc.initial_state(1, generator=torch.Generator().manual_seed(seed))
        want = enc.unroll(torch.from_numpy(np.stack(raw.frames[-len(states) :]))[None], s0)[0]
        np.testing.assert_allclose(np.stack(states), want.numpy(), **TOL)
    assert len({tuple(np.round(o, 6)) for o in [env.reset(seed=5)[0], env.reset(seed=5)[0]]}) == 1


def test_frozen_encoder_loads_a_registry_name(tmp_path):
    enc = _conv(seed=3)
    save_encoder(enc, "srlfd-fake-s8", {"method": "srlfd", "experiment": "fake"}, registry=tmp_path)
    env = FrozenEncoder(RecordFrames(FakeImageEnv()), "srlfd-fake-s8", registry=tmp_path)
    obs, _ = env.reset(seed=0)
    frame = env.env.frames[-1]
    np.testing.assert_allclose(obs, np.concatenate([_phi(enc, frame)] * 2), **TOL)
    assert env.encoder.card["name"] == "srlfd-fake-s8" and not env.encoder.training


def test_mismatched_observations_are_refused_with_the_fix():
    with pytest.raises(SrlfdError, match=r"expects \(64, 64, 3\).*image_size=64"):
        FrozenEncoder(FakeImageEnv(), ConvEncoder(4))
    state_env = gym.make("CartPole-v1")
    with pytest.raises(SrlfdError, match="obs_mode='pixels'"):
        FrozenEncoder(state_env, _conv())
    with pytest.raises(SrlfdError, match="not an srlfd encoder"):
        FrozenEncoder(FakeImageEnv(), torch.nn.Linear(2, 2))  # type: ignore[arg-type]


# ------------------------------------------------------------------------------------------- vector envs
def _rollout_vector(envs, steps: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    obs, _ = envs.reset(seed=seed)
    out = [(obs, None, None)]
    for _ in range(steps):
        obs, _, term, trunc, info = envs.step(rng.uniform(-1, 1, (envs.num_envs, 2)).astype(np.float32))
        out.append((obs, term | trunc, info))
    return out


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
def test_batched_vector_wrapper_equals_one_wrapper_per_env(mode):
    enc = _conv()
    batched = FrozenEncoderVector(SyncVectorEnv([FakeImageEnv] * 3, autoreset_mode=mode), enc)
    per_env = SyncVectorEnv([lambda: FrozenEncoder(FakeImageEnv(), enc)] * 3, autoreset_mode=mode)
    assert batched.single_observation_space == per_env.single_observation_space
    assert batched.observation_space.shape == (3, 8)
    n_done = 0
    for (a, done, info_a), (b, _, info_b) in zip(
        _rollout_vector(batched, 30), _rollout_vector(per_env, 30), strict=True
    ):
        np.testing.assert_allclose(a, b, **TOL)
        if done is not None and done.any():
            n_done += int(done.sum())
            if mode == AutoresetMode.SAME_STEP:  # the finished episodes' final states, too
                for i in np.flatnonzero(done):
                    np.testing.assert_allclose(info_a["final_obs"][i], info_b["final_obs"][i], **TOL)
    assert n_done >= 8


def test_vector_wrapper_encodes_each_step_in_one_forward_pass():
    enc = _conv()
    calls = []
    enc.register_forward_hook(lambda m, inp, out: calls.append(inp[0].shape[0]))
    envs = FrozenEncoderVector(SyncVectorEnv([FakeImageEnv] * 4), enc)
    envs.reset(seed=0)
    for _ in range(10):
        envs.step(envs.action_space.sample())
    assert calls == [4] * 11


def test_vector_wrapper_with_autoreset_disabled_restarts_only_the_masked_envs():
    enc = _conv()
    batched = FrozenEncoderVector(
        SyncVectorEnv([FakeImageEnv] * 3, autoreset_mode=AutoresetMode.DISABLED), enc
    )
    per_env = SyncVectorEnv(
        [lambda: FrozenEncoder(FakeImageEnv(), enc)] * 3, autoreset_mode=AutoresetMode.DISABLED
    )
    a, _ = batched.reset(seed=2)
    b, _ = per_env.reset(seed=2)
    resets = 0
    for _ in range(25):
        np.testing.assert_allclose(a, b, **TOL)
        actions = np.zeros((3, 2), np.float32)
        a, _, term, trunc, _ = batched.step(actions)
        b, *_ = per_env.step(actions)
        np.testing.assert_allclose(a, b, **TOL)
        done = term | trunc
        if done.any():
            resets += 1
            kept = a[~done].copy()
            a, _ = batched.reset(options={"reset_mask": done})
            b, _ = per_env.reset(options={"reset_mask": done})
            np.testing.assert_array_equal(a[~done], kept)  # the others keep their state
            half = a.shape[1] // 2
            np.testing.assert_allclose(a[done, :half], a[done, half:], **TOL)  # a new episode: (o_0, o_0)
    assert resets >= 3


# ------------------------------------------------------------------------------------------- numpy inputs
def test_encoders_accept_numpy_uint8_hwc_frames_single_or_batched():
    frames = np.random.default_rng(0).integers(0, 256, size=(5, SIDE, SIDE, 3), dtype=np.uint8)
    pca = PCAEncoder(3, obs_shape=(SIDE, SIDE, 3))
    pca.components.normal_()
    for enc in (_conv(), pca):
        want = enc(torch.from_numpy(frames))
        assert want.shape == (5, enc.latent_dim)
        torch.testing.assert_close(enc(frames), want)
        torch.testing.assert_close(enc(frames[2]), want[2])  # one (H, W, C) frame -> (latent_dim,)
        torch.testing.assert_close(enc(torch.from_numpy(frames[2])), want[2])
        frames.setflags(write=False)  # e.g. a gymnasium observation
        torch.testing.assert_close(enc(list(frames)), want)
        frames.setflags(write=True)
        pair = enc.encode_pair(frames[:2], frames[2:4])
        torch.testing.assert_close(pair, torch.cat([want[:2], want[2:4]], dim=1))
        torch.testing.assert_close(enc.encode_pair(frames[0], frames[1]), torch.cat([want[0], want[1]]))


def test_recurrent_encoder_accepts_numpy_positions_single_or_batched():
    enc = LinearRecurrentEncoder(4, init_std=0.3, seed=0)
    obs = np.random.default_rng(0).normal(size=(3, 2))  # float64 metres: cast to the weights' dtype
    state = enc.initial_state(3, generator=torch.Generator().manual_seed(0))
    want = enc(torch.from_numpy(obs).float(), state)
    torch.testing.assert_close(enc(obs, state), want)
    torch.testing.assert_close(enc(obs[1], state[1]), want[1])


# ------------------------------------------------------------------------------------------- SB3
def test_sb3_features_extractor_is_the_frozen_encoder_on_frame_pairs(tmp_path):
    from stable_baselines3 import SAC

    from srlfd.wrappers import FrozenEncoderExtractor

    enc = _conv(seed=4)
    save_encoder(enc, "srlfd-fake-s8", {"method": "srlfd", "experiment": "fake"}, registry=tmp_path)
    env = FrameStackObservation(FakeImageEnv(), 2)  # (o_{t-1}, o_t), the first step (o_0, o_0)
    kwargs = {
        "features_extractor_class": FrozenEncoderExtractor,
        "features_extractor_kwargs": {"encoder": "srlfd-fake-s8", "registry": str(tmp_path)},
    }
    model = SAC(
        "MlpPolicy", env, policy_kwargs=kwargs, learning_starts=16, batch_size=16, buffer_size=200, seed=0
    )
    before = {k: v.clone() for k, v in model.actor.features_extractor.state_dict().items()}
    model.learn(total_timesteps=40)
    extractor = model.actor.features_extractor
    assert extractor.features_dim == 8 and not extractor.phi.training
    assert all(torch.equal(before[k], v) for k, v in extractor.state_dict().items()), (
        "the frozen encoder trained"
    )
    pairs = np.stack([env.reset(seed=s)[0] for s in range(3)])
    feats = extractor(torch.from_numpy(pairs).float())
    torch.testing.assert_close(feats, torch.cat([enc(pairs[:, 0]), enc(pairs[:, 1])], dim=1))
    with pytest.raises(SrlfdError, match="FrameStackObservation"):
        FrozenEncoderExtractor(FakeImageEnv().observation_space, enc)


def test_readme_example_is_the_tested_file_and_runs_with_a_tiny_budget(monkeypatch, capsys):
    code = EXAMPLE.read_text()
    blocks = re.findall(r"```python\n(.*?)```", (ROOT / "README.md").read_text(), flags=re.S)
    assert code in blocks, f"README.md's Python section must show {EXAMPLE.relative_to(ROOT)} verbatim"
    assert len([line for line in code.splitlines() if line.strip()]) <= 12
    assert code.count("total_timesteps=20_000") == 1
    exec(
        compile(code.replace("total_timesteps=20_000", "total_timesteps=150"), str(EXAMPLE), "exec"),
        {"__name__": "__main__"},
    )
    assert capsys.readouterr().out.strip() in ("reached the goal", "missed the goal")


def test_vector_wrapper_on_the_reacher_with_a_zoo_encoder():
    envs = FrozenEncoderVector(
        gym.make_vec("srlfd/Reacher-v0", num_envs=2, goal=(0.1, 0.08)), "srlfd-reacher-s16"
    )
    single = FrozenEncoder(gym.make("srlfd/Reacher-v0", goal=(0.1, 0.08)), load_encoder("srlfd-reacher-s16"))
    obs, _ = envs.reset(seed=0)
    want, _ = single.reset(seed=0)  # make_vec seeds sub-env i with seed + i
    assert obs.shape == (2, 16) and envs.single_observation_space == single.observation_space
    np.testing.assert_allclose(obs[0], want, **TOL)
    for _ in range(3):
        obs, *_ = envs.step(np.full((2, 2), 0.5, np.float32))
        want, *_ = single.step(np.full(2, 0.5, np.float32))
    np.testing.assert_allclose(obs[0], want, rtol=1e-4, atol=1e-5)


# ------------------------------------------------------------------------------------------- SacConfig
def test_sac_config_takes_a_loaded_encoder_module(tmp_path, monkeypatch):
    import srlfd.registry
    from srlfd.transfer import sac

    torch.manual_seed(0)
    save_encoder(
        ConvEncoder(8), "srlfd-reacher-s16", {"method": "srlfd", "experiment": "reacher"}, registry=tmp_path
    )
    phi = load_encoder("srlfd-reacher-s16", registry=tmp_path)
    before = {k: v.clone() for k, v in phi.state_dict().items()}
    cfg = sac.SacConfig(
        encoder=phi,
        timesteps=60,
        learning_starts=30,
        batch_size=16,
        buffer_size=200,
        eval_every=60,
        eval_episodes=1,
        out=str(tmp_path / "runs"),
        net_arch=[16],
        seed=3,
    )
    assert cfg.encoder == "srlfd-reacher-s16"
    assert sac.run_dir_for(cfg) == tmp_path / "runs" / "transfer" / "reacher" / "srlfd-reacher-s16" / "seed3"
    monkeypatch.setattr(srlfd.registry, "load_encoder", lambda *a, **k: pytest.fail("looked the name up"))
    summary = sac.train(cfg)  # the module itself is used
    assert summary["status"] == "done" and summary["state_dim"] == 16
    assert summary["config"]["encoder"] == "srlfd-reacher-s16"
    assert all(torch.equal(before[k], v) for k, v in phi.state_dict().items())
    with pytest.raises(SrlfdError, match="no registry card"):
        sac.SacConfig(encoder=ConvEncoder(8))


# ------------------------------------------------------------------------------------------- picking an encoder
def test_list_encoders_filters_by_method_experiment_and_state_dim(tmp_path):
    for name, method, experiment, latent in [
        ("srlfd-reacher-s8", "srlfd", "reacher", 4),
        ("srlfd-reacher-noisy-s8", "srlfd", "reacher-noisy", 4),
        ("pca-reacher-s16", "pca", "reacher", 8),
    ]:
        save_encoder(_conv(latent), name, {"method": method, "experiment": experiment}, registry=tmp_path)

    def names(**kw):
        return [c["name"] for c in srlfd.list_encoders(registry=tmp_path, **kw)]

    assert names(method="srlfd") == ["srlfd-reacher-noisy-s8", "srlfd-reacher-s8"]
    assert names(experiment="reacher") == ["pca-reacher-s16", "srlfd-reacher-s8"]
    assert names(method="srlfd", experiment="reacher", state_dim=8) == ["srlfd-reacher-s8"]
    assert names(state_dim=16) == ["pca-reacher-s16"] and names(method="vae") == []
    assert names(pattern="*-noisy-*", method="srlfd") == ["srlfd-reacher-noisy-s8"]
    shipped = srlfd.list_encoders(method="srlfd", experiment="reacher", state_dim=16)
    assert [c["name"] for c in shipped] == ["srlfd-reacher-s16"]
