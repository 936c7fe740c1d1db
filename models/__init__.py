"""Representation methods (installed as ``srlfd.models``): one LightningModule per file."""
