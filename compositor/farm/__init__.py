"""farm stage."""
