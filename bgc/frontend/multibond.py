"""Vector elements (multibonds) expanded into scalar bond graph elements at flatten time.

A vector element `KIND NAME[n]` becomes n scalar elements `NAME[0]` ... `NAME[n-1]` (a name a
user cannot write, so no clash), and a bond between two vector ends of n components becomes n
scalar bonds, one per component.  Causality, equations and the Jacobian then work per component,
unchanged.  How each kind expands:

- 0, 1, Se, Sf: one scalar element per component (`x0`, `e`, `f`: a number for every component or
  a vector of n).
- I, C, R: a number (isotropic), a vector (diagonal) or a diagonal matrix gives one linear scalar
  element per component.  A full n x n matrix couples them: component k gets the explicit law
  I: f_k = (M^-1 p)_k, C: e_k = (c^-1 q)_k, R: e_k = (R f)_k, in the states (flows) of all n
  components -- exactly the vector law, solved for each component.  A coupled I or C also gets
  the attribute `inverse`, its state from the variables its law gives (I: p_k = (M f)_k, C:
  q_k = (c e)_k), which derivative causality uses (two bodies joined rigidly).
- TF, MTF, GY, MGY with an m x n matrix modulus M (n in, m out; a number or a vector is a diagonal
  n x n one): one scalar two-port `NAME[i][j]` of modulus M_ij per non-zero entry (`NAME[k]` when
  the matrix is diagonal), a 1-junction `NAME.in[j]` per input component with more than one entry
  (its common flow f_in_j feeds every entry of column j, its efforts add up e_in_j), and per output
  component with more than one entry a 0-junction `NAME.out[i]` (TF: common effort, flows add up
  to f_out_i) or a 1-junction (GY: common flow, efforts add up to e_out_i).  That is exactly
  power-conserving: TF f_out = M f_in, e_in = M^T e_out; GY e_out = M f_in, e_in = M^T f_out.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import sympy as sp

from ..diagnostics import BgcError, Loc
from ..middle import elements
from ..middle.symbols import sym
from . import vectors


def component(full: str, *index: int) -> str:
    """The flat name of one component: `w[2]`, `J[0][1]`."""
    return full + "".join(f"[{k}]" for k in index)


def symbols(full: str, dims: tuple[int, ...]) -> sp.ImmutableMatrix:
    """The symbols of a vector (n,) or matrix (n, m) parameter: `r[0]`, ... or `J[0][0]`, ..."""
    if len(dims) == 1:
        return vectors.vector([sym(component(full, k)) for k in range(dims[0])])
    rows, cols = dims
    return vectors.Matrix([[sym(component(full, i, j)) for j in range(cols)] for i in range(rows)])


def entries(value, dims: tuple[int, ...]):
    """(component name suffix indices, value) of a vector or matrix parameter."""
    if len(dims) == 1:
        return [((k,), value[k]) for k in range(dims[0])]
    return [((i, j), value[i, j]) for i in range(dims[0]) for j in range(dims[1])]


@dataclass
class Expansion:
    """What one vector element becomes: scalar elements (name, kind, attrs), bonds between them,
    and the component nodes that its in side and its out side offer to outside bonds."""

    elements: list[tuple[str, str, dict]] = field(default_factory=list)
    bonds: list[tuple[str, str]] = field(default_factory=list)
    params: list[tuple[str, object]] = field(default_factory=list)   # derived parameters (name, value)
    ins: list[str] = field(default_factory=list)
    outs: list[str] = field(default_factory=list)


def per_component(value, n: int, what: str, loc: Loc) -> list:
    """A number for every component, or the n components of a vector."""
    if not vectors.is_matrix(value):
        return [value] * n
    if vectors.is_vector(value) and value.shape[0] == n:
        return list(value)
    raise BgcError(f"{what} is {vectors.describe(value)}, but a number or a vector of {n} is expected here",
                   loc, hint=f"give one value for every component, or [v0, ..., v{n - 1}]")


def _diagonal(value, n: int):
    """The n diagonal entries if `value` is a number, a vector of n or a diagonal n x n matrix; None
    for a full n x n matrix."""
    if not vectors.is_matrix(value) or vectors.is_vector(value):
        return None
    if any(value[i, j] != 0 for i in range(n) for j in range(n) if i != j):
        return None
    return [value[k, k] for k in range(n)]


def _square(value, n: int, what: str, loc: Loc) -> None:
    if vectors.is_matrix(value) and not vectors.is_vector(value) and value.shape != (n, n):
        raise BgcError(f"{what} is {vectors.describe(value)}, but the element has {n} components", loc,
                       hint=f"give a number, a vector of {n} (a diagonal) or an {n}x{n} matrix")


def expand(full: str, kind: str, attrs: dict, size: int | None, locs: dict[str, Loc], loc: Loc,
           is_parameter=lambda s: False) -> Expansion:
    """The scalar elements of vector element `full` of `kind` with `size` components (None: a
    two-port whose size comes from its matrix modulus).  `is_parameter(symbol)` tells the
    parameters: a full matrix of parameters is inverted once per parameter change (derived
    parameters), not in every law."""
    entry = elements.kind(kind)
    if entry.ports == elements.TWO_PORT:
        return _two_port(full, kind, attrs["r"], size, locs["r"])
    n = size
    out = Expansion()
    names = [component(full, k) for k in range(n)]
    out.ins = out.outs = names
    per = [dict() for _ in range(n)]
    coef = entry.laws[0] if entry.explicit_laws else None
    for a, value in attrs.items():
        what = f"attribute `{a}` of {kind} `{full}`"
        if a == coef and kind in ("I", "C", "R") and vectors.is_matrix(value) and not vectors.is_vector(value):
            _square(value, n, what, locs[a])
            diag = _diagonal(value, n)
            if diag is None:
                _coupled(kind, full, _as_parameters(full, a, value, out, is_parameter), per, out)
                continue
            value = vectors.vector(diag)
        for k, v in enumerate(per_component(value, n, what, locs[a])):
            per[k][a] = v
    out.elements = [(name, kind, attrs_k) for name, attrs_k in zip(names, per)]
    return out


def _as_parameters(full: str, attr: str, matrix, out: Expansion, is_parameter):
    """A matrix of parameter expressions as the symbols of derived parameters `full.attr[i][j]`
    (so that its inverse is in n*n symbols, small); any other matrix unchanged."""
    free = matrix.free_symbols
    if not free or not all(is_parameter(s) for s in free) or all(v.is_Symbol or v.is_number for v in matrix):
        return matrix
    rows, cols = matrix.shape
    names = [[component(f"{full}.{attr}", i, j) for j in range(cols)] for i in range(rows)]
    out.params += [(names[i][j], matrix[i, j]) for i in range(rows) for j in range(cols)]
    return vectors.Matrix([[sym(n) for n in row] for row in names])


def _coupled(kind: str, full: str, matrix, per: list[dict], out: Expansion) -> None:
    """A full n x n inertia, compliance or resistance: each component's explicit law in all of them."""
    n = matrix.shape[0]
    if kind == "R":
        own = vectors.vector([sym(f"{component(full, k)}.f") for k in range(n)])
        law, values = "e", matrix * own                        # e = R f
    else:
        var = elements.kind(kind).state
        own = vectors.vector([sym(f"{component(full, k)}.{var}") for k in range(n)])
        law = elements.kind(kind).explicit_laws[0]
        inverse = matrix.inv() if matrix.free_symbols else sp.ImmutableMatrix(sp.Matrix(matrix).inv())
        if matrix.free_symbols and all(v.is_Symbol or v.is_number for v in matrix):   # parameters: once
            names = [[component(f"{full}.inverse", i, j) for j in range(n)] for i in range(n)]
            out.params += [(names[i][j], inverse[i, j]) for i in range(n) for j in range(n)]
            inverse = vectors.Matrix([[sym(x) for x in row] for row in names])
        values = inverse * own                                 # I: f = M^-1 p;  C: e = c^-1 q
    for k in range(n):
        per[k].pop(elements.kind(kind).laws[0], None)
        per[k][law] = values[k]
    if kind != "R":      # derivative causality: the state from the imposed variables, I: p = M f, C: q = c e
        given = vectors.vector([sym(f"{component(full, k)}.{law}") for k in range(n)])
        for k, v in enumerate(matrix * given):
            per[k]["inverse"] = v


