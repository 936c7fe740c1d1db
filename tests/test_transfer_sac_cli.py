"""``srlfd transfer sac`` takes :class:`SacConfig` through jsonargparse (issue 17): one flag per field, its help the
field's docstring, the Reacher reproduction's commands parsed to the configs they always meant."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from srlfd.reproduce import reacher
from srlfd.transfer import sac_cli
from srlfd.transfer.sac_config import SacConfig, run_dir_for


def _flags(parser) -> dict[str, object]:
    return {o: a for a in parser._actions for o in a.option_strings}


def test_every_field_is_a_flag_documented_by_its_docstring():
    parser = sac_cli.build_parser()
    flags = _flags(parser)
    for f in dataclasses.fields(SacConfig):
        spelled = f"--no-{f.name.replace('_', '-')}" if f.default is True else sac_cli.flag(f.name)
        assert spelled in flags, f"SacConfig.{f.name} has no flag {spelled}"
        assert flags[spelled].dest == f.name
        assert f.name == "encoder" or len(flags[spelled].help) > 10, f"SacConfig.{f.name} has no docstring"
    text = parser.format_help()
    assert "Uniform-random steps before learning starts" in text  # learning_starts' docstring
    assert "--quiet" in text and "<function" not in text and "type: int" in text


def test_defaults_are_the_dataclass_defaults():
    assert sac_cli.parse(["--encoder", "ground-truth"]) == SacConfig(encoder="ground-truth")


def test_the_reproductions_commands_parse_to_the_same_configs(tmp_path):
    """The smoke budget's SAC command (every flag `srlfd reproduce reacher` passes), flag by flag."""
    smoke = reacher.BUDGETS["smoke"]
    plan = reacher.plan(smoke, 1, tmp_path / "runs", 1, [])
    job = next(j for j in plan.sac if j.encoder == "random-reacher-s16")
    argv = job.argv[job.argv.index("sac") + 1 :]
    assert argv[:2] == ["--encoder", "random-reacher-s16"]
    expected = SacConfig(
        encoder="random-reacher-s16",
        experiment="reacher",
        seed=0,
        timesteps=smoke.timesteps,
        eval_every=smoke.eval_every,
        eval_episodes=smoke.eval_episodes,
        out=str(tmp_path / "runs"),
        threads=1,
        overwrite=True,
        learning_starts=50,
        batch_size=32,
        buffer_size=1000,
        net_arch=[32, 32],
    )
    assert sac_cli.parse(argv) == expected
    for job in plan.sac:  # every run of the plan: its run folder is the one the reproduction expects
        assert run_dir_for(sac_cli.parse(job.argv[job.argv.index("sac") + 1 :])) == job.run_dir
    raw = sac_cli.parse(["--encoder", "raw-pixels", "--latent-dim", "24", "--no-progress"])
    assert (raw.latent_dim, raw.progress) == (24, False)
    assert sac_cli.parse(["--encoder", "x", "--quiet"]).progress is False


def test_integers_take_whole_numbers_in_exponent_form():
    cfg = sac_cli.parse(["--encoder", "ground-truth", "--timesteps", "1e5", "--buffer-size", "2e4"])
    assert (cfg.timesteps, cfg.buffer_size) == (100_000, 20_000)
    assert type(cfg.timesteps) is int
    with pytest.raises(SystemExit):
        sac_cli.parse(["--encoder", "ground-truth", "--timesteps", "1.5e0"])


def test_a_yaml_config_sets_fields_and_flags_after_it_override(tmp_path: Path):
    path = tmp_path / "sac.yaml"
    path.write_text("encoder: ground-truth\nlearning_starts: 7\nnet_arch: [8, 8]\noverwrite: true\nseed: 4\n")
    cfg = sac_cli.parse(["--config", str(path), "--seed", "5"])
    assert (cfg.encoder, cfg.learning_starts, cfg.net_arch, cfg.overwrite, cfg.seed) == (
        "ground-truth",
        7,
        [8, 8],
        True,
        5,
    )


def test_unknown_and_malformed_flags_exit_with_the_usage(capsys):
    for argv in (
        ["--encoder", "x", "--learning_rate_typo", "1"],
        ["--encoder", "x", "--reward", "shaped"],
        [],
    ):
        with pytest.raises(SystemExit) as exit_:
            sac_cli.parse(argv)
        assert exit_.value.code == 2
    assert "usage: srlfd transfer sac" in capsys.readouterr().err
