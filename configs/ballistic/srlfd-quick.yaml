# Quick budget (minutes on 2 CPU cores): the same model with fewer, shorter epochs and a larger, cosine-annealed
# learning rate (see docs/notes/ballistic.md for why). The numbers are `srlfd reproduce ballistic --budget quick`'s
# (srlfd/reproduce/ballistic.py PRETRAIN_BUDGETS["quick"]: 72 x 500 iterations, the cosine schedule sets the
# length, so early stopping never cuts it short); tests/test_ballistic_pipeline.py checks they agree.
# Run:  srlfd fit --config configs/ballistic/srlfd-quick.yaml
seed_everything: 0
model:
  class_path: srlfd.models.recurrent.RecurrentSRLfD
  init_args:
    n_heads: 6
    state_dim: 4
    hidden: 32
    lr: 3.0e-2
    lr_schedule: cosine  # anneal to 0 over max_epochs x iterations_per_epoch (docs/notes/ballistic.md)
    s0_var: 0.02
    experiment: ballistic
data:
  class_path: srlfd.datamodules.ballistic.BallisticDataModule
  init_args:
    n_oracles: 6
    batch_size: 256
    max_tasks_per_batch: 6
    iterations_per_epoch: 500
    seed: 0
    oracle_seed: 0
trainer:
  max_epochs: 72
  log_every_n_steps: 50
  logger:
    class_path: lightning.pytorch.loggers.TensorBoardLogger
    init_args:
      save_dir: runs/pretrain
      name: ballistic/srlfd-s4-k6
      version: seed0-quick
      default_hp_metric: false
  callbacks:
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args:
        monitor: val/tracking_error
        mode: min
        filename: best
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args:  # periodic last.ckpt: `--ckpt_path last` resumes an interrupted run mid-epoch
        save_last: true
        save_top_k: 0
        every_n_train_steps: 100
    - class_path: lightning.pytorch.callbacks.EarlyStopping
      init_args:
        monitor: val/tracking_error
        mode: min
        check_on_train_epoch_end: false  # judge on validation results only (also when max_steps ends an epoch early)
        patience: 72
    - class_path: srlfd.callbacks.ExportEncoder
      init_args:
        budget: quick
        overwrite: true
