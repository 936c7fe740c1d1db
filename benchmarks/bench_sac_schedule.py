"""SAC's update schedule: SB3's default (1 gradient step per env step) against the authors' released code
(64 gradient steps every 2 episodes of at most 50 steps: ``--train-freq 100 --gradient-steps 64``, 0.64 per env
step), side by side in one process (1 torch thread, the Reacher env), on the frozen-encoder state and on the
ground truth.

Env steps/s of training only (no evaluation episodes), the agents of both schedules learning in alternating
chunks of 100 env steps (one update round of the authors' schedule per chunk), so machine load hits both alike;
ratio = authors' / default. Whether the authors' schedule keeps the learning curves is a separate measurement
(``docs/notes/sac.md``: SAC runs on the ground truth with each schedule).
"""

from __future__ import annotations

import tempfile

from benchmarks.bench_sac import _build, _encoder_name, _interleaved_steps_per_s

SCHEDULES = {
    "default": {"train_freq": 1, "gradient_steps": 1},
    "authors": {"train_freq": 100, "gradient_steps": 64},
}


def run(quick: bool) -> list[dict]:
    import torch

    torch.set_num_threads(1)
    steps = 300 if quick else 1500
    rows: list[dict] = []
    with tempfile.TemporaryDirectory() as folder:
        name, registry = _encoder_name(folder)
        for label, encoder, reg in (
            ("ground-truth state", "ground-truth", None),
            (f"frozen encoder ({name})", name, registry),
        ):
            models = {k: _build(encoder, reg, **kw) for k, kw in SCHEDULES.items()}
            rates = _interleaved_steps_per_s(models, steps, chunk=100)
            for m in models.values():
                m.get_env().close()
            rows.append(
                {
                    "name": f"SAC env steps/s, {label}, SB3 default schedule",
                    "value": rates["default"],
                    "unit": "steps/s",
                }
            )
            rows.append(
                {
                    "name": f"SAC env steps/s, {label}, authors' schedule (64 updates / 100 steps)",
                    "value": rates["authors"],
                    "unit": "steps/s",
                    "ratio": rates["authors"] / rates["default"],
                }
            )
    return rows
