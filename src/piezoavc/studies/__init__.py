"""CLI-facing studies: each writes figures (PNG), numbers (CSV/JSON) and a Markdown summary."""
