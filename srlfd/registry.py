"""The model zoo: encoders saved as ``<name>.safetensors`` + ``<name>.json`` (the card), loaded by name.

Loading never unpickles anything: the card (JSON) names the class (``class_path``, restricted to the ``srlfd``
packages unless ``trust_class_path=True``) and its keyword arguments, the weights are safetensors, their sha256
is checked against the card, the state dict is loaded strictly and the module comes back frozen (``eval()``,
``requires_grad_(False)``) with the card in ``module.card``.

Search path: ``$SRLFD_REGISTRY`` (colon-separated folders), then ``./checkpoints``, then the zoo shipped inside
the package. The first folder holding a name wins. Writes go to ``registry`` if given, else the first folder of
``$SRLFD_REGISTRY``, else ``./checkpoints``; they are atomic (temp file + rename), weights first, card last, so a
crash leaves either the old entry or the new one (a card is what makes an entry visible).
"""

from __future__ import annotations

import datetime as _dt
import difflib
import fnmatch
import hashlib
import importlib
import json
import os
import re
import subprocess
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch
from torch import nn

from srlfd.errors import RegistryError
from srlfd.nn import Encoder

__all__ = [
    "SCHEMA_VERSION",
    "REQUIRED_CARD_FIELDS",
    "load_encoder",
    "list_encoders",
    "save_encoder",
    "read_card",
    "registry_paths",
    "find_entry",
    "git_commit",
    "update_card",
]

SCHEMA_VERSION = 1
#: Fields every card carries (the loader and ``srlfd zoo`` rely on them).
REQUIRED_CARD_FIELDS = (
    "schema_version",
    "name",
    "method",
    "experiment",
    "class_path",
    "init_args",
    "obs_shape",
    "obs_dtype",
    "latent_dim",
    "state_dim",
    "recurrent",
    "sha256",
    "dataset_id",
    "metrics",
    "quality",
    "git_commit",
    "command",
    "created",
)
#: Module prefixes a card's ``class_path`` may name without ``trust_class_path=True``.
ALLOWED_CLASS_PREFIXES = ("srlfd.",)
_NAME_RE = re.compile(r"^[a-z0-9][a-z0-9._-]*$")


def registry_paths() -> list[Path]:
    """The folders searched, in order: ``$SRLFD_REGISTRY``, ``./checkpoints``, the shipped zoo (deduplicated)."""
    paths: list[Path] = [Path(p) for p in os.environ.get("SRLFD_REGISTRY", "").split(os.pathsep) if p]
    paths.append(Path.cwd() / "checkpoints")
    paths.append(shipped_zoo())
    seen: set[Path] = set()
    unique = []
    for p in paths:
        key = p.resolve()
        if key not in seen:
            seen.add(key)
            unique.append(p)
    return unique


def shipped_zoo() -> Path:
    """The ``checkpoints/`` folder installed with the package (``srlfd.checkpoints``)."""
    import srlfd.checkpoints as zoo

    return Path(zoo.__file__).parent


def default_write_path() -> Path:
    env = [p for p in os.environ.get("SRLFD_REGISTRY", "").split(os.pathsep) if p]
    return Path(env[0]) if env else Path.cwd() / "checkpoints"


def _search(registry: str | Path | None) -> list[Path]:
    return [Path(registry)] if registry is not None else registry_paths()


def read_card(path: Path) -> dict[str, Any]:
    """Parse and validate one card file; raises :class:`RegistryError` with the file named."""
    try:
        card = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError) as e:
        raise RegistryError(f"cannot read card {path}: {e}") from None
    except json.JSONDecodeError as e:
        raise RegistryError(f"card {path} is not valid JSON ({e.msg} at line {e.lineno}); re-export the entry") from None
    if not isinstance(card, dict):
        raise RegistryError(f"card {path} must hold a JSON object, found {type(card).__name__}")
    version = card.get("schema_version")
    if version != SCHEMA_VERSION:
        raise RegistryError(
            f"card {path} has schema_version {version!r}; this srlfd reads version {SCHEMA_VERSION}: "
            "upgrade srlfd or re-export the entry"
        )
    missing = [f for f in REQUIRED_CARD_FIELDS if f not in card]
    if missing:
        raise RegistryError(f"card {path} lacks the fields {missing}; re-export the entry")
    return card


