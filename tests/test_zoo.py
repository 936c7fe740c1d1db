"""Every encoder shipped in the package's zoo (``srlfd/checkpoints/*.json``) loads, verifies and runs.

Walks the shipped folder itself (``srlfd.registry.shipped_zoo()``), not the search path: the tests run with
``$SRLFD_REGISTRY`` and the cwd in a tmp dir. ``checkpoints/oracles/`` (SAC policies, not encoders) is skipped:
only top-level cards are zoo entries.
"""

from __future__ import annotations

import json
import re
import shlex
from pathlib import Path

import pytest
import torch
import yaml
from doc_blocks import doc_block

import srlfd.ballistic_budgets as bb
import srlfd.reproduce.ballistic as rb
from srlfd.budgets import REACHER_PRETRAIN_NAME
from srlfd.registry import (
    REQUIRED_CARD_FIELDS,
    config_differences,
    config_leaves,
    list_encoders,
    load_encoder,
    read_card,
    shipped_zoo,
)

ROOT = Path(__file__).resolve().parents[1]
ZOO = shipped_zoo()
BALLISTIC_RESULTS = ROOT / "results" / "ballistic-quick"
BALLISTIC_COMMAND = rb.reproduce_command(
    "quick", bb.DEFAULT_SEEDS["quick"], bb.DEFAULT_SWEEP_SEEDS["quick"], 0.0, bb.DEFAULT_WIDE_SEEDS["quick"]
)
CARDS = sorted(ZOO.glob("*.json"))
#: fields a shipped card needs besides REQUIRED_CARD_FIELDS: how long it trained and the exact setup
SHIPPED_FIELDS = ("budget", "config")
#: the ballistic part of the zoo (paper §5): the S_d sweep at K = 6, the K sweep at S_d = 4, the random baseline
BALLISTIC = (
    [f"srlfd-ballistic-s{s}-k6" for s in (2, 3, 4, 5, 6, 8, 10, 12, 14, 20)]
    + [f"srlfd-ballistic-s4-k{k}" for k in (1, 2, 4, 8)]
    + ["random-ballistic-s4"]
)


def _observation(card: dict, batch: int) -> torch.Tensor:
    """A generated batch ``(batch, *obs_shape)`` of the card's dtype: pixels 0..255 for uint8, else N(0, 10²)."""
    gen = torch.Generator().manual_seed(0)
    shape = (batch, *card["obs_shape"])
    if card["obs_dtype"] == "uint8":
        return torch.randint(0, 256, shape, generator=gen, dtype=torch.uint8)
    return torch.randn(shape, generator=gen, dtype=getattr(torch, card["obs_dtype"])) * 10.0


def test_zoo_ships_the_ballistic_entries() -> None:
    names = {c["name"] for c in list_encoders(registry=ZOO)}
    missing = sorted(set(BALLISTIC) - names)
    assert not missing, (
        f"shipped zoo {ZOO} lacks {missing}; copy them from `srlfd reproduce ballistic`'s registry/seed0"
    )


def test_every_card_file_is_listed() -> None:
    # list_encoders silently skips unreadable cards: a broken shipped card must fail here instead.
    listed = {c["name"] for c in list_encoders(registry=ZOO)}
    assert listed == {p.stem for p in CARDS}, "some shipped cards are unreadable; run `srlfd zoo show NAME`"


