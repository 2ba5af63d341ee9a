"""Tier 1: the parameter-space design with the steering actuator in the loop, against python-control.

The plant behind the actuator is G_A(z) = ZOH{G(s) / (tau s + 1)} z^-N.  The references here are built with
python-control only: ``c2d`` of the series system (``control.c2d(G * 1/(tau s + 1), Ts, 'zoh')``) or of the
car with the lag as a fifth state, the dead time as a pure delay (a shift register in state space, so no
polynomial of degree 30 is rooted), the closed loop with the PD by ``control.feedback`` and its poles from the
state matrix; phase margins and the mixed-sensitivity peak from python-control's evaluation of the loop.
"""

import math

import control
import numpy as np
import pytest

from dobdrive.agent import design
from dobdrive.agent.actuator import AUTOWARE_SAMPLE, ActuatorParams
from dobdrive.agent.design import DesignError, DesignSpec
from dobdrive.agent.discretize import derived_gn_s, minimum_phase_split, zoh_with_actuator
from dobdrive.agent.params import EQ21, MPS_PER_KMH, PAPER_BOX, TABLE1

DT = 0.01
STEPS = AUTOWARE_SAMPLE.dead_time_steps(DT)
TAU = AUTOWARE_SAMPLE.time_constant_s
DENSE = np.geomspace(1e-2, math.pi / DT * (1 - 1e-7), 4000)


def car_behind_lag(params, speed_kmh, mass_kg, tau):
    """python-control: the continuous car G(s) (eq. 5 from dobdrive's parameter set) in series with 1/(tau s+1),
    discretised by c2d (ZOH) as one state-space system."""
    num_s, den_s = derived_gn_s(params, speed_kmh * MPS_PER_KMH, mass_kg)
    series = control.ss(control.tf(list(num_s), list(den_s)))
    if tau > 0:
        series = series * control.ss(control.tf([1.0], [tau, 1.0]))
    return control.c2d(series, DT, "zoh")


def shift_register(n):
    a = np.diag(np.ones(n - 1), -1) if n > 1 else np.zeros((1, 1))
    b = np.zeros((n, 1))
    b[0, 0] = 1.0
    c = np.zeros((1, n))
    c[0, -1] = 1.0
    return control.ss(a, b, c, 0, DT)


def pd_ss(kd, kp):
    return control.ss(control.tf([kp + kd, -kd], [1.0, 0.0], DT))


def reference_stable(plant_d, steps, kd, kp):
    loop = plant_d * shift_register(steps) * pd_ss(kd, kp) if steps else plant_d * pd_ss(kd, kp)
    closed = control.feedback(loop, 1)
    return bool(np.max(np.abs(np.linalg.eigvals(closed.A))) < 1.0)


def plant_response(plant_d, omega):
    """python-control's frequency response of the delay-free plant (vectorised)."""
    return np.ravel(control.frequency_response(plant_d, omega).complex)


def reference_loop(g, steps, kd, kp, omega):
    """L(e^{jwT}) = C G e^{-jwTN} from python-control's G at ``omega``."""
    z = np.exp(1j * omega * DT)
    return (kp + kd * (1 - 1 / z)) * g * z ** (-steps)


def reference_pm(plant_d, steps, kd, kp, g_dense=None):
    """Smallest phase margin [deg] over all |L| = 1 crossings, refined by bisection on python-control's L."""
    g_dense = plant_response(plant_d, DENSE) if g_dense is None else g_dense
    loop = reference_loop(g_dense, steps, kd, kp, DENSE)
    mag = np.abs(loop) - 1.0
    pm = math.inf

    def at(w):
        return reference_loop(complex(np.squeeze(plant_d(np.exp(1j * w * DT)))), steps, kd, kp, np.array([w]))[0]

    for i in np.nonzero(mag[:-1] * mag[1:] < 0)[0]:
        lo, hi = DENSE[i], DENSE[i + 1]
        for _ in range(30):
            mid = 0.5 * (lo + hi)
            lo, hi = (lo, mid) if (abs(at(lo)) - 1.0) * (abs(at(mid)) - 1.0) <= 0 else (mid, hi)
        pm = min(pm, math.degrees((np.angle(at(lo)) + 2 * math.pi) % (2 * math.pi) - math.pi))
    return pm


def reference_ms_peak(g_dense, steps, kd, kp, spec):
    loop = reference_loop(g_dense, steps, kd, kp, DENSE)
    ws = np.abs(np.ravel(control.frequency_response(control.tf(*spec.ws.coefficients()), DENSE).complex))
    wt = np.abs(np.ravel(control.frequency_response(control.tf(*spec.wt.coefficients()), DENSE).complex))
    return float(np.max((ws + wt * np.abs(loop)) / np.abs(1.0 + loop)))