def _two_port(full: str, kind: str, r, size: int | None, loc: Loc) -> Expansion:
    """A transformer or gyrator of matrix modulus: scalar two-ports per entry and the junctions
    that share the components between them (module docstring)."""
    if vectors.is_matrix(r) and not vectors.is_vector(r):
        rows, cols = r.shape
        if size is not None and cols != size:
            raise BgcError(f"the modulus of {kind} `{full}` is {vectors.describe(r)}: {cols} input components, "
                           f"but the element is declared with {size}", loc,
                           hint=f"an m x n modulus maps n input components to m output components")
        matrix = r
    else:
        size = r.shape[0] if size is None else size      # a vector modulus: its diagonal
        matrix = vectors.Matrix(sp.diag(*per_component(r, size, f"the modulus of {kind} `{full}`", loc)))
        rows = cols = size
    out = Expansion()
    nonzero = [(i, j) for i in range(rows) for j in range(cols) if matrix[i, j] != 0]
    diagonal = rows == cols and all(i == j for i, j in nonzero)
    name = {(i, j): component(full, i) if diagonal else component(full, i, j) for i, j in nonzero}
    out.elements = [(name[ij], kind, {"r": matrix[ij]}) for ij in nonzero]
    out_junction = "0" if elements.kind(kind).causality.sets == elements.EFFORT else "1"
    for j in range(cols):
        out.ins.append(_side(out, [name[ij] for ij in nonzero if ij[1] == j], f"{full}.in[{j}]", "1", True))
    for i in range(rows):
        out.outs.append(_side(out, [name[ij] for ij in nonzero if ij[0] == i], f"{full}.out[{i}]", out_junction,
                              False))
    return out


