# Partial config, layered after a configs/reacher/*.yaml: the quick budget's callbacks (best checkpoint on val/loss,
# export labelled "quick"; no early stopping). Steps come from the command line, e.g.
#   srlfd fit --config configs/reacher/srlfd-reacher-s16.yaml --config configs/overrides/reacher-quick.yaml \
#             --data.init_args.steps_per_epoch=100 --trainer.max_epochs=4
trainer:
  callbacks:
  - class_path: lightning.pytorch.callbacks.ModelCheckpoint
    init_args: {monitor: val/loss, mode: min, filename: best}
  - class_path: srlfd.callbacks.ExportEncoder
    init_args: {budget: quick, overwrite: true}
