"""Fused runs: a chain of formula nodes solved by one generated function instead of a call per node.

A node's ``compute`` may say what it computes as text: a compiled formula of pure infix
arithmetic carries ``compute.fusable = (body, constants)``, where ``body`` is a Python
expression over the generated names ``v0 v1 ...`` (its inputs, in port order) and ``k0 k1 ...``
(``constants``), equal to the call for Python scalar arguments (:mod:`flowgraph.expr` sets it).

When such nodes follow each other in the scheduler's order, each the only reader of the one
before (a chain, whatever the other inputs: a run inside a lattice or a random DAG has the same
form), :func:`fused_run` writes one function for the run.  Per node it reads its other inputs,
checks that every one is a Python scalar, evaluates the body,
and compares and stores the result exactly as the scheduler's inline path does (an unchanged
result stops the run: nothing downstream expires).  It returns how far it got:

* ``m`` (the run's length): every node ran and the last one's result changed;
* ``-(k + 1)``: node ``k`` ran and its result did not change: the change stops there;
* ``k`` (``0 <= k < m``): node ``k`` was *not* run: an input was not a Python scalar (a list, an
  array, ``MISSING``) or its body raised.  The scheduler then runs node ``k`` its general way,
  which gives the list matching, the skip or the error on the node exactly as it always does
  (formulas are pure, so evaluating one again changes nothing).

So nothing observable differs from running the nodes one by one; only the per-node call and
its bookkeeping are gone.  Slots and constants are bound as tuples, not written into the source,
so the source depends only on the formulas and on which input of each node carries the chain:
a generated graph of 100,000 formulas of a few kinds compiles a few functions.  As in
:mod:`flowgraph.expr`, no text from a graph file reaches the source: formula bodies are the
compiler's own text over generated names, and the source is checked word by word before it is
compiled.
"""
from __future__ import annotations

import re
from typing import Any, Callable, Sequence

__all__ = ["ENABLED", "MAX_RUN", "fusable", "fused_run"]

#: Nodes per generated function (a longer chain is several runs, one after the other).
MAX_RUN = 128
#: False: the scheduler fuses nothing (tests compare both ways).
ENABLED = True

_SCALAR = frozenset((float, int, bool))
_BODY = re.compile(r"[vk0-9 ()+\-*/%<>=!.]*")
_NAME = re.compile(r"\b([vk])([0-9]+)\b")
_WORDS = frozenset(("def", "make", "run", "V", "S", "I", "O", "K", "old", "type", "is", "not",
                    "in", "or", "and", "if", "return", "try", "except", "Exception", "float"))
_GENERATED = re.compile(r"a[0-9]+(_[0-9]+)?")

#: A run's shape (per node: formula and which inputs carry the chain) -> its compiled ``make``.
_MAKERS: dict[tuple, Callable[..., Callable[[], int]]] = {}
_MAX_MAKERS = 1024


def fusable(call: Callable[..., Any]) -> tuple[str, tuple] | None:
    """``call.fusable`` if it has one (checked for form when its run is compiled), else None."""
    return getattr(call, "fusable", None)


def fused_run(values: list,
              members: Sequence[tuple[Callable[..., Any], int | tuple[int, ...], int]]) -> Callable[[], int] | None:
    """The function solving a chain of nodes in one call; see the module docstring.

    ``members`` are the nodes of consecutive positions, each as ``(compute, input slot or slots
    in port order, output slot)`` (the scheduler's inline entries); each node reads
    the one before's output through at least one input.  None if some node's ``fusable`` is not
    what :func:`fusable_text` accepts.  The caller clears the expired flags of the nodes that ran.
    """
    # the run's shape, flat (a tuple per node would be a hundred thousand objects for the garbage
    # collector to count in a big graph): per node its fusable, its chain inputs as a bit mask,
    # and its number of inputs
    shape: list[Any] = []
    add = shape.append
    others: list[int] = []   # the slots of the other inputs, all nodes after each other
    consts: list[Any] = []
    prev = -1
    for call, ins, out in members:
        f = call.fusable
        add(f)
        if type(ins) is int:
            if ins == prev:
                add(1)
            else:
                add(0)
                others.append(ins)
            add(1)
        else:
            mask = 0
            for j, s in enumerate(ins):
                if s == prev:
                    mask |= 1 << j
                else:
                    others.append(s)
            add(mask)
            add(len(ins))
        if type(f) is tuple and len(f) == 2 and type(f[1]) is tuple:
            consts += f[1]
        prev = out
    key = tuple(shape)
    make = _MAKERS.get(key)
    if make is None:
        if any(fusable_text(f) is None for f in shape[::3]):
            return None
        make = _compile(key)
        if len(_MAKERS) >= _MAX_MAKERS:
            _MAKERS.clear()
        _MAKERS[key] = make
    return make(values, _SCALAR, tuple(others), tuple(m[2] for m in members), tuple(consts))


def fusable_text(f: Any) -> tuple[str, tuple] | None:
    """``f`` if it is a well-formed ``(body, constants)``, else None."""
    if type(f) is not tuple or len(f) != 2 or type(f[0]) is not str or not _BODY.fullmatch(f[0]):
        return None
    if type(f[1]) is not tuple or any(type(k) not in _SCALAR for k in f[1]):
        return None
    return f


def _compile(key: tuple) -> Callable[..., Callable[[], int]]:
    """Write and compile the ``make`` of one run's shape.

    ``key``: per node ``(body, constants), chain inputs as a bit mask, number of inputs``, flat.  The
    slots and constants are read from three tuples bound once (``I`` the other inputs' slots,
    ``O`` the output slots, ``K`` the constants, each for all the nodes in turn), so a run costs
    three objects, not a cell per slot.
    """
    lines: list[str] = []
    n_in = n_k = 0
    for k in range(len(key) // 3):
        (body, consts), mask, nvars = key[3 * k:3 * k + 3]
        names = []
        ext = []
        for j in range(nvars):
            if mask >> j & 1:
                names.append(f"a{k - 1}")   # the chain: the node before's result, known to be a scalar
            else:
                names.append(f"a{k}_{j}")
                ext.append((j, n_in))
                n_in += 1
        base = n_k
        n_k += len(consts)
        text = _NAME.sub(lambda m: names[int(m[2])] if m[1] == "v" else f"K[{base + int(m[2])}]", body)
        lines += [f"a{k}_{j} = V[I[{i}]]" for j, i in ext]
        if ext:
            # a float (the common case) costs an identity test; anything else the set lookup
            lines.append(f"if {' or '.join(f'type(a{k}_{j}) is not float and type(a{k}_{j}) not in S' for j, _ in ext)}:")
            lines.append(f"    return {k}")
        lines += ["try:", f"    a{k} = {text}", "except Exception:", f"    return {k}",
                  f"old = V[O[{k}]]",
                  f"if old == a{k} and type(old) is type(a{k}):", f"    return {-(k + 1)}",
                  f"V[O[{k}]] = a{k}"]
    source = "\n".join(["def make(V, S, I, O, K):", "    def run():"] + [f"        {b}" for b in lines]
                        + [f"        return {len(key) // 3}", "    return run", ""])
    for word in re.findall(r"[A-Za-z_][A-Za-z_0-9]*", source):
        if word not in _WORDS and not _GENERATED.fullmatch(word):
            raise AssertionError(f"generated run source holds {word!r}")
    namespace: dict[str, Any] = {"__builtins__": {"type": type, "float": float, "Exception": Exception}}
    exec(compile(source, "<flowgraph fused run>", "exec"), namespace)
    return namespace["make"]
