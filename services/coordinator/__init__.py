"""The coordinator: engine (threads, bus handlers), study state, chunk planning, work queue."""