def double_root_error(plant, kd, kp):
    """Rounding error bound of the largest root of z D + ((kp + kd) z - kd) N if it is (nearly) double."""
    poly = np.polyadd(np.polymul(plant.den, [1.0, 0.0]), np.polymul(plant.num, [kp + kd, -kd]))
    roots = np.roots(poly)
    root = roots[np.argmax(np.abs(roots))]
    scale = np.sum(np.abs(poly) * np.abs(root) ** np.arange(poly.size - 1, -1, -1))
    return math.sqrt(2 * np.finfo(float).eps * scale / abs(np.polyval(np.polyder(poly, 2), root)))


def near_one(poles):
    """Distance from z = 1 of the two poles nearest to it (the double integrator's, displaced by rounding)."""
    return float(np.max(np.sort(np.abs(np.asarray(poles) - 1.0))[:2]))


@pytest.mark.parametrize("speed_kmh, mass_kg, tau, steps", [(50, 1600, 0.27, 24), (90, 3200, 0.27, 24),
                                                            (60, 2000, 0.0, 10), (90, 1600, 0.35, 0)])
def test_zoh_with_actuator_matches_python_control(speed_kmh, mass_kg, tau, steps):
    """G_A(z) against control.c2d(G * 1/(tau s + 1), Ts, 'zoh') * z^-N, on the unit circle."""
    num_s, den_s = derived_gn_s(EQ21, speed_kmh * MPS_PER_KMH, mass_kg)
    ours = zoh_with_actuator(num_s, den_s, DT, tau, steps)
    series = control.tf(list(num_s), list(den_s)) * (control.tf([1.0], [tau, 1.0]) if tau else 1)
    theirs = control.c2d(series, DT, "zoh") * control.tf([1.0], [1.0] + [0.0] * steps, DT)
    assert ours.order == len(den_s) - 1 + (tau > 0) + steps
    assert np.sum(ours.poles() == 0.0) >= steps  # the dead time is exactly N poles at z = 0 (no Pade)
    z = np.exp(1j * DENSE * DT)
    ref = np.ravel(control.frequency_response(theirs, DENSE).complex)
    # Conditioning of the comparison: each side puts the double integrator's poles at 1 +- delta (rounding of
    # a double root: delta ~ sqrt(eps)), which moves G by about delta^2 / |z - 1|^2 relative; elsewhere the two
    # agree to rounding of the coefficients.
    delta2 = near_one(ours.poles()) ** 2 + near_one(control.poles(theirs)) ** 2
    tolerance = 4.0 * delta2 / np.abs(z - 1.0) ** 2 + 1e-9
    assert np.all(np.abs(ours.freqresp(DENSE) / ref - 1.0) <= tolerance)
    if tau:
        # ... and it is not the product of separately discretised factors
        split = control.c2d(control.tf(list(num_s), list(den_s)), DT, "zoh") * control.c2d(
            control.tf([1.0], [tau, 1.0]), DT, "zoh")
        assert np.max(np.abs(np.ravel(control.frequency_response(split, DENSE).complex)
                             * z ** (-steps) / ref - 1.0)) > 0.1


def test_minimum_phase_split():
    """The car behind a lag (relative degree 3) has a sampling zero outside the unit circle; the split keeps
    the product, unit DC gain for G_u and a minimum-phase G_m of the same relative degree."""
    num_s, den_s = derived_gn_s(EQ21, 60 * MPS_PER_KMH, 2000.0)
    plant = zoh_with_actuator(num_s, den_s, DT, TAU)
    g_m, g_u = minimum_phase_split(plant)
    zeros = np.roots(plant.trimmed_num())
    assert np.sum(np.abs(zeros) >= 1.0) == 1 and -4.0 < zeros[np.argmax(np.abs(zeros))].real < -3.0
    assert g_u.dc_gain() == pytest.approx(1.0, abs=1e-12)
    assert np.all(np.abs(np.roots(g_m.trimmed_num())) < 1.0)
    assert len(g_m.trimmed_num()) == len(plant.trimmed_num())
    w = np.geomspace(0.1, 300, 50)
    assert np.allclose(g_m.freqresp(w) * g_u.freqresp(w), plant.freqresp(w), rtol=1e-10)
    same, unit = minimum_phase_split(zoh_with_actuator((1.0,), (1.0, 1.0), DT))
    assert unit.order == 0 and same.num == zoh_with_actuator((1.0,), (1.0, 1.0), DT).num


