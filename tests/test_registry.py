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
    card = load_encoder(
        "srlfd-test-s8"
    ).card  # still loads: the hash vouches for the weights, not the card text
    assert card["transfer"] == {
        "tracker": {"tracking_error": 0.01, "seeds": [0]},
        "sac": {"success_rate": 0.5},
    }
    with pytest.raises(RegistryError, match="cannot change"):
        update_card("srlfd-test-s8", {"sha256": "0" * 64})


# --- issue 16 §12: names and file modes ----------------------------------------------------------------------
@pytest.mark.parametrize("name", ["abc\n", "srlfd-test-s8\n", "a" * 300])
def test_bad_names_are_refused_in_one_line(tmp_path, name):
    # `abc\n` passed the old `^…$` regex (`$` matches before a trailing newline); 300 characters gave an OSError.
    with pytest.raises(RegistryError, match="invalid encoder name|too long"):
        save_encoder(LinearRecurrentEncoder(2), name, {})
    assert not (tmp_path / "registry").exists() or list((tmp_path / "registry").iterdir()) == []


def test_exported_files_follow_the_umask(tmp_path):
    import os
    import stat

    old = os.umask(0o022)
    try:
        _, path = _save(tmp_path)
        _save(tmp_path, overwrite=True)  # the overwrite path writes other files: same modes
    finally:
        os.umask(old)
    for f in (path, path.with_suffix(".safetensors")):
        assert stat.S_IMODE(f.stat().st_mode) == 0o644, f"{f.name} is {oct(f.stat().st_mode)}, not 0o644"


# --- issue 16 §8: an overwrite leaves the old entry or the new one ---------------------------------------------
def _enc(value: float) -> LinearRecurrentEncoder:
    enc = LinearRecurrentEncoder(2)
    with torch.no_grad():
        for p in enc.parameters():
            p.fill_(value)
    return enc


def test_full_disk_during_overwrite_keeps_the_old_entry(tmp_path, monkeypatch):
    """ENOSPC on the card write (after the new weights are written) leaves the old entry loading, unchanged."""
    import errno

    import srlfd.registry as reg

    save_encoder(_enc(1.0), "srlfd-test-s2", {"method": "old", "git_commit": "x"})
    real = reg._atomic_write

    def full_on_card(path, data):
        if path.suffix == ".json":
            raise OSError(errno.ENOSPC, "No space left on device")
        real(path, data)

    monkeypatch.setattr(reg, "_atomic_write", full_on_card)
    with pytest.raises(RegistryError, match="no space left"):
        save_encoder(_enc(2.0), "srlfd-test-s2", {"method": "new", "git_commit": "x"}, overwrite=True)
    monkeypatch.setattr(reg, "_atomic_write", real)
    loaded = load_encoder(
        "srlfd-test-s2"
    )  # the old code left the old card with the new weights: sha256 mismatch
    assert loaded.card["method"] == "old"
    assert all(float(p.flatten()[0]) == 1.0 for p in loaded.parameters())
    assert sorted(p.name for p in (tmp_path / "registry").iterdir()) == [
        "srlfd-test-s2.json",
        "srlfd-test-s2.safetensors",
    ]


