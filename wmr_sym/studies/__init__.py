"""Layer 5, studies: the built-in study specs (``NAME.toml`` in this folder), the runner
that streams their runs into a table, and the report (figures, CSV tables, summary.md)."""
