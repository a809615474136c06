"""ecobench: identify an electric two-wheeler's parameter set from bench data and run
closed-loop NMPC eco-driving trials on it.

The package is laid out by pipeline stage (see README): ``data`` loads and validates files,
``models`` holds plain physics functions, ``fit`` one module per identification, ``params`` the
parameter-set schema and presets, ``control`` and ``sim`` the closed loop, ``steps`` every command
as a library function, ``cli`` the command line over the steps.
"""

from importlib.metadata import PackageNotFoundError, version

#: the distribution's name on the package index (the import package is ``ecobench``)
DISTRIBUTION = "ecobench-twowheeler"

try:
    __version__ = version(DISTRIBUTION)
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+unknown"

__all__ = ["__version__"]