def test_overwrite_cut_short_after_the_switch_is_the_new_entry(tmp_path, monkeypatch):
    """A failure after the card switched to the new weights (hard link impossible) leaves a valid new entry."""
    import srlfd.registry as reg

    save_encoder(_enc(1.0), "srlfd-test-s2", {"method": "old", "git_commit": "x"})

    real_link = reg.os.link

    def no_link(src, dst):
        raise OSError(1, "hard links not supported")

    monkeypatch.setattr(reg.os, "link", no_link)
    save_encoder(_enc(2.0), "srlfd-test-s2", {"method": "new", "git_commit": "x"}, overwrite=True)
    monkeypatch.setattr(reg.os, "link", real_link)
    assert any(
        p.name.startswith(".srlfd-test-s2.") for p in (tmp_path / "registry").iterdir()
    )  # on its versioned file
    loaded = load_encoder("srlfd-test-s2")
    assert loaded.card["method"] == "new" and all(float(p.flatten()[0]) == 2.0 for p in loaded.parameters())
    save_encoder(_enc(3.0), "srlfd-test-s2", {"method": "newer", "git_commit": "x"}, overwrite=True)
    assert load_encoder("srlfd-test-s2").card["method"] == "newer"
    # the next write tidied up: back to the plain two files
    assert sorted(p.name for p in (tmp_path / "registry").iterdir()) == [
        "srlfd-test-s2.json",
        "srlfd-test-s2.safetensors",
    ]


FULL_DISK_SCRIPT = r"""
import json, os, sys, torch
from srlfd.nn import LinearRecurrentEncoder
from srlfd.registry import load_encoder, save_encoder
from srlfd.errors import RegistryError
reg = sys.argv[1]
def enc(v):
    e = LinearRecurrentEncoder(2)
    with torch.no_grad():
        for p in e.parameters():
            p.fill_(v)
    return e
big = {"method": "old", "git_commit": "x", "config": "x" * 20000}  # a card of 5 pages, weights of 1 page
save_encoder(enc(1.0), "srlfd-test-s2", big, registry=reg)
reserve = os.path.join(reg, "..", "reserve")
with open(reserve, "wb") as f:
    f.write(b"r" * 8192)  # two pages kept free for the overwrite
try:
    with open(os.path.join(reg, "..", "filler"), "wb") as f:
        while True:
            f.write(b"f" * 4096)
            f.flush()
except OSError:
    pass
os.unlink(reserve)
try:
    save_encoder(enc(2.0), "srlfd-test-s2", {**big, "method": "new"}, registry=reg, overwrite=True)
    outcome = "written"
except RegistryError as e:
    outcome = str(e)
try:
    loaded = load_encoder("srlfd-test-s2", registry=reg)
    state = [loaded.card["method"], float(next(loaded.parameters()).flatten()[0])]
except RegistryError as e:
    state = ["broken", str(e)]
print(json.dumps({"outcome": outcome, "state": state, "files": sorted(os.listdir(reg))}))
"""


def test_overwrite_on_a_real_full_tmpfs(tmp_path):
    """The same on a real full file system: a 512 KiB tmpfs in a private mount namespace (skipped where the
    system does not allow unprivileged mounts)."""
    import json
    import os
    import shutil
    import subprocess
    import sys

    if shutil.which("unshare") is None:
        pytest.skip("no unshare(1)")
    mnt = tmp_path / "mnt"
    mnt.mkdir()
    script = tmp_path / "full.py"
    script.write_text(FULL_DISK_SCRIPT)
    probe = subprocess.run(
        [
            "unshare",
            "--user",
            "--map-root-user",
            "--mount",
            "sh",
            "-c",
            f"mount -t tmpfs -o size=512k tmpfs {mnt}",
        ],
        capture_output=True,
    )
    if probe.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {probe.stderr.decode()[:200]}")
    cmd = f"mount -t tmpfs -o size=512k tmpfs {mnt} && mkdir {mnt}/reg && {sys.executable} {script} {mnt}/reg"
    proc = subprocess.run(
        ["unshare", "--user", "--map-root-user", "--mount", "sh", "-c", cmd],
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, "OMP_NUM_THREADS": "1"},
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    assert "no space left" in result["outcome"].lower(), result
    assert result["state"] == ["old", 1.0], result  # the old code: "broken" (old card, new weights)
    assert result["files"] == ["srlfd-test-s2.json", "srlfd-test-s2.safetensors"], result


