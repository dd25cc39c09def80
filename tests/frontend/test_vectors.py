"""Vector (multi)bonds in the language (issue 10, part 1): the syntax, the expansion into scalar
components at flatten time, vector expressions, and the located errors of bad vector input."""
import math

import numpy as np
import pytest
import sympy as sp

from bgc.diagnostics import BgcError
from bgc.frontend.parser import parse_source
from bgc.frontend.printer import format_source
from bgc.middle.symbols import sym
from bgc.pipeline import run

VECTOR_MODEL = """model A
  parameter r[3] = [1, 2, 3] "m";
  parameter J[3, 3] = [1, 0, 0; 0, 2, 0; 0, 0, 3];
  port a[3], b;
  1 w[3];
  I body[3](m = [1, 2, 3], p0 = r);
  MTF t(r = transpose(skew(r)) * J);
  bond[3] a -> w -> body;
  bond b -> w[1];
  output h = dot(body.p, body.p) + w[2].f + w.f[2] + cross(r, r)[0] + J[1][2] + (r * 2)[1];
end A;
"""


def flat(source: str, model: str | None = None):
    return run(source=source, model=model, until="flatten")["flatten"]


def error_of(source: str) -> BgcError:
    with pytest.raises(BgcError) as info:
        run(source=source, until="equations")
    return info.value


def value(expr: str, params: str = ""):
    """The flattened value of an output expression (a sympy number or expression)."""
    g = flat(f"model A\n{params}\n  output y = {expr};\nend A;\n")
    if "y" in g.outputs:
        return g.outputs["y"].expr
    return sp.Matrix([g.outputs[f"y[{k}]"].expr for k in range(len(g.outputs))])


# ---- syntax ------------------------------------------------------------------------------
def test_vector_syntax_prints_back_to_the_same_text():
    sf = parse_source(VECTOR_MODEL)
    text = format_source(sf)
    assert format_source(parse_source(text)) == text
    for line in ("parameter r[3] = [1, 2, 3]", "parameter J[3, 3] = [1, 0, 0; 0, 2, 0; 0, 0, 3];",
                 "port a[3];", "1 w[3];", "I body[3](m = [1, 2, 3], p0 = r);", "bond b -> w[1];",
                 "bond[3] a -> w;", "bond[3] w -> body;",
                 "w.f[2] + w.f[2]", "J[1][2]", "(r * 2)[1]"):
        assert line in text, line
    m = sf.models[0]
    assert [p.size for p in m.ports] == [3, 1]
    assert [e.size for e in m.elements] == [3, 3, None]
    assert m.params[1].dims == (3, 3)


def test_a_size_must_be_a_whole_number():
    with pytest.raises(BgcError, match="a size must be a whole number >= 1, not `2.5`"):
        parse_source("model A\n  1 w[2.5];\nend A;\n")


# ---- expansion ------------------------------------------------------------------------------
def test_vector_elements_and_bonds_expand_into_components():
    g = flat("""model A
  Se tau[3](e = [1, 2, 3]);
  1 w[3](x0 = [0.1, 0.2, 0.3]);
  I body[3](m = [4, 5, 6], p0 = 7);
  bond tau -> w -> body;
  output x = w.x;
end A;""")
    assert {n: e.kind for n, e in g.elements.items()} == {
        "tau[0]": "Se", "tau[1]": "Se", "tau[2]": "Se", "w[0]": "1", "w[1]": "1", "w[2]": "1",
        "body[0]": "I", "body[1]": "I", "body[2]": "I"}
    assert [g.elements[f"tau[{k}]"].attrs["e"] for k in range(3)] == [1, 2, 3]
    assert [g.elements[f"body[{k}]"].attrs["m"] for k in range(3)] == [4, 5, 6]
    assert [g.params[f"body[{k}].p0"].expr for k in range(3)] == [7, 7, 7]
    assert [g.params[f"w[{k}].x0"].expr for k in range(3)] == [sp.Float(0.1), sp.Float(0.2), sp.Float(0.3)]
    assert g.displacements == ["w[0]", "w[1]", "w[2]"]
    bonds = [(b.src, b.dst, b.group, b.component) for b in g.bonds]
    assert bonds[:3] == [(f"tau[{k}]", f"w[{k}]", "tau -> w", k) for k in range(3)]
    assert bonds[3:] == [(f"w[{k}]", f"body[{k}]", "w -> body", k) for k in range(3)]


