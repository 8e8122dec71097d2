"""Concept plugins, discovered through the ``igen.concepts`` entry-point group.

Built-ins (``igen_plugins``) register there exactly like a third-party package, so they have no
privilege. A plugin that fails to import or is not a :class:`~igen_cli.concepts.Concept` is recorded
with its error and skipped: ``igen plugins`` shows it, nothing else breaks (httpie's approach).
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import metadata

from .concepts import ENTRY_POINT_GROUP, Concept
from .errors import PluginError


@dataclass(frozen=True)
class PluginEntry:
    """One discovered plugin: its concept instance, or the error that kept it out."""

    name: str
    source: str
    concept: Concept | None = None
    error: str | None = None


class Registry:
    """Concepts by name. Build it from entry points (the default) or from classes (tests)."""

    def __init__(self, entries):
        self.entries = list(entries)
        self.concepts = {e.name: e.concept for e in self.entries if e.concept is not None}

    @classmethod
    def from_classes(cls, *classes, source="test"):
        return cls(_entry(c.name, source, lambda c=c: c) for c in classes)

    @classmethod
    def from_entry_points(cls):
        entries = []
        for ep in metadata.entry_points(group=ENTRY_POINT_GROUP):
            dist = getattr(ep, "dist", None)
            source = f"{dist.name} {dist.version}" if dist else ep.value
            entries.append(_entry(ep.name, f"{source} ({ep.value})", ep.load))
        return cls(sorted(entries, key=lambda e: e.name))

    @property
    def errors(self):
        return [e for e in self.entries if e.error]

    def get(self, name: str) -> Concept:
        if name in self.concepts:
            return self.concepts[name]
        broken = {e.name: e.error for e in self.errors}
        if name in broken:
            raise PluginError(f"concept {name!r} failed to load: {broken[name]}")
        raise PluginError(f"unknown concept {name!r}; available: {', '.join(sorted(self.concepts)) or 'none'}")


def _entry(name, source, load) -> PluginEntry:
    try:
        obj = load()
        concept = obj() if isinstance(obj, type) else obj
        if not isinstance(concept, Concept):
            raise TypeError(f"{obj!r} is not an igen_cli.concepts.Concept")
        if concept.name != name:
            raise ValueError(f"entry point {name!r} names a concept called {concept.name!r}")
    except Exception as exc:  # a broken plugin must never take the CLI down
        return PluginEntry(name, source, None, f"{type(exc).__name__}: {exc}")
    return PluginEntry(name, source, concept)


_default = None


def default_registry() -> Registry:
    """The process-wide registry from entry points (built once)."""
    global _default
    if _default is None:
        _default = Registry.from_entry_points()
    return _default