def _all_card_files(registry: str | Path | None) -> dict[str, Path]:
    found: dict[str, Path] = {}
    for folder in _search(registry):
        if folder.is_dir():
            for f in sorted(folder.glob("*.json")):
                found.setdefault(f.stem, f)
    return found


def find_entry(name: str, registry: str | Path | None = None) -> Path:
    """Path of the card for ``name``; an unknown name raises with the closest names in the error."""
    cards = _all_card_files(registry)
    if name in cards:
        return cards[name]
    close = difflib.get_close_matches(name, list(cards), n=5, cutoff=0.5)
    hint = f" Did you mean: {', '.join(close)}?" if close else ""
    where = ", ".join(str(p) for p in _search(registry))
    raise RegistryError(
        f"no encoder named {name!r} in the registry ({where}).{hint} Run `srlfd zoo list` to see every name."
    )


def list_encoders(pattern: str | None = None, registry: str | Path | None = None) -> list[dict[str, Any]]:
    """Cards of every entry whose name matches the glob ``pattern`` (all if None), sorted by name.

    Unreadable cards are skipped here (``srlfd zoo show NAME`` reports why); loading one raises.
    """
    out = []
    for name, path in sorted(_all_card_files(registry).items()):
        if pattern and not fnmatch.fnmatch(name, pattern) and pattern not in name:
            continue
        try:
            card = read_card(path)
        except RegistryError:
            continue
        card["path"] = str(path)
        out.append(card)
    return out


def _import_class(class_path: str, trust_class_path: bool, base: type[nn.Module] = nn.Module) -> Any:
    """The class at ``class_path`` (only under ``srlfd.`` unless trusted), refused unless it subclasses ``base``."""
    if not isinstance(class_path, str) or "." not in class_path:
        raise RegistryError(f"card class_path must be 'package.module.Class', got {class_path!r}")
    if not trust_class_path and not class_path.startswith(ALLOWED_CLASS_PREFIXES):
        raise RegistryError(
            f"card class_path {class_path!r} is outside the srlfd packages; refusing to import it. "
            "If you trust this file, pass trust_class_path=True (CLI: --trust-class-path)."
        )
    module_name, _, cls_name = class_path.rpartition(".")
    try:
        cls = getattr(importlib.import_module(module_name), cls_name)
    except (ImportError, AttributeError) as e:
        raise RegistryError(f"card class_path {class_path!r} does not import ({e}); is the right srlfd installed?") from None
    if not (isinstance(cls, type) and issubclass(cls, base)):
        raise RegistryError(f"card class_path {class_path!r} is not a {base.__module__}.{base.__qualname__} class")
    return cls


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def load_encoder(
    name: str,
    registry: str | Path | None = None,
    *,
    trust_class_path: bool = False,
    device: str | torch.device = "cpu",
) -> Encoder:
    """Load the encoder ``name`` frozen (eval mode, no grad), with its card in ``.card``.

    Args:
        name: registry name, e.g. ``"srlfd-ballistic-s4-k6"``.
        registry: look only in this folder instead of the search path.
        trust_class_path: allow a card's ``class_path`` outside the ``srlfd`` packages.
        device: where to put the weights.
    """
    from safetensors import SafetensorError
    from safetensors.torch import load as st_load

    card_path = find_entry(name, registry)
    card = read_card(card_path)
    weights_path = card_path.with_suffix(".safetensors")
    if not weights_path.is_file():
        raise RegistryError(f"entry {name!r}: weights file {weights_path} is missing; re-export the entry")
    digest = _sha256(weights_path)
    if digest != card["sha256"]:
        raise RegistryError(
            f"entry {name!r}: sha256 of {weights_path.name} is {digest[:12]}…, the card says {str(card['sha256'])[:12]}…; "
            "the weights were modified or truncated — re-export or re-download the entry"
        )
    cls: type[Encoder] = _import_class(card["class_path"], trust_class_path, base=Encoder)
    try:
        module = cls(**card["init_args"])
    except TypeError as e:
        raise RegistryError(f"entry {name!r}: cannot build {card['class_path']} from the card's init_args ({e})") from None
    try:
        state = st_load(weights_path.read_bytes())
    except (SafetensorError, ValueError, OSError) as e:
        raise RegistryError(f"entry {name!r}: weights file {weights_path} is unreadable ({e})") from None
    expected = module.state_dict()
    if set(state) != set(expected):
        raise RegistryError(
            f"entry {name!r}: weights hold {sorted(set(state) ^ set(expected))[:5]} that do not match "
            f"{card['class_path']}; the card and weights disagree"
        )
    bad = [k for k in state if tuple(state[k].shape) != tuple(expected[k].shape)]
    if bad:
        k = bad[0]
        raise RegistryError(
            f"entry {name!r}: tensor {k!r} has shape {tuple(state[k].shape)}, the card's module expects "
            f"{tuple(expected[k].shape)}"
        )
    module.load_state_dict(state, strict=True)
    if int(module.latent_dim) != int(card["latent_dim"]) or list(module.obs_shape) != list(card["obs_shape"]):
        raise RegistryError(
            f"entry {name!r}: rebuilt module has latent_dim {module.latent_dim}, obs_shape {list(module.obs_shape)}; "
            f"the card says {card['latent_dim']}, {card['obs_shape']}"
        )
    module.requires_grad_(False)
    module.eval()
    module.to(device)
    card["path"] = str(card_path)
    module.card = card
    return module