@pytest.fixture(scope="module")
def actuator_design():
    plants = design.box_plants(EQ21, PAPER_BOX, DT, actuator=AUTOWARE_SAMPLE)
    return plants, design.design_region(plants, DesignSpec())


def test_actuator_regions_match_python_control_on_a_grid(actuator_design):
    """Stability and PM regions of each vertex against python-control's closed loop at grid points inside and
    outside; the admissible region is empty because no stable point meets the mixed-sensitivity bound."""
    plants, result = actuator_design
    spec = result.spec
    corners = {c.name: c for c in PAPER_BOX.corners()}
    mismatches, inside, outside = [], 0, 0
    for region in result.plants:
        corner = corners[region.name]
        plant_d = car_behind_lag(EQ21, corner.speed_kmh, corner.mass_kg, TAU)
        g_dense = plant_response(plant_d, DENSE)
        kd0, kp0, kd1, kp1 = region.stable.bounds
        box = (0.0, 1.2 * kd1, 0.0, 1.2 * kp1)
        for kd in np.linspace(box[0], box[1], 9)[1:]:
            for kp in np.linspace(box[2], box[3], 9)[1:]:
                stable = reference_stable(plant_d, STEPS, kd, kp)
                pm = reference_pm(plant_d, STEPS, kd, kp, g_dense) if stable else -math.inf
                for constraint, expected in (("stable", stable), ("phase_margin", stable and 20 <= pm <= 80)):
                    margin = design.boundary_distance(getattr(region, constraint), kd, kp, box)
                    if abs(margin) < 4e-3:  # within the curves' sampling of a boundary: not decidable
                        continue
                    inside += expected
                    outside += not expected
                    if (margin > 0) != expected:
                        mismatches.append((region.name, constraint, kd, kp, expected))
                if stable:
                    assert reference_ms_peak(g_dense, STEPS, kd, kp, spec) > 1.0
    assert inside > 40 and outside > 40
    assert not mismatches, mismatches
    assert result.admissible.is_empty and result.mixed_sensitivity.area == 0.0
    assert not any(r.mixed_sensitivity_infeasible for r in result.plants)


def test_relaxed_suggestion_drops_mixed_sensitivity(actuator_design):
    """With the autoware-sample actuator no PD meets every constraint; dropping mixed sensitivity is enough, and
    python-control confirms the suggestion's stability and PM range at every vertex."""
    plants, result = actuator_design
    choice = design.relaxed_suggestion(result)
    assert not choice.all_constraints and choice.dropped == ("mixed sensitivity",)
    assert choice.pm_range_deg == (20.0, 80.0)
    kd, kp = choice.point
    for corner in PAPER_BOX.corners():
        plant_d = car_behind_lag(EQ21, corner.speed_kmh, corner.mass_kg, TAU)
        assert reference_stable(plant_d, STEPS, kd, kp)
        assert 20.0 <= reference_pm(plant_d, STEPS, kd, kp) <= 80.0
    # the same plants without the actuator: a far larger region, and every constraint met
    ideal = design.design_region(design.box_plants(EQ21, PAPER_BOX, DT), DesignSpec())
    assert ideal.stable.area > 1000 * result.stable.area
    assert design.relaxed_suggestion(ideal).all_constraints


def test_relaxation_lowers_the_phase_margin_bound(actuator_design):
    plants, _ = actuator_design
    result = design.design_region(plants, DesignSpec(pm_range_deg=(60.0, 62.0)))
    assert result.phase_margin.is_empty
    choice = design.relaxed_suggestion(result, pm_step_deg=5.0)
    assert choice.dropped[0] == "mixed sensitivity" and choice.dropped[1].startswith("phase-margin lower bound 60 -> ")
    low, high = choice.pm_range_deg
    assert high == 62.0 and low < 60.0 and (60.0 - low) % 5.0 == 0.0
    kd, kp = choice.point
    pms = []
    for corner in PAPER_BOX.corners():
        plant_d = car_behind_lag(EQ21, corner.speed_kmh, corner.mass_kg, TAU)
        pms.append(reference_pm(plant_d, STEPS, kd, kp))
    assert all(low - 0.5 <= pm <= high + 0.5 for pm in pms), pms  # 0.5 deg: the mapped curves' sampling
    assert min(pms) < 60.0  # the relaxation was needed at this point


