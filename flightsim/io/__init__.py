"""File formats: validated TOML inputs, CSV outputs, plots."""
