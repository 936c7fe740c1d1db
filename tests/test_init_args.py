"""Encoders capture their ``init_args`` automatically (issue 17): the card records the arguments of the most-derived
``__init__``, defaults included, and ``cls(**init_args)`` rebuilds the module."""

from __future__ import annotations

import json

import pytest
import torch

from srlfd.nn import ConvEncoder, Encoder, LinearRecurrentEncoder, PCAEncoder
from srlfd.oracles import SacActor
from srlfd.registry import _jsonable, list_encoders, load_encoder, save_encoder, shipped_zoo


class WideConv(ConvEncoder):
    """A subclass with its own arguments, calling its parent with computed ones."""

    def __init__(self, per_frame: int, width: int = 2, seed: int | None = 0) -> None:
        super().__init__(per_frame * width, seed=seed, init_std=0.02)


class Keywords(LinearRecurrentEncoder):
    def __init__(self, state_dim: int, **options: float) -> None:
        super().__init__(state_dim, **options)  # type: ignore[arg-type]


def test_init_args_are_the_most_derived_call_with_defaults():
    assert ConvEncoder(8, seed=3).init_args == {
        "latent_dim": 8,
        "obs_shape": (64, 64, 3),
        "init_std": None,
        "seed": 3,
    }
    assert PCAEncoder(4, obs_shape=[8, 8, 3]).init_args == {"latent_dim": 4, "obs_shape": [8, 8, 3]}
    assert LinearRecurrentEncoder(4).init_args == {
        "state_dim": 4,
        "obs_dim": 2,
        "s0_var": 0.02,
        "init_std": None,
        "seed": None,
    }
    assert SacActor(hidden=[32]).init_args == {"hidden": [32], "obs_dim": 6, "act_dim": 2}
    assert WideConv(4).init_args == {"per_frame": 4, "width": 2, "seed": 0}
    assert Keywords(3, s0_var=0.5).init_args == {"state_dim": 3, "s0_var": 0.5}


def test_a_subclass_round_trips_through_the_registry_without_listing_its_arguments(tmp_path):
    torch.manual_seed(0)
    enc = WideConv(4, width=3)
    save_encoder(enc, "wide-test-s24", {"method": "test", "experiment": "test"}, registry=tmp_path)
    card = json.loads((tmp_path / "wide-test-s24.json").read_text())
    assert card["init_args"] == {"per_frame": 4, "width": 3, "seed": 0}
    loaded = load_encoder("wide-test-s24", registry=tmp_path, trust_class_path=True)
    assert type(loaded).__name__ == "WideConv" and loaded.latent_dim == 12
    frames = torch.randint(0, 256, (2, 64, 64, 3), dtype=torch.uint8)
    assert torch.equal(loaded(frames), enc.eval()(frames))


def test_the_shipped_cards_are_what_the_classes_record():
    """Rebuilding every shipped encoder from its card records exactly the card's init_args."""
    names = [c["name"] for c in list_encoders(registry=shipped_zoo())]
    assert names
    for name in names:
        card = json.loads((shipped_zoo() / f"{name}.json").read_text())
        assert _jsonable(load_encoder(name, registry=shipped_zoo()).init_args) == card["init_args"], name


def test_positional_varargs_are_refused():
    with pytest.raises(TypeError, match=r"takes \*args"):

        class Bad(Encoder):
            def __init__(self, *sizes: int) -> None:
                super().__init__()