def git_commit() -> str:
    """HEAD of the git checkout we run in (``-dirty`` when it has uncommitted changes), or ``"unknown"``."""
    try:
        root = Path(__file__).resolve().parent.parent
        sha = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, timeout=5, check=True
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"], cwd=root, capture_output=True, text=True, timeout=5
        ).stdout.strip()
        return sha + ("-dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def _atomic_write(path: Path, data: bytes) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _jsonable(value: Any) -> Any:
    """Make a card value JSON-safe (tensors and numpy scalars to floats, tuples to lists)."""
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, torch.Tensor):
        return value.item() if value.numel() == 1 else value.tolist()
    if hasattr(value, "item") and callable(value.item):  # numpy scalar
        return value.item()
    if isinstance(value, Path):
        return str(value)
    return value


def save_encoder(
    module: nn.Module,
    name: str,
    card_fields: Mapping[str, Any] | None = None,
    registry: str | Path | None = None,
    overwrite: bool = False,
) -> Path:
    """Write ``module`` to the registry as ``name``; returns the card's path.

    Args:
        module: an encoder following the contract of :mod:`srlfd.nn` (``init_args``, ``latent_dim``, ``obs_shape``).
        name: ``<method>-<experiment>[-<variant>]-s<state_dim>[-k<K>]``, lowercase.
        card_fields: method, experiment, dataset_id, metrics, quality, command, config, budget… (anything else
            JSON-serialisable is kept too). Fields the module defines (class, shapes, hash) are filled in here.
        registry: target folder (default: first of ``$SRLFD_REGISTRY``, else ``./checkpoints``).
        overwrite: replace an existing entry of that name.
    """
    from safetensors.torch import save as st_save

    if not _NAME_RE.match(name):
        raise RegistryError(f"invalid encoder name {name!r}: use lowercase letters, digits, '-', '_' and '.'")
    for attr in ("init_args", "latent_dim", "obs_shape", "obs_dtype"):
        if not hasattr(module, attr):
            raise RegistryError(f"{type(module).__name__} lacks {attr!r}; encoders must follow the srlfd.nn contract")
    folder = Path(registry) if registry is not None else default_write_path()
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise RegistryError(f"cannot create registry folder {folder}: {e}") from None
    if not os.access(folder, os.W_OK):
        raise RegistryError(f"registry folder {folder} is not writable; pass registry=… or set $SRLFD_REGISTRY")
    card_path = folder / f"{name}.json"
    weights_path = folder / f"{name}.safetensors"
    if card_path.exists() and not overwrite:
        raise RegistryError(f"encoder {name!r} already exists in {folder}; pass overwrite=True (CLI: --overwrite)")
    state = {k: v.detach().cpu().contiguous() for k, v in module.state_dict().items()}
    blob = st_save(state, metadata={"name": name})
    fields = dict(card_fields or {})
    cls = type(module)
    card: dict[str, Any] = {
        "schema_version": SCHEMA_VERSION,
        "name": name,
        "method": fields.pop("method", "unknown"),
        "experiment": fields.pop("experiment", "unknown"),
        "class_path": f"{cls.__module__}.{cls.__qualname__}",
        "init_args": _jsonable(module.init_args),
        "obs_shape": list(module.obs_shape),  # type: ignore[arg-type]
        "obs_dtype": str(module.obs_dtype),
        "latent_dim": int(module.latent_dim),  # type: ignore[arg-type]
        "state_dim": int(fields.pop("state_dim", _state_dim(module))),
        "recurrent": bool(getattr(module, "recurrent", False)),
        "sha256": hashlib.sha256(blob).hexdigest(),
        "dataset_id": fields.pop("dataset_id", None),
        "metrics": fields.pop("metrics", {}),
        "quality": fields.pop("quality", {}),
        "git_commit": fields.pop("git_commit", None) or git_commit(),
        "command": fields.pop("command", None),
        "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        **fields,
    }
    text = json.dumps(_jsonable(card), indent=2, sort_keys=False) + "\n"
    is_new = not card_path.exists()
    try:
        _atomic_write(weights_path, blob)
        _atomic_write(card_path, text.encode())  # the card makes the entry visible: written last
    except BaseException as e:
        if is_new and not card_path.exists():
            weights_path.unlink(missing_ok=True)  # no half entry: weights without a card are removed
        if isinstance(e, OSError):
            raise RegistryError(f"cannot write entry {name!r} to {folder}: {e}") from None
        raise
    return card_path


