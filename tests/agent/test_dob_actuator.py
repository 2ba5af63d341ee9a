"""Tier 2: the DOB with a nominal model that includes the steering actuator (``nominal_model = "with-actuator"``)
in the SISO harness, against the car behind the autoware-sample actuator at the paper's four corners.

Independent references: the plant is the textbook single-track car with the lag as a fifth state, discretised
by python-control's ``c2d`` (ZOH of the augmented system) and put behind the dead time by the harness's delay
line; the observer's structure (d^ = Q [G_m^-1 y - G_u z^-N u]) is rebuilt here from python-control's ``c2d`` of
the nominal car and of Q, and its closed loop with the plant is formed and solved by python-control in state space
(the delay as a shift register, so no polynomial of degree 30 is ever rooted).
"""

import control
import numpy as np
import pytest
from conftest import DT, context, simulate_siso_loop

from dobdrive.agent import design
from dobdrive.agent.actuator import AUTOWARE_SAMPLE
from dobdrive.agent.controllers.paper import PDCDOB, PDDOB
from dobdrive.agent.controllers.registry import (
    build_controller,
    controller_options,
    load_controller_class,
    resolve_controller,
)
from dobdrive.agent.discretize import DiscreteTF
from dobdrive.agent.errors import InputError
from dobdrive.agent.params import EQ21, MPS_PER_KMH, PAPER_BOX
from dobdrive.agent.road import EllipseRoad

TAU, STEPS = AUTOWARE_SAMPLE.time_constant_s, AUTOWARE_SAMPLE.dead_time_steps(DT)
WARM_UP_S, RUN_S = 40.0, 60.0


@pytest.fixture(scope="module")
def designed_pd():
    """(kd, kp) that `dobdrive design --vertices --actuator autoware-sample` suggests (eq21 box; its region is
    checked against python-control in test_design_actuator.py)."""
    plants = design.box_plants(EQ21, PAPER_BOX, DT, actuator=AUTOWARE_SAMPLE)
    return design.relaxed_suggestion(design.design_region(plants, design.DesignSpec())).point


def textbook_matrices(speed_mps, mass_kg, p=EQ21):
    """The textbook single-track car in the path frame, states [beta, r, dpsi, y], inputs [steering, curvature]
    (written here, not dobdrive's model)."""
    v, m = speed_mps, mass_kg
    cf, cr, lf, lr = p.cornering_stiffness_front_npr, p.cornering_stiffness_rear_npr, p.cg_to_front_axle_m, p.cg_to_rear_axle_m
    inertia, ls = p.yaw_inertia_kgm2, p.preview_distance_m
    a = np.array([[-(cr + cf) / (m * v), -1 + (cr * lr - cf * lf) / (m * v * v), 0, 0],
                  [(cr * lr - cf * lf) / inertia, -(cr * lr * lr + cf * lf * lf) / (inertia * v), 0, 0],
                  [0, 1, 0, 0],
                  [v, ls, v, 0]])
    b = np.array([[cf / (m * v), 0], [cf * lf / inertia, 0], [0, -v], [0, -ls * v]])
    return a, b


def lagged_car_ss(speed_mps, mass_kg, tau):
    """Continuous car behind a first-order lag: states [beta, r, dpsi, y, delta], input the lag's target."""
    a, b = textbook_matrices(speed_mps, mass_kg)
    a5 = np.zeros((5, 5))
    a5[:4, :4] = a
    a5[:4, 4] = b[:, 0]
    a5[4, 4] = -1.0 / tau
    b5 = np.zeros((5, 1))
    b5[4, 0] = 1.0 / tau
    c5 = np.zeros((1, 5))
    c5[0, 3] = 1.0
    return control.ss(a5, b5, c5, 0)


def shift_register(n):
    """z^-n in state space (exact zeros and ones)."""
    a = np.diag(np.ones(n - 1), -1)
    b = np.zeros((n, 1))
    b[0, 0] = 1.0
    c = np.zeros((1, n))
    c[0, -1] = 1.0
    return control.ss(a, b, c, 0, DT)


def harness_plant(corner):
    """G_A without its delay as a DiscreteTF for the harness (python-control's c2d, then its ss2tf)."""
    sys_d = control.c2d(lagged_car_ss(corner.speed_kmh * MPS_PER_KMH, corner.mass_kg, TAU), DT, "zoh")
    tf = control.ss2tf(sys_d)
    return DiscreteTF.from_coefficients(np.ravel(tf.num[0][0]), np.ravel(tf.den[0][0]), DT), sys_d


def curvature_disturbance(corner):
    """The ellipse's curvature at the output, y_rho = G_rho(z) rho (superposition: the plant is linear), after a
    WARM_UP_S arc at the start curvature (the steady start of paper-delay / real-car). Returns (d, first index)."""
    v = corner.speed_kmh * MPS_PER_KMH
    a, b = textbook_matrices(v, corner.mass_kg)
    sys_d = control.c2d(control.ss(a, b[:, 1:2], np.array([[0, 0, 0, 1.0]]), 0), DT, "zoh")
    road = EllipseRoad()
    n_warm, n_run = int(round(WARM_UP_S / DT)), int(round(RUN_S / DT))
    rho = np.concatenate([np.full(n_warm, road.curvature_along(np.array([0.0]))[0]),
                          road.curvature_along(np.arange(n_run) * DT * v)])
    response = control.forced_response(sys_d, U=rho)
    return np.ravel(response.outputs), n_warm


