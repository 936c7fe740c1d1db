"""The install extras: the core (torch, safetensors, numpy, gymnasium) loads every zoo encoder and runs the gymnasium
wrappers with the extras absent (simulated: ``sys.modules[name] = None`` makes ``import name`` fail exactly as
for a package that is not installed), and code that needs an extra says which one in one line."""

from __future__ import annotations

import re
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from srlfd.extras import EXTRAS

tomllib = pytest.importorskip("tomllib")  # Python >= 3.11

ROOT = Path(__file__).resolve().parent.parent
CORE = {"torch", "safetensors", "numpy", "gymnasium"}
#: top-level modules of every optional dependency (and of what they pull in)
OPTIONAL_MODULES = sorted(set(EXTRAS) | {"pandas", "cloudpickle", "rliable"})
HEAVY = ("pybullet", "stable_baselines3", "minari", "matplotlib", "lightning", "sklearn", "tensorboard")


def _project() -> dict:
    return tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]


def _names(requirements: list[str]) -> set[str]:
    return {re.split(r"[\[<>=!~; ]", r, maxsplit=1)[0].lower() for r in requirements}


def _run(code: str, *, block: bool) -> subprocess.CompletedProcess[str]:
    prelude = f"import sys\nfor _m in {OPTIONAL_MODULES!r}:\n    sys.modules[_m] = None\n" if block else ""
    return subprocess.run(
        [sys.executable, "-c", prelude + textwrap.dedent(code)],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=ROOT,
    )


def test_core_dependencies_and_extras():
    project = _project()
    assert _names(project["dependencies"]) == CORE
    extras = project["optional-dependencies"]
    assert set(EXTRAS.values()) <= set(extras), "srlfd.extras names an extra that pyproject.toml lacks"
    assert "pybullet" in _names(extras["envs"]) and "stable-baselines3" in _names(extras["rl"])
    assert "minari" in _names(extras["data"]) and "matplotlib" in _names(extras["reports"])
    assert "lightning" in _names(extras["train"])
    everything = {e for e in extras if e not in ("all", "dev")}
    (all_req,) = extras["all"]
    assert set(re.fullmatch(r"srlfd\[(.*)\]", all_req).group(1).split(",")) == everything  # type: ignore[union-attr]
    assert "srlfd[all]" in extras["dev"] and {"pytest", "ruff", "mypy"} <= _names(extras["dev"])


def test_core_install_loads_every_zoo_encoder_and_runs_the_wrapper_without_the_extras():
    out = _run(
        """
        import gymnasium as gym
        import numpy as np
        from gymnasium.utils.env_checker import check_env

        import srlfd
        from srlfd.wrappers import FrozenEncoder

        class Synthetic(gym.Env):
            def __init__(self, shape, dtype):
                lo, hi = (0, 255) if dtype == np.uint8 else (-np.inf, np.inf)
                self.observation_space = gym.spaces.Box(lo, hi, shape=shape, dtype=dtype)
                self.action_space = gym.spaces.Box(-1, 1, shape=(2,), dtype=np.float32)
            def reset(self, *, seed=None, options=None):
                super().reset(seed=seed)
                self.t = 0
                return self._obs(), {}
            def _obs(self):
                return self.np_random.integers(0, 256, self.observation_space.shape, dtype=np.uint8) \\
                    if self.observation_space.dtype == np.uint8 else self.np_random.normal(size=self.observation_space.shape).astype(np.float32)
            def step(self, action):
                self.t += 1
                return self._obs(), 0.0, self.t >= 3, False, {}

        import warnings
        warnings.simplefilter("ignore")
        cards = srlfd.list_encoders()
        assert len(cards) >= 30, len(cards)
        for card in cards:
            phi = srlfd.load_encoder(card["name"])
            dtype = np.uint8 if phi.obs_dtype == "uint8" else np.float32
            env = FrozenEncoder(Synthetic(tuple(phi.obs_shape), dtype), phi)
            check_env(env, skip_render_check=True)
            obs, _ = env.reset(seed=0)
            assert obs.shape == (card["state_dim"],), (card["name"], obs.shape)
        print("loaded", len(cards))
    """,
        block=True,
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith("loaded")


def test_without_an_extra_the_error_is_one_line_naming_it():
    out = _run(
        """
        import gymnasium as gym
        import srlfd
        from srlfd.extras import MissingExtraError

        for what, extra in [("gym.make('srlfd/Reacher-v0')", "envs"),
                            ("__import__('srlfd.wrappers').wrappers.EncoderStateVecEnv", "rl"),
                            ("__import__('srlfd.extras').extras.require('minari', 'srlfd demos')", "data")]:
            try:
                eval(what)
            except MissingExtraError as e:
                assert isinstance(e, ModuleNotFoundError) and "\\n" not in str(e), str(e)
                assert f"pip install 'srlfd[{extra}]'" in str(e), str(e)
                print(e)
            else:
                raise SystemExit(f"{what} did not fail")
    """,
        block=True,
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.splitlines() == [
        "the Reacher env needs pybullet, which is not installed: pip install 'srlfd[envs]'",
        "srlfd.wrappers.EncoderStateVecEnv needs stable_baselines3, which is not installed: pip install 'srlfd[rl]'",
        "srlfd demos needs minari, which is not installed: pip install 'srlfd[data]'",
    ]


def test_cli_names_the_missing_extra_in_one_line():
    out = _run(
        """
        from srlfd.cli import main
        raise SystemExit(main(["fit", "--help"]))
    """,
        block=True,
    )
    assert out.returncode == 2, out.stderr
    assert (
        out.stderr.strip()
        == "srlfd fit: error: this needs lightning, which is not installed: pip install 'srlfd[train]'"
    )


def test_loading_and_wrapping_imports_none_of_the_heavy_extras():
    """With everything installed, using an encoder still imports none of pybullet, SB3, minari, matplotlib…"""
    out = _run(
        f"""
        import sys
        import numpy as np
        import gymnasium as gym
        import srlfd
        from srlfd.wrappers import FrozenEncoder, FrozenEncoderVector

        phi = srlfd.load_encoder("srlfd-reacher-s16")
        frames = np.zeros((2, 64, 64, 3), np.uint8)
        assert tuple(phi(frames).shape) == (2, 8) and tuple(phi(frames[0]).shape) == (8,)
        srlfd.load_encoder("pca-reacher-s16")(frames)
        srlfd.load_encoder("srlfd-ballistic-s4-k6")
        loaded = sorted(m for m in {HEAVY!r} if m in sys.modules)
        assert not loaded, loaded
    """,
        block=False,
    )
    assert out.returncode == 0, out.stderr
