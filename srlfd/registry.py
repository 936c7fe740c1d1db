"""The model zoo: encoders saved as ``<name>.safetensors`` + ``<name>.json`` (the card), loaded by name.

Loading never unpickles anything: the card (JSON) names the class (``class_path``, restricted to the ``srlfd``
packages unless ``trust_class_path=True``) and its keyword arguments, the weights are safetensors, their sha256
is checked against the card, the state dict is loaded strictly and the module comes back frozen (``eval()``,
``requires_grad_(False)``) with the card in ``module.card``.

Search path: the user registry — ``$SRLFD_REGISTRY`` (``os.pathsep``-separated folders) if set, else the per-user
folder :func:`user_registry` — then ``./checkpoints``, then the zoo shipped inside the package. The first folder
holding a name wins; an entry that hides a shipped zoo entry of the same name (with other weights) is loaded
with a :class:`ShadowedEntryWarning`, and its card's ``shadows`` field names the shipped card. Writes go to ``registry`` if given, else the first folder of the user registry: never into
``./checkpoints`` or the shipped zoo unless a caller names that folder.

Writes are safe against crashes, full disks and concurrent writers:

* every file is written to a temp file, fsynced and renamed into place, with the umask's permissions;
* a new entry writes its weights, then its card (the card is what makes an entry visible);
* an overwrite writes the new weights under a versioned hidden name, then switches the card to them (one
  rename), then moves them to ``<name>.safetensors`` with a hard link and switches the card back: every state on
  disk is the old entry or the new one, never the old card with the new weights;
* writers hold an exclusive ``flock`` on the registry folder around check-and-write and read-modify-write
  (``update_card``); ``load_encoder`` reads a card and its weights under a shared lock (POSIX; elsewhere no lock).
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import difflib
import errno
import fnmatch
import hashlib
import importlib
import json
import math
import os
import re
import stat
import subprocess
import sys
import tempfile
import warnings
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import torch
from torch import nn

from srlfd.errors import RegistryError
from srlfd.nn import Encoder
from srlfd.paths import registry_env_folders

try:
    import fcntl
except ImportError:  # Windows: no flock; writes stay atomic, concurrent writers are not serialised
    fcntl = None  # type: ignore[assignment]

__all__ = [
    "SCHEMA_VERSION",
    "REQUIRED_CARD_FIELDS",
    "load_encoder",
    "list_encoders",
    "save_encoder",
    "read_card",
    "registry_paths",
    "user_registry",
    "default_write_path",
    "scan_cards",
    "find_entry",
    "git_commit",
    "update_card",
    "card_text",
    "LOOKUP_FIELDS",
    "ShadowedEntryWarning",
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
_NAME_RE = re.compile(r"[a-z0-9][a-z0-9._-]*")
#: longest entry name: the hidden versioned weights file ``.<name>.<sha16>.safetensors.<random>.tmp`` must stay
#: under the 255-byte file-name limit of common file systems
MAX_NAME_LEN = 128
#: largest card read, bytes (shipped cards are a few KiB; a bigger file is refused, not read into memory)
MAX_CARD_BYTES = 4 << 20


def user_registry() -> Path:
    """The per-user registry folder, used when ``$SRLFD_REGISTRY`` is unset.

    ``$XDG_DATA_HOME/srlfd/registry`` (default ``~/.local/share/srlfd/registry``) on Linux and other POSIX systems,
    ``~/Library/Application Support/srlfd/registry`` on macOS, ``%LOCALAPPDATA%\\srlfd\\registry`` on Windows. A
    data folder, not a cache: trained encoders are not re-creatable on demand.
    """
    if sys.platform == "win32":
        base = Path(os.environ.get("LOCALAPPDATA") or Path.home() / "AppData" / "Local")
    elif sys.platform == "darwin":
        base = Path.home() / "Library" / "Application Support"
    else:
        base = Path(os.environ.get("XDG_DATA_HOME") or Path.home() / ".local" / "share")
    return base / "srlfd" / "registry"


def _user_folders() -> list[Path]:
    """``$SRLFD_REGISTRY``'s folders if it is set, else ``[user_registry()]``."""
    return registry_env_folders() or [user_registry()]


