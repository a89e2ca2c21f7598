"""The toolbox's version (from the installed distribution's metadata): what a certificate records as its writer
and ``nmpnn-design --version`` prints."""

from importlib.metadata import PackageNotFoundError
from importlib.metadata import version as _version

__all__ = ["__version__"]

try:
    __version__ = _version("nmpnn-design")
except PackageNotFoundError:  # running from a source tree without install
    __version__ = "0.0.0+local"
