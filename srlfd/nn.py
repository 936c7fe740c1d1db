"""Encoders and heads shared by every method and runner.

Encoder contract (see the README's "Contracts"): an ``nn.Module`` with

* ``obs_shape`` (tuple) and ``obs_dtype`` (str, e.g. ``"uint8"``): one raw observation as the env emits it;
* ``latent_dim`` (int): size of ``forward(obs)``'s output;
* ``init_args`` (dict): the keyword arguments that rebuild the module (the registry stores them on the card);
* frame encoders: ``forward(obs) -> (B, latent_dim)``; the policy state is ``[phi(o_{t-1}), phi(o_t)]``;
* recurrent encoders (``recurrent = True``): ``initial_state(batch_size)`` and ``forward(obs, state) -> state``;
  the policy state is ``s_t`` itself.

Encoders take raw observations (uint8 images, metres) and normalise inside, so a runner never needs to know how
they were trained. Calling an encoder (``encoder(obs)``, not ``encoder.forward(obs)``) also accepts numpy arrays
and lists (moved to the encoder's device) and a single observation without the batch axis:

>>> phi = srlfd.load_encoder("srlfd-reacher-s16")
>>> phi(frames)           # numpy uint8 (B, 64, 64, 3) -> tensor (B, 8)
>>> phi(frame)            # numpy uint8 (64, 64, 3)    -> tensor (8,)
"""

from __future__ import annotations

import functools
import inspect
import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

from srlfd.errors import ConfigError

__all__ = [
    "Encoder",
    "FrameEncoder",
    "RecurrentEncoder",
    "ConvEncoder",
    "LinearRecurrentEncoder",
    "unit_pixels",
    "PCAEncoder",
    "HeadBank",
    "mlp",
    "state_dim_of",
]


class Encoder(nn.Module):
    """Base class of every exportable encoder.

    ``init_args`` (stored on the registry card, so the module is rebuilt as ``cls(**init_args)`` without pickle)
    are captured automatically: the arguments the most-derived ``__init__`` was called with, defaults filled in
    (:meth:`__init_subclass__` wraps each subclass's ``__init__``), so a subclass never lists them by hand.

    ``encoder(obs, *rest)`` runs ``forward`` after :meth:`as_batch`: ``obs`` may be a tensor, a numpy array or a
    list, batched ``(B, *obs_shape)`` or a single observation ``obs_shape`` (then the output has no batch axis
    either, and a recurrent encoder's ``state`` may be ``(S,)`` too). Frame encoders take uint8 HWC images as the
    env emits them (``(H, W, C)`` or ``(B, H, W, C)``, values 0–255); the result is always a tensor on the
    encoder's device (``.cpu().numpy()`` for numpy).
    """

    recurrent: bool = False
    obs_shape: tuple[int, ...]
    obs_dtype: str
    latent_dim: int
    card: dict[str, Any]
    """Set by :func:`srlfd.registry.load_encoder`: the registry card the weights came with."""

    def __init__(self, **init_args: Any) -> None:
        super().__init__()
        # Replaced, once the outermost __init__ returns, by the arguments it was called with (__init_subclass__).
        self.init_args: dict[str, Any] = dict(init_args)

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        init = cls.__dict__.get("__init__")
        if init is not None:
            cls.__init__ = _recording_init(cls, init)  # type: ignore[method-assign]

    @property
    def state_dim(self) -> int:
        """Size of the state a downstream learner sees."""
        return state_dim_of(self)

    def _weights_device(self) -> torch.device:
        """Where the encoder's weights (or buffers) live; numpy inputs are moved there."""
        for t in (*self.parameters(), *self.buffers()):
            return t.device
        return torch.device("cpu")

    def as_batch(self, obs: Any) -> tuple[Tensor, bool]:
        """``obs`` as a tensor with a batch axis, and whether it was a single observation.

        Numpy arrays and lists become tensors on the weights' device (uint8 images stay uint8: ``forward`` normalises;
        float observations take the weights' float dtype). Tensors keep their device and dtype. A shape that is
        neither ``obs_shape`` nor ``(B, *obs_shape)`` is passed on unchanged, for ``forward`` to refuse.
        """
        if not isinstance(obs, Tensor):
            arr = np.ascontiguousarray(obs)
            if (
                not arr.flags.writeable
            ):  # e.g. a gymnasium observation: torch refuses to share read-only memory
                arr = arr.copy()
            obs = torch.from_numpy(arr).to(self._weights_device())
            if obs.is_floating_point():
                dtype = next((p.dtype for p in self.parameters() if p.is_floating_point()), torch.float32)
                obs = obs.to(dtype)
        if tuple(obs.shape) == tuple(self.obs_shape):
            return obs.unsqueeze(0), True
        return obs, False

    def __call__(self, obs: Any, *rest: Any, **kwargs: Any) -> Any:
        batch, single = self.as_batch(obs)
        if single:
            rest = tuple(r.unsqueeze(0) if isinstance(r, Tensor) and r.dim() == 1 else r for r in rest)
        out = super().__call__(batch, *rest, **kwargs)
        return out[0] if single else out


