"""Files in and out: the one atomic writer, CSV and JSON tables, provenance, the reader of
trajectory tables, and experiment files (``--config FILE.toml``)."""
