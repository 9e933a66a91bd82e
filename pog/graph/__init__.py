"""Power-oriented graphs: typed blocks joined by power sections, on networkx.

:mod:`pog.graph.nodes` holds the blocks (energy stores, static blocks, connections, sources,
ports), :mod:`pog.graph.graph` the graph that joins them by power sections and validates it
before any algebra, and :mod:`pog.graph.registry` the node types a model file may name.
"""

from .registry import NODE_TYPES, NodeFileType
from .nodes import (EFFORT, FLOW, Capacitor, Connection, CoulombFriction, Damper, EffortSource,
                    FlowSource, Gyrator, Inductor, Inertia, Mass, Node, NonlinearStatic, Port,
                    QuadraticDrag, Conductor, Resistor, Source, Spring, Static, Storage, Transformer)
from .graph import Graph, Parameter, Section, symbol_for

__all__ = [
    "Graph", "Node", "Section", "Parameter",
    "Storage", "Inertia", "Mass", "Inductor", "Capacitor", "Spring",
    "Static", "Damper", "Resistor", "Conductor", "NonlinearStatic", "CoulombFriction", "QuadraticDrag",
    "Connection", "Transformer", "Gyrator",
    "Source", "EffortSource", "FlowSource", "Port",
    "FLOW", "EFFORT", "symbol_for", "NODE_TYPES", "NodeFileType",
]