def _state_dim(module: nn.Module) -> int:
    from srlfd.nn import state_dim_of

    return state_dim_of(module)


#: card fields ``update_card`` may not change: they define the module and vouch for the weights
_FROZEN_FIELDS = ("schema_version", "name", "class_path", "init_args", "obs_shape", "obs_dtype", "latent_dim",
                  "state_dim", "recurrent", "sha256")


def update_card(name: str, fields: Mapping[str, Any], registry: str | Path | None = None) -> Path:
    """Add or replace card fields of an existing entry (e.g. a transfer result measured later), atomically.

    Nested dicts are merged one level deep (``{"transfer": {"tracker": …}}`` keeps other transfer results). The
    fields that define the module or vouch for the weights (class, shapes, sha256…) cannot be changed here.
    """
    card_path = find_entry(name, registry)
    card = read_card(card_path)
    frozen = sorted(set(fields) & set(_FROZEN_FIELDS))
    if frozen:
        raise RegistryError(f"update_card cannot change {frozen} of {name!r}; re-export the encoder instead")
    for key, value in _jsonable(dict(fields)).items():
        if isinstance(value, dict) and isinstance(card.get(key), dict):
            card[key] = {**card[key], **value}
        else:
            card[key] = value
    _atomic_write(card_path, (json.dumps(card, indent=2) + "\n").encode())
    return card_path
