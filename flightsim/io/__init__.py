"""Generic strict readers: TOML/JSON tables (``fields``) and CSV columns (``csvdata``)."""