def build(name, **options):
    spec = resolve_controller(name)
    return build_controller(spec, load_controller_class(spec), context(), options)


def independent_dob(kd, kp, tau_n=TAU, steps=STEPS, tau_q=0.5):
    """K(z) from y to u (r = 0) of the with-actuator DOB, rebuilt from python-control pieces: returns an ss."""
    nominal = control.c2d(lagged_car_ss(60 * MPS_PER_KMH, 2000.0, tau_n), DT, "zoh")
    tf = control.ss2tf(nominal)
    num, den = np.ravel(tf.num[0][0]), np.ravel(tf.den[0][0])
    num = np.trim_zeros(np.where(np.abs(num) < 1e-14 * np.max(np.abs(num)), 0.0, num), "f")
    zeros = np.roots(num)
    bad = zeros[np.abs(zeros) >= 1.0]
    assert bad.size == 1 and -4.0 < bad[0].real < -3.0  # the sampling zero of relative degree 3
    g_u_num = np.real(np.poly(bad)) / np.real(np.polyval(np.poly(bad), 1.0))
    g_m_num = np.polymul(np.real(np.poly(zeros[np.abs(zeros) < 1.0])), [num[0] * np.polyval(np.poly(bad), 1.0), 0.0])
    q = control.c2d(control.tf([1.0], np.polymul(np.polymul([tau_q, 1], [tau_q, 1]), [tau_q, 1])), DT, "zoh")
    q_over_gm = control.ss(q * control.tf(den, g_m_num, DT))
    q_gu = control.ss(q * control.tf(g_u_num, [1.0, 0.0], DT)) * shift_register(steps)
    unity = control.ss([], [], [], [[1.0]], DT)
    return control.feedback(unity, q_gu, sign=1) * (pd_ss(kd, kp) + q_over_gm)


def pd_ss(kd, kp):
    """C(z) = kp + kd (1 - z^-1), from y's error to u."""
    return control.ss(control.tf([kp + kd, -kd], [1.0, 0.0], DT))


def closed_loop(plant_ss_d, controller_ss):
    """S = 1 / (1 + P z^-N K): output disturbance -> y, in state space."""
    unity = control.ss([], [], [], [[1.0]], DT)
    return control.feedback(unity, plant_ss_d * shift_register(STEPS) * controller_ss)


def spectral_radius(sys):
    return float(np.max(np.abs(np.linalg.eigvals(sys.A))))


def rms(y):
    return float(np.sqrt(np.mean(y * y)))


@pytest.mark.parametrize("corner", PAPER_BOX.corners(), ids=lambda c: c.name)
def test_with_actuator_dob_in_the_harness(corner, designed_pd):
    """At each corner behind the autoware-sample actuator, with the designed PD underneath: the closed loops
    are stable (python-control), the harness (the controller objects, built through the registry) follows
    python-control's closed loop of the documented structure, and the DOB still helps (PD+DOB RMS below PD's
    under the ellipse's curvature; the ratios are in the README)."""
    kd, kp = designed_pd
    plant_tf, plant_ss = harness_plant(corner)
    d, start = curvature_disturbance(corner)
    pd = build("pd", kp=kp, kd=kd)
    dob = build("pd+dob", kp=kp, kd=kd, nominal_model="with-actuator")
    y_pd = simulate_siso_loop(plant_tf, pd, np.zeros(d.size), d, delay_steps=STEPS)
    y_dob = simulate_siso_loop(plant_tf, dob, np.zeros(d.size), d, delay_steps=STEPS)
    s_pd = closed_loop(plant_ss, pd_ss(kd, kp))
    s_dob = closed_loop(plant_ss, independent_dob(kd, kp))
    assert spectral_radius(s_pd) < 1.0 and spectral_radius(s_dob) < 1.0
    # The harness runs the plant as a transfer function, whose double integrator sits at 1 +- delta (a double
    # root's rounding, delta ~ 1e-6 here): over n steps that mode departs from python-control's state-space one
    # by about (delta n)^2 relative, which bounds the comparison.
    delta = float(np.max(np.sort(np.abs(plant_tf.poles() - 1.0))[:2]))
    tolerance = (delta * d.size) ** 2 + 1e-9
    for y, s_loop in ((y_pd, s_pd), (y_dob, s_dob)):
        reference = np.ravel(control.forced_response(s_loop, U=d).outputs)
        assert np.max(np.abs(y - reference)) <= tolerance * np.max(np.abs(reference))
    assert rms(y_dob[start:]) < rms(y_pd[start:])


