"""splash stage."""
