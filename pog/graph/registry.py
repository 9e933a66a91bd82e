"""The node-type registry: which block types a model file may name, and the keys each takes.

Every block class that a model file may name declares, once, in its own body::

    class Inertia(Storage):
        type_name = "inertia"
        model_file = NodeFileType(coefficient=("coefficient", "J"),
                                  keys=("state", "time_varying"), required=("coefficient",),
                                  doc="rotational inertia J (kg m^2), state: angular velocity")

and :class:`~pog.graph.Node` registers it in :data:`NODE_TYPES` under its ``type_name`` when
the class is created. A class that declares no ``model_file`` of its own (an abstract base,
or a user's subclass) is not in model files. The model-file reader
(:mod:`pog.io.modelfile`) checks a ``[nodes.NAME]`` table against this entry and builds the
block from it.
"""

from __future__ import annotations

import dataclasses
import types
from typing import Any, Mapping, cast

__all__ = ["NodeFileType", "NODE_TYPES", "register_node_type"]


@dataclasses.dataclass(frozen=True)
class NodeFileType:
    """How one block type is written in a model file.

    ``coefficient`` is the coefficient (or gain) key, canonical name first and then its
    aliases (``("coefficient", "J")``); ``keys`` the type's other keys; ``required`` the keys
    that must be given (a coefficient key counts when any of its aliases is); ``doc`` the
    one-line description shown in a hint. ``name`` (the ``type`` value) and ``cls`` are
    filled in by the registry from the declaring class.
    """

    coefficient: tuple[str, ...] = ()
    keys: tuple[str, ...] = ()
    required: tuple[str, ...] = ()
    doc: str = ""
    name: str = ""
    cls: type | None = None

    @property
    def valid_keys(self) -> tuple[str, ...]:
        """Every key a node table of this type may hold."""
        return ("type", "description", *self.coefficient, *self.keys)

    def build(self, name: str, coefficient: Any, options: Mapping[str, Any]) -> Any:
        """The block ``cls(name, coefficient, **options)`` (no coefficient: ``cls(name,
        **options)``)."""
        assert self.cls is not None, "an unregistered NodeFileType builds nothing"
        if coefficient is None:
            return self.cls(name, **options)
        return self.cls(name, coefficient, **options)


_REGISTRY: dict[str, NodeFileType] = {}

#: Every node type a model file may name, ``{type name: NodeFileType}``, in the order the
#: classes were declared (read-only; a class joins it by declaring ``model_file``).
NODE_TYPES: Mapping[str, NodeFileType] = types.MappingProxyType(_REGISTRY)


def register_node_type(cls: type) -> None:
    """Register ``cls`` under its ``type_name`` when it declares ``model_file`` in its own
    body; otherwise give it ``model_file = None`` (it is not in model files)."""
    spec = cls.__dict__.get("model_file")
    if spec is None:
        cls.model_file = None  # type: ignore[attr-defined]
        return
    if not isinstance(spec, NodeFileType):
        raise TypeError(f"{cls.__name__}.model_file must be a NodeFileType, not {spec!r}")
    name = getattr(cls, "type_name", "")
    if not name:
        raise TypeError(f"{cls.__name__} declares model_file but no type_name")
    if name in _REGISTRY:
        raise TypeError(f"node type {name!r} of {cls.__name__} is already declared by "
                        f"{cast(type, _REGISTRY[name].cls).__name__}")
    bound = dataclasses.replace(spec, name=name, cls=cls)
    cls.model_file = bound  # type: ignore[attr-defined]
    _REGISTRY[name] = bound