def test_with_actuator_q_is_robust_to_the_actuator_box(designed_pd):
    """The default Q (tau_q = 0.5 s) keeps the loop stable when the real actuator is anywhere in the actuator box
    (tau 0.2-0.35 s, dead time 0.2-0.3 s) at every corner; a faster Q (tau_q = 0.3 s) does not: the reason
    for the default (python-control closed loops of the independently rebuilt observer)."""
    kd, kp = designed_pd
    radii = {0.5: [], 0.3: []}
    for corner in PAPER_BOX.corners():
        for tau in (0.2, 0.27, 0.35):
            plant = control.c2d(lagged_car_ss(corner.speed_kmh * MPS_PER_KMH, corner.mass_kg, tau), DT, "zoh")
            for steps in (20, 24, 30):
                for tau_q in radii:
                    unity = control.ss([], [], [], [[1.0]], DT)
                    loop = control.feedback(unity, plant * shift_register(steps) * independent_dob(kd, kp, tau_q=tau_q))
                    radii[tau_q].append(spectral_radius(loop))
    assert max(radii[0.5]) < 1.0
    assert max(radii[0.3]) > 1.0


def test_with_actuator_without_an_actuator_is_the_params_dob():
    """No lag and no dead time: the with-actuator DOB is the paper's structure on the params model with eq. 22."""
    ours = PDDOB(context(), nominal_model="with-actuator", nominal_time_constant_s=0.0, nominal_dead_time_s=0.0)
    params = PDDOB(context(), nominal_model="params")
    assert ours.q_filter == params.q_filter
    assert ours._q_over_gn.tf == params._q_over_gn.tf and ours._q_u.tf == params._q_u.tf


def test_with_actuator_options_through_the_registry():
    spec = resolve_controller("pd+dob")
    named, _ = controller_options(load_controller_class(spec))
    assert {"nominal_time_constant_s", "nominal_dead_time_s", "q_time_constant_s"} <= set(named)
    dob = build("pd+dob", nominal_model="with-actuator", nominal_dead_time_s=0.1, nominal_time_constant_s=0.1)
    assert dob.nominal_dead_time_steps == 10 and dob._q_u.tf.order == 3 + 1 + 10  # Q, G_u, z^-10
    assert dob.state_space()[0].shape == (1 + dob._q_over_gn.tf.order + dob._q_u.tf.order,) * 2


@pytest.mark.parametrize("options, message", [
    ({"nominal_model": "with-actuator", "nominal_dead_time_s": 0.245},
     r"^nominal_dead_time_s: must be a whole number of samples of 0\.01 s"),
    ({"nominal_model": "with-actuator", "nominal_time_constant_s": -0.1}, r"^nominal_time_constant_s: must be in \[0, 10\]"),
    ({"nominal_model": "with-actuator", "q_time_constant_s": 0.0}, r"^q_time_constant_s: must be in \(0, 10\] s"),
    ({"nominal_model": "with-actuator", "q_time_constant_s": "fast"}, r"^q_time_constant_s: must be a number"),
    ({"nominal_model": "with-actuator", "discretization": "tustin"}, r"^discretization: nominal_model = with-actuator needs zoh"),
    ({"nominal_dead_time_s": 0.24}, r"^nominal_dead_time_s: only with nominal_model = with-actuator"),
])
def test_with_actuator_bad_options(options, message):
    with pytest.raises(InputError, match=message):
        PDDOB(context(), **options)


def test_cdob_refuses_with_actuator():
    with pytest.raises(InputError, match=r"^nominal_model: unknown value 'with-actuator'"):
        PDCDOB(context(), nominal_model="with-actuator")


def test_paper_dob_on_the_designed_pd_is_not_enough(designed_pd):
    """The README's comparison: the paper's pd+dob (published G_n, eq. 22) on the same PD behind the same actuator
    is stable at a, b and d but not at c (python-control's closed loop with the controller's own state space),
    and at a and b its RMS is below the with-actuator DOB's."""
    kd, kp = designed_pd
    unity = control.ss([], [], [], [[1.0]], DT)
    radii, better = {}, {}
    for corner in PAPER_BOX.corners():
        plant_tf, plant_ss = harness_plant(corner)
        paper = build("pd+dob", kp=kp, kd=kd)
        a, b, c, d = paper.state_space()
        y_to_u = control.ss(a, b.reshape(-1, 1), c.reshape(1, -1), d, DT)
        radii[corner.name] = spectral_radius(control.feedback(unity, plant_ss * shift_register(STEPS) * (-1 * y_to_u)))
        if corner.name in "ab":
            dist, start = curvature_disturbance(corner)
            ours = build("pd+dob", kp=kp, kd=kd, nominal_model="with-actuator")
            y_paper = simulate_siso_loop(plant_tf, paper, np.zeros(dist.size), dist, delay_steps=STEPS)
            y_ours = simulate_siso_loop(plant_tf, ours, np.zeros(dist.size), dist, delay_steps=STEPS)
            better[corner.name] = rms(y_paper[start:]) < rms(y_ours[start:])
    assert radii["a"] < 1.0 and radii["b"] < 1.0 and radii["d"] < 1.0 < radii["c"], radii
    assert better == {"a": True, "b": True}
