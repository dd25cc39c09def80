"""Vector and matrix values of expressions: the arithmetic and the functions of 3D mechanics.

A value is a sympy scalar, or an `ImmutableMatrix`: a vector of n components is an n x 1 column,
a matrix has rows and columns.  Every operation expands into scalar sympy expressions at flatten
time (`cross(a, b)` is three scalar expressions), so the later passes see scalars only and the
analytic Jacobian differentiates them exactly.  A 1 x 1 result (`transpose(a) * b`) is a number.

Each function checks the shapes of its arguments and raises a located `BgcError` with a hint.
"""
from __future__ import annotations

import sympy as sp

from ..diagnostics import BgcError, Loc

Matrix = sp.ImmutableMatrix


def is_matrix(v) -> bool:
    return isinstance(v, sp.MatrixBase)


def is_vector(v) -> bool:
    """A column of components (n x 1)."""
    return is_matrix(v) and v.shape[1] == 1


def describe(v) -> str:
    """`a number`, `a vector of 3`, `a 3x3 matrix`: for messages."""
    if not is_matrix(v):
        return "a number"
    rows, cols = v.shape
    return f"a vector of {rows}" if cols == 1 else f"a {rows}x{cols} matrix"


def scalar_result(v):
    """A 1 x 1 matrix as a number, anything else unchanged."""
    return v[0, 0] if is_matrix(v) and v.shape == (1, 1) else v


def vector(items) -> sp.ImmutableMatrix:
    return Matrix([[x] for x in items])


def components(v) -> list:
    """The entries of a vector, first to last (of a matrix, row by row)."""
    return list(v) if is_matrix(v) else [v]


def literal(rows: list[list], loc: Loc, row_locs: list[Loc]) -> sp.ImmutableMatrix:
    """`[a, b, c]` (a vector) or `[a, b; c, d]` (a matrix, row by row) from scalar entries."""
    for row, row_loc in zip(rows, row_locs):
        for v in row:
            if is_matrix(v):
                raise BgcError(f"an entry of a vector or matrix literal is {describe(v)}", row_loc,
                               hint="entries are numbers: write a matrix row by row, `[a, b, c; d, e, f]`")
    if len(rows) == 1:
        return vector(rows[0])
    widths = sorted({len(r) for r in rows})
    if len(widths) > 1:
        raise BgcError(f"the rows of a matrix literal have different lengths ({', '.join(map(str, widths))})",
                       loc, hint="every row separated by ';' has the same number of entries")
    return Matrix(rows)


def index(base, idx, loc: Loc, base_text: str):
    """`base[idx]`: a component of a vector, a row (as a vector) of a matrix; from 0."""
    if not is_matrix(base):
        raise BgcError(f"`{base_text}` is a number and has no components", loc,
                       hint="only vectors and matrices are indexed: `w.f[0]`, `R[1][2]`")
    if not (isinstance(idx, sp.Integer) or (idx.is_number and idx.is_integer)):
        raise BgcError(f"an index must be a whole number written in the model, not `{idx}`", loc,
                       hint="components count from 0: `v[0]`, `v[1]`, `v[2]`")
    k, rows = int(idx), base.shape[0]
    if not 0 <= k < rows:
        raise BgcError(f"index {k} is out of range for `{base_text}`, {describe(base)}", loc,
                       hint=f"indices count from 0 to {rows - 1}")
    if base.shape[1] == 1:
        return base[k, 0]
    return vector(base.row(k))


def _need(v, what: str, ok: bool, loc: Loc, func: str, hint: str):
    if not ok:
        raise BgcError(f"`{func}` takes {what}, got {describe(v)}", loc, hint=hint)
    return v


def _vec(v, n: int | None, loc: Loc, func: str):
    ok = is_vector(v) and (n is None or v.shape[0] == n)
    what = f"a vector of {n}" if n else "a vector"
    return _need(v, what, ok, loc, func, f"write e.g. `{func}([x, y, z], ...)`; index a matrix's row with M[i]")


def _cross(args, loc):
    a, b = (_vec(v, 3, loc, "cross") for v in args)
    return vector(a.cross(b))


def _dot(args, loc):
    a, b = (_vec(v, None, loc, "dot") for v in args)
    if a.shape != b.shape:
        raise BgcError(f"`dot` of vectors of different sizes ({a.shape[0]} and {b.shape[0]})", loc,
                       hint="both vectors need the same number of components")
    return sp.Add(*[x * y for x, y in zip(a, b)])


def skew_matrix(v) -> sp.ImmutableMatrix:
    """The cross-product matrix: skew(v) * w == cross(v, w)."""
    x, y, z = v
    return Matrix([[0, -z, y], [z, 0, -x], [-y, x, 0]])


def _skew(args, loc):
    return skew_matrix(_vec(args[0], 3, loc, "skew"))


