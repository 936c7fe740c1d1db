# Paper §5 budget: recurrent SRLfD, K = 6 oracles, S_d = 4, Adam 1e-4, 10 000 iterations per epoch,
# early stopping patience 40 on val/tracking_error. Run:  srlfd fit --config configs/ballistic/srlfd.yaml
seed_everything: 0
model:
  class_path: srlfd.models.recurrent.RecurrentSRLfD
  init_args:
    tasks: 6
    state_dim: 4
    hidden: 32
    lr: 1.0e-4
    s0_var: 0.02
    experiment: ballistic
data:
  class_path: srlfd.datamodules.ballistic.BallisticDataModule
  init_args:
    tasks: 6
    batch_size: 256
    max_tasks_per_batch: 6
    iterations_per_epoch: 10000
    seed: 0
    oracle_seed: 0
trainer:
  max_epochs: 1000
  log_every_n_steps: 100
  logger:
    class_path: lightning.pytorch.loggers.TensorBoardLogger
    init_args:
      save_dir: runs/pretrain
      name: ballistic/srlfd-s4-k6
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
        every_n_train_steps: 1000
    - class_path: lightning.pytorch.callbacks.EarlyStopping
      init_args:
        monitor: val/tracking_error
        mode: min
        check_on_train_epoch_end: false  # judge on validation results only (also when max_steps ends an epoch early)
        patience: 40
    - class_path: srlfd.callbacks.ExportEncoder
      init_args:
        budget: paper
        overwrite: true
