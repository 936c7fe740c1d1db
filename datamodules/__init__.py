"""LightningDataModules (installed as ``srlfd.datamodules``)."""

from srlfd.layout import check_package_name

check_package_name(__name__)