def test_no_stabilising_pd_evidence():
    """table1 behind the autoware-sample actuator: corners b, c, d (open-loop unstable) cannot be stabilised by a
    PD in the window; the evidence's spectral radius is python-control's closed loop at the reported point."""
    plants = design.box_plants(TABLE1, PAPER_BOX, DT, actuator=AUTOWARE_SAMPLE)
    result = design.design_region(plants, DesignSpec())
    choice = design.relaxed_suggestion(result)
    assert choice.point is None and choice.dropped[-1] == "phase margin"
    assert [e["plant"] for e in choice.unstabilisable] == ["b", "c", "d"]
    corners = {c.name: c for c in PAPER_BOX.corners()}
    kd0, kd1, kp0, kp1 = result.window
    for entry in choice.unstabilisable:
        corner = corners[entry["plant"]]
        plant_d = car_behind_lag(TABLE1, corner.speed_kmh, corner.mass_kg, TAU)
        closed = control.feedback(plant_d * shift_register(STEPS) * pd_ss(entry["at"]["kd"], entry["at"]["kp"]), 1)
        radius = float(np.max(np.abs(np.linalg.eigvals(closed.A))))
        # dobdrive roots the degree-30 closed-loop polynomial; where the radius is smallest two roots meet (a
        # double root), whose error is about sqrt(2 eps sum|a_i||r|^i / |p''(r)|) (second-order perturbation)
        assert entry["min_spectral_radius"] == pytest.approx(radius, abs=10 * double_root_error(
            plants[ord(entry["plant"]) - ord("a")][1], entry["at"]["kd"], entry["at"]["kp"]))
        assert radius > 1.0
        # and no PD of a coarse grid of the window does better (python-control)
        for kd in np.linspace(kd0, kd1, 7):
            for kp in np.linspace(kp0, kp1, 7):
                assert not reference_stable(plant_d, STEPS, kd, kp)


def test_actuator_box_vertices():
    """--actuator-box: every (speed, mass) vertex crossed with every (min, max) of the actuator's fields."""
    box = design.parse_actuator_box(["time_constant_s=0.2:0.35", "dead_time_s=0.2:0.3"])
    assert box == (("time_constant_s", 0.2, 0.35), ("dead_time_s", 0.2, 0.3))
    plants = design.box_plants(EQ21, PAPER_BOX, DT, actuator=AUTOWARE_SAMPLE, actuator_box=box)
    assert len(plants) == 16 and plants[0][0] == "a tau=0.2 Td=0.2" and plants[-1][0] == "d tau=0.35 Td=0.3"
    assert {p.order for _, p in plants} == {5 + 20, 5 + 30}
    result = design.design_region(plants, DesignSpec())
    choice = design.relaxed_suggestion(result)
    kd, kp = choice.point
    corners = {c.name: c for c in PAPER_BOX.corners()}
    for name, _ in plants:
        corner, tau_text, td_text = name.split()
        tau, steps = float(tau_text.split("=")[1]), round(float(td_text.split("=")[1]) / DT)
        assert reference_stable(car_behind_lag(EQ21, corners[corner].speed_kmh, corners[corner].mass_kg, tau),
                                steps, kd, kp), name


@pytest.mark.parametrize("words, message", [
    (["time_constant_s=0.35:0.2"], "actuator_box.time_constant_s: need min <= max (got 0.35:0.2)"),
    (["mass_kg=1:2"], "actuator_box: 'mass_kg' is not an actuator field (allowed: dead_time_s, time_constant_s)"),
    (["rate_limit_rps=1:5"], "actuator_box.rate_limit_rps: nonlinear"),
    (["time_constant_s=0.2"], "actuator_box.time_constant_s: expected MIN:MAX"),
    (["time_constant_s"], "actuator_box: expected FIELD=MIN:MAX"),
    (["dead_time_s=0.1:0.2", "dead_time_s=0.1:0.3"], "actuator_box.dead_time_s: given twice"),
])
def test_actuator_box_bad_input(words, message):
    with pytest.raises(DesignError, match="^" + message.replace("(", r"\(").replace(")", r"\)")):
        design.parse_actuator_box(words)


def test_dead_time_must_be_whole_samples():
    with pytest.raises(DesignError, match=r"^actuator\.dead_time_s: must be a whole number of samples of 0\.01 s"):
        design.box_plants(EQ21, PAPER_BOX, DT, actuator=ActuatorParams(dead_time_s=0.245))
    box = design.parse_actuator_box(["dead_time_s=0.2:0.305"])
    with pytest.raises(DesignError, match=r"^actuator_box\.dead_time_s: must be a whole number of samples"):
        design.box_plants(EQ21, PAPER_BOX, DT, actuator=AUTOWARE_SAMPLE, actuator_box=box)
    box = design.parse_actuator_box(["time_constant_s=-0.1:0.2"])
    with pytest.raises(DesignError, match=r"^actuator_box\.time_constant_s: must be in \[0, 10\] s"):
        design.box_plants(EQ21, PAPER_BOX, DT, actuator=AUTOWARE_SAMPLE, actuator_box=box)