# --- issue 16 §7: concurrent writers, real processes ------------------------------------------------------------
WRITER_SCRIPT = r"""
import json, pathlib, sys, time, torch
from srlfd.errors import RegistryError
from srlfd.nn import LinearRecurrentEncoder
from srlfd.registry import load_encoder, save_encoder, update_card
reg, writer, rounds, mode, n = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4], int(sys.argv[5])
gate = pathlib.Path(reg).parent / "gate"
gate.mkdir(exist_ok=True)
(gate / str(writer)).touch()
while len(list(gate.iterdir())) < n:  # start together, so the rounds overlap
    time.sleep(0.001)
enc = LinearRecurrentEncoder(2)
with torch.no_grad():
    for p in enc.parameters():
        p.fill_(float(writer))  # the weights say which writer wrote them
fields = {"method": "srlfd", "experiment": "test", "writer": writer, "git_commit": "test"}
out = {"torn": 0, "errors": [], "won": []}
for r in range(rounds):
    if mode == "overwrite":
        save_encoder(enc, "srlfd-test-s2", fields, registry=reg, overwrite=True)
        try:
            e = load_encoder("srlfd-test-s2", registry=reg)
            out["torn"] += int(float(next(e.parameters()).flatten()[0]) != e.card["writer"])
        except RegistryError as err:
            out["errors"].append(str(err)[:200])
    elif mode == "create":
        try:
            save_encoder(enc, f"srlfd-test-r{r}", fields, registry=reg)
            out["won"].append(r)
        except RegistryError as err:
            if "already exists" not in str(err):
                out["errors"].append(str(err)[:200])
    else:
        update_card("srlfd-test-s2", {"transfer": {f"w{writer}-{r}": r}}, registry=reg)
print(json.dumps(out))
"""


def _writers(tmp_path, mode: str, n: int = 2, rounds: int = 60) -> list[dict]:
    import json
    import os
    import subprocess
    import sys

    script = tmp_path / "writer.py"
    script.write_text(WRITER_SCRIPT)
    reg = tmp_path / "registry"
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    procs = [
        subprocess.Popen(
            [sys.executable, str(script), str(reg), str(w + 1), str(rounds), mode, str(n)],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=env,
        )
        for w in range(n)
    ]
    outs = [p.communicate(timeout=300) for p in procs]
    for p, (_, err) in zip(procs, outs, strict=True):
        assert p.returncode == 0, err[-3000:]
    return [json.loads(o.strip().splitlines()[-1]) for o, _ in outs]


def test_concurrent_overwrites_never_tear_an_entry(tmp_path):
    # The old code: ~7 % of rounds loaded a card of one writer with the weights of the other, or a hash mismatch.
    results = _writers(tmp_path, "overwrite")
    assert [r["errors"] for r in results] == [[], []]
    assert [r["torn"] for r in results] == [0, 0]
    final = load_encoder("srlfd-test-s2", registry=tmp_path / "registry")
    assert float(next(final.parameters()).flatten()[0]) == final.card["writer"]
    assert sorted(p.name for p in (tmp_path / "registry").iterdir()) == [
        "srlfd-test-s2.json",
        "srlfd-test-s2.safetensors",
    ]


def test_concurrent_creates_of_one_name_have_one_winner(tmp_path):
    # The old code let both writers "create" the same new name (check, then write, unlocked).
    rounds = 100
    results = _writers(tmp_path, "create", rounds=rounds)
    assert [r["errors"] for r in results] == [[], []]
    won = sorted(r for res in results for r in res["won"])
    assert won == list(range(rounds)), "a name was created twice, or not at all"
    for r in range(rounds):
        e = load_encoder(f"srlfd-test-r{r}", registry=tmp_path / "registry")
        assert float(next(e.parameters()).flatten()[0]) == e.card["writer"]


