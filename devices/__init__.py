"""Built-in device files (YAML), installed as package data."""
