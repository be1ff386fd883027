"""CLI commands (filled in by the owning stage)."""

COMMANDS: list = []