def test_concurrent_update_card_loses_nothing(tmp_path):
    # The old code lost about half of the updates (read-modify-write without a lock).
    save_encoder(_enc(0.0), "srlfd-test-s2", {"git_commit": "x"}, registry=tmp_path / "registry")
    rounds = 60
    _writers(tmp_path, "update", rounds=rounds)
    card = load_encoder("srlfd-test-s2", registry=tmp_path / "registry").card
    assert len(card["transfer"]) == 2 * rounds


# --- issue 16 §9: one bad card never breaks `srlfd zoo list` ------------------------------------------------------
def test_zoo_list_skips_and_reports_bad_cards(tmp_path):
    import os
    import subprocess
    import sys

    reg = tmp_path / "registry"
    _, good = _save(tmp_path, "srlfd-good-s8")
    card = json.loads(good.read_text())
    (reg / "deep.json").write_text("[" * 100_000 + "]" * 100_000)  # RecursionError in the old reader
    (reg / "listy.json").write_text(
        json.dumps({**card, "name": "listy", "metrics": [1, 2]})
    )  # TypeError in zoo list
    (reg / "numbered.json").write_text(json.dumps({**card, "name": 12345}))
    (reg / "twin.json").write_text(json.dumps(card))  # repeats srlfd-good-s8's name: was listed twice
    (reg / "zero.json").symlink_to("/dev/zero")  # MemoryError in the old reader
    os.mkfifo(reg / "fifo.json")  # hung the old reader
    proc = subprocess.run(
        [sys.executable, "-m", "srlfd.cli", "zoo", "list", "--registry", str(reg)],
        capture_output=True,
        text=True,
        timeout=120,
        env={**os.environ, "OMP_NUM_THREADS": "1"},
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    rows = [line.split()[0] for line in proc.stdout.splitlines()[1:]]
    assert rows == ["srlfd-good-s8"]
    for bad in ("deep", "listy", "numbered", "twin", "zero", "fifo"):
        assert f"{bad}.json" in proc.stderr, f"{bad}.json was not reported as skipped"
    assert "Traceback" not in proc.stderr


def test_a_rerun_removes_what_a_killed_writer_left(tmp_path):
    """Temp files of a SIGKILLed export of a name are removed by the next write of that name, and only those."""
    reg = tmp_path / "registry"
    reg.mkdir()
    debris = [
        ".srlfd-test-s8.json.k1l_d.tmp",
        ".srlfd-test-s8.safetensors.x9.tmp",
        "..srlfd-test-s8.0123456789abcdef.safetensors.q.tmp",
        ".srlfd-test-s8.0123456789abcdef.safetensors",
    ]
    for name in [*debris, ".other-s8.json.abc.tmp"]:
        (reg / name).write_bytes(b"partial")
    _save(tmp_path)
    assert sorted(p.name for p in reg.iterdir()) == [
        ".other-s8.json.abc.tmp",
        "srlfd-test-s8.json",
        "srlfd-test-s8.safetensors",
    ]


def _edit_init_args(path, **init_args):
    card = json.loads(path.read_text())
    card["init_args"].update(init_args)
    if "latent_dim" in init_args:
        card["latent_dim"], card["state_dim"] = init_args["latent_dim"], 2 * init_args["latent_dim"]
    path.write_text(json.dumps(card))


def _record_real_builds(monkeypatch):
    """Every ConvEncoder built off the meta device (a real allocation) while loading."""
    real_builds: list[dict] = []
    init = ConvEncoder.__init__

    def spy(self, *args, **kwargs):
        if torch.empty(0).device.type != "meta":
            real_builds.append(kwargs)
        init(self, *args, **kwargs)

    monkeypatch.setattr(ConvEncoder, "__init__", spy)
    return real_builds


@pytest.mark.parametrize(
    "init_args, match",
    [
        ({"latent_dim": 10**9}, r"latent_dim = 1000000000 is not a size in \[1, 65536\]"),
        ({"obs_shape": [4096, 4096, 3]}, "holds more than 16777216 values"),
        ({"latent_dim": 20_000}, r"tensor 'fc.bias' has shape \(4,\), the card's module expects \(20000,\)"),
        ({"latent_dim": -3}, r"latent_dim = -3 is not a size"),
        ({"latent_dim": True}, r"latent_dim"),  # refused by the card types or the size caps
    ],
)
def test_card_sizes_are_checked_before_the_module_is_built(tmp_path, monkeypatch, init_args, match):
    """Issue 16 item 10: an untrusted card's init_args (latent_dim 10⁹…) are capped and checked against the
    safetensors header before any real module is built (latent_dim 20 000 took 1.7 GB and 8 s before refusal)."""
    _, path = _save(tmp_path)
    _edit_init_args(path, **init_args)
    real_builds = _record_real_builds(monkeypatch)
    with pytest.raises(RegistryError, match=match):
        load_encoder("srlfd-test-s8")
    assert real_builds == []


def test_a_card_init_args_the_class_refuses_is_one_registry_error(tmp_path):
    _, path = _save(tmp_path)
    _edit_init_args(path, obs_shape=[36, 36])  # ConvEncoder asserts (H, W, C)
    with pytest.raises(RegistryError, match="cannot build srlfd.nn.ConvEncoder"):
        load_encoder("srlfd-test-s8")


def test_a_good_card_is_built_once_for_real(tmp_path, monkeypatch):
    _save(tmp_path)
    real_builds = _record_real_builds(monkeypatch)
    assert load_encoder("srlfd-test-s8").latent_dim == 4
    assert len(real_builds) == 1


def test_a_user_entry_shadowing_a_shipped_name_warns_and_says_which_file(tmp_path):
    """Issue 16 item 11: a user entry named like a shipped zoo entry (other weights) wins the search path, but
    loading it warns and the card records the file loaded (path, sha256) and the shipped one it hides."""
    import shutil
    import warnings

    from srlfd.registry import ShadowedEntryWarning, shipped_zoo

    name = "srlfd-ballistic-s4-k6"
    torch.manual_seed(0)
    path = save_encoder(LinearRecurrentEncoder(4), name, {"method": "srlfd", "experiment": "ballistic"})
    with pytest.warns(ShadowedEntryWarning, match=rf"loaded from {path} .*shadows the shipped zoo entry"):
        enc = load_encoder(name)
    assert enc.card["path"] == str(path) and enc.card["shadows"] == str(shipped_zoo() / f"{name}.json")
    assert len(enc.card["sha256"]) == 64
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert "shadows" not in load_encoder(name, registry=path.parent).card  # asked for that folder
        assert "shadows" not in load_encoder("srlfd-ballistic-s4-k1", registry=shipped_zoo()).card
        for suffix in (".json", ".safetensors"):  # an exact copy of the shipped entry hides nothing
            shutil.copyfile(shipped_zoo() / f"{name}{suffix}", path.with_suffix(suffix))
        assert load_encoder(name).card["path"] == str(path)


class OutsideEncoder(LinearRecurrentEncoder):
    """An encoder class outside the srlfd packages (here: this test module)."""


def test_trust_class_path_loads_a_class_outside_srlfd(tmp_path):
    """The promise of ``load_encoder(trust_class_path=True)``: refused by default, loaded (same outputs) when
    trusted."""
    torch.manual_seed(0)
    enc = OutsideEncoder(3)
    path = save_encoder(enc, "outside-test-s3", {"method": "srlfd", "experiment": "test"})
    assert json.loads(path.read_text())["class_path"] == f"{__name__}.OutsideEncoder"
    with pytest.raises(RegistryError, match="outside the srlfd packages; refusing to import it"):
        load_encoder("outside-test-s3")
    loaded = load_encoder("outside-test-s3", trust_class_path=True)
    assert type(loaded).__name__ == "OutsideEncoder"
    obs, state = torch.randn(5, 2), torch.randn(5, 3)
    assert torch.equal(loaded(obs, state), enc(obs, state))
