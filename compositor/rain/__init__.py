"""rain stage."""