def test_vector_ports_join_component_by_component():
    g = flat("""model Body
  port tau[3];
  1 w[3];
  I body[3](m = 2);
  bond tau -> w -> body;
end Body;
model Top
  Body b;
  Se s[3](e = [1, 2, 3]);
  bond s -> b.tau;
  output torque = b.tau.e;
end Top;""")
    assert sorted(g.ports) == ["b.tau[0]", "b.tau[1]", "b.tau[2]"]
    for k in range(3):
        bid, _ = g.ports[f"b.tau[{k}]"]
        assert (g.bonds[bid].src, g.bonds[bid].dst) == (f"s[{k}]", f"b.w[{k}]")
    assert [g.outputs[f"torque[{k}]"].expr for k in range(3)] == [sym(f"b.tau[{k}].e") for k in range(3)]


def test_vector_inputs_are_one_input_per_component_or_bound_to_a_vector():
    g = flat("""model Body
  input F[3] = [0, 0, 1] "N";
  Se push[3](e = F);
  1 v[3];
  I m[3](m = 2);
  bond push -> v -> m;
end Body;
model Top
  input Fz = 3;
  Body a(F = [1, 0, 2*Fz]);
  Body b;
end Top;""")
    assert {n: i.default for n, i in g.inputs.items()} == {"Fz": 3.0, "b.F[0]": 0.0, "b.F[1]": 0.0, "b.F[2]": 1.0}
    assert [g.elements[f"a.push[{k}]"].attrs["e"] for k in range(3)] == [1, 0, 2 * sym("Fz")]
    assert [g.elements[f"b.push[{k}]"].attrs["e"] for k in range(3)] == [sym(f"b.F[{k}]") for k in range(3)]
    err = error_of("""model Body
  input F[3];
  Se push[3](e = F);
  1 v[3];
  I m[3](m = 2);
  bond push -> v -> m;
end Body;
model Top
  Body a(F = [1, 0]);
end Top;""")
    _located(err, 9, 10, "input `a.F` is a vector of 3, but it is bound to a vector of 2")


def _two_port(modulus: str, size: str = "", n_in: int = 3, n_out: int = 3):
    return flat(f"""model A
  1 u[{n_in}];
  1 v[{n_out}];
  I m[{n_in}](m = 1);
  C c[{n_out}](c = 1);
  MTF tp{size}(r = {modulus});
  bond u -> m;
  bond u -> tp -> v -> c;
end A;""")


def test_a_full_matrix_mtf_has_an_entry_per_component_and_junctions():
    g = _two_port("rotz(t) * rotx(2*t)")
    kinds = {n: e.kind for n, e in g.elements.items() if n.startswith("tp")}
    assert sorted(n for n, k in kinds.items() if k == "MTF") == [f"tp[{i}][{j}]" for i in range(3) for j in range(3)
                                                                   if (i, j) != (2, 0)]   # rotz*rotx has R[2][0] = 0
    # the 1-junction of each input column is merged into the 1-junction u[j] it is bonded to; the
    # 0-junction of each output row stays (v is a 1-junction)
    assert not [n for n, k in kinds.items() if k == "1"]
    assert sorted(n for n, k in kinds.items() if k == "0") == ["tp.out[0]", "tp.out[1]", "tp.out[2]"]
    assert {b.dst for b in g.bonds if b.src == "u[0]"} == {"m[0]", "tp[0][0]", "tp[1][0]"}
    assert {b.dst for b in g.bonds if b.src == "u[1]"} == {"m[1]", "tp[0][1]", "tp[1][1]", "tp[2][1]"}
    T = sp.Symbol("t")
    R = sp.Matrix([[sp.cos(T), -sp.sin(T), 0], [sp.sin(T), sp.cos(T), 0], [0, 0, 1]]) * \
        sp.Matrix([[1, 0, 0], [0, sp.cos(2 * T), -sp.sin(2 * T)], [0, sp.sin(2 * T), sp.cos(2 * T)]])
    for name, e in g.elements.items():
        if e.kind == "MTF":
            i, j = int(name[3]), int(name[6])
            got = e.attrs["r"].subs({s: T for s in e.attrs["r"].free_symbols})
            assert sp.simplify(got - R[i, j]) == 0


