"""Object sets (data package)."""
