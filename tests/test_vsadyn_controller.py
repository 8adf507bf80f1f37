"""The controller's and the integrator's single steps against independent computations."""

from __future__ import annotations

import numpy as np
import pytest

from vsadyn import DimensionError
from vsadyn.sim import default_config, nominal_arm
from vsadyn.sim.controller import GainScheduledPID, pid_torque, saturate
from vsadyn.sim.integrator import rk4_step
from vsadyn.sim.reactions import retract_torque, stop_torque, zero_g_torque

#: agreement of the batched law with the scalar hand computation [N m], [rad s]
LAW_TOL = 1e-12
SEED = 20240611


def _random_state(rng: np.random.Generator, B: int) -> dict[str, np.ndarray]:
    """Measured signals, references and integrals of ``B`` runs, some far enough off to saturate."""
    scale = np.where(rng.random(B) < 0.3, 5.0, 0.2)  # about a third of the runs with large errors
    q = rng.uniform(-1.5, 1.5, (2, B))
    return {
        "theta_d": q + rng.normal(0, 1, (2, B)) * scale, "tau_ff": rng.normal(0, 3.0, (2, B)),
        "q_ref": q + rng.normal(0, 1, (2, B)) * scale, "dq_ref": rng.normal(0, 1.0, (2, B)),
        "q": q, "dq": rng.normal(0, 1.0, (2, B)), "theta": q + rng.normal(0, 0.02, (2, B)),
        "dtheta": rng.normal(0, 1.0, (2, B)), "integral": rng.uniform(-0.25, 0.25, (2, B)),
        "level": rng.integers(1, 5, (2, B)),
    }


def _hand_pid(c: dict, s: dict, j: int, b: int, advance: bool) -> tuple[float, float]:
    """The PID law for one joint and run in scalars, straight from the configuration's tables."""
    lv = int(s["level"][j, b]) - 1
    kp, ki, kd, kt = (float(c[k][j][lv]) for k in ("kp", "ki", "kd", "kt"))
    dt, lim, tmax = 1.0 / float(c["rate"]), float(c["integral_limit"]), float(c["tau_max"][j])
    v = lambda key: float(s[key][j, b])
    integral = v("integral")
    if advance:
        integral = min(max(integral + (v("q_ref") - v("q")) * dt, -lim), lim)
    tau = (v("tau_ff") + kp * (v("theta_d") - v("theta")) + ki * integral + kd * (v("dq_ref") - v("dtheta"))
           + kt * (v("dq") - v("dtheta")))
    return min(max(tau, -tmax), tmax), integral


def test_pid_torque_equals_the_law_computed_by_hand_at_random_states():
    cfg = default_config()["controller"]
    ctrl = GainScheduledPID(nominal_arm(), cfg, float(cfg["rate"]))
    rng = np.random.default_rng(SEED)
    B = 40
    saturated = 0
    for trial in range(5):
        s = _random_state(rng, B)
        advance = rng.random(B) < 0.7 if trial % 2 else None
        before = s["integral"].copy()
        tau, integral = pid_torque(ctrl.gains_at(s["level"] - 1), s["theta_d"], s["tau_ff"], s["q_ref"],
                                   s["dq_ref"], s["q"], s["dq"], s["theta"], s["dtheta"], s["integral"], ctrl.dt,
                                   ctrl.integral_limit, ctrl.tau_max, advance=advance)
        assert tau.shape == integral.shape == (2, B)
        assert np.array_equal(s["integral"], before)  # the caller's integral is not modified
        for j in range(2):
            for b in range(B):
                adv = True if advance is None else bool(advance[b])
                t_h, i_h = _hand_pid(cfg, s, j, b, adv)
                assert abs(tau[j, b] - t_h) <= LAW_TOL * max(1.0, abs(t_h)), (trial, j, b)
                assert abs(integral[j, b] - i_h) <= LAW_TOL, (trial, j, b)
                saturated += abs(t_h) == float(cfg["tau_max"][j])
        if advance is not None:  # a run that does not advance keeps its integral exactly
            assert np.array_equal(integral[:, ~advance], before[:, ~advance])
    assert saturated > 0  # the saturation was exercised


