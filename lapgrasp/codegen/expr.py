"""Scalar expression graphs, simplified as they are built, and their Python source.

An expression is a Python ``float`` (a constant) or a :class:`Node` of a
:class:`Graph`. Arithmetic on them folds constants, drops zero terms and unit
factors, and shares identical subexpressions: every node is hash-consed, so
building ``x * y`` twice gives the same node, and a node is computed once in
the generated source however many outputs use it. The algorithms in
:mod:`lapgrasp.codegen.dynamics` are written once over such expressions; run
on nodes they build a graph, run on floats they compute numbers.

The rewrites are exact in IEEE arithmetic (``x * 1``, ``x + 0``, ``-(-x)``,
``x * -c`` as ``-(x * c)``...), except that constant factors are folded where
both operands of an operation are constants, which re-associates nothing.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, cast

if TYPE_CHECKING:
    from typing_extensions import TypeIs

#: Operations a node can be; ``var`` nodes read an argument array.
ARITHMETIC = ("add", "sub", "mul", "div", "neg", "cos", "sin", "sqrt")


class Node:
    """One operation of a :class:`Graph` on earlier nodes or constants.

    Attributes:
        graph: The graph the node belongs to.
        id: Its index in ``graph.nodes``, which orders it after its arguments.
        id_: The constructor's name of ``id``.
        op: One of :data:`ARITHMETIC`, or ``var``.
        args: Its operands (expressions), or a ``var`` node's ``(array name, index)``.
    """

    __slots__ = ("graph", "id", "op", "args", "__weakref__")

    def __init__(self, graph: Graph, id_: int, op: str, args: tuple[Any, ...]) -> None:
        self.graph = graph
        self.id = id_
        self.op = op
        self.args = args

    def __add__(self, other: Expr) -> Expr:
        return add(self, other)

    def __radd__(self, other: Expr) -> Expr:
        return add(other, self)

    def __sub__(self, other: Expr) -> Expr:
        return sub(self, other)

    def __rsub__(self, other: Expr) -> Expr:
        return sub(other, self)

    def __mul__(self, other: Expr) -> Expr:
        return mul(self, other)

    def __rmul__(self, other: Expr) -> Expr:
        return mul(other, self)

    def __truediv__(self, other: Expr) -> Expr:
        return div(self, other)

    def __rtruediv__(self, other: Expr) -> Expr:
        return div(other, self)

    def __neg__(self) -> Expr:
        return neg(self)

    def __repr__(self) -> str:
        return f"<{self.op} #{self.id}>"


Expr = float | Node


class Graph:
    """The nodes built so far, each unique by operation and arguments."""

    def __init__(self) -> None:
        self.nodes: list[Node] = []
        self._index: dict[tuple[str, tuple[Any, ...]], Node] = {}

    def node(self, op: str, args: tuple[Any, ...]) -> Node:
        """The node of ``op`` on ``args``: the existing one if it was built before, else a new one.

        Args:
            op: One of :data:`ARITHMETIC`, or ``var``.
            args: The operands (nodes or constants), or a ``var`` node's ``(array name, index)``.
        """
        key = (op, tuple(a.id if isinstance(a, Node) else ("c", a) for a in args)) if op != "var" else (op, args)
        found = self._index.get(key)
        if found is None:
            found = Node(self, len(self.nodes), op, args)
            self.nodes.append(found)
            self._index[key] = found
        return found

    def var(self, array: str, index: int) -> Node:
        """The entry ``array[index]`` of an argument.

        Args:
            array: The argument's name in the generated function.
            index: The entry's index.
        """
        return self.node("var", (array, index))


def is_const(x: Expr) -> TypeIs[float]:
    """Whether ``x`` is a constant (a number) rather than a :class:`Node`.

    Args:
        x: An expression.
    """
    return not isinstance(x, Node)


def _graph(*xs: Expr) -> Graph:
    for x in xs:
        if isinstance(x, Node):
            return x.graph
    raise AssertionError("no node among the operands")


def _ordered(a: Node, b: Node) -> tuple[Node, Node]:
    return (a, b) if a.id <= b.id else (b, a)


def neg(a: Expr) -> Expr:
    """``-a``, as ``x`` for ``a = -x`` and ``y - x`` for ``a = x - y``.

    Args:
        a: An expression.
    """
    if is_const(a):
        return -a
    if a.op == "neg":
        return cast(Node, a.args[0])  # a neg node's operand is a node: neg folds constants
    if a.op == "sub":
        return a.graph.node("sub", (a.args[1], a.args[0]))
    return a.graph.node("neg", (a,))


def add(a: Expr, b: Expr) -> Expr:
    """``a + b``, zero terms dropped and negations turned into subtractions.

    Args:
        a: A term.
        b: The other term.
    """
    if is_const(a):
        if is_const(b):
            return a + b
        a, b = b, a
    # now a is a node
    if is_const(b):
        if b == 0.0:
            return a
        if b < 0.0:
            return sub(a, -b)
        if a.op == "neg":  # -x + c = c - x
            return a.graph.node("sub", (b, a.args[0]))
        return a.graph.node("add", (a, b))
    if b.op == "neg":
        return sub(a, b.args[0])
    if a.op == "neg":
        return sub(b, a.args[0])
    return a.graph.node("add", _ordered(a, b))


def sub(a: Expr, b: Expr) -> Expr:
    """``a - b``, zero terms dropped, negations folded in, ``0`` for ``x - x``.

    Args:
        a: The minuend.
        b: The subtrahend.
    """
    if is_const(b):
        if is_const(a):
            return a - b
        if b == 0.0:
            return a
        if b < 0.0:
            return add(a, -b)
        if a.op == "neg":  # -x - c = -(x + c)
            return neg(add(a.args[0], b))
        return a.graph.node("sub", (a, b))
    if is_const(a):
        if a == 0.0:
            return neg(b)
        if b.op == "neg":
            return add(a, b.args[0])
        return b.graph.node("sub", (a, b))
    if a is b:
        return 0.0
    if b.op == "neg":
        return add(a, b.args[0])
    if a.op == "neg":
        return neg(add(a.args[0], b))
    return a.graph.node("sub", (a, b))


def mul(a: Expr, b: Expr) -> Expr:
    """``a * b``, ``0`` for a zero factor, unit factors dropped, signs moved out of the product.

    Args:
        a: A factor.
        b: The other factor.
    """
    if is_const(a):
        if is_const(b):
            return a * b
        a, b = b, a
    # now a is a node
    if is_const(b):
        if b == 0.0:
            return 0.0
        if b == 1.0:
            return a
        if b == -1.0:
            return neg(a)
        if a.op == "neg":
            return mul(a.args[0], -b)
        if b < 0.0:  # x * -c = -(x * c): shares x * c with its positive uses
            return neg(a.graph.node("mul", (a, -b)))
        return a.graph.node("mul", (a, b))
    sign = 1
    if a.op == "neg":  # a neg node's operand is a node: neg folds constants
        a, sign = cast(Node, a.args[0]), -sign
    if b.op == "neg":
        b, sign = cast(Node, b.args[0]), -sign
    n = a.graph.node("mul", _ordered(a, b))
    return n if sign > 0 else neg(n)


def div(a: Expr, b: Expr) -> Expr:
    """``a / b``, ``a`` for ``b = 1``, ``0`` for ``a = 0``, signs moved out of the quotient.

    Args:
        a: The dividend.
        b: The divisor.
    """
    if is_const(b):
        if is_const(a):
            return a / b
        if b == 1.0:
            return a
        return _graph(a).node("div", (a, b))
    if is_const(a) and a == 0.0:
        return 0.0
    sign = 1
    if not is_const(a) and a.op == "neg":
        a, sign = a.args[0], -sign
    if b.op == "neg":
        b, sign = cast(Node, b.args[0]), -sign
    n = b.graph.node("div", (a, b))
    return n if sign > 0 else neg(n)


def cos(a: Expr) -> Expr:
    """``cos(a)``, with ``cos(-x)`` as ``cos(x)``.

    Args:
        a: The angle [rad].
    """
    if is_const(a):
        return math.cos(a)
    if a.op == "neg":  # cos is even, exactly, in IEEE libms
        a = cast(Node, a.args[0])
    return a.graph.node("cos", (a,))


def sin(a: Expr) -> Expr:
    """``sin(a)``, with ``sin(-x)`` as ``-sin(x)``.

    Args:
        a: The angle [rad].
    """
    if is_const(a):
        return math.sin(a)
    if a.op == "neg":  # sin is odd
        return neg(a.graph.node("sin", (a.args[0],)))
    return a.graph.node("sin", (a,))


def sqrt(a: Expr) -> Expr:
    """``sqrt(a)``.

    Args:
        a: An expression, non-negative where it is evaluated.
    """
    if is_const(a):
        return math.sqrt(a)
    return a.graph.node("sqrt", (a,))


def dot(xs: Iterable[Expr], ys: Iterable[Expr]) -> Expr:
    """``sum(x * y)``, left to right, zero terms dropped.

    Args:
        xs: The first factors.
        ys: The second factors, as many.
    """
    total: Expr = 0.0
    for x, y in zip(xs, ys, strict=True):
        total = add(total, mul(x, y))
    return total


# -- source --------------------------------------------------------------------


@dataclass(frozen=True)
class Output:
    """``target = expr`` at the end of a function, ``target`` like ``tau[2]`` or ``M[0, 1]``.

    Attributes:
        target: The output entry assigned, as source text (``tau[2]``, ``M[0, 1]``).
        expr: Its value: a node of the graph, or a constant.
    """

    target: str
    expr: Expr


@dataclass(frozen=True)
class Function:
    """A generated function: its name, argument names, docstring and outputs.

    Attributes:
        name: The function's name in the generated module (``rnea``, ``crba``...).
        args: Its argument names, in order: ``theta`` first, the output arrays last.
        doc: Its docstring's text (escaped when written: :func:`docstring_text`).
        outputs: The assignments it ends with, in order.
    """

    name: str
    args: tuple[str, ...]
    doc: str
    outputs: tuple[Output, ...]


def _const(c: float) -> str:
    if not math.isfinite(c):
        raise ValueError(f"a non-finite constant {c!r} in the model")
    return repr(float(c))


def docstring_text(text: str) -> str:
    """``text`` safe inside a triple-quoted docstring (model and frame names come from URDFs).

    Args:
        text: The text to escape.
    """
    return text.replace("\\", "\\\\").replace('"', '\\"')


def reachable(outputs: Sequence[Expr]) -> list[Node]:
    """The nodes ``outputs`` depend on, in an order where arguments come first.

    Args:
        outputs: The expressions to compute.
    """
    seen: set[int] = set()
    stack = [o for o in outputs if isinstance(o, Node)]
    found: list[Node] = []
    while stack:
        n = stack.pop()
        if n.id in seen:
            continue
        seen.add(n.id)
        found.append(n)
        if n.op != "var":
            stack.extend(a for a in n.args if isinstance(a, Node))
    found.sort(key=lambda n: n.id)  # a node is always built after its arguments
    return found


def count_operations(outputs: Sequence[Expr]) -> int:
    """Arithmetic operations and function calls computing ``outputs`` (array reads excluded).

    Args:
        outputs: The expressions to compute.
    """
    return sum(1 for n in reachable(outputs) if n.op != "var")


def emit(fn: Function) -> tuple[str, int]:
    """The Python source of ``fn`` (straight-line, one assignment per operation) and its operation count.

    Args:
        fn: The function to write.
    """
    exprs = [o.expr for o in fn.outputs]
    nodes = reachable(exprs)
    names: dict[int, str] = {}
    lines = [f"def {fn.name}({', '.join(fn.args)}):", f'    """{docstring_text(fn.doc)}"""']

    def ref(x: Expr) -> str:
        return _const(x) if is_const(x) else names[x.id]

    ops = 0
    k = 0
    for n in nodes:
        if n.op == "var":
            array, index = n.args
            name = f"{array}{index}"
            names[n.id] = name
            lines.append(f"    {name} = {array}[{index}]")
            continue
        name = f"t{k}"
        k += 1
        names[n.id] = name
        ops += 1
        a = n.args
        if n.op == "add":
            rhs = f"{ref(a[0])} + {ref(a[1])}"
        elif n.op == "sub":
            rhs = f"{ref(a[0])} - {ref(a[1])}"
        elif n.op == "mul":
            rhs = f"{ref(a[0])} * {ref(a[1])}"
        elif n.op == "div":
            rhs = f"{ref(a[0])} / {ref(a[1])}"
        elif n.op == "neg":
            rhs = f"-{ref(a[0])}"
        elif n.op in ("cos", "sin", "sqrt"):
            rhs = f"math.{n.op}({ref(a[0])})"
        else:  # pragma: no cover
            raise AssertionError(n.op)
        lines.append(f"    {name} = {rhs}")
    for o in fn.outputs:
        lines.append(f"    {o.target} = {ref(o.expr)}")
    return "\n".join(lines) + "\n", ops
