"""Problem objects as JAX pytrees: the numbers that change between the points of a sweep are traced leaves, the
settings that fix the compiled code are static.

A jitted function that takes a problem object as an argument is compiled once per *static* structure (grid level
and size, number of instances, discretization options, structural section) and reused for every value of the
leaves (Mach number, free-stream angle, grid nodes, prescribed amplitude, ...). So a flutter boundary, an LCO curve
or a Mach continuation compiles once per grid level and instance count instead of once per point — the
static-vs-traced split of lineax/optimistix (`eqx.field(static=True)`), written out for frozen dataclasses.

A static field may hold an object whose equality is not the one the compiled code depends on (a grid compares its
node arrays; a problem definition includes its Mach number). `StaticRef` compares such a field by a key of what
the traced code reads from it (e.g. the grid's level and size: the nodes themselves travel as a leaf).
"""
from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np


def array_module(x):
    """NumPy for a NumPy array (host-side work: no XLA program compiled per shape), jax.numpy otherwise (traced
    or device arrays)."""
    return np if isinstance(x, np.ndarray) else jnp


class StaticRef:
    """A static pytree field compared and hashed by `key`; `value` is the object itself."""

    __slots__ = ("key", "value")

    def __init__(self, value, key):
        self.value, self.key = value, key

    def __eq__(self, other):
        return isinstance(other, StaticRef) and self.key == other.key

    def __hash__(self):
        return hash(self.key)

    def __repr__(self):
        return f"StaticRef({self.key!r})"


def register_problem_pytree(cls, data_fields, static_keys=None):
    """Register the frozen dataclass `cls` as a pytree whose leaves are `data_fields`; every other field (init or
    not) is static, compared by its own equality or, for a field named in `static_keys`, by ``static_keys[f](v)``.

    Unflattening bypasses ``__init__``/``__post_init__``: the traced copy must not re-validate tracers, and fields
    computed in ``__post_init__`` are restored as they were.
    """
    data_fields = tuple(data_fields)
    static_keys = dict(static_keys or {})
    names = [f.name for f in dataclasses.fields(cls)]
    unknown = [f for f in (*data_fields, *static_keys) if f not in names]
    if unknown:
        raise ValueError(f"{cls.__name__}: no dataclass field(s) {unknown}")
    static_fields = tuple(f for f in names if f not in data_fields)

    def flatten(obj):
        aux = tuple(StaticRef(getattr(obj, f), static_keys[f](getattr(obj, f))) if f in static_keys
                    else getattr(obj, f) for f in static_fields)
        # a Python float would be a weakly typed scalar, a NumPy one a strong one: two compilations for one
        # problem; every float leaf goes in as float64
        leaves = tuple(np.float64(v) if isinstance(v, (float, int)) and not isinstance(v, bool) else v
                       for v in (getattr(obj, f) for f in data_fields))
        return leaves, aux

    def unflatten(aux, children):
        obj = object.__new__(cls)
        for f, v in zip(data_fields, children):
            object.__setattr__(obj, f, v)
        for f, v in zip(static_fields, aux):
            object.__setattr__(obj, f, v.value if isinstance(v, StaticRef) else v)
        return obj

    jax.tree_util.register_pytree_node(cls, flatten, unflatten)
    return cls


def is_concrete(x) -> bool:
    """True for a Python/NumPy number (validate it), False for a tracer (inside a transformation: do not)."""
    return not isinstance(x, jax.core.Tracer)
