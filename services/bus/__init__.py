"""The zenoh side: session configuration and opening, and the standalone router."""
