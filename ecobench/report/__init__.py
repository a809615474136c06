"""report stage of the ecobench pipeline (see README)."""