def unit_pixels(pixels: Tensor) -> Tensor:
    """Pixel values 0–255 → [0, 1]: float32, or for uint8 input under autocast the autocast dtype (bf16 / fp16).

    Autocast casts a conv's input to its low-precision dtype anyway. Converting the exact uint8 integers straight
    to that dtype and dividing there gives bit-for-bit the values of that cast of the float32 quotient (the
    division runs in float32 and rounds once; ``tests/test_nn.py`` checks all 256 values) at about a quarter of
    the memory traffic, which is ~20 % of a bf16 SRLfD step on CPU. Shape and strides are kept.
    """
    if pixels.dtype != torch.uint8:
        return pixels.float() / 255.0  # a new tensor: never divide the caller's floats in place
    device = pixels.device.type
    dtype = torch.get_autocast_dtype(device) if torch.is_autocast_enabled(device) else torch.float32
    return pixels.to(dtype).div_(255.0)


def state_dim_of(encoder: nn.Module) -> int:
    """S, the size of the state an encoder gives a downstream learner (the ``state_dim`` of every method and the
    ``-s<S>`` of registry names): ``2 * latent_dim`` for frame encoders (the state ``[phi(o_{t-1}), phi(o_t)]``),
    ``latent_dim`` for recurrent ones (the state ``s_t``)."""
    latent = int(encoder.latent_dim)  # type: ignore[arg-type]
    return latent if getattr(encoder, "recurrent", False) else 2 * latent


def _recording_init(cls: type[Encoder], init: Callable[..., None]) -> Callable[..., None]:
    """``cls.__init__`` that, when it is the most-derived ``__init__`` of the instance, records its arguments (by
    name, defaults applied) as ``self.init_args``."""
    signature = inspect.signature(init)
    if any(p.kind is inspect.Parameter.VAR_POSITIONAL for p in signature.parameters.values()):
        raise TypeError(
            f"{cls.__qualname__}.__init__ takes *args: an encoder must be rebuildable from keywords"
        )

    @functools.wraps(init)
    def __init__(self: Encoder, *args: Any, **kwargs: Any) -> None:
        init(self, *args, **kwargs)
        if next(c for c in type(self).__mro__ if "__init__" in c.__dict__) is cls:
            bound = signature.bind(self, *args, **kwargs)
            bound.apply_defaults()
            recorded: dict[str, Any] = {}
            for name, value in list(bound.arguments.items())[1:]:  # without self
                kind = signature.parameters[name].kind
                recorded.update(value if kind is inspect.Parameter.VAR_KEYWORD else {name: value})
            self.init_args = recorded

    return __init__


class FrameEncoder(Encoder):
    """Maps one observation to a latent vector: ``forward(obs: (B, *obs_shape)) -> (B, latent_dim)``."""

    def encode_pair(self, prev_obs: Any, obs: Any) -> Tensor:
        """The paper's state ``[phi(o_{t-1}), phi(o_t)]``, shape ``(B, 2 * latent_dim)``, in one forward pass.

        ``prev_obs`` and ``obs``: ``(B, *obs_shape)`` tensors or numpy arrays (e.g. uint8 HWC frames), or single
        observations (then the state is ``(2 * latent_dim,)``).
        """
        (prev, single), (cur, _) = self.as_batch(prev_obs), self.as_batch(obs)
        both = self(torch.cat([prev, cur], dim=0))
        state = torch.cat(both.chunk(2, dim=0), dim=1)
        return state[0] if single else state


class RecurrentEncoder(Encoder):
    """``s_t = phi([o_t, s_{t-1}])``: ``forward(obs: (B, obs_dim), state: (B, S)) -> (B, S)``.

    Called as ``encoder(obs, state)``, ``obs`` may also be numpy and a single ``(obs_dim,)`` observation with a
    ``(S,)`` state.
    """

    recurrent = True

    def initial_state(self, batch_size: int, generator: torch.Generator | None = None) -> Tensor:
        raise NotImplementedError

    def unroll(
        self, obs: Tensor, state: Tensor | None = None, generator: torch.Generator | None = None
    ) -> Tensor:
        """Run the recursion over a sequence ``obs: (B, T, obs_dim)``; returns every state, ``(B, T, S)``."""
        if state is None:
            state = self.initial_state(obs.shape[0], generator=generator).to(obs)
        states = []
        for t in range(obs.shape[1]):
            state = self(obs[:, t], state)
            states.append(state)
        return torch.stack(states, dim=1)


