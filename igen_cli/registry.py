"""Concept plugins, discovered through the ``igen.concepts`` entry-point group.

Built-ins (``igen_plugins``) register there exactly like a third-party package, so they have no
privilege but one: their names. The plugin boundary is contained (httpie's approach, widened):

* Importing, instantiating or reading a third-party concept may raise anything, ``BaseException``
  included (a plugin calling ``sys.exit()`` or raising ``KeyboardInterrupt`` at import). The failure
  is recorded with its plugin and cause and the plugin skipped; ``igen plugins`` lists it and every
  other command works. Only here (and in :func:`call`, around ``build``) is ``BaseException`` caught.
* A third-party concept named like a built-in (``dgg``) does not shadow it: the built-in keeps the
  bare name, the plugin is listed as a conflict, and a device file selects it explicitly with
  ``concept: <distribution>:<name>`` (e.g. ``concept: igen-extra:dgg``). Every concept is reachable
  by such a qualified name; two third-party plugins sharing a name (no built-in) are both qualified-only.
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import metadata

from .concepts import ENTRY_POINT_GROUP, Concept
from .config.schema import Mapping
from .errors import IgenError, PluginError

BUILTIN_DIST = "igen"
"""The distribution whose entry points are the built-in concepts."""


@dataclass(frozen=True)
class PluginEntry:
    """One discovered plugin: its concept instance, or the error that kept it out."""

    name: str
    source: str
    concept: Concept | None = None
    error: str | None = None
    dist: str = ""
    """Distribution name, the qualifier of ``concept: dist:name``."""
    builtin: bool = False
    description: str = ""
    conflict: str | None = None
    """Set when the bare name belongs to another plugin: why, and how to select this one."""

    @property
    def qualified(self):
        return f"{self.dist}:{self.name}" if self.dist else self.name

    @property
    def status(self):
        if self.error:
            return f"FAILED: {self.error}"
        if self.conflict:
            return f"CONFLICT: {self.conflict}"
        return "ok"


class Registry:
    """Concepts by name. Build it from entry points (the default) or from classes (tests)."""

    def __init__(self, entries):
        entries = list(entries)
        loaded = [e for e in entries if e.concept is not None]
        by_name = {}
        for e in loaded:
            by_name.setdefault(e.name, []).append(e)
        self.concepts, self.qualified = {}, {}
        out = []
        for e in entries:
            if e.concept is not None:
                self.qualified[e.qualified] = e.concept
                rivals = by_name[e.name]
                builtins = [r for r in rivals if r.builtin]
                if len(rivals) > 1 and not (e.builtin and len(builtins) == 1):
                    owner = f"the built-in {e.name!r} wins" if builtins else \
                        f"{len(rivals)} plugins are named {e.name!r}"
                    e = _replace(e, conflict=f"{owner}; select this one with 'concept: {e.qualified}'")
                else:
                    self.concepts[e.name] = e.concept
            out.append(e)
        self.entries = out

    @classmethod
    def from_classes(cls, *classes, source="test"):
        return cls(_entry(c.name, source, lambda c=c: c) for c in classes)

    @classmethod
    def from_entry_points(cls):
        entries = []
        for ep in metadata.entry_points(group=ENTRY_POINT_GROUP):
            dist = getattr(ep, "dist", None)
            dist_name = _dist_name(dist)
            source = f"{dist_name} {getattr(dist, 'version', '?')}" if dist else ep.value
            entries.append(_entry(ep.name, f"{source} ({ep.value})", ep.load, dist=dist_name,
                                  builtin=dist_name == BUILTIN_DIST and ep.value.startswith("igen_plugins.")))
        return cls(sorted(entries, key=lambda e: (e.name, not e.builtin, e.dist)))

    @property
    def errors(self):
        return [e for e in self.entries if e.error]

    @property
    def conflicts(self):
        return [e for e in self.entries if e.conflict]

    def get(self, name: str) -> Concept:
        """A concept by bare name (``dgg``) or qualified name (``igen-extra:dgg``)."""
        if name in self.concepts:
            return self.concepts[name]
        if name in self.qualified:
            return self.qualified[name]
        for e in self.entries:
            if e.error and name in (e.name, e.qualified):
                raise PluginError(f"concept {name!r} failed to load: {e.error}")
            if e.conflict and name == e.name:
                raise PluginError(f"concept {name!r} is ambiguous: {e.conflict}")
        raise PluginError(f"unknown concept {name!r}; available: {', '.join(sorted(self.concepts)) or 'none'}")


def call(concept, what, fn, *args):
    """Run plugin code (``build``, a schema's ``validate``): igen's own errors pass through, any
    other exception, ``SystemExit`` and ``KeyboardInterrupt`` included, becomes a :class:`PluginError`
    naming the concept and the cause (a plugin that exits must not end igen silently)."""
    try:
        return fn(*args)
    except IgenError:   # SchemaError is one
        raise
    except BaseException as exc:  # noqa: BLE001 - the plugin boundary (see the module docstring)
        raise PluginError(f"concept {getattr(concept, 'name', '?')!r} failed in {what}: "
                          f"{type(exc).__name__}: {exc}") from None


def _dist_name(dist):
    try:
        return str(dist.name) if dist is not None else ""
    except Exception:  # noqa: BLE001 - broken metadata: an unqualified plugin
        return ""


def _replace(entry, **changes):
    from dataclasses import replace
    return replace(entry, **changes)


def _entry(name, source, load, dist="", builtin=False) -> PluginEntry:
    try:
        obj = load()
        concept = obj() if isinstance(obj, type) else obj
        if not isinstance(concept, Concept):
            raise TypeError(f"{obj!r} is not an igen_cli.concepts.Concept")
        if concept.name != name:
            raise ValueError(f"entry point {name!r} names a concept called {concept.name!r}")
        description = str(concept.description)
        if not isinstance(concept.schema, Mapping):
            raise TypeError("its schema is not an igen_cli.config.schema.Mapping")
    except BaseException as exc:  # noqa: BLE001 - SystemExit/KeyboardInterrupt at import too: see the docstring
        try:
            reason = f"{type(exc).__name__}: {exc}"
        except BaseException:  # noqa: BLE001 - an exception whose str() raises
            reason = type(exc).__name__
        return PluginEntry(name, source, None, reason, dist=dist, builtin=builtin)
    return PluginEntry(name, source, concept, dist=dist, builtin=builtin, description=description)


_default = None


def default_registry() -> Registry:
    """The process-wide registry from entry points (built once)."""
    global _default
    if _default is None:
        _default = Registry.from_entry_points()
    return _default