def test_a_diagonal_or_permutation_modulus_needs_no_junctions():
    g = _two_port("[2, 3, 4]")
    assert sorted(n for n in g.elements if n.startswith("tp")) == ["tp[0]", "tp[1]", "tp[2]"]
    assert [g.elements[f"tp[{k}]"].attrs["r"] for k in range(3)] == [2, 3, 4]
    g = _two_port("[0, 1, 0; 0, 0, 1; 1, 0, 0]")
    assert sorted(n for n in g.elements if n.startswith("tp")) == ["tp[0][1]", "tp[1][2]", "tp[2][0]"]
    assert {(b.src, b.dst) for b in g.bonds if b.dst.startswith("tp")} == {("u[1]", "tp[0][1]"), ("u[2]", "tp[1][2]"),
                                                                          ("u[0]", "tp[2][0]")}


def test_a_non_square_modulus_maps_three_components_to_one():
    g = _two_port("transpose([0.6, 0, 0.8])", n_out=1)
    assert sorted(n for n, e in g.elements.items() if e.kind == "MTF") == ["tp[0][0]", "tp[0][2]"]
    assert g.elements["tp.out[0]"].kind == "0"


def test_a_full_inertia_couples_the_component_laws():
    g = flat("""model A
  1 w[2];
  I body[2](m = [2, 1; 1, 3]);
  bond w -> body;
end A;""")
    p0, p1 = sym("body[0].p"), sym("body[1].p")
    inv = sp.Matrix([[2, 1], [1, 3]]).inv()
    assert sp.simplify(g.elements["body[0]"].attrs["f"] - (inv[0, 0] * p0 + inv[0, 1] * p1)) == 0
    assert sp.simplify(g.elements["body[1]"].attrs["f"] - (inv[1, 0] * p0 + inv[1, 1] * p1)) == 0
    assert "m" not in g.elements["body[0]"].attrs


def test_a_scalar_model_flattens_as_before():
    g = flat("""model A
  Se s(e = 1);
  1 j;
  I m(m = 2);
  bond s -> j -> m;
end A;""")
    assert sorted(g.elements) == ["j", "m", "s"]
    assert all(b.group == "" for b in g.bonds)
    assert "component" not in g.format()


def test_the_causality_dump_shows_a_multibond_with_a_stroke_per_component():
    text = run(source="""model A
  Se tau[3](e = 0);
  1 w[3];
  I body[3](m = 1);
  bond tau -> w -> body;
end A;""", until="causality")["causality"].format()
    assert "  multibond tau -> w [3]: ---|> ---|> ---|>" in text
    assert "    b#4: w[1] ---|> body[1]    (effort set by w[1])" in text


# ---- expressions ---------------------------------------------------------------------------
def test_vector_functions_give_the_right_numbers():
    assert value("cross([1, 2, 3], [4, 5, 6])") == sp.Matrix([-3, 6, -3])
    assert value("dot([1, 2, 3], [4, 5, 6])") == 32
    assert value("skew([1, 2, 3]) * [4, 5, 6]") == sp.Matrix([-3, 6, -3])
    assert value("transpose([1, 2]) * [3, 4]") == 11
    assert value("norm([3, 4])") == 5
    assert value("(diag([1, 2, 3]) * [1, 1, 1])[2]") == 3
    assert value("[1, 2; 3, 4][1][0]") == 3
    assert value("r[2] - r[0]", "  parameter r[3] = [1, 2, 5];") == sym("r[2]") - sym("r[0]")
    branches = value("if t > 1 then [1, 2] else [3, 4]")[1]
    assert isinstance(branches, sp.Piecewise) and [a[0] for a in branches.args] == [2, 4]
    rz = value("rotz(0.3) * [1, 0, 0]")
    assert np.allclose([float(x) for x in rz], [math.cos(0.3), math.sin(0.3), 0])
    rx = value("rotx(0.3) * [0, 1, 0]")
    assert np.allclose([float(x) for x in rx], [0, math.cos(0.3), math.sin(0.3)])
    ry = value("roty(0.3) * [0, 0, 1]")
    assert np.allclose([float(x) for x in ry], [math.sin(0.3), 0, math.cos(0.3)])