@pytest.mark.parametrize("card_path", CARDS, ids=[p.stem for p in CARDS])
def test_shipped_entry(card_path: Path) -> None:
    card = read_card(card_path)
    missing = [
        f for f in (*REQUIRED_CARD_FIELDS, *SHIPPED_FIELDS) if card.get(f) in (None, "") and f != "dataset_id"
    ]
    assert "dataset_id" in card and not missing, (
        f"{card_path.name} lacks {missing}; re-export it with provenance"
    )
    assert card["name"] == card_path.stem
    assert card_path.with_suffix(".safetensors").is_file(), f"{card_path.stem}.safetensors is missing"
    assert str(card["command"]).startswith("srlfd "), (
        f"{card_path.name}: command must be an srlfd command line"
    )
    # A clone runs the command from its root: no path of the machine that exported it (cards shipped by
    # `benchmarks.demo_oracles --ship` named /work/main/runs/… as their log folder).
    absolute = [t for t in shlex.split(card["command"]) if t.split("=", 1)[-1].startswith(("/", "~"))]
    absolute += re.findall(r"^\s*[\w_]+: (/\S*)$", str(card.get("config") or ""), flags=re.M)
    absolute += [str(card["checkpoint"])] if str(card.get("checkpoint") or "x").startswith("/") else []
    assert not absolute, f"{card_path.name}: command, config or checkpoint names machine paths {absolute}"

    phi = load_encoder(card["name"], registry=ZOO)  # verifies the sha256 and the tensor shapes
    assert not any(p.requires_grad for p in phi.parameters()) and not phi.training
    obs = _observation(card, batch=3)
    with torch.no_grad():
        if card["recurrent"]:
            state = phi.initial_state(3, generator=torch.Generator().manual_seed(0))
            out = phi(obs, state)
            assert out.shape == (3, card["state_dim"])
            seq = phi.unroll(obs[:, None].expand(3, 4, *card["obs_shape"]).contiguous(), state)
            assert seq.shape == (3, 4, card["state_dim"]) and torch.isfinite(seq).all()
        else:
            out = phi(obs)
            assert out.shape == (3, card["latent_dim"])
            assert card["state_dim"] == 2 * card["latent_dim"]
    assert torch.isfinite(out).all(), f"{card['name']}: non-finite output on a generated observation"


@pytest.mark.parametrize("name", [n for n in BALLISTIC if (ZOO / f"{n}.json").is_file()])
def test_ballistic_card_provenance(name: str) -> None:
    """A shipped ballistic entry is seed 0 of the committed quick reproduction (`results/ballistic-quick`): the
    same weights, today's fit config (so `srlfd fit` on it rebuilds the run), and the tracker over every seed."""
    card = json.loads((ZOO / f"{name}.json").read_text())
    assert card["command"] == BALLISTIC_COMMAND, f"{name}: not exported by `{BALLISTIC_COMMAND}`"
    assert card["budget"] == "quick" and card["experiment"] == "ballistic" and card["seed"] == 0
    reproduced = BALLISTIC_RESULTS / "registry" / "seed0" / f"{name}.json"
    assert reproduced.is_file() and json.loads(reproduced.read_text())["sha256"] == card["sha256"], (
        f"{name}: the shipped weights are not seed 0 of {BALLISTIC_RESULTS}; copy registry/seed0 again"
    )
    tracker = card["transfer"]["tracker"]
    assert tracker["seeds"][0] == 0 and len(tracker["seeds"]) >= 3 and tracker["budget"] == "quick"
    assert tracker["this_encoder"]["seeds"] == [0]
    assert tracker["tracking_error_x1e3"] == pytest.approx(tracker["tracking_error"] * 1e3)
    assert tracker["tracking_error_x1e3_ci95"][0] <= tracker["tracking_error_x1e3"]
    assert 0 < tracker["tracking_error"] < 10, "tracking error in m² on the tracker validation paths"
    if card["method"] == "srlfd":
        s_d, k = (int(v) for v in re.fullmatch(r"srlfd-ballistic-s(\d+)-k(\d+)", name).groups())
        assert card["dataset_id"] == f"generated:ballistic-oracles-k{k}-seed0"
        assert card["tasks"] == k and card["state_dim"] == s_d and "val/tracking_error" in card["metrics"]
        assert _leaves(yaml.safe_load(card["config"])) == _leaves(rb.fit_config(k, s_d, 0, "quick")), (
            f"{name}: its config is not what `srlfd reproduce ballistic` writes today"
        )


_leaves = config_leaves  # one flattening of a nested config (srlfd.registry's), shared with other tests


REACHER_CARDS = [p for p in CARDS if json.loads(p.read_text()).get("budget") == REACHER_PRETRAIN_NAME]


@pytest.mark.parametrize("card_path", REACHER_CARDS, ids=[p.stem for p in REACHER_CARDS])
def test_reacher_card_command_rebuilds_its_config_from_the_repo(card_path: Path) -> None:
    """The card's command names an in-repo config; every model, data and schedule key of that config is on the
    card's full config with the same value (the run's overrides only touch the logger and extra callbacks)."""
    card = json.loads(card_path.read_text())
    match = re.search(r"--config (configs/reacher/[\w.-]+\.yaml)", card["command"])
    assert match, f"{card_path.name}: command {card['command']!r} names no configs/reacher/*.yaml"
    config = ROOT / match.group(1)
    assert config.is_file(), f"{card_path.name}: {match.group(1)} is not in the repository"
    differ = config_differences(card, yaml.safe_load(config.read_text()))
    assert not differ, f"{card_path.name} was not trained by {match.group(1)} as it is now: {differ}"


