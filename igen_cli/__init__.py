"""igen: design, simulate and drive hand-held inertia generators."""

__version__ = "0.1.0"
