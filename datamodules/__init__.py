"""LightningDataModules (installed as ``srlfd.datamodules``)."""