class ConvEncoder(FrameEncoder):
    """The paper's image encoder phi (§4): conv 32@8x8/4 → conv 64@4x4/2 → conv 32@3x3/1 → FC to ``latent_dim``.

    ``encoder(obs)``: uint8 HWC images ``(B, H, W, C)`` or one ``(H, W, C)`` image, tensor or numpy, values
    0–255 (floats in 0–255 work too) -> ``(B, latent_dim)`` or ``(latent_dim,)``.

    Args:
        latent_dim: output size per frame (S/2 for a state of size S).
        obs_shape: ``(H, W, C)`` of the uint8 images the env emits.
        init_std: if set, every weight is drawn from N(0, init_std) and biases are zero (the random-network
            baseline uses 0.02); otherwise PyTorch's default initialisation.
        seed: seed of that initialisation, so a random network is reproducible from its card.
    """

    def __init__(
        self,
        latent_dim: int,
        obs_shape: Sequence[int] = (64, 64, 3),
        init_std: float | None = None,
        seed: int | None = None,
    ) -> None:
        obs_shape = tuple(int(s) for s in obs_shape)
        if len(obs_shape) != 3:
            raise ConfigError(f"obs_shape must be (H, W, C), got {obs_shape}")
        if latent_dim <= 0:
            raise ConfigError(f"latent_dim must be positive, got {latent_dim}")
        super().__init__()
        self.obs_shape = obs_shape
        self.obs_dtype = "uint8"
        self.latent_dim = int(latent_dim)
        h, w, c = obs_shape
        self.conv = nn.Sequential(
            nn.Conv2d(c, 32, kernel_size=8, stride=4),
            nn.ReLU(),
            nn.Conv2d(32, 64, kernel_size=4, stride=2),
            nn.ReLU(),
            nn.Conv2d(64, 32, kernel_size=3, stride=1),
            nn.ReLU(),
            nn.Flatten(),
        )
        with torch.no_grad():
            n_flat = self.conv(torch.zeros(1, c, h, w)).shape[1]
        self.fc = nn.Linear(n_flat, self.latent_dim)
        if init_std is not None:
            gaussian_init_(self, init_std, seed)

    def forward(self, obs: Tensor) -> Tensor:
        if obs.shape[1:] != self.obs_shape:
            raise ConfigError(
                f"expected observations of shape (B, {', '.join(map(str, self.obs_shape))}), got {tuple(obs.shape)}; "
                "pass a batch of HWC images as the env emits them"
            )
        return self.fc(self.conv(unit_pixels(obs.permute(0, 3, 1, 2))))  # HWC → CHW in [0, 1]


class LinearRecurrentEncoder(RecurrentEncoder):
    """The ballistic phi (§5): one linear layer ``(obs_dim + state_dim) → state_dim``.

    ``encoder(obs, state)``: positions ``(B, obs_dim)`` in m and states ``(B, state_dim)`` -> ``(B, state_dim)``
    (numpy, or one ``(obs_dim,)`` position with a ``(state_dim,)`` state, accepted too).

    Args:
        state_dim: S_d, the size of the state (and of ``latent_dim``).
        obs_dim: size of one measurement (2: the projectile's x, y in metres).
        s0_var: variance of the initial state s_0 ~ N(0, s0_var · I) (paper: 0.02).
        init_std: if set, weights ~ N(0, init_std), biases zero (random baseline: 0.02).
        seed: seed of that initialisation.
    """

    def __init__(
        self,
        state_dim: int,
        obs_dim: int = 2,
        s0_var: float = 0.02,
        init_std: float | None = None,
        seed: int | None = None,
    ) -> None:
        if state_dim <= 0:
            raise ConfigError(f"state_dim must be positive, got {state_dim}")
        super().__init__()
        self.obs_shape = (int(obs_dim),)
        self.obs_dtype = "float32"
        self.latent_dim = int(state_dim)
        self.s0_std = math.sqrt(s0_var)
        self.linear = nn.Linear(obs_dim + state_dim, state_dim)
        if init_std is not None:
            gaussian_init_(self, init_std, seed)

    def initial_state(self, batch_size: int, generator: torch.Generator | None = None) -> Tensor:
        device = self.linear.weight.device
        if generator is not None and generator.device != device:
            return (torch.randn(batch_size, self.latent_dim, generator=generator) * self.s0_std).to(device)
        return torch.randn(batch_size, self.latent_dim, generator=generator, device=device) * self.s0_std

    def forward(self, obs: Tensor, state: Tensor) -> Tensor:
        return self.linear(torch.cat([obs, state], dim=-1))


