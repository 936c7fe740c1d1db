# Partial config for configs/reacher/random-*.yaml at the quick budget: export only (the random network trains no step).
trainer:
  callbacks:
  - class_path: srlfd.callbacks.ExportEncoder
    init_args: {budget: quick, overwrite: true}
