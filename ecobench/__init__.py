"""ecobench: identify an electric two-wheeler's parameter set from bench data and run
closed-loop NMPC eco-driving trials on it.

The package is laid out by pipeline stage (see README): ``data`` loads and validates files,
``models`` holds plain physics functions, ``fit`` one module per identification, ``params`` the
parameter-set schema and presets, ``control`` and ``sim`` the closed loop, ``cli`` the commands.
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("ecobench")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+unknown"

__all__ = ["__version__"]