def test_the_simulators_controller_step_is_pid_torque_on_its_own_integrators():
    cfg = default_config()["controller"]
    ctrl = GainScheduledPID(nominal_arm(), cfg, float(cfg["rate"]))
    rng = np.random.default_rng(SEED + 1)
    B = 6
    ctrl.reset(B)
    integral = np.zeros((2, B))
    for _ in range(4):
        s = _random_state(rng, B)
        lvi = s["level"] - 1
        got = ctrl.step(s["theta_d"], s["tau_ff"], s["q_ref"], s["dq_ref"], lvi, s["q"], s["dq"], s["theta"],
                        s["dtheta"])
        want, integral = pid_torque(ctrl.gains_at(lvi), s["theta_d"], s["tau_ff"], s["q_ref"], s["dq_ref"], s["q"],
                                    s["dq"], s["theta"], s["dtheta"], integral, ctrl.dt, ctrl.integral_limit,
                                    ctrl.tau_max)
        assert np.array_equal(got, want) and np.array_equal(ctrl.integral, integral)
    # gains per joint and level straight from the table
    lvi = np.array([[0, 3, 2], [1, 1, 0]])
    g = ctrl.gains_at(lvi)
    for j in range(2):
        for b in range(3):
            assert list(g[j, b]) == [cfg[k][j][lvi[j, b]] for k in ("kp", "ki", "kd", "kt")]


def test_the_reactions_commands_equal_their_laws_by_hand():
    cfg = default_config()["controller"]
    ctrl = GainScheduledPID(nominal_arm(), cfg, float(cfg["rate"]))
    rng = np.random.default_rng(SEED + 2)
    B = 5
    lvi = rng.integers(0, 4, (2, B))
    g = ctrl.gains_at(lvi)
    grav, grav_h, th_h, push = (rng.normal(0, 2, (2, B)) for _ in range(4))
    dq, th, dth = rng.normal(0, 1, (2, B)), rng.normal(0, 1, (2, B)), rng.normal(0, 1, (2, B))
    stop, ret, zg = (stop_torque(g, grav_h, th_h, dq, th, dth), retract_torque(g, grav, push, dq, dth),
                     zero_g_torque(g, grav, dq, dth))
    for j in range(2):
        for b in range(B):
            kp, _, kd, kt = (float(cfg[k][j][lvi[j, b]]) for k in ("kp", "ki", "kd", "kt"))
            damp = kt * (dq[j, b] - dth[j, b])
            assert stop[j, b] == pytest.approx(grav_h[j, b] + kp * (th_h[j, b] - th[j, b]) - kd * dth[j, b] + damp,
                                               abs=LAW_TOL)
            assert ret[j, b] == pytest.approx(grav[j, b] + push[j, b] - kd * dth[j, b] + damp, abs=LAW_TOL)
            assert zg[j, b] == pytest.approx(grav[j, b] + damp, abs=LAW_TOL)
    lim = np.asarray(cfg["tau_max"])
    tau = rng.normal(0, 50, (2, B))
    assert np.array_equal(saturate(tau, lim), np.clip(tau, -lim[:, None], lim[:, None]))


@pytest.mark.parametrize("call, msg", [
    (lambda: pid_torque(np.zeros((2, 3)), *([np.zeros((2, 3))] * 9), 1e-3, 0.2, np.ones(2)),
     r"gains: expected shape \(2, 3, 4\)"),
    (lambda: rk4_step(lambda x: x, np.ones(2), 0.1, ((), ())), r"inputs: expected .* \(3 entries\), got 2"),
    (lambda: rk4_step(lambda x: x[0], (np.ones(2), np.ones(3)), 0.1), r"deriv: expected a derivative in 2 parts"),
])
def test_single_steps_refuse_bad_input(call, msg):
    with pytest.raises(DimensionError, match=msg):
        call()


def test_rk4_step_is_fourth_order_and_takes_inputs_at_start_middle_and_end():
    # dx/dt = -a(t) x with a(t) = 1 + t (a time-varying input); x(t) = exp(-(t + t^2 / 2))
    def run(n: int) -> float:
        h, x = 1.0 / n, np.array([1.0])
        for i in range(n):
            t = i * h
            x = rk4_step(lambda x, a: -a * x, x, h, ((1.0 + t,), (1.0 + t + 0.5 * h,), (1.0 + t + h,)))
        return float(x[0])

    exact = np.exp(-1.5)
    errors = [abs(run(n) - exact) for n in (10, 20, 40)]
    ratios = [errors[0] / errors[1], errors[1] / errors[2]]
    assert all(14.0 < r < 18.0 for r in ratios), ratios  # 2^4 = 16: fourth order
    assert errors[-1] < 1e-7


def test_rk4_step_on_a_state_in_parts_equals_each_part_alone():
    rng = np.random.default_rng(SEED + 3)
    A, Bm = rng.normal(0, 1, (3, 3)), rng.normal(0, 1, (2, 2))
    x, y = rng.normal(0, 1, 3), rng.normal(0, 1, 2)
    u = ((0.5,), (0.7,), (0.9,))
    both = rk4_step(lambda s, c: (c * (A @ s[0]), c * (Bm @ s[1])), (x, y), 0.05, u)
    alone = (rk4_step(lambda s, c: c * (A @ s), x, 0.05, u), rk4_step(lambda s, c: c * (Bm @ s), y, 0.05, u))
    assert isinstance(both, tuple) and all(np.array_equal(a, b) for a, b in zip(both, alone))
