"""Helpers shared by tests (no tests here): live services, clusters of real processes."""
