"""Loaders and validators for the files ecobench reads: CSV tables, grids, images, drive cycles."""
