"""SAC transfer throughput and replay memory, side by side in one process (1 torch thread, the Reacher env).

* env steps/s of SAC (256-256, batch 256, one gradient step per env step) on a frozen image encoder's state
  ``[phi(o_{t-1}), phi(o_t)]`` — rendering 64×64 frames and encoding them every step — vs SAC on the ground-truth
  state in the same env; ratio = encoder / ground truth (target ≥ 0.85). The two agents learn in alternating
  chunks of 100 steps, so load from other processes hits both alike. Raw pixels (phi trained inside SAC) too,
  in fp32 and under bf16 autocast (``--precision bf16-mixed``), the two alternating in chunks of 20 steps; ratio =
  bf16 / fp32 (a speed-up only where the CPU has native bf16).
* replay-buffer bytes per transition and at the default capacities: vector states (1e6 transitions) and raw
  pixels (50 000) with :class:`srlfd.transfer.sac_parts.PairFrameReplayBuffer` vs SB3's plain ``ReplayBuffer``.

The encoder is ``srlfd-reacher-s16`` when the registry has it, else an untrained ``ConvEncoder(8)`` (the same
network, so the same cost).
"""

from __future__ import annotations

import tempfile
import time
from typing import Any


def _encoder_name(folder: str) -> tuple[str, str | None]:
    import torch

    from srlfd.errors import RegistryError
    from srlfd.nn import ConvEncoder
    from srlfd.registry import find_entry, save_encoder

    try:
        find_entry("srlfd-reacher-s16")
        return "srlfd-reacher-s16", None
    except RegistryError:
        torch.manual_seed(0)
        save_encoder(
            ConvEncoder(8), "bench-reacher-s16", {"method": "bench", "experiment": "reacher"}, registry=folder
        )
        return "bench-reacher-s16", folder


def _build(encoder: str, registry: str | None, **kw: Any) -> Any:
    """A SAC agent past its warm-up (learning starts at 256, so every timed step also trains)."""
    from srlfd.transfer.sac import SacConfig, build

    model, _, eval_env, _ = build(
        SacConfig(encoder=encoder, registry=registry, learning_starts=256, eval_episodes=1, **kw)
    )
    eval_env.close()
    model.learn(total_timesteps=300)
    return model


def _interleaved_steps_per_s(models: dict[str, Any], steps: int, chunk: int) -> dict[str, float]:
    """Env steps/s of each agent's ``learn``, timed in alternating chunks so machine load hits all alike."""
    spent = dict.fromkeys(models, 0.0)
    done = 0
    while done < steps:
        n = min(chunk, steps - done)
        for key, model in models.items():
            t0 = time.perf_counter()
            model.learn(total_timesteps=n, reset_num_timesteps=False)
            spent[key] += time.perf_counter() - t0
        done += n
    return {key: steps / t for key, t in spent.items()}


def _bytes_per_transition(buffer_cls: Any, obs_space: Any, act_space: Any, n: int = 1000) -> float:
    from srlfd.transfer.sac_parts import replay_buffer_bytes

    return replay_buffer_bytes(buffer_cls(n, obs_space, act_space, device="cpu")) / n


def run(quick: bool) -> list[dict]:
    import numpy as np
    import torch
    from gymnasium import spaces
    from stable_baselines3.common.buffers import ReplayBuffer

    from srlfd.optim import native_bf16
    from srlfd.transfer.sac_parts import PairFrameReplayBuffer

    torch.set_num_threads(1)
    steps = 300 if quick else 1500
    rows: list[dict] = []
    with tempfile.TemporaryDirectory() as folder:
        name, registry = _encoder_name(folder)
        gt_model = _build("ground-truth", None)
        enc_model = _build(name, registry)
        rates = _interleaved_steps_per_s({"gt": gt_model, "enc": enc_model}, steps, chunk=100)
        raw_model = _build("raw-pixels", None, buffer_size=2000, precision="32-true")
        raw_bf16_model = _build("raw-pixels", None, buffer_size=2000, precision="bf16-mixed")
        raw_rates = _interleaved_steps_per_s(
            {"fp32": raw_model, "bf16": raw_bf16_model}, 20 if quick else 100, chunk=20
        )
        for m in (gt_model, enc_model, raw_model, raw_bf16_model):
            m.get_env().close()
    gt, enc = rates["gt"], rates["enc"]
    rows.append({"name": "SAC env steps/s, ground-truth state", "value": gt, "unit": "steps/s"})
    rows.append(
        {
            "name": f"SAC env steps/s, frozen encoder from pixels ({name})",
            "value": enc,
            "unit": "steps/s",
            "ratio": enc / gt,
        }
    )
    raw = raw_rates["fp32"]
    rows.append(
        {
            "name": "SAC env steps/s, raw pixels (phi trained in SAC, fp32)",
            "value": raw,
            "unit": "steps/s",
            "ratio": raw / gt,
        }
    )
    rows.append(
        {
            "name": "SAC env steps/s, raw pixels, phi under bf16 autocast vs fp32 (native bf16: "
            f"{native_bf16('cpu')})",
            "value": raw_rates["bf16"],
            "unit": "steps/s",
            "ratio": raw_rates["bf16"] / raw,
        }
    )
    act = spaces.Box(-1, 1, (2,), np.float32)
    pair = spaces.Box(0, 255, (2, 64, 64, 3), np.uint8)
    per = {
        "ground-truth (4 floats)": _bytes_per_transition(ReplayBuffer, gt_model.observation_space, act),
        "frozen encoder (16 floats)": _bytes_per_transition(ReplayBuffer, enc_model.observation_space, act),
        "raw pixels, SB3 ReplayBuffer": _bytes_per_transition(ReplayBuffer, pair, act),
        "raw pixels, PairFrameReplayBuffer": _bytes_per_transition(PairFrameReplayBuffer, pair, act),
    }
    for label, b in per.items():
        rows.append({"name": f"replay bytes/transition, {label}", "value": b, "unit": "B"})
    rows.append(
        {
            "name": "replay buffer at 1e6 transitions, frozen encoder",
            "value": per["frozen encoder (16 floats)"] * 1e6 / 2**20,
            "unit": "MiB",
            "ratio": per["frozen encoder (16 floats)"] / per["ground-truth (4 floats)"],
        }
    )
    ours, plain = per["raw pixels, PairFrameReplayBuffer"], per["raw pixels, SB3 ReplayBuffer"]
    rows.append(
        {
            "name": "replay buffer at 50k transitions, raw pixels (PairFrameReplayBuffer vs SB3)",
            "value": ours * 5e4 / 2**20,
            "unit": "MiB",
            "ratio": ours / plain,
        }
    )
    return rows