def registry_paths() -> list[Path]:
    """The folders searched, in order: the user registry (``$SRLFD_REGISTRY``, else :func:`user_registry`),
    ``./checkpoints``, the shipped zoo (deduplicated)."""
    paths: list[Path] = _user_folders()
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
    """Where exports go without an explicit ``registry``: the first ``$SRLFD_REGISTRY`` folder, else
    :func:`user_registry`. Never ``./checkpoints`` (in a checkout that folder *is* the shipped zoo)."""
    return _user_folders()[0]


def is_shipped_zoo(folder: str | Path) -> bool:
    """Whether ``folder`` is the zoo installed with the package (in a checkout: the repo's ``checkpoints/``)."""
    try:
        return Path(folder).resolve() == shipped_zoo().resolve()
    except OSError:
        return False


@contextlib.contextmanager
def _folder_lock(folder: Path, exclusive: bool) -> Iterator[None]:
    """Hold ``flock`` on ``folder`` (exclusive for writers, shared for readers) for the ``with`` block.

    The lock is on the folder itself, so no lock file is left in the registry. Without ``fcntl`` (Windows), or
    when the folder cannot be opened, the block runs unlocked.
    """
    if fcntl is None:
        yield
        return
    try:
        fd = os.open(folder, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError:
        yield
        return
    try:
        fcntl.flock(fd, fcntl.LOCK_EX if exclusive else fcntl.LOCK_SH)
        yield
    finally:
        os.close(fd)  # closing the descriptor releases the lock


def _search(registry: str | Path | None) -> list[Path]:
    return [Path(registry)] if registry is not None else registry_paths()


def _read_regular_file(path: Path, limit: int, what: str = "card") -> bytes:
    """The bytes of ``path`` if it is a regular file of at most ``limit`` bytes (FIFOs, devices are refused
    without blocking: opened with ``O_NONBLOCK``, checked with ``fstat`` before any read)."""
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    except OSError as e:
        raise RegistryError(f"cannot read {what} {path}: {e.strerror}") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise RegistryError(f"{what} {path} is not a regular file; remove it")
        if st.st_size > limit:
            raise RegistryError(
                f"{what} {path} is {st.st_size} bytes, more than the {limit} allowed; remove it"
            )
        with os.fdopen(fd, "rb", closefd=False) as f:
            data = f.read(limit + 1)
    except OSError as e:
        raise RegistryError(f"cannot read {what} {path}: {e.strerror}") from None
    finally:
        os.close(fd)
    if len(data) > limit:
        raise RegistryError(f"{what} {path} is larger than the {limit} bytes allowed; remove it")
    return data


#: card fields and the JSON types they must have (``read_card`` refuses anything else)
_CARD_TYPES: dict[str, type | tuple[type, ...]] = {
    "name": str,
    "method": str,
    "experiment": str,
    "class_path": str,
    "init_args": dict,
    "obs_shape": list,
    "obs_dtype": str,
    "latent_dim": int,
    "state_dim": int,
    "recurrent": bool,
    "sha256": str,
    "metrics": dict,
    "quality": dict,
}


def read_card(path: Path) -> dict[str, Any]:
    """Parse and validate one card file; raises :class:`RegistryError` with the file named.

    Only a regular file of at most :data:`MAX_CARD_BYTES` is read; its ``name`` must be the file's stem and the
    fields the loader and ``srlfd zoo`` use must have their JSON types.
    """
    data = _read_regular_file(path, MAX_CARD_BYTES)
    try:
        card = json.loads(data.decode("utf-8"))
    except UnicodeDecodeError as e:
        raise RegistryError(f"cannot read card {path}: not UTF-8 ({e.reason})") from None
    except json.JSONDecodeError as e:
        raise RegistryError(
            f"card {path} is not valid JSON ({e.msg} at line {e.lineno}); re-export the entry"
        ) from None
    except RecursionError:
        raise RegistryError(f"card {path} nests too deeply to be a card; remove it") from None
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
    for key, kind in _CARD_TYPES.items():
        value = card[key]
        if not isinstance(value, kind) or (kind is int and isinstance(value, bool)):
            raise RegistryError(
                f"card {path}: field {key!r} must be a JSON {getattr(kind, '__name__', kind)}, "
                f"found {type(value).__name__}; re-export the entry"
            )
    if card["name"] != path.stem:
        raise RegistryError(
            f"card {path} names itself {card['name']!r}, not {path.stem!r}; rename the file or "
            "re-export the entry"
        )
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


def scan_cards(
    pattern: str | None = None, registry: str | Path | None = None
) -> tuple[list[dict[str, Any]], list[tuple[Path, str]]]:
    """``(cards, skipped)``: the readable cards whose name matches the glob ``pattern`` (all if None), sorted by
    name, and ``(path, reason)`` for each matching card that could not be read (one bad card never hides the rest).
    """
    out: list[dict[str, Any]] = []
    skipped: list[tuple[Path, str]] = []
    for name, path in sorted(_all_card_files(registry).items()):
        if pattern and not fnmatch.fnmatch(name, pattern) and pattern not in name:
            continue
        try:
            card = read_card(path)
        except RegistryError as e:
            skipped.append((path, str(e)))
            continue
        card["path"] = str(path)
        out.append(card)
    return out, skipped


def list_encoders(
    pattern: str | None = None,
    registry: str | Path | None = None,
    *,
    method: str | None = None,
    experiment: str | None = None,
    state_dim: int | None = None,
) -> list[dict[str, Any]]:
    """Cards of every entry whose name matches the glob ``pattern`` (all if None), sorted by name, keeping only
    the cards whose ``method`` (``"srlfd"``, ``"pca"``…), ``experiment`` (``"reacher"``, ``"ballistic"``…) and
    ``state_dim`` (the size of the state a learner sees, e.g. 16) equal the ones given.

    >>> [c["name"] for c in list_encoders(method="srlfd", experiment="reacher")]
    ['srlfd-reacher-s16', 'srlfd-reacher-s48']

    Unreadable cards are skipped here (:func:`scan_cards` says why; ``srlfd zoo list`` prints it); loading one
    raises.
    """
    wanted = {
        k: v
        for k, v in (("method", method), ("experiment", experiment), ("state_dim", state_dim))
        if v is not None
    }
    return [c for c in scan_cards(pattern, registry)[0] if all(c.get(k) == v for k, v in wanted.items())]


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
        raise RegistryError(
            f"card class_path {class_path!r} does not import ({e}); is the right srlfd installed?"
        ) from None
    if not (isinstance(cls, type) and issubclass(cls, base)):
        raise RegistryError(
            f"card class_path {class_path!r} is not a {base.__module__}.{base.__qualname__} class"
        )
    return cls


#: largest weights file read, bytes
MAX_WEIGHTS_BYTES = 4 << 30
#: largest latent / state / observation size a card may ask for (shipped cards: at most 24 and 64x64x3)
MAX_CARD_DIM = 1 << 16
#: largest number of values in one observation a card may ask for (a 64x64x3 frame holds 12 288)
MAX_CARD_OBS_VALUES = 1 << 24
#: ``init_args`` keys holding a size (an int, or a list of ints for ``obs_shape``), capped like the card fields
_SIZE_KEYS = ("latent_dim", "state_dim", "obs_dim", "act_dim", "obs_shape", "hidden", "n_components")


def _check_card_sizes(name: str, card: Mapping[str, Any]) -> None:
    """Refuse sizes no encoder needs (``latent_dim`` 10⁹…) before anything is built from the card."""
    sizes: list[tuple[str, Any]] = [("latent_dim", card["latent_dim"]), ("state_dim", card["state_dim"])]
    sizes += [(f"obs_shape[{i}]", v) for i, v in enumerate(card["obs_shape"])]
    init_args = card["init_args"]
    for key in _SIZE_KEYS:
        value = init_args.get(key)
        if isinstance(value, (list, tuple)):
            sizes += [(f"init_args.{key}[{i}]", v) for i, v in enumerate(value)]
        elif value is not None:
            sizes.append((f"init_args.{key}", value))
    for label, value in sizes:
        if not isinstance(value, int) or isinstance(value, bool) or not 0 < value <= MAX_CARD_DIM:
            raise RegistryError(
                f"entry {name!r}: {label} = {value!r} is not a size in [1, {MAX_CARD_DIM}]; the card is "
                "corrupt or not an srlfd export: re-export the entry"
            )
    for label, shape in (
        ("obs_shape", card["obs_shape"]),
        ("init_args.obs_shape", init_args.get("obs_shape")),
    ):
        if isinstance(shape, (list, tuple)) and math.prod(shape) > MAX_CARD_OBS_VALUES:
            raise RegistryError(
                f"entry {name!r}: {label} {list(shape)} holds more than {MAX_CARD_OBS_VALUES} values; the card is "
                "corrupt or not an srlfd export: re-export the entry"
            )


def _header_shapes(name: str, blob: bytes, weights_path: Path) -> dict[str, tuple[int, ...]]:
    """Tensor name → shape from a safetensors file's JSON header, read without loading any tensor."""
    try:
        n = int.from_bytes(blob[:8], "little")
        if len(blob) < 8 or n > len(blob) - 8:
            raise ValueError("header length beyond the end of the file")
        header = json.loads(blob[8 : 8 + n].decode("utf-8"))
        if not isinstance(header, dict):
            raise ValueError("header is not a JSON object")
        shapes = {}
        for key, info in header.items():
            if key == "__metadata__":
                continue
            shape = info["shape"]
            if not isinstance(shape, list) or not all(isinstance(d, int) and d >= 0 for d in shape):
                raise ValueError(f"tensor {key!r} has shape {shape!r}")
            shapes[key] = tuple(shape)
        return shapes
    except (ValueError, KeyError, TypeError, UnicodeDecodeError, RecursionError) as e:
        raise RegistryError(f"entry {name!r}: weights file {weights_path} is unreadable ({e})") from None


def _expected_shapes(
    name: str, cls: type[nn.Module], card: Mapping[str, Any]
) -> dict[str, tuple[int, ...]] | None:
    """The state dict shapes of ``cls(**init_args)``, built on the ``meta`` device (no memory is allocated), or
    None when the class cannot be built there (then it is built for real, after the size caps)."""
    try:
        with torch.device("meta"):
            probe = cls(**card["init_args"])
    except (TypeError, ValueError, AssertionError) as e:
        raise RegistryError(
            f"entry {name!r}: cannot build {card['class_path']} from the card's init_args ({e})"
        ) from None
    except (NotImplementedError, RuntimeError):
        return None
    return {k: tuple(v.shape) for k, v in probe.state_dict().items()}


def _compare_shapes(
    name: str,
    card: Mapping[str, Any],
    found: Mapping[str, tuple[int, ...]],
    expected: Mapping[str, tuple[int, ...]],
) -> None:
    if set(found) != set(expected):
        raise RegistryError(
            f"entry {name!r}: weights hold {sorted(set(found) ^ set(expected))[:5]} that do not match "
            f"{card['class_path']}; the card and weights disagree"
        )
    bad = [k for k in found if tuple(found[k]) != tuple(expected[k])]
    if bad:
        k = bad[0]
        raise RegistryError(
            f"entry {name!r}: tensor {k!r} has shape {tuple(found[k])}, the card's module expects "
            f"{tuple(expected[k])}"
        )


def _versioned_weights_name(name: str, sha256: str) -> str:
    """Hidden file an overwrite writes its weights to before the card switches to them."""
    return f".{name}.{sha256[:16]}.safetensors"


def weights_file(card_path: Path, card: Mapping[str, Any]) -> Path:
    """The weights file of a card: ``<name>.safetensors``, or the versioned file its ``weights`` field names
    (only while an overwrite is being committed, or when one was cut short after its switch)."""
    ref = card.get("weights")
    if ref is None:
        return card_path.with_suffix(".safetensors")
    if not isinstance(ref, str) or ref != _versioned_weights_name(
        card_path.stem, str(card.get("sha256", ""))
    ):
        raise RegistryError(
            f"card {card_path}: field 'weights' = {ref!r} is not this entry's versioned weights file; "
            "re-export the entry"
        )
    return card_path.parent / ref


class ShadowedEntryWarning(UserWarning):
    """A user registry (or ``./checkpoints``) entry hides the shipped zoo entry of the same name."""


def _shadowed_zoo_card(name: str, card_path: Path, card: Mapping[str, Any]) -> Path | None:
    """The shipped zoo's card of ``name`` if ``card_path`` is another folder's entry with other weights."""
    zoo = shipped_zoo()
    shipped = zoo / f"{name}.json"
    try:
        if card_path.parent.resolve() == zoo.resolve() or not shipped.is_file():
            return None
        return None if read_card(shipped).get("sha256") == card.get("sha256") else shipped
    except (OSError, RegistryError):
        return shipped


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
    with _folder_lock(card_path.parent, exclusive=False):  # a card and its weights from one writer
        card = read_card(card_path)
        weights_path = weights_file(card_path, card)
        if not weights_path.is_file():
            raise RegistryError(
                f"entry {name!r}: weights file {weights_path} is missing; re-export the entry"
            )
        blob = _read_regular_file(weights_path, MAX_WEIGHTS_BYTES, what="weights file")
    digest = hashlib.sha256(blob).hexdigest()
    if digest != card["sha256"]:
        raise RegistryError(
            f"entry {name!r}: sha256 of {weights_path.name} is {digest[:12]}…, the card says {str(card['sha256'])[:12]}…; "
            "the weights were modified or truncated — re-export or re-download the entry"
        )
    cls: type[Encoder] = _import_class(card["class_path"], trust_class_path, base=Encoder)
    # Sizes first, then the shapes of the module the card describes (built on the meta device) against the
    # safetensors header: an untrusted card cannot make us allocate more than its (bounded) weights file.
    _check_card_sizes(name, card)
    header = _header_shapes(name, blob, weights_path)
    expected = _expected_shapes(name, cls, card)
    if expected is not None:
        _compare_shapes(name, card, header, expected)
    try:
        module = cls(**card["init_args"])
    except (TypeError, ValueError, AssertionError) as e:
        raise RegistryError(
            f"entry {name!r}: cannot build {card['class_path']} from the card's init_args ({e})"
        ) from None
    try:
        state = st_load(blob)
    except (SafetensorError, ValueError, OSError) as e:
        raise RegistryError(f"entry {name!r}: weights file {weights_path} is unreadable ({e})") from None
    _compare_shapes(
        name,
        card,
        {k: tuple(v.shape) for k, v in state.items()},
        {k: tuple(v.shape) for k, v in module.state_dict().items()},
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
    shadowed = _shadowed_zoo_card(name, card_path, card) if registry is None else None
    if shadowed is not None:
        card["shadows"] = str(shadowed)
        warnings.warn(
            f"encoder {name!r} loaded from {card_path} (sha256 {card['sha256'][:12]}…), which shadows the "
            f"shipped zoo entry {shadowed}; rename or remove yours to use the shipped one",
            ShadowedEntryWarning,
            stacklevel=2,
        )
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
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=root,
            capture_output=True,
            text=True,
            timeout=5,
        ).stdout.strip()
        return sha + ("-dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def _umask() -> int:
    """The process umask (read from ``/proc`` where it can be, so it is never changed, even briefly)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _atomic_write(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` by temp file + fsync + rename, with mode ``0o666 & ~umask`` (like ``open``)."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            if hasattr(
                os, "fchmod"
            ):  # mkstemp creates 0o600: a shared registry must be readable as umask allows
                os.fchmod(f.fileno(), 0o666 & ~_umask())
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _fsync_folder(folder: Path) -> None:
    """Make the renames in ``folder`` durable (best effort: not every platform can open a folder)."""
    with contextlib.suppress(OSError):
        fd = os.open(folder, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def _jsonable(value: Any) -> Any:
    """Make a card value JSON-safe (tensors, numpy arrays and scalars to numbers, tuples to lists)."""
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, torch.Tensor):
        return value.item() if value.numel() == 1 else value.tolist()
    if getattr(value, "ndim", 0) and callable(getattr(value, "tolist", None)):  # numpy array
        return value.tolist()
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

    check_name(name)
    for attr in ("init_args", "latent_dim", "obs_shape", "obs_dtype"):
        if not hasattr(module, attr):
            raise RegistryError(
                f"{type(module).__name__} lacks {attr!r}; encoders must follow the srlfd.nn contract"
            )
    folder = writable_folder(registry)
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
    card.pop("weights", None)  # the writer decides where the weights go
    card = _jsonable(card)
    card_path = folder / f"{name}.json"
    try:
        with _folder_lock(folder, exclusive=True):  # the existence check and the write are one step
            if card_path.exists() and not overwrite:
                raise RegistryError(
                    f"encoder {name!r} already exists in {folder}; pass overwrite=True "
                    "(srlfd export: --overwrite; srlfd fit: --export.overwrite=true)"
                )
            _remove_debris(card_path)
            if card_path.exists():
                _commit_overwrite(card_path, blob, card)
            else:
                _commit_new(card_path, blob, card)
    except OSError as e:
        raise RegistryError(f"cannot write entry {name!r} to {folder}: {_os_reason(e)}") from None
    return card_path


def check_name(name: str) -> None:
    """Refuse a registry name that is not ``[a-z0-9][a-z0-9._-]*`` (whole string) or longer than
    :data:`MAX_NAME_LEN`."""
    if not isinstance(name, str) or not _NAME_RE.fullmatch(name):
        raise RegistryError(
            f"invalid encoder name {name!r}: use lowercase letters, digits, '-', '_' and '.', "
            "starting with a letter or digit"
        )
    if len(name) > MAX_NAME_LEN:
        raise RegistryError(f"encoder name of {len(name)} characters is too long: at most {MAX_NAME_LEN}")


def writable_folder(registry: str | Path | None) -> Path:
    """The folder a write goes to (``registry``, else :func:`default_write_path`), created and checked writable."""
    folder = Path(registry) if registry is not None else default_write_path()
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise RegistryError(f"cannot create registry folder {folder}: {_os_reason(e)}") from None
    if not os.access(folder, os.W_OK):
        raise RegistryError(
            f"registry folder {folder} is not writable; pass registry=… or set $SRLFD_REGISTRY"
        )
    return folder


def _os_reason(e: OSError) -> str:
    if e.errno == errno.ENOSPC:
        return "no space left on the device (the previous entry, if any, is unchanged); free space and retry"
    return str(e)


LOOKUP_FIELDS = ("path", "shadows")
"""Fields a lookup adds to a card in memory (where this copy was found, which zoo entry it hides): they describe
one machine's search path, so no card file ever stores them."""


def card_text(card: Mapping[str, Any]) -> str:
    """A card as its file holds it: indented JSON without :data:`LOOKUP_FIELDS`, newline-terminated."""
    return (
        json.dumps({k: v for k, v in card.items() if k not in LOOKUP_FIELDS}, indent=2, sort_keys=False)
        + "\n"
    )


def config_leaves(tree: object, prefix: str = "") -> dict[str, object]:
    """``{"a.b.c": value}`` for every leaf of a nested config mapping (lists are leaves)."""
    if not isinstance(tree, dict):
        return {prefix: tree}
    out: dict[str, object] = {}
    for key, value in tree.items():
        out.update(config_leaves(value, f"{prefix}.{key}" if prefix else str(key)))
    return out


def config_differences(
    card: Mapping[str, Any], config: Mapping[str, Any]
) -> dict[str, tuple[object, object]]:
    """``{key: (value the card's fit ran with, value in config)}`` for every leaf of LightningCLI ``config``
    (model, data, seed, trainer; not the logger's folders or the callbacks) that the card's full ``config`` (the
    YAML ``srlfd fit`` records) does not have: empty when the card was trained by that config as it is now."""
    import yaml

    ran = config_leaves(yaml.safe_load(str(card.get("config") or "")) or {})
    wanted = config_leaves(dict(config))
    return {
        k: (ran.get(k), v)
        for k, v in wanted.items()
        if not k.startswith(("trainer.logger.", "trainer.callbacks")) and ran.get(k) != v
    }


def _card_bytes(card: Mapping[str, Any]) -> bytes:
    return card_text(card).encode()


def _commit_new(card_path: Path, blob: bytes, card: dict[str, Any]) -> None:
    """A new entry: weights, then the card that makes it visible; on failure no weights are left behind."""
    weights_path = card_path.with_suffix(".safetensors")
    try:
        _atomic_write(weights_path, blob)
        _atomic_write(card_path, _card_bytes(card))
    except BaseException:
        if not card_path.exists():
            weights_path.unlink(missing_ok=True)  # no half entry: weights without a card are removed
        raise
    _fsync_folder(card_path.parent)


def _commit_overwrite(card_path: Path, blob: bytes, card: dict[str, Any]) -> None:
    """Replace an entry so that every state on disk is the old entry or the new one (caller holds the lock).

    1. the new weights go to a hidden versioned file (a full disk here leaves the old entry untouched);
    2. the card is switched to them in one rename (the new entry is now complete);
    3. the versioned file is hard-linked to ``<name>.safetensors`` and the card switched back to the plain name,
       then the versioned file and any stale one are removed. If step 3 fails (a full disk, no hard links), the
       entry stays valid on its versioned file and the next write tidies up.
    """
    folder, name = card_path.parent, card_path.stem
    try:
        old_ref: str | None = read_card(card_path).get("weights")
    except RegistryError:
        old_ref = None
    versioned = folder / _versioned_weights_name(name, card["sha256"])
    try:
        _atomic_write(versioned, blob)
        _atomic_write(card_path, _card_bytes({**card, "weights": versioned.name}))
    except BaseException:
        if read_card_weights_ref(card_path) != versioned.name:
            versioned.unlink(missing_ok=True)
        raise
    _fsync_folder(folder)
    with contextlib.suppress(OSError):
        link = folder / f".{name}.safetensors.{os.getpid()}.link.tmp"
        link.unlink(missing_ok=True)
        try:
            os.link(versioned, link)
            os.replace(link, card_path.with_suffix(".safetensors"))
        finally:
            link.unlink(missing_ok=True)
        _atomic_write(card_path, _card_bytes(card))
        versioned.unlink(missing_ok=True)
    if (
        isinstance(old_ref, str)
        and old_ref != versioned.name
        and "/" not in old_ref
        and old_ref.startswith(".")
    ):
        with contextlib.suppress(OSError):
            (folder / old_ref).unlink(missing_ok=True)  # a versioned file an earlier overwrite left
    _fsync_folder(folder)


def _remove_debris(card_path: Path) -> None:
    """Delete the temp and unreferenced versioned files of entry ``card_path`` that a killed writer left.

    Called with the folder's exclusive lock held: every writer holds it while its files exist, so no live writer
    owns these.
    """
    name = card_path.stem
    pattern = re.compile(
        rf"\.\.?{re.escape(name)}\.(json|safetensors|[0-9a-f]{{16}}\.safetensors)(\..+\.tmp)?"
    )
    keep = read_card_weights_ref(card_path) if card_path.exists() else None
    with contextlib.suppress(OSError):
        for entry in os.listdir(card_path.parent):
            if entry != keep and pattern.fullmatch(entry):
                with contextlib.suppress(OSError):
                    (card_path.parent / entry).unlink()


def read_card_weights_ref(card_path: Path) -> str | None:
    """The ``weights`` field of the card on disk (``None`` if absent or unreadable)."""
    try:
        return read_card(card_path).get("weights")
    except RegistryError:
        return None


def _state_dim(module: nn.Module) -> int:
    from srlfd.nn import state_dim_of

    return state_dim_of(module)


#: card fields ``update_card`` may not change: they define the module and vouch for the weights
_FROZEN_FIELDS = (
    "schema_version",
    "name",
    "class_path",
    "init_args",
    "obs_shape",
    "obs_dtype",
    "latent_dim",
    "state_dim",
    "recurrent",
    "sha256",
    "weights",
)


def update_card(name: str, fields: Mapping[str, Any], registry: str | Path | None = None) -> Path:
    """Add or replace card fields of an existing entry (e.g. a transfer result measured later), atomically.

    Nested dicts are merged one level deep (``{"transfer": {"tracker": …}}`` keeps other transfer results). The
    fields that define the module or vouch for the weights (class, shapes, sha256…) cannot be changed here.
    """
    frozen = sorted(set(fields) & set(_FROZEN_FIELDS))
    if frozen:
        raise RegistryError(f"update_card cannot change {frozen} of {name!r}; re-export the encoder instead")
    card_path = find_entry(name, registry)
    try:
        with _folder_lock(
            card_path.parent, exclusive=True
        ):  # read-modify-write: no concurrent update is lost
            card = read_card(card_path)
            for key, value in _jsonable(dict(fields)).items():
                if isinstance(value, dict) and isinstance(card.get(key), dict):
                    card[key] = {**card[key], **value}
                else:
                    card[key] = value
            _atomic_write(card_path, _card_bytes(card))
    except OSError as e:
        raise RegistryError(
            f"cannot update the card of {name!r} in {card_path.parent}: {_os_reason(e)}"
        ) from None
    return card_path