class PCAEncoder(FrameEncoder):
    """Linear projection of a flattened uint8 frame onto principal axes (fitted by :class:`srlfd.models.pca.PCA`).

    Args:
        latent_dim: number of components kept per frame (S/2).
        obs_shape: ``(H, W, C)`` of the uint8 frames.

    Buffers: ``mean`` ``(H·W·C,)`` and ``components`` ``(latent_dim, H·W·C)``, in [0, 1] intensity units;
    ``φ(o) = (o/255 - mean) @ componentsᵀ``. ``encoder(obs)`` takes ``(B, H, W, C)`` or ``(H, W, C)`` uint8
    images, tensor or numpy. Defined here, with no Lightning import, so the core install loads PCA entries.
    """

    mean: Tensor
    components: Tensor

    def __init__(self, latent_dim: int, obs_shape: Sequence[int] = (64, 64, 3)) -> None:
        obs_shape = tuple(int(s) for s in obs_shape)
        if latent_dim <= 0:
            raise ConfigError(f"latent_dim must be positive, got {latent_dim}")
        super().__init__()
        self.obs_shape = obs_shape
        self.obs_dtype = "uint8"
        self.latent_dim = int(latent_dim)
        d = int(np.prod(obs_shape))
        if latent_dim > d:
            raise ConfigError(f"latent_dim={latent_dim} exceeds the {d} pixel values of a frame")
        self.register_buffer("mean", torch.zeros(d))
        self.register_buffer("components", torch.zeros(self.latent_dim, d))

    def forward(self, obs: Tensor) -> Tensor:
        if obs.shape[1:] != self.obs_shape:
            raise ConfigError(
                f"expected observations of shape (B, {', '.join(map(str, self.obs_shape))}), got {tuple(obs.shape)}"
            )
        x = obs.reshape(obs.shape[0], -1).float() / 255.0
        return (x - self.mean) @ self.components.T


def gaussian_init_(module: nn.Module, std: float, seed: int | None = None) -> None:
    """Weights ~ N(0, std), biases 0 — the paper's random-network initialisation."""
    gen = torch.Generator().manual_seed(seed) if seed is not None else None
    with torch.no_grad():
        for name, p in module.named_parameters():
            if name.endswith("bias"):
                p.zero_()
            else:
                p.copy_(torch.randn(p.shape, generator=gen) * std)


def mlp(
    in_dim: int, hidden: Sequence[int], out_dim: int, activation: type[nn.Module] = nn.ReLU
) -> nn.Sequential:
    """A plain MLP ``in_dim → hidden... → out_dim`` with ``activation`` between layers."""
    layers: list[nn.Module] = []
    d = in_dim
    for h in hidden:
        layers += [nn.Linear(d, h), activation()]
        d = h
    layers.append(nn.Linear(d, out_dim))
    return nn.Sequential(*layers)


class HeadBank(nn.Module):
    """K independent MLP heads evaluated together with batched matmuls (no Python loop over heads).

    Args:
        tasks: K, the number of heads (one per task / oracle).
        in_dim: size of the state the heads read.
        hidden: hidden layer sizes (ballistic: ``(32,)``; Reacher: ``(256, 256)``).
        out_dim: action size.
        activation: ``"relu"`` or ``"leaky_relu"``.

    ``forward(x: (K', N, in_dim), heads: (K',) long) -> (K', N, out_dim)``: group ``k`` of ``N`` samples goes
    through head ``heads[k]``. Each layer is initialised like ``nn.Linear``.
    """

    def __init__(
        self, tasks: int, in_dim: int, hidden: Sequence[int], out_dim: int, activation: str = "relu"
    ) -> None:
        super().__init__()
        if tasks <= 0:
            raise ConfigError(f"tasks must be positive, got {tasks}")
        if activation not in ("relu", "leaky_relu"):
            raise ConfigError(f"activation must be 'relu' or 'leaky_relu', got {activation!r}")
        self.tasks = tasks
        self.activation = activation
        dims = [in_dim, *hidden, out_dim]
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for d_in, d_out in zip(dims[:-1], dims[1:], strict=True):
            w = torch.empty(tasks, d_in, d_out)
            b = torch.empty(tasks, 1, d_out)
            bound = 1.0 / math.sqrt(d_in)  # nn.Linear's default: U(-1/sqrt(fan_in), 1/sqrt(fan_in))
            nn.init.uniform_(w, -bound, bound)
            nn.init.uniform_(b, -bound, bound)
            self.weights.append(nn.Parameter(w))
            self.biases.append(nn.Parameter(b))

    def forward(self, x: Tensor, heads: Tensor) -> Tensor:
        if not (x.dim() == 3 and x.shape[0] == heads.shape[0]):
            raise ConfigError(
                f"expected x of shape (K', N, in_dim) with K' = len(heads) = {heads.shape[0]}, got {tuple(x.shape)}"
            )
        act = nn.functional.relu if self.activation == "relu" else nn.functional.leaky_relu
        n_layers = len(self.weights)
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            x = torch.baddbmm(b[heads], x, w[heads])
            if i < n_layers - 1:
                x = act(x)
        return x
