"""The shipped model zoo (installed as ``srlfd.checkpoints``): safetensors weights and JSON cards."""

from srlfd.layout import check_package_name

check_package_name(__name__)
