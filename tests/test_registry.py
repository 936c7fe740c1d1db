"""Registry round trip and every bad input of issue 2 §5."""

from __future__ import annotations

import json

import pytest
import torch

import srlfd
from srlfd.errors import RegistryError
from srlfd.nn import ConvEncoder, LinearRecurrentEncoder
from srlfd.registry import REQUIRED_CARD_FIELDS, list_encoders, load_encoder, save_encoder

SMALL = (36, 36, 3)  # smallest image the paper's conv stack accepts: fast tests


def _save(tmp_path, name="srlfd-test-s8", **kw):
    torch.manual_seed(0)
    enc = ConvEncoder(latent_dim=4, obs_shape=SMALL)
    path = save_encoder(enc, name, {"method": "srlfd", "experiment": "test", "dataset_id": "x"}, **kw)
    return enc, path


def test_round_trip_identical_outputs(tmp_path):
    enc, path = _save(tmp_path)
    loaded = srlfd.load_encoder("srlfd-test-s8")
    obs = torch.randint(0, 256, (5, *SMALL), dtype=torch.uint8)
    assert torch.equal(enc(obs), loaded(obs))
    assert not loaded.training
    assert all(not p.requires_grad for p in loaded.parameters())
    card = loaded.card
    assert set(REQUIRED_CARD_FIELDS) <= set(card)
    assert card["state_dim"] == 8 and card["latent_dim"] == 4 and card["recurrent"] is False
    assert card["obs_shape"] == list(SMALL) and card["obs_dtype"] == "uint8"
    assert path.parent == tmp_path / "registry"


def test_recurrent_round_trip():
    torch.manual_seed(0)
    enc = LinearRecurrentEncoder(state_dim=4)
    save_encoder(enc, "srlfd-ballistic-s4-k6", {"method": "srlfd", "experiment": "ballistic"})
    loaded = load_encoder("srlfd-ballistic-s4-k6")
    obs, s = torch.randn(3, 2), torch.randn(3, 4)
    assert torch.equal(enc(obs, s), loaded(obs, s))
    assert loaded.card["recurrent"] is True and loaded.card["state_dim"] == 4


def test_list_and_pattern(tmp_path):
    _save(tmp_path, "srlfd-test-s8")
    _save(tmp_path, "pca-test-s8")
    names = [c["name"] for c in list_encoders()]  # the search path: our registry first, then the shipped zoo
    assert {"pca-test-s8", "srlfd-test-s8"} <= set(names)
    mine = tmp_path / "registry"
    assert [c["name"] for c in list_encoders(registry=mine)] == ["pca-test-s8", "srlfd-test-s8"]
    assert [c["name"] for c in list_encoders("pca-*", registry=mine)] == ["pca-test-s8"]


def test_unknown_name_suggests_close_names(tmp_path):
    _save(tmp_path, "srlfd-reacher-s16")
    with pytest.raises(RegistryError, match=r"Did you mean: srlfd-reacher-s16"):
        load_encoder("srlfd-reacher-s61")


def test_hash_mismatch(tmp_path):
    _, path = _save(tmp_path)
    w = path.with_suffix(".safetensors")
    data = bytearray(w.read_bytes())
    data[-1] ^= 0xFF
    w.write_bytes(bytes(data))
    with pytest.raises(RegistryError, match="sha256"):
        load_encoder("srlfd-test-s8")


def test_truncated_weights_with_matching_hash(tmp_path):
    # A truncated file whose card was (maliciously or by a broken tool) updated: safetensors must refuse it cleanly.
    import hashlib

    _, path = _save(tmp_path)
    w = path.with_suffix(".safetensors")
    w.write_bytes(w.read_bytes()[:100])
    card = json.loads(path.read_text())
    card["sha256"] = hashlib.sha256(w.read_bytes()).hexdigest()
    path.write_text(json.dumps(card))
    with pytest.raises(RegistryError, match="unreadable"):
        load_encoder("srlfd-test-s8")


def test_missing_weights(tmp_path):
    _, path = _save(tmp_path)
    path.with_suffix(".safetensors").unlink()
    with pytest.raises(RegistryError, match="missing"):
        load_encoder("srlfd-test-s8")


def _edit_card(path, **changes):
    card = json.loads(path.read_text())
    card.update(changes)
    path.write_text(json.dumps(card))


def test_class_path_that_does_not_import(tmp_path):
    _, path = _save(tmp_path)
    _edit_card(path, class_path="srlfd.nn.NoSuchEncoder")
    with pytest.raises(RegistryError, match="does not import"):
        load_encoder("srlfd-test-s8")


