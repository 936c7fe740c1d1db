"""Representation methods (installed as ``srlfd.models``): one LightningModule per file."""

from srlfd.layout import check_package_name

check_package_name(__name__)
