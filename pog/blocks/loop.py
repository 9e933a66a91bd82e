"""A closed loop: a POG plant with control and signal blocks, assembled into one
:class:`~pog.compile.SystemSpec` (one system, one exact Jacobian), with algebraic loops
reported by name."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import sympy as sp

from ..errors import AlgebraicLoopError, SignalError
from ..expr import TIME
from ..graph import symbol_for
from .base import Block, BlockContext

if TYPE_CHECKING:
    from ..compile import CompiledModel, SystemSpec
    from ..symbolic import Model

__all__ = ["ClosedLoop"]


class ClosedLoop:
    """A plant (:class:`pog.Model`) with control and signal blocks, compiled as one system.

    >>> loop = ClosedLoop(plant)                                  # doctest: +SKIP
    >>> loop.add(PI("pi", "w_ref", "J.omega", K_P=2, K_I=0.5))    # doctest: +SKIP
    >>> loop.drive("T_in", "pi")                                  # doctest: +SKIP
    """

    def __init__(self, plant: Model, *, name: str | None = None):
        self.plant = plant
        self.name = name or f"{plant.name}_loop"
        self.blocks: list[Block] = []
        self.driven: dict[str, str] = {}
        self.driven_parameters: dict[str, str] = {}
        self._params: dict[str, float] = {}

    def add(self, *blocks: Block) -> "ClosedLoop":
        for b in blocks:
            if not isinstance(b, Block):
                raise SignalError(f"add() takes pog.blocks blocks, got {b!r}")
            if any(b.name == o.name for o in self.blocks):
                raise SignalError(f"block {b.name!r} is added twice", where=b.name)
            self.blocks.append(b)
        return self

    def drive(self, plant_input: str, signal: str) -> "ClosedLoop":
        """Feed ``signal`` to the plant input named ``plant_input``, or to a time-varying
        parameter of the plant (an inverter's modulation ``m_q(t)``, a gear ratio
        ``R_q(t)``), which then follows the signal instead of a function of time."""
        names = self.plant.symbols
        inputs = [names[s] for s in self.plant.inputs]
        varying = [k for k, p in self.plant.parameters.items() if p.time_varying]
        if plant_input not in inputs and plant_input not in varying:
            raise SignalError(f"the plant has no input or time-varying parameter "
                              f"{plant_input!r}", where=plant_input,
                              hint="inputs: " + ", ".join(inputs) +
                                   ("; time-varying parameters: " + ", ".join(varying)
                                    if varying else ""))
        if plant_input in self.driven or plant_input in self.driven_parameters:
            raise SignalError(f"plant input {plant_input!r} is driven twice", where=plant_input)
        if plant_input in inputs:
            self.driven[plant_input] = signal
        else:
            self.driven_parameters[plant_input] = signal
        return self

    # -- assembly ---------------------------------------------------------------------
    def to_spec(self) -> SystemSpec:
        from ..compile import spec_from_model

        plant = self.plant
        # a pog.compile.ModelSource is derived here, on a miss
        spec = spec_from_model(getattr(plant, "model")() if hasattr(plant, "compile_source")
                               else plant)
        self._params = {}
        state_sym = dict(zip(spec.state_names, spec.states))
        input_sym = dict(zip(spec.input_names, spec.inputs))
        out_expr = dict(zip(spec.output_names, spec.outputs))
        producers: dict[str, Block] = {}
        for b in self.blocks:
            for o in b.outputs:
                if o in producers or o in state_sym or o in out_expr or o in input_sym:
                    raise SignalError(f"signal {o!r} of block {b.name!r} is defined twice",
                                      where=b.name, hint="rename the block")
                producers[o] = b
        self._check_loops(spec, producers, state_sym, out_expr, input_sym)
        new_states: list[tuple[sp.Symbol, str, sp.Expr]] = []
        runtime_extra: list[tuple[str, sp.Symbol, float]] = []
        events: list[tuple[str, sp.Expr, int, dict, dict]] = []
        schedules: list[tuple[str, list, list]] = []
        base_w = len(spec.runtime_names)
        resolved: dict[str, sp.Expr] = {}
        sub_u = {input_sym[k]: None for k in self.driven}

        def signal(name: str, stack=()) -> sp.Expr:
            if name in resolved:
                return resolved[name]
            if name == "t":
                return TIME
            if name in producers:
                b = producers[name]
                self._expand(b, signal, new_states, runtime_extra, events, schedules, resolved,
                             base_w)
                return resolved[name]
            if name in state_sym:
                return state_sym[name]
            if name in out_expr:
                return plant_out(name)
            if name in input_sym:
                if name in self.driven:
                    return signal(self.driven[name])
                return input_sym[name]
            raise SignalError(f"unknown signal {name!r}", where=name,
                              hint="a block output, a plant state, output or input, or 't'")

        def plant_out(name):
            # only what the output feeds through: substituting every driven input would
            # recurse through controllers that measure this very output
            e = out_expr[name]
            sub = {input_sym[k]: signal(v) for k, v in self.driven.items()
                   if input_sym[k] in e.free_symbols}
            for k, v in self.driven_parameters.items():
                sym = spec.runtime_symbols[spec.time_varying[k][0]]
                if sym in e.free_symbols:
                    sub[sym] = signal(v)
            return e.xreplace(sub)

        for b in self.blocks:
            for o in b.outputs:
                signal(o)
        usub = {input_sym[k]: signal(v) for k, v in self.driven.items()}
        del sub_u
        usub.update(self._parameter_substitution(spec, signal, state_sym))
        rhs = [e.xreplace(usub) for e in spec.rhs]
        outs = [e.xreplace(usub) for e in spec.outputs]
        powers = {k: (kind, e.xreplace(usub)) for k, (kind, e) in spec.powers.items()}
        n0 = spec.n
        states = list(spec.states) + [s for s, _, _ in new_states]
        names = list(spec.state_names) + [nm for _, nm, _ in new_states]
        rhs += [d for _, _, d in new_states]
        L = sp.SparseMatrix(len(states), len(states),
                            {k: v.xreplace(usub) for k, v in sp.SparseMatrix(spec.L).todok().items()})
        for i in range(n0, len(states)):
            L[i, i] = 1
        ext = [s for s in spec.inputs if s not in usub]
        ext_names = [nm for nm, s in zip(spec.input_names, spec.inputs) if s not in usub]
        sig_names = [o for b in self.blocks for o in b.outputs]
        outs += [resolved[o] for o in sig_names]
        # driven plant inputs are reported under their own names
        drv = [k for k in spec.input_names if k in self.driven]
        outs += [usub[input_sym[k]] for k in drv]
        params = dict(spec.parameters)
        psyms = dict(spec.parameter_symbols)
        for k, v in self._params.items():
            params[k] = v
            psyms[k] = symbol_for(k)
        rt_names = list(spec.runtime_names) + [nm for nm, _, _ in runtime_extra]
        rt_syms = list(spec.runtime_symbols) + [s for _, s, _ in runtime_extra]
        rt_def = list(spec.runtime_defaults) + [v for _, _, v in runtime_extra]
        ev_exprs = {nm: e.xreplace(usub) for nm, e, _, _, _ in events}
        from ..compile import DiscreteEvent, DiscreteSchedule, SystemSpec
        discrete_events = [DiscreteEvent(nm, k, int(d), when, set_)
                           for k, (nm, _, d, when, set_) in enumerate(events)]
        scheduled = [DiscreteSchedule(name, tuple(float(t) for t in times), tuple(sets))
                     for name, times, sets in schedules]
        return SystemSpec(
            name=self.name, states=states, state_names=names, inputs=ext, input_names=ext_names,
            L=L, rhs=rhs, output_names=list(spec.output_names) + sig_names + drv,
            outputs=outs, parameters=params, parameter_symbols=psyms,
            runtime_names=rt_names, runtime_symbols=rt_syms, runtime_defaults=rt_def,
            time_varying={k: v for k, v in spec.time_varying.items()
                          if k not in self.driven_parameters},
            powers=powers, energies={k: e.xreplace(usub) for k, e in spec.energies.items()},
            events=ev_exprs, block_states=dict(spec.block_states),
            discrete_events=discrete_events, schedules=scheduled,
            discrete_init={base_w + i: v for i, (_, _, v) in enumerate(runtime_extra)})

    # -- the source key: structure and numbers without deriving the plant -------------------
    def compile_source(self) -> tuple[str, dict] | None:
        """``(source key, numbers)`` when the plant is a :class:`pog.compile.ModelSource`
        (``None`` otherwise): the key digests the plant's source key, the loop's name, what
        drives what and each block's structure, written by its equations on symbolic inputs
        (``signal[<name>]``; an ``Expression`` by its text's normal form, unparsed:
        :meth:`~pog.blocks.Block.source_structure`): its type, name, signals, outputs, states, discrete values,
        events and which values its schedules set. The numbers are the plant's and the
        blocks' parameter values, the discrete values' initial values and the schedules'
        times and values (:func:`pog.compile.source.source_numbers`)."""
        if not hasattr(self.plant, "compile_source"):
            return None
        from ..graph.fingerprint import digest

        plant_key, numbers = self.plant.compile_source()
        new_states: list = []
        runtime_extra: list = []
        events: list = []
        schedules: list = []
        resolved: dict = {}

        def signal(name: str) -> sp.Expr:
            return TIME if name == "t" else sp.Symbol(f"signal[{name}]")

        saved, self._params = self._params, {}
        # unevaluated: sympy's simplification of Min/Max would be most of the cost, and an
        # unevaluated expression tells structures apart at least as well as an evaluated one;
        # once for all blocks: each switch of sympy's evaluate flag clears all of its caches
        try:  # a block naming a parameter of a later block: no source key, the full build
            blocks = []
            with sp.evaluate(False):
                for b in self.blocks:
                    self._expand(b, signal, new_states, runtime_extra, events, schedules,
                                 resolved, 0, structure=True)
                    blocks.append((type(b).__module__, type(b).__qualname__, b.name,
                                   b.inputs, b.outputs, b.feedthrough,
                                   [resolved[o] for o in b.outputs]))
            block_params = self._params
        except (SignalError, TypeError, ValueError, AttributeError):
            return None
        finally:
            self._params = saved
        names = [nm for nm, _, _ in runtime_extra]
        key = digest("closed loop", plant_key, self.name, sorted(self.driven.items()),
                     sorted(self.driven_parameters.items()), blocks,
                     [(nm, d) for _, nm, d in new_states], [(nm, s) for nm, s, _ in runtime_extra],
                     [(nm, e, d, {names[i]: v for i, v in when.items()},
                       {names[i]: v for i, v in set_.items()})
                      for nm, e, d, when, set_ in events],
                     [(nm, sorted({names[i] for st in sets for i in st}))
                      for nm, _, sets in schedules])
        params = dict(numbers["parameters"])
        params.update(block_params)
        return key, {"parameters": params,
                     "runtime": {nm: v for nm, _, v in runtime_extra},
                     "schedules": [(nm, [float(t) for t in times],
                                    [{names[i]: v for i, v in st.items()} for st in sets])
                                   for nm, times, sets in schedules]}

    def _parameter_substitution(self, spec, signal, state_sym) -> dict:
        """Run-time symbols of driven time-varying parameters → their signals (and their
        time derivatives, where the model needs them: those signals must not depend on a
        state, whose derivative the algebra does not have)."""
        out = {}
        states = set(state_sym.values())
        for name, sig in self.driven_parameters.items():
            iv, idd = spec.time_varying[name]
            expr = signal(sig)
            out[spec.runtime_symbols[iv]] = expr
            der = spec.runtime_symbols[idd]
            used = any(der in e.free_symbols for e in (*spec.rhs, *spec.outputs,
                                                       *[e for _, e in spec.powers.values()],
                                                       *sp.SparseMatrix(spec.L).values()))
            if used:
                if expr.free_symbols & states:
                    raise SignalError(
                        f"the model needs d/dt of {name!r}, but the signal {sig!r} driving it "
                        "depends on a state", where=name,
                        hint="drive it with a signal of time (a TimeTable), or use the "
                             "'state' reading of the time-varying coefficient")
                out[der] = sp.diff(expr, TIME)
        return out

    def _expand(self, b: Block, signal, new_states, runtime_extra, events, schedules,
                resolved, base_w, structure: bool = False) -> None:
        """Run ``b``'s equations (or, for the source key, ``structure``, its
        :meth:`~pog.blocks.Block.source_structure`) and collect what they ask for."""
        loop = self
        local_discrete: dict[str, int] = {}

        class Ctx(BlockContext):
            def state_symbol(self, local):
                return symbol_for(f"{b.name}.{local}")

            def state(self, local, derivative):
                new_states.append((symbol_for(f"{b.name}.{local}"), f"{b.name}.{local}",
                                   derivative))

            def discrete(self, local, initial):
                idx = base_w + len(runtime_extra)
                sym = sp.Symbol(f"_d{len(runtime_extra)}", real=True)
                runtime_extra.append((f"{b.name}.{local}", sym, float(initial)))
                local_discrete[local] = idx
                return sym

            def _idx(self, m):
                return {local_discrete[k]: float(v) for k, v in m.items()}

            def event(self, name, expr, direction, *, when, set):
                events.append((name, expr, direction, self._idx(when), self._idx(set)))

            def schedule(self, times, actions):
                schedules.append((b.name, list(times), [self._idx(a) for a in actions]))

        ctx = Ctx(loop, b)
        ins = [signal(i) for i in b.inputs]
        outs = b.source_structure(ins, ctx) if structure else b.equations(ins, ctx)
        for o, e in zip(b.outputs, outs):
            resolved[o] = e

    def _check_loops(self, spec, producers, state_sym, out_expr, input_sym) -> None:
        import networkx as nx

        G = nx.DiGraph()
        for b in self.blocks:
            if b.feedthrough:
                for i in b.inputs:
                    for o in b.outputs:
                        G.add_edge(i, o, via=b.name)
        for k, v in self.driven.items():
            G.add_edge(v, k, via=f"drive {k}")
        for oname, e in out_expr.items():
            for k in self.driven:
                if input_sym[k] in e.free_symbols:
                    G.add_edge(k, oname, via=f"plant feed-through {k} → {oname}")
        for k, v in self.driven_parameters.items():
            G.add_edge(v, k, via=f"drive {k}")
            sym = spec.runtime_symbols[spec.time_varying[k][0]]
            for oname, e in out_expr.items():
                if sym in e.free_symbols:
                    G.add_edge(k, oname, via=f"plant feed-through {k} → {oname}")
        try:
            cycle = nx.find_cycle(G)
        except nx.NetworkXNoCycle:
            return
        names = []
        for a, c in cycle:
            via = G.edges[a, c]["via"]
            names.append(via)
        raise AlgebraicLoopError(
            "algebraic loop through " + " → ".join(dict.fromkeys(names)),
            where=", ".join(dict.fromkeys(names)),
            hint="break it with a state (FirstOrderLag) or measure a plant state instead of "
                 "a feed-through output")

    def to_scipy(self, values: Any = None) -> Any:
        """The loop as ``scipy.signal.StateSpace`` when it is linear
        (:func:`pog.blocks.lti.loop_matrices`; refused naming a nonlinear block)."""
        from .lti import loop_to_scipy
        return loop_to_scipy(self, values)

    def to_control(self, values: Any = None) -> Any:
        """The loop as a python-control ``StateSpace`` with its signal names, when linear."""
        from .lti import loop_to_control
        return loop_to_control(self, values)

    def compile(self, **options: Any) -> CompiledModel:
        from ..compile import compile_model
        return compile_model(self, **options)