def test_quat_to_rot_is_a_rotation_for_any_nonzero_quaternion():
    # a quarter turn about z: q = (cos 45deg, 0, 0, sin 45deg) takes x to y
    g = flat("model A\n  output y = quat_to_rot(cos(pi/4), 0, 0, sin(pi/4)) * [1, 0, 0];\nend A;\n")
    assert np.allclose([float(g.outputs[f"y[{k}]"].expr) for k in range(3)], [0, 1, 0])
    # the same matrix from a non-unit quaternion (scaled by 3) and from a vector of 4
    g = flat("""model A
  parameter q[4] = [0.3, -0.5, 0.2, 0.7];
  output a = quat_to_rot(q);
  output b = quat_to_rot(3*q[0], 3*q[1], 3*q[2], 3*q[3]);
end A;""")
    values = {sym(f"q[{k}]"): v for k, v in enumerate([0.3, -0.5, 0.2, 0.7])}
    A = np.array([[float(g.outputs[f"a[{i}][{j}]"].expr.subs(values)) for j in range(3)] for i in range(3)])
    B = np.array([[float(g.outputs[f"b[{i}][{j}]"].expr.subs(values)) for j in range(3)] for i in range(3)])
    np.testing.assert_allclose(A @ A.T, np.eye(3), atol=1e-14)
    assert np.linalg.det(A) == pytest.approx(1)
    np.testing.assert_allclose(A, B, atol=1e-14)
    # against the rotation by angle 2*acos(q0/|q|) about the axis (Rodrigues), written here
    q = np.array([0.3, -0.5, 0.2, 0.7]) / np.linalg.norm([0.3, -0.5, 0.2, 0.7])
    angle, axis = 2 * math.acos(q[0]), q[1:] / np.linalg.norm(q[1:])
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    np.testing.assert_allclose(A, np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K, atol=1e-14)


@pytest.mark.slow
def test_vector_laws_differentiate_exactly():
    """The analytic Jacobian of a law written with vector functions is its exact derivative:
    dh/dt = Rz(h0) (a x h), whose Jacobian is written here by hand."""
    import bgc
    m = bgc.compile(source="""model A
  Se tau[3](e = rotz(body.p[0]) * cross([1, 2, 3], body.p));
  1 w[3];
  I body[3](m = [1, 2, 3]);
  bond tau -> w -> body;
end A;""")
    h = np.array([0.3, -0.7, 1.1])
    a = np.array([1.0, 2.0, 3.0])
    c, s = math.cos(h[0]), math.sin(h[0])
    Rz, dRz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]), np.array([[-s, -c, 0], [c, -s, 0], [0, 0, 0]])
    skew_a = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    expected = Rz @ skew_a
    expected[:, 0] += dRz @ np.cross(a, h)
    np.testing.assert_allclose(m.rhs(0.0, h), Rz @ np.cross(a, h), rtol=1e-14, atol=1e-14)
    np.testing.assert_allclose(m.jacobian(0.0, h), expected, rtol=1e-13, atol=1e-14)


# ---- errors ----------------------------------------------------------------------------------
def _located(err: BgcError, line: int, col: int, *texts: str):
    out = str(err)
    assert f"<string>:{line}:{col}: error:" in out, out
    for t in texts:
        assert t in out, out


def test_a_size_mismatch_names_both_ends():
    err = error_of("""model A
  1 w[3];
  Se s(e = 1);
  I m[3](m = 1);
  bond w -> m;
  bond s -> w;
end A;""")
    _located(err, 6, 8, "bond `s -> w` joins ends of different sizes: `s` is a scalar, `w` is a multibond of 3",
             "<string>:3:3: note: `s` is declared here", "<string>:2:3: note: `w` is declared here", "hint:")


def test_a_size_mismatch_at_a_vector_port():
    err = error_of("""model M
  port a[3];
  1 w[2];
  bond a -> w;
end M;
model A
  M m;
  Se s[3](e = 0);
  bond s -> m.a;
end A;""")
    _located(err, 4, 8, "`a` is a multibond of 3, `w` is a multibond of 2")