def test_readme_zoo_table_is_the_zoo_list_of_the_shipped_cards():
    """The README's zoo table is ``srlfd zoo list --markdown`` of the shipped zoo (regenerate: run it and paste
    between the ``<!-- zoo:list -->`` markers)."""
    from srlfd.registry import scan_cards
    from srlfd.zoo import markdown_table

    cards, skipped = scan_cards(None, registry=ZOO)
    assert skipped == []
    assert doc_block(ROOT / "README.md", "zoo:list") == markdown_table(cards), (
        "README's zoo table is stale: run `python tools/update_docs.py` (it pastes `srlfd zoo list --markdown`)"
    )


def test_zoo_list_transfer_column_counts_seeds_in_words():
    from srlfd.zoo import _fmt_transfer

    one = {"sac": {"success_rate": 0.32, "seeds": [0]}}
    five = {"sac": {"success_rate": 0.8, "success_rate_ci95": [0.676, 0.884], "seeds": [0, 1, 2, 3, 4]}}
    assert _fmt_transfer(one) == "sac 0.320 (1 seed)"
    assert _fmt_transfer(five) == "sac 0.800 [0.676, 0.884] (5 seeds)"
    assert (
        _fmt_transfer({"sac": {**five["sac"], "timesteps": 20_000}})
        == "sac 0.800 [0.676, 0.884] (5 seeds, 20k steps)"
    )
    assert _fmt_transfer({"sac": {"success_rate": 0.5, "timesteps": 2_500}}) == "sac 0.500 (2500 steps)"


def test_zoo_list_tracking_error_interval_is_in_the_same_unit_as_its_mean():
    """Bug: `tracker 1.49e-3 [0.8737, 2.685]` read as an interval 600× wider than the mean."""
    from srlfd.zoo import _fmt_transfer

    card = {
        "tracker": {
            "tracking_error_x1e3": 1.49,
            "tracking_error_x1e3_ci95": [0.8737, 2.685],
            "seeds": [0, 1, 2],
        }
    }
    assert _fmt_transfer(card) == "tracker 1.49e-3 [0.8737e-3, 2.685e-3] (3 seeds)"


@pytest.mark.parametrize("card_path", CARDS, ids=lambda p: p.stem)
def test_shipped_card_holds_no_lookup_fields(card_path):
    """``path`` / ``shadows`` say where one machine found a card; earlier ships wrote the maintainer's path
    (``/work/run/runs/...``) onto the shipped cards."""
    from srlfd.registry import LOOKUP_FIELDS

    assert not set(json.loads(card_path.read_text())) & set(LOOKUP_FIELDS)


def test_ship_writes_cards_without_lookup_fields(tmp_path, monkeypatch):
    import srlfd.registry
    import srlfd.reproduce.reacher as rr
    from srlfd.nn import ConvEncoder
    from srlfd.registry import LOOKUP_FIELDS, save_encoder

    zoo = tmp_path / "zoo"
    zoo.mkdir()
    for module in (srlfd.registry, rr):
        monkeypatch.setattr(module, "shipped_zoo", lambda: zoo)
    torch.manual_seed(0)
    save_encoder(
        ConvEncoder(8),
        "x-reacher-s16",
        {"method": "random", "experiment": "reacher"},
        registry=tmp_path / "reg",
    )
    assert rr.ship_to_zoo(tmp_path / "reg") == ["x-reacher-s16"]
    card = json.loads((zoo / "x-reacher-s16.json").read_text())
    assert card["name"] == "x-reacher-s16" and not set(card) & set(LOOKUP_FIELDS)


def test_zoo_list_leaves_out_columns_no_listed_card_has(capsys):
    """A Reacher listing printed two columns of dashes (the ballistic tracker's error and Δx probe); now a column
    is shown when one listed card fills it."""
    from srlfd.cli import main

    assert main(["zoo", "list", "srlfd-reacher-s*"]) == 0
    header = capsys.readouterr().out.splitlines()[0].split()
    assert "knn_mse" in header and "transfer" in header
    assert "val/tracking_error" not in header and "probe_r2_dx" not in header
    assert main(["zoo", "list", "srlfd-ballistic-*"]) == 0
    header = capsys.readouterr().out.splitlines()[0].split()
    assert "val/tracking_error" in header and "knn_mse" not in header