def test_class_path_outside_srlfd_is_refused(tmp_path):
    _, path = _save(tmp_path)
    _edit_card(path, class_path="os.system")
    with pytest.raises(RegistryError, match="outside the srlfd packages"):
        load_encoder("srlfd-test-s8")


def test_class_path_that_is_not_an_encoder_is_refused(tmp_path):
    _, path = _save(tmp_path)
    _edit_card(path, class_path="srlfd.nn.HeadBank")  # an srlfd nn.Module, but not an encoder
    with pytest.raises(RegistryError, match="not a srlfd.nn.Encoder class"):
        load_encoder("srlfd-test-s8")


def test_unknown_schema_version(tmp_path):
    _, path = _save(tmp_path)
    _edit_card(path, schema_version=99)
    with pytest.raises(RegistryError, match="schema_version 99"):
        load_encoder("srlfd-test-s8")


def test_malformed_json(tmp_path):
    _, path = _save(tmp_path)
    path.write_text("{not json")
    with pytest.raises(RegistryError, match="not valid JSON"):
        load_encoder("srlfd-test-s8")


def test_shape_mismatch_between_card_and_weights(tmp_path):
    _, path = _save(tmp_path)
    card = json.loads(path.read_text())
    card["init_args"]["latent_dim"] = 5
    path.write_text(json.dumps(card))
    with pytest.raises(RegistryError, match="shape"):
        load_encoder("srlfd-test-s8")


def test_existing_name_needs_overwrite(tmp_path):
    _save(tmp_path)
    with pytest.raises(RegistryError, match="already exists"):
        _save(tmp_path)
    _save(tmp_path, overwrite=True)


def test_unwritable_registry(tmp_path):
    import os

    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        if os.access(ro, os.W_OK):
            pytest.skip("this user (root) ignores folder permissions; see test_registry_path_under_a_file")
        with pytest.raises(RegistryError, match="not writable"):
            _save(tmp_path, registry=ro)
    finally:
        ro.chmod(0o700)


def test_registry_path_under_a_file(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(RegistryError, match="cannot create registry folder"):
        _save(tmp_path, registry=blocker / "zoo")


def test_invalid_name():
    with pytest.raises(RegistryError, match="invalid encoder name"):
        save_encoder(LinearRecurrentEncoder(2), "Bad Name", {})


def test_search_path_order(tmp_path, monkeypatch):
    first, second = tmp_path / "a", tmp_path / "b"
    torch.manual_seed(1)
    save_encoder(LinearRecurrentEncoder(2), "x-ballistic-s2", {"method": "first"}, registry=first)
    save_encoder(LinearRecurrentEncoder(2), "x-ballistic-s2", {"method": "second"}, registry=second)
    monkeypatch.setenv("SRLFD_REGISTRY", f"{second}:{first}")
    assert load_encoder("x-ballistic-s2").card["method"] == "second"
    monkeypatch.setenv("SRLFD_REGISTRY", f"{first}:{second}")
    assert load_encoder("x-ballistic-s2").card["method"] == "first"


def test_no_temp_files_left(tmp_path):
    _save(tmp_path)
    leftovers = [p.name for p in (tmp_path / "registry").iterdir() if p.name.startswith(".")]
    assert leftovers == []


def test_interrupted_write_leaves_no_entry(tmp_path, monkeypatch):
    """A crash while the card is written (after the weights) leaves the registry as it was."""
    import srlfd.registry as reg

    real = reg._atomic_write

    def crash_on_card(path, data):
        if path.suffix == ".json":
            raise KeyboardInterrupt  # what Ctrl-C or a SIGTERM handler raises mid-export
        real(path, data)

    monkeypatch.setattr(reg, "_atomic_write", crash_on_card)
    with pytest.raises(KeyboardInterrupt):
        _save(tmp_path)
    assert list((tmp_path / "registry").iterdir()) == []
    monkeypatch.setattr(reg, "_atomic_write", real)
    _save(tmp_path)  # and a re-run finishes the job
    assert load_encoder("srlfd-test-s8").card["name"] == "srlfd-test-s8"


def test_update_card_merges_and_protects_identity(tmp_path):
    from srlfd.registry import update_card

    _save(tmp_path)
    update_card("srlfd-test-s8", {"transfer": {"tracker": {"tracking_error": 0.01, "seeds": [0]}}})
    update_card("srlfd-test-s8", {"transfer": {"sac": {"success_rate": 0.5}}})
    card = load_encoder("srlfd-test-s8").card  # still loads: the hash vouches for the weights, not the card text
    assert card["transfer"] == {"tracker": {"tracking_error": 0.01, "seeds": [0]}, "sac": {"success_rate": 0.5}}
    with pytest.raises(RegistryError, match="cannot change"):
        update_card("srlfd-test-s8", {"sha256": "0" * 64})