@pytest.mark.parametrize("source, line, col, texts", [
    ("  Se s[3](e = identity(3));\n  1 w[3];\n  I m[3](m = 1);\n  bond s -> w -> m;", 2, 15,
     ["attribute `e` of Se `s` is a 3x3 matrix, but a number or a vector of 3 is expected here", "hint:"]),
    ("  parameter M[2, 2] = [1, 2; 3];", 2, 23, ["the rows of a matrix literal have different lengths", "hint:"]),
    ("  parameter r[3] = [1, 2];", 2, 13, ["parameter `r` is declared a vector of 3 but its value is a vector of 2",
                                            "hint:"]),
    ("  parameter r = [1, 2, 3];", 2, 13, ["parameter `r` is a vector of 3, but it is declared as a number",
                                            "hint: declare its size: `parameter r[3] = ...;`"]),
    ("  1 w[3];\n  I m[3](m = 1);\n  bond w -> m;\n  output y = w.f[3];", 5, 18,
     ["index 3 is out of range for `w.f`, a vector of 3", "hint: indices count from 0 to 2"]),
    ("  1 w[3];\n  I m[3](m = 1);\n  Se s(e = 1);\n  bond w -> m;\n  bond s -> w[5];", 6, 15,
     ["component 5 is out of range: `w` has 3 components", "hint: components count from 0 to 2"]),
    ("  1 w[3];\n  I m[3](m = 1);\n  bond[2] w -> m;", 4, 11,
     ["bond[2] `w -> m` joins ends of 3 components", "hint: the size written in `bond[2]`"]),
    ("  1 w;\n  Se s(e = 1);\n  bond s -> w[0];", 4, 15, ["`w` is a scalar and has no components", "hint:"]),
    ("  I m(m = [1, 2, 3]);\n  Se s(e = 1);\n  bond s -> m;", 2, 11,
     ["attribute `m` of I `m` is a vector of 3, but `m` is a scalar element", "hint: declare its size"]),
    ("  parameter r[3] = [1, 2, 3];\n  output y = sin(r);", 3, 14, ["`sin` takes numbers, got a vector of 3"]),
    ("  parameter r[3] = [1, 2, 3];\n  output y = r * r;", 3, 16,
     ["`*` of a vector of 3 and a vector of 3 in `r * r`: the sizes do not match", "dot(a, b)"]),
    ("  parameter r[2] = [1, 2];\n  output y = cross(r, r);", 3, 14, ["`cross` takes a vector of 3, got a vector of 2"]),
    ("  parameter k = 2;\n  output y = k[0];", 3, 16, ["`k` is a number and has no components"]),
    ("  parameter r[3] = [1, 2, 3];\n  parameter k = 1;\n  output y = r[k];", 4, 16,
     ["an index must be a whole number written in the model"]),
    ("  1 w[3];\n  1 v[3];\n  MTF t[3](r = [1, 2; 3, 4]);\n  I m[3](m = 1);\n  I n[3](m = 1);\n"
     "  bond w -> t -> v;\n  bond w -> m;\n  bond v -> n;", 4, 16,
     ["the modulus of MTF `t` is a 2x2 matrix: 2 input components, but the element is declared with 3"]),
    ("  parameter r[3] = [1, 2, 3];\n  output y = r + 1;", 3, 16, ["`+` of a vector of 3 and a number"]),
])
def test_bad_vector_input_is_a_located_error(source, line, col, texts):
    _located(error_of(f"model A\n{source}\nend A;\n"), line, col, *texts)


def test_a_vector_storage_in_derivative_causality_is_one_warning():
    cg = run(source="""model A
  Se tau[3](e = 1);
  1 w[3];
  I a[3](m = [1, 2, 3]);
  I b[3](m = 2);
  bond tau -> w -> a;
  bond w -> b;
end A;""", until="causality")["causality"]
    assert cg.derivative == ["b[0]", "b[1]", "b[2]"]
    warnings = [m for k, m, _ in cg.diagnostics.items if k == "warning"]
    assert warnings == ["I `b` (components 0, 1, 2) is forced into derivative causality; its states depend on the "
                        "others and are eliminated"]


