"""The recipes shipped with ecobench (TOML files; ``ecobench recipe list``)."""
