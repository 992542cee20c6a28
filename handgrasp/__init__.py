"""handgrasp."""
