"""rfca: DEM design of similar materials by fine-aggregate fraction (RFCA)."""
from importlib.metadata import PackageNotFoundError, version as _version

try:
    __version__ = _version("rfca")
except PackageNotFoundError:  # running from a source tree without installation
    __version__ = "0.2.0"