def test_a_vector_port_may_be_split_into_scalar_bonds_inside():
    """The way from the scalar 3D models (vx, vy, vz ports) to multibonds: a module offers `port v[3]`
    and bonds each component inside on its own."""
    g = flat("""model Point
  port v[3];
  I mx(m = 1);
  I my(m = 2);
  I mz(m = 3);
  bond v[0] -> mx;
  bond v[1] -> my;
  bond v[2] -> mz;
end Point;
model Top
  Point p;
  Se f[3](e = [1, 2, 3]);
  bond f -> p.v;
end Top;""")
    pairs = sorted((b.src, b.dst) for b in g.bonds)
    assert pairs == [("f[0]", "p.mx"), ("f[1]", "p.my"), ("f[2]", "p.mz")]


def test_vector_laws_read_their_own_vector_variable():
    g = flat("""model A
  Sf v[3](f = [1, 2, 3]);
  0 n[3];
  R d[3](f = 2*e + cross([0, 0, 1], e)) "a one-way vector law f = f(e)";
  C s[3](e = [q[0]^3, q[1], 4*q[2]]);
  bond v -> n -> d;
  bond n -> s;
end A;""")
    e = [sym(f"d[{k}].e") for k in range(3)]
    assert [g.elements[f"d[{k}]"].attrs["f"] for k in range(3)] == [2 * e[0] - e[1], 2 * e[1] + e[0], 2 * e[2]]
    q = [sym(f"s[{k}].q") for k in range(3)]
    assert [g.elements[f"s[{k}]"].attrs["e"] for k in range(3)] == [q[0] ** 3, q[1], 4 * q[2]]
    assert all(g.elements[f"d[{k}]"].law() == "f" for k in range(3))


MERGE_BY_HAND = """model A
  Se F[3](e = [1, 2, 3]);
  1 w[3];
  I m[3](m = 1);
  0 s[3];
  C c[3](c = 1);
  bond F -> w -> m;
  bond s -> c;
%s
end A;"""


def test_a_matrix_two_port_compiles_to_the_scalar_two_ports_written_by_hand():
    """`bond w -> rot -> s;` with `1 w[3]`, `0 s[3]`: the junctions the expansion adds per shared
    column (1) and row (0) merge into w[j] and s[i], so the graph is exactly the nine scalar MTFs
    `r<i><j>` one would write between the same junctions, with the same bonds and no others."""
    matrix = flat(MERGE_BY_HAND % "  MTF rot(r = [1, 2, 3; 4, 5, 6; 7, 8, 9]);\n  bond w -> rot -> s;")
    by_hand = flat(MERGE_BY_HAND % "".join(f"  MTF r{i}{j}(r = {3 * i + j + 1});\n  bond w[{j}] -> r{i}{j} -> s[{i}];\n"
                                           for i in range(3) for j in range(3)))

    def named(node):           # rot[i][j] -> r<i><j>
        return "r" + node[4] + node[7] if node.startswith("rot[") else node
    assert not [n for n in matrix.elements if ".in[" in n or ".out[" in n]
    assert sorted((named(b.src), named(b.dst)) for b in matrix.bonds) == sorted((b.src, b.dst) for b in by_hand.bonds)
    assert {named(n): e.attrs["r"] for n, e in matrix.elements.items() if e.kind == "MTF"} == \
        {n: e.attrs["r"] for n, e in by_hand.elements.items() if e.kind == "MTF"}


def test_a_port_bond_is_not_merged_away():
    """A column junction whose neighbour is reached through a port keeps its bond: the port's
    variables (`a.f`) live on it."""
    g = flat("""model Inner
  port a[2];
  MTF rot(r = [1, 2; 3, 4; 5, 6]);
  0 s[3];
  C c[3](c = 1);
  bond a -> rot -> s -> c;
  output fa = a.f[0];
end Inner;
model Top
  Se F[2](e = [1, 2]);
  1 w[2];
  I m[2](m = 1);
  bond F -> w -> m;
  Inner x;
  bond w -> x.a;
end Top;""")
    assert "x.rot.in[0]" in g.elements and "x.rot.in[1]" in g.elements
    assert "x.rot.out[0]" not in g.elements                   # merged into the 0-junction x.s[0]
    assert {b.dst for b in g.bonds if b.src == "x.rot.in[0]"} == {"x.rot[0][0]", "x.rot[1][0]", "x.rot[2][0]"}