def _side(out: Expansion, entries: list[str], junction: str, kind: str, inward: bool) -> str:
    """The element a component of one side of the expansion bonds to: its one entry, or a junction of
    `kind` shared by the entries of that row or column (bonded towards them on the input side)."""
    if len(entries) == 1:
        return entries[0]
    out.elements.append((junction, kind, {}))
    out.bonds += [(junction, e) if inward else (e, junction) for e in entries]
    return junction


def junctions_of(kind: str, plan: Expansion) -> list[str]:
    """The junctions the expansion of a matrix two-port added (`NAME.in[j]`, `NAME.out[i]`); none
    for any other vector element (a vector junction's components are the user's own)."""
    if elements.kind(kind).ports != elements.TWO_PORT:
        return []
    return [name for name, k, _ in plan.elements if k in ("0", "1")]


def merge_into_neighbours(added: list[str], elements: dict, bonds: list, keep: set[int]) -> list:
    """Merge each junction a two-port's expansion added into a junction of the same kind that one
    bond joins it to (`rot.in[j]` into the 1-junction `w[j]` of `bond w -> rot -> ...`): two
    junctions of one kind joined by a bond are one junction (1: one common flow, the efforts of
    both sides in one sum; 0: likewise with effort and flows), so the bond and the added junction
    go and the added junction's other bonds move to the neighbour with their directions.  A matrix
    modulus then compiles to exactly the scalar two-ports and junctions one would write by hand,
    with no extra bond variables in the equations.

    `elements`: name -> flat element (kind in `.kind`), changed in place; `bonds`: objects with
    `src`/`dst`; `keep`: ids of bonds that must stay (the bonds of joined ports).  Returns the
    bonds that remain, in their order."""
    at: dict[str, list] = {}
    for b in bonds:
        at.setdefault(b.src, []).append(b)
        at.setdefault(b.dst, []).append(b)
    dropped: set[int] = set()
    for name in added:
        kind = elements[name].kind
        mine = [b for b in at.get(name, []) if id(b) not in dropped]
        link = next((b for b in mine if id(b) not in keep and b.src != b.dst
                     and (b.dst if b.src == name else b.src) in elements
                     and elements[b.dst if b.src == name else b.src].kind == kind), None)
        if link is None:
            continue
        other = link.dst if link.src == name else link.src
        dropped.add(id(link))
        at[other] = [b for b in at[other] if b is not link]
        for b in mine:
            if b is link:
                continue
            if b.src == name:
                b.src = other
            if b.dst == name:
                b.dst = other
            at[other].append(b)
        del elements[name]
        at.pop(name, None)
    return [b for b in bonds if id(b) not in dropped]
