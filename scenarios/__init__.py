"""Built-in scenario files (YAML): the paper's experiments."""