def _transpose(args, loc):
    (m,) = args
    _need(m, "a vector or a matrix", is_matrix(m), loc, "transpose", "a number is its own transpose")
    return m.T


def _norm(args, loc):
    v = _vec(args[0], None, loc, "norm")
    return sp.sqrt(sp.Add(*[x * x for x in v]))


def _diag(args, loc):
    v = _vec(args[0], None, loc, "diag")
    return Matrix(sp.diag(*list(v)))


def _scalars(args, loc, func):
    for v in args:
        if is_matrix(v):
            raise BgcError(f"`{func}` takes numbers, got {describe(v)}", loc,
                           hint=f"pass the components: `{func}(q[0], q[1], q[2], q[3])`")
    return args


def quaternion_matrix(q0, q1, q2, q3) -> sp.ImmutableMatrix:
    """The rotation matrix of the quaternion q0 + q1 i + q2 j + q3 k (scalar first), body frame to
    the reference frame.  Divided by |q|^2, so it is an exact rotation for any q != 0: a quaternion
    state that drifts off the unit sphere still gives an orthogonal matrix."""
    s = 2 / (q0 ** 2 + q1 ** 2 + q2 ** 2 + q3 ** 2)
    return Matrix([
        [1 - s * (q2 ** 2 + q3 ** 2), s * (q1 * q2 - q0 * q3), s * (q1 * q3 + q0 * q2)],
        [s * (q1 * q2 + q0 * q3), 1 - s * (q1 ** 2 + q3 ** 2), s * (q2 * q3 - q0 * q1)],
        [s * (q1 * q3 - q0 * q2), s * (q2 * q3 + q0 * q1), 1 - s * (q1 ** 2 + q2 ** 2)]])


def _quat_to_rot(args, loc):
    if len(args) == 1:
        q = _vec(args[0], 4, loc, "quat_to_rot")
        return quaternion_matrix(*q)
    if len(args) != 4:
        raise BgcError(f"`quat_to_rot` takes 4 numbers or a vector of 4, got {len(args)} arguments", loc,
                       hint="quat_to_rot(q0, q1, q2, q3), scalar part first")
    return quaternion_matrix(*_scalars(args, loc, "quat_to_rot"))


def _rot(axis: int):
    def rot(args, loc):
        (a,) = _scalars(args, loc, ("rotx", "roty", "rotz")[axis])
        c, s = sp.cos(a), sp.sin(a)
        return Matrix({0: [[1, 0, 0], [0, c, -s], [0, s, c]],
                       1: [[c, 0, s], [0, 1, 0], [-s, 0, c]],
                       2: [[c, -s, 0], [s, c, 0], [0, 0, 1]]}[axis])
    return rot


def _identity(args, loc):
    (n,) = args
    if not (n.is_number and n.is_integer and 1 <= int(n) <= 100):
        raise BgcError(f"`identity` takes a whole number written in the model, not `{n}`", loc,
                       hint="identity(3) is the 3x3 unit matrix")
    return Matrix(sp.eye(int(n)))


#: name -> (fewest arguments, most arguments, implementation(args, loc))
FUNCTIONS = {
    "cross": (2, 2, _cross), "dot": (2, 2, _dot), "skew": (1, 1, _skew), "transpose": (1, 1, _transpose),
    "norm": (1, 1, _norm), "diag": (1, 1, _diag), "quat_to_rot": (1, 4, _quat_to_rot),
    "rotx": (1, 1, _rot(0)), "roty": (1, 1, _rot(1)), "rotz": (1, 1, _rot(2)), "identity": (1, 1, _identity),
}


def call(func: str, args: list, loc: Loc):
    return scalar_result(FUNCTIONS[func][2](args, loc))


def arithmetic(op: str, a, b, loc: Loc, text: str):
    """`a op b` where at least one side is a vector or matrix."""
    if op in "+-":
        if not (is_matrix(a) and is_matrix(b)) or a.shape != b.shape:
            raise BgcError(f"`{op}` of {describe(a)} and {describe(b)} in `{text}`", loc,
                           hint="add vectors of the same size; a number is not added to a vector")
        return a + b if op == "+" else a - b
    if op == "*":
        if is_matrix(a) and is_matrix(b):
            if a.shape[1] != b.shape[0]:
                raise BgcError(f"`*` of {describe(a)} and {describe(b)} in `{text}`: the sizes do not match",
                               loc, hint="M * v needs as many columns in M as components in v; "
                                         "use dot(a, b) or cross(a, b) for two vectors")
            return scalar_result(a * b)
        return a * b
    if op == "/":
        if is_matrix(b):
            raise BgcError(f"division by {describe(b)} in `{text}`", loc, hint="divide only by a number")
        return a / b
    raise BgcError(f"`{op}` does not take {describe(a if is_matrix(a) else b)} in `{text}`", loc,
                   hint="powers and comparisons are of numbers; index a component, e.g. v[0]")
