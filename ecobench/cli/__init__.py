"""Command-line interface: one module per command, a thin view over the library."""
