"""One error policy (issue 17): user-facing validation raises the project's error (:class:`srlfd.errors.SrlfdError`,
printed by the CLI as one line), never ``assert``, which ``python -O`` strips and which prints a traceback. An
``assert`` in product code states an internal invariant only (type narrowing, "cannot happen"), so it carries no
message for a user."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from srlfd.errors import ConfigError, SrlfdError

ROOT = Path(__file__).resolve().parents[1]
PRODUCT = ("srlfd", "models", "datamodules", "configs")


def _asserts_with_a_message() -> list[str]:
    found = []
    for folder in PRODUCT:
        for path in sorted((ROOT / folder).rglob("*.py")):
            rel = path.relative_to(ROOT).as_posix()
            for node in ast.walk(ast.parse(path.read_bytes())):
                if isinstance(node, ast.Assert) and node.msg is not None:
                    found.append(f"{rel}:{node.lineno}")
    return found


def test_no_user_facing_assert_in_product_code():
    found = _asserts_with_a_message()
    assert found == [], (
        f"raise srlfd.errors.ConfigError / SrlfdError instead of assert with a message: {found}"
    )


def test_the_checks_are_the_projects_errors():
    from srlfd.nn import ConvEncoder, HeadBank, PCAEncoder
    from srlfd.quality import knn_mse, probe_targets

    for make in (
        lambda: ConvEncoder(0),
        lambda: ConvEncoder(8, obs_shape=(64, 64)),
        lambda: PCAEncoder(10**6, obs_shape=(4, 4, 3)),
        lambda: HeadBank(0, 4, (8,), 2),
        lambda: HeadBank(2, 4, (8,), 2, activation="tanh"),
        lambda: probe_targets(np.zeros((3, 5))),
        lambda: knn_mse(np.zeros((3, 2)), np.zeros((3, 1)), k=5),
    ):
        with pytest.raises(ConfigError):
            make()
    with pytest.raises(ConfigError, match=r"expected observations of shape \(B, 64, 64, 3\)"):
        ConvEncoder(8).forward(np.zeros((1, 32, 32, 3), np.uint8))  # type: ignore[arg-type]
    assert issubclass(ConfigError, SrlfdError) and issubclass(ConfigError, ValueError)


def test_the_ballistic_checks_are_the_projects_errors():
    """These were ``assert``s with a message (AssertionError, stripped under ``-O``) until issue 17's last step."""
    import torch

    from srlfd.envs.ballistic import draw_oracles, kalman_predictions, trajectories

    one = torch.ones(1)
    for make in (
        lambda: draw_oracles(0, seed=0),
        lambda: trajectories(one * 20, one * 0.8, one, n_positions=2),
        lambda: kalman_predictions(torch.zeros(2, 5), torch.ones(2)),
        lambda: kalman_predictions(torch.zeros(2, 5, 2), torch.ones(3)),
        lambda: kalman_predictions(torch.zeros(2, 5, 2), torch.ones(2), q=-1.0),
    ):
        with pytest.raises(ConfigError):
            make()


def test_the_checks_survive_python_O():
    code = (
        "from srlfd.nn import ConvEncoder\n"
        "from srlfd.errors import ConfigError\n"
        "assert False, 'unreachable'\n"  # stripped under -O: proves the flag is on
        "try:\n    ConvEncoder(0)\nexcept ConfigError as e:\n    print('refused:', e)\n"
    )
    proc = subprocess.run([sys.executable, "-O", "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "refused: latent_dim must be positive, got 0"
