"""impacts stage."""
