"""`import srlfd` registers the gymnasium ids cheaply (no torch, no pybullet), in either import order."""

from __future__ import annotations

import subprocess
import sys
import textwrap

IDS = ("srlfd/Reacher-v0", "srlfd/ReacherNoisy-v0")


def _run(code: str) -> str:
    out = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True, timeout=120
    )
    assert out.returncode == 0, out.stderr
    return out.stdout


def test_import_srlfd_registers_both_ids_without_torch_or_pybullet():
    _run(f"""
        import sys
        import srlfd
        assert not {{"torch", "pybullet", "gymnasium"}} & set(sys.modules), "import srlfd alone must stay light"
        import gymnasium as gym
        assert all(i in gym.registry for i in {IDS!r}), sorted(gym.registry)[-5:]
        assert not {{"torch", "pybullet"}} & set(sys.modules), sorted({{"torch", "pybullet"}} & set(sys.modules))
        assert gym.__spec__.loader is gym.__loader__ and type(gym.__loader__).__name__ == "SourceFileLoader"
    """)


def test_ids_register_when_gymnasium_was_imported_first():
    _run(f"""
        import sys
        import gymnasium as gym
        from gymnasium import spaces  # noqa: F401
        import srlfd
        assert all(i in gym.registry for i in {IDS!r})
        assert not {{"torch", "pybullet"}} & set(sys.modules)
    """)


def test_a_submodule_import_of_gymnasium_registers_too():
    _run(f"""
        import srlfd
        from gymnasium.envs.registration import registry
        assert all(i in registry for i in {IDS!r})
    """)


def test_issue_command_makes_the_reacher():
    out = _run("""
        import srlfd, gymnasium as gym
        env = gym.make("srlfd/Reacher-v0")
        obs, _ = env.reset(seed=0)
        print(obs.shape, obs.dtype)
        env.close()
    """)
    assert out.strip() == "(64, 64, 3) uint8"
