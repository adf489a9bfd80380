"""railsweep services: bus, coordinator, workers, archive, API, CLI."""
