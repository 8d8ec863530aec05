"""Data folders (robots/, object_sets/) mapped into the package at install time."""
