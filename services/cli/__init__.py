"""The `railsweep` command."""
