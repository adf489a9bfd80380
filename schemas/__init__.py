"""railsweep schemas: the pydantic contract between API, workers, archive and CLI."""
