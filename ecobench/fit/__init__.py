"""One module per identification; each returns a result object with ``report()`` and ``summary()``."""
