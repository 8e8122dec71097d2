"""The device-concept plugin interface.

A concept turns validated parameters into a :class:`~igen_cli.model.RigidBodyTree`; everything else
(mass matrix, rendering law, requirements, tuning, the bench) is generic code over the tree.

How to write one (built-ins in ``plugins/`` follow the same rules as a third-party package):

1. Subclass :class:`Concept`; set ``name`` (the device file's ``concept:`` value) and a one-line
   ``description``.
2. Declare ``schema``, a :class:`~igen_cli.config.schema.Mapping` of the ``params:`` section. Keys in
   units other than SI say so in their name (``offset_mm``) and their field carries the scale.
3. Implement ``build(params)``: ``params`` is already validated and in SI units; return a tree whose
   first body is the frame, with joints described at the home configuration in frame coordinates.
   For a combination the schema cannot express, raise
   :class:`~igen_cli.config.schema.SchemaError` with the key path (``("params", "bodies", 2)``) so
   the message points at the line, or :class:`~igen_cli.errors.ModelError`.
4. Expose the class under the entry-point group ``igen.concepts`` (``name = "module:Class"``).
5. Ship a device file that uses it, or set ``example`` to a ``params`` mapping: the contract test
   (``tests/test_contract.py``) builds and simulates every registered concept from one of them.
"""

from __future__ import annotations

from .config.schema import REQUIRED, Inertia, Mapping, Number, Vector
from .model.tree import RigidBodyTree

ENTRY_POINT_GROUP = "igen.concepts"


class Concept:
    """Base class of a concept plugin (see the module docstring for the rules)."""

    name: str = ""
    description: str = ""
    schema: Mapping = Mapping({})
    example: dict | None = None

    def build(self, params: dict) -> RigidBodyTree:  # pragma: no cover - interface
        raise NotImplementedError


def body_schema(doc: str, *, com: bool = False, optional: bool = False) -> Mapping:
    """Mass properties of one body: ``mass_kg``, ``inertia_kg_m2`` about its centre of mass
    (frame axes at home) and, with ``com=True``, ``com_m``, its centre of mass at home."""
    fields = {
        "mass_kg": Number(default=0.0 if optional else REQUIRED, minimum=0.0, doc="mass"),
        "inertia_kg_m2": Inertia(default=[0.0, 0.0, 0.0] if optional else REQUIRED,
                                 doc="[Ixx, Iyy, Izz] or 3x3 about the centre of mass, frame axes at home"),
    }
    if com:
        fields["com_m"] = Vector(default=[0.0, 0.0, 0.0], doc="centre of mass at home, frame coordinates")
    return Mapping(fields, default={} if optional else REQUIRED, doc=doc)
