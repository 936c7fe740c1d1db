"""Lightning configs of the shipped methods (installed as ``srlfd.configs``; YAML files per experiment)."""

from srlfd.layout import check_package_name

check_package_name(__name__)
