"""The railsweep HTTP API (FastAPI): ``create_app(settings, coordinator)``."""
