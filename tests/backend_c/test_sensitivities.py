"""Forward parameter sensitivities (CVODES, from the generated tangent equations) against closed forms
and central finite differences of whole simulations."""
import numpy as np
import pytest

import bgc
from bgc.backend_c.runtime import SensitivitiesUnavailable
from bgc.middle import jacobian as jacobian_pass

LAG = """
model Lag
  parameter tau = 2.0 "s, time constant";
  parameter x0 = 0.5 "1, start value";
  parameter k = 3.0 "1, output gain";
  input u = 1.0 "1";
  Se src(e = u);
  1 j;
  R r(r = tau);
  C c(c = 1.0, q0 = x0);
  bond src -> j;
  bond j -> r;
  bond j -> c;
  output y = k*c.q;
end Lag;
"""

TANK = """
model Tank
  parameter kp = 1e-5 "m^3/(s V), pump gain";
  parameter a = 2e-5 "m^2, outlet area";
  parameter A = 0.01 "m^2, cross-section";
  parameter rho = 1000.0 "kg/m^3";
  parameter p_tr = 10.0 "Pa, laminar transition";
  parameter h0 = 0.1 "m, start level";
  input u = 0.0 "V, pump voltage";
  Sf pump(f = kp*u);
  0 top;
  C tank(c = A/(rho*g), q0 = h0*A);
  R out(f = a*sqrt(2/rho)*e/(e^2 + p_tr^2)^0.25);
  bond pump -> top;
  bond top -> tank;
  bond top -> out;
  output h = tank.q/A "m";
end Tank;
"""

FRICTION = """
model Slider
  parameter m = 2.0 "kg";
  parameter Fc = 0.8 "N, Coulomb friction";
  parameter v0 = 0.05 "m/s, regularisation speed";
  parameter b = 0.3 "N s/m, viscous friction";
  input F = 0.0 "N";
  Se force(e = F);
  1 v(x0 = 0.0);
  I mass(m = m);
  R fric(e = Fc*tanh(f/v0) + b*f);
  bond force -> v;
  bond v -> mass;
  bond v -> fric;
  output pos = v.x "m";
  output vel = mass.f "m/s";
end Slider;
"""

NEWTON = """
model Loop
  parameter a = 1.0 "1, gain of the cubic law f = a (e^3 + e)";
  parameter r2 = 4.0 "Pa s/m^3";
  parameter q0 = 0.7 "m^3";
  Sf s(f = k.q);
  1 j;
  R r(f = a*(e^3 + e));
  Se s2(e = r.e);
  1 j2;
  C k(c = 2.0, q0 = q0);
  R d(r = r2);
  bond s -> j;
  bond j -> r;
  bond s2 -> j2;
  bond j2 -> k;
  bond j2 -> d;
  output y = r.e;
end Loop;
"""

TOL = dict(rtol=1e-10, atol=1e-14)


def _central(model, column, param, rel=1e-4, **kw):
    """d column / d param by central differences of two simulations, integrated much tighter than the
    sensitivity runs (the differences' error is the integration error over the step)."""
    kw.update(rtol=1e-12, atol=1e-16)
    p0 = model.parameters[param]
    h = rel * (abs(p0) or 1.0)
    params = dict(kw.pop("params", {}))
    up = model.simulate(params={**params, param: p0 + h}, **kw)[column]
    down = model.simulate(params={**params, param: p0 - h}, **kw)[column]
    return (up - down) / (2 * h)


def test_first_order_lag_matches_the_closed_form():
    model = bgc.compile(source=LAG)
    assert model.has_sensitivities
    assert "sensitivities: analytic (CVODES forward sensitivities)" in model.report
    r = model.simulate(times=np.linspace(0, 6, 13), sensitivities=["tau", "x0", "k"], **TOL)
    t, tau, x0 = r.time, 2.0, 0.5
    x = 1 + (x0 - 1) * np.exp(-t / tau)             # x' = (u - x)/tau, u = 1
    assert np.max(np.abs(r["c.q"] - x)) < 1e-8
    dx_dtau = (x0 - 1) * np.exp(-t / tau) * t / tau ** 2
    dx_dx0 = np.exp(-t / tau)                        # x0 enters through the derived c.q0 = x0
    assert np.max(np.abs(r.sensitivity("c.q", "tau") - dx_dtau)) < 1e-8
    assert np.max(np.abs(r.sensitivity("c.q", "x0") - dx_dx0)) < 1e-8
    assert r.sensitivity("c.q", "x0")[0] == 1.0
    # an output that depends on a parameter directly: y = k x
    assert np.max(np.abs(r.sensitivity("y", "k") - x)) < 1e-8
    assert np.max(np.abs(r.sensitivity("y", "tau") - 3 * dx_dtau)) < 1e-7
    assert np.all(r.sensitivity("c.q", "k") == 0.0)


def test_start_value_parameter_of_a_state():
    model = bgc.compile(source=LAG)
    r = model.simulate(times=np.linspace(0, 4, 5), params={"x0": 0.2}, sensitivities=["c.q0"], **TOL)
    assert np.max(np.abs(r.sensitivity("c.q", "c.q0") - np.exp(-r.time / 2.0))) < 1e-8


def test_a_start_state_given_as_x0_is_a_sensitivity_parameter():
    """Multiple shooting's segments: x0 sets the state's start-value parameter c.q0, so the sensitivity
    to c.q0 is d x/d x(t0) (an identity start), the parameter x0 it was derived from no longer acts,
    and tau acts from the given start, started at t0 = 1 s."""
    model = bgc.compile(source=LAG)
    t = np.linspace(1.0, 5.0, 9)
    r = model.simulate(times=t, x0={"c.q": 0.2}, sensitivities=["c.q0", "x0", "tau", "k"], **TOL)
    tau, decay = 2.0, np.exp(-(t - 1.0) / 2.0)
    assert np.max(np.abs(r["c.q"] - (1 - 0.8 * decay))) < 1e-8
    assert r.sensitivity("c.q", "c.q0")[0] == 1.0
    assert np.max(np.abs(r.sensitivity("c.q", "c.q0") - decay)) < 1e-8
    assert np.max(np.abs(r.sensitivity("y", "c.q0") - 3.0 * decay)) < 1e-7
    assert np.all(r.sensitivity("c.q", "x0") == 0.0)
    assert np.max(np.abs(r.sensitivity("c.q", "tau") - (-0.8) * decay * (t - 1.0) / tau ** 2)) < 1e-8
    assert np.max(np.abs(r.sensitivity("y", "k") - r["c.q"])) < 1e-8


def test_torricelli_tank_matches_central_differences():
    model = bgc.compile(source=TANK)
    t = np.linspace(0, 300, 61)
    u = (t, 3.0 + 2.0 * np.sin(t / 20))
    r = model.simulate(times=t, inputs={"u": u}, sensitivities=["a", "kp", "h0", "A"], **TOL)
    for param in ("a", "kp", "h0", "A"):
        fd = _central(model, "h", param, times=t, inputs={"u": u}, **TOL)
        exact = r.sensitivity("h", param)
        assert np.max(np.abs(exact)) > 1e-3 * abs(np.max(r["h"]) / model.parameters[param])   # not all zero
        assert np.max(np.abs(exact - fd)) < 1e-5 * np.max(np.abs(fd)), param


def test_mass_with_tanh_friction_matches_central_differences():
    model = bgc.compile(source=FRICTION)
    t = np.linspace(0, 5, 101)
    F = (t, 1.5 * np.sin(2 * t))
    r = model.simulate(times=t, inputs={"F": F}, sensitivities=["m", "Fc", "v0", "b"], **TOL)
    for column in ("pos", "vel"):
        for param in ("m", "Fc", "v0", "b"):
            fd = _central(model, column, param, times=t, inputs={"F": F}, **TOL)
            exact = r.sensitivity(column, param)
            assert np.max(np.abs(exact - fd)) < 1e-4 * np.max(np.abs(fd)) + 1e-9, (column, param)


def test_newton_block_sensitivities_by_the_implicit_function_theorem():
    model = bgc.compile(source=NEWTON)
    assert "by Newton iteration in C" in model.report
    assert model.has_sensitivities
    t = np.linspace(0, 10, 21)
    r = model.simulate(times=t, sensitivities=["a", "r2", "q0"], **TOL)
    for column in ("k.q", "y"):
        for param in ("a", "r2", "q0"):
            fd = _central(model, column, param, times=t, **TOL)
            exact = r.sensitivity(column, param)
            assert np.max(np.abs(exact)) > 1e-3
            assert np.max(np.abs(exact - fd)) < 1e-5 * np.max(np.abs(fd)), (column, param)


def test_sensitivity_arguments_are_checked():
    model = bgc.compile(source=LAG)
    with pytest.raises(ValueError, match="no parameter 'nope'"):
        model.simulate(t_end=1, sensitivities=["tau", "nope"])
    with pytest.raises(ValueError, match="named twice"):
        model.simulate(t_end=1, sensitivities=["tau", "tau"])
    with pytest.raises(ValueError, match="not a string"):
        model.simulate(t_end=1, sensitivities="tau")
    r = model.simulate(t_end=1, sensitivities=["tau"])
    with pytest.raises(KeyError, match="'k'"):
        r.sensitivity("y", "k")
    with pytest.raises(KeyError, match="no result column 'z'"):
        r.sensitivity("z", "tau")
    plain = model.simulate(t_end=1)
    assert plain.sensitivities == {}


def test_a_model_without_sensitivity_code_says_so(monkeypatch):
    monkeypatch.setattr(jacobian_pass, "_TANGENT_MAX_BLOCKS", 0)
    model = bgc.compile(source=LAG.replace('k = 3.0', 'k = 3.25'))
    assert not model.has_sensitivities
    assert ("sensitivities: unavailable (the model has 8 blocks; sensitivity code is generated for up to 0): "
            "fits use finite differences") in model.report
    with pytest.raises(SensitivitiesUnavailable, match="finite differences"):
        model.simulate(t_end=1, sensitivities=["tau"])
    assert model.simulate(t_end=1)["c.q"][-1] > 0.5
