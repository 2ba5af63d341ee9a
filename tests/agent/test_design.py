"""Tier 1: the parameter-space PD design (paper Section V) against python-control.

The regions come from boundary mapping (one linear equation per frequency).
Here they are checked point by point on grids with an independent path:
python-control's closed loop (poles), its ``stability_margins`` on the sampled
loop, cross-checked with a frequency-response phase margin, and the mixed
sensitivity from python-control's frequency response with the weights built as
python-control transfer functions.
"""

import math
import warnings

import control
import numpy as np
import pytest
from numpy.testing import assert_allclose

from dobdrive.agent import design
from dobdrive.agent.controllers.paper import PDGains
from dobdrive.agent.design import DesignError, DesignSpec, Weight
from dobdrive.agent.discretize import DiscreteTF, published_gn_z
from dobdrive.agent.params import EQ21, PAPER_BOX, TABLE1

DT = 0.01
DENSE = np.geomspace(1e-3, math.pi / DT * (1 - 1e-7), 6000)


def control_loop(plant: DiscreteTF, kd: float, kp: float, form: str):
    return PDGains(kp, kd, form).transfer_function(DT).to_control() * plant.to_control()


def truth(plant: DiscreteTF, kd: float, kp: float, spec: DesignSpec) -> dict:
    """Properties of (kd, kp) computed with python-control only."""
    loop = control_loop(plant, kd, kp, spec.pd_form)
    closed = control.feedback(loop, 1)
    stable = bool(np.max(np.abs(control.poles(closed))) < 1.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        margins = control.stability_margins(loop, returnall=True)
    pms = np.asarray(margins[1], dtype=float)
    wgc = np.asarray(margins[4], dtype=float)
    if wgc.size:
        # python-control 0.10 reports spurious discrete-time crossovers for these plants (poles at and
        # just outside z = 1): frequencies where |L| is 5-13, not 1.  Keep only the crossovers that
        # the loop's own frequency response confirms (DT margins there have a record of such problems:
        # python-control issues #465 and #523).
        at_wgc = np.abs(np.asarray(control.frequency_response(loop, wgc).complex).ravel())
        pms = pms[np.abs(at_wgc - 1.0) < 1e-3]
    pm_control = float(np.min(pms)) if pms.size else math.inf
    response = control.frequency_response(loop, DENSE)
    values = np.asarray(response.complex).ravel()
    # Independent frequency-response phase margin: every |L| = 1 crossing, refined by bisection on |L(e^{jwT})|.
    ctl = PDGains(kp, kd, spec.pd_form).transfer_function(DT)
    lz = lambda w: complex(ctl.freqresp(np.array([w]))[0] * plant.freqresp(np.array([w]))[0])  # noqa: E731
    mag = np.abs(values) - 1.0
    pm_fr = math.inf
    for i in np.nonzero(mag[:-1] * mag[1:] < 0)[0]:
        lo, hi = DENSE[i], DENSE[i + 1]
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            if (abs(lz(lo)) - 1.0) * (abs(lz(mid)) - 1.0) <= 0:
                hi = mid
            else:
                lo = mid
        pm_fr = min(pm_fr, math.degrees((np.angle(lz(lo)) + 2 * math.pi) % (2 * math.pi) - math.pi))
    ws_tf = control.tf(*spec.ws.coefficients())
    wt_tf = control.tf(*spec.wt.coefficients())
    ws = np.abs(np.asarray(control.frequency_response(ws_tf, DENSE).complex).ravel())
    wt = np.abs(np.asarray(control.frequency_response(wt_tf, DENSE).complex).ravel())
    ms_peak = float(np.max((ws + wt * np.abs(values)) / np.abs(1.0 + values)))
    return {"stable": stable, "pm_control": pm_control, "pm_fr": pm_fr, "ms_peak": ms_peak}


@pytest.mark.parametrize("form, pm_deg, crossover", [("backward", 24.0, 4.1), ("backward-ts", 100.8, 7.85)])
def test_paper_point_phase_margin(form, pm_deg, crossover):
    """docs/paper-notes.md s. 3: about 24 deg at 4.1 rad/s (backward), 101 deg at 7.9 rad/s (backward-ts)."""
    spec = DesignSpec(pd_form=form)
    gn = published_gn_z(DT)
    report = design.evaluate_point(gn, 0.07, 0.2, spec)
    ref = truth(gn, 0.07, 0.2, spec)
    assert report.stable and ref["stable"]
    assert report.phase_margin_deg == pytest.approx(pm_deg, abs=0.3)
    assert report.crossover_rps == pytest.approx(crossover, abs=0.05)
    assert report.phase_margin_deg == pytest.approx(ref["pm_control"], abs=0.05)
    assert report.phase_margin_deg == pytest.approx(ref["pm_fr"], abs=0.05)
    assert report.mixed_sensitivity_peak == pytest.approx(ref["ms_peak"], rel=2e-3)


def test_paper_point_classified_honestly():
    """Backward form: PM inside [20, 80] but |W_S S| + |W_T T| peaks at about 3; backward-ts: PM 101 deg, outside."""
    gn = published_gn_z(DT)
    backward = design.design_region([("nominal", gn)], DesignSpec(pd_form="backward"))
    scaled = design.design_region([("nominal", gn)], DesignSpec(pd_form="backward-ts"))
    point = (0.07, 0.2)
    assert backward.stable.contains(design.shapely_point(*point))
    assert backward.phase_margin.contains(design.shapely_point(*point))
    assert not backward.mixed_sensitivity.contains(design.shapely_point(*point))
    assert not backward.admissible.contains(design.shapely_point(*point))
    assert scaled.stable.contains(design.shapely_point(*point))
    assert not scaled.phase_margin.contains(design.shapely_point(*point))
    assert not scaled.admissible.contains(design.shapely_point(*point))
    # With analog weights the backward-ts point meets the mixed-sensitivity bound (peak 0.85 at Nyquist);
    # with ZOH-discretised weights it does not (the statement of docs/paper-notes.md s. 3 holds only for those).
    analog = design.evaluate_point(gn, *point, DesignSpec(pd_form="backward-ts"))
    zoh = design.evaluate_point(gn, *point, DesignSpec(pd_form="backward-ts", weight_method="zoh"))
    assert analog.mixed_sensitivity_peak < 1.0 < zoh.mixed_sensitivity_peak


def test_boundary_equations():
    """A mapped stability point puts a closed-loop root on the unit circle; a PM point has |L| = 1 at PM."""
    gn = published_gn_z(DT)
    for form in ("backward", "backward-ts"):
        spec = DesignSpec(pd_form=form)
        omega = np.array([0.7, 4.0, 30.0, 200.0])
        curves = design.boundary_curves(gn, spec, omega, (0, 1, 0, 1))
        complex_curve = curves.stability[-1]
        for w, (kd, kp) in zip(omega, complex_curve):
            roots = design.closed_loop_roots(gn, kd, kp, form)
            assert np.min(np.abs(roots - np.exp(1j * w * DT))) < 1e-6
        for w, (kd, kp) in zip(omega, curves.pm_min):
            loop = design.loop_response(gn, kd, kp, form, np.array([w]))[0]
            assert abs(loop) == pytest.approx(1.0, rel=1e-9)
            assert math.degrees(np.angle(loop)) == pytest.approx(-180.0 + 20.0, abs=1e-7)
        # z = 1 and z = -1 lines: kp = -D(1)/N(1) (= 0, double integrator) and kp + 2 kd' = -D(-1)/N(-1).
        assert_allclose(curves.stability[0][:, 1], 0.0, atol=1e-12)
        kd, kp = curves.stability[1][0]
        roots = design.closed_loop_roots(gn, kd, kp, form)
        assert np.min(np.abs(roots + 1.0)) < 1e-6


def _grid_check(name, plant, spec, result_window, region_of, n=13):
    """Every grid point clear of the boundaries is classified as python-control says."""
    kd0, kd1, kp0, kp1 = result_window
    mismatches, checked = [], 0
    for kd in np.linspace(kd0, kd1, n + 2)[1:-1]:
        for kp in np.linspace(kp0, kp1, n + 2)[1:-1]:
            ref = truth(plant, kd, kp, spec)
            assert ref["pm_control"] == pytest.approx(ref["pm_fr"], abs=0.5) or not ref["stable"]
            lo, hi = spec.pm_range_deg
            want = {
                "stable": ref["stable"],
                "phase_margin": ref["stable"] and lo <= ref["pm_control"] <= hi,
                "mixed_sensitivity": ref["stable"] and ref["ms_peak"] < 1.0,
            }
            for constraint, expected in want.items():
                region = region_of(constraint)
                margin = design.boundary_distance(region, kd, kp, result_window)
                if abs(margin) < 4e-3:  # on a boundary within the sampling of the curves: not decidable
                    continue
                checked += 1
                if (margin > 0) != expected:
                    mismatches.append((name, constraint, round(kd, 4), round(kp, 4), expected))
    assert checked > 3 * n * n * 0.8
    assert not mismatches, mismatches


@pytest.mark.parametrize("form", ["backward", "backward-ts"])
def test_regions_match_python_control_on_a_grid(form):
    spec = DesignSpec(pd_form=form)
    gn = published_gn_z(DT)
    result = design.design_region([("nominal", gn)], spec)
    region = result.plants[0]
    assert 0 < region.mixed_sensitivity.area < region.phase_margin.area < region.stable.area
    _grid_check("nominal", gn, spec, result.window, lambda c: getattr(region, c))
    # and zoomed in on the paper's point, where the PM and MS boundaries are close
    kd_scale = DT if form == "backward-ts" else 1.0
    zoom = (0.0, 3.0 * kd_scale, 0.0, 1.5)
    zoomed = design.design_region([("nominal", gn)], spec, window=zoom)
    _grid_check("nominal-zoom", gn, spec, zoom, lambda c: getattr(zoomed.plants[0], c))
    # and on the mixed-sensitivity region's own bounding box
    kd0, kp0, kd1, kp1 = region.mixed_sensitivity.bounds
    pad_kd, pad_kp = 0.15 * (kd1 - kd0), 0.15 * (kp1 - kp0)
    ms_box = (max(0.0, kd0 - pad_kd), kd1 + pad_kd, max(0.0, kp0 - pad_kp), kp1 + pad_kp)
    _grid_check("nominal-ms", gn, spec, ms_box, lambda c: getattr(region, c))


def test_vertices_intersection_and_table1_box():
    """Over the box the regions are the intersections of the vertices' regions, checked per vertex."""
    spec = DesignSpec()
    plants = design.box_plants(TABLE1, PAPER_BOX, DT)
    result = design.design_region(plants, spec)
    assert [name for name, _ in plants] == ["a", "b", "c", "d"]
    # the paper's point destabilises all four table1 corners
    for _, plant in plants:
        assert not truth(plant, 0.07, 0.2, spec)["stable"]
    assert not result.stable.contains(design.shapely_point(0.07, 0.2))
    for constraint in ("stable", "phase_margin", "mixed_sensitivity", "admissible"):
        meet = result.plants[0].__dict__[constraint]
        for plant_region in result.plants[1:]:
            meet = meet.intersection(plant_region.__dict__[constraint])
        assert result.region(constraint).symmetric_difference(meet).area < 1e-9 * max(meet.area, 1.0)
    (kd, kp), label = design.suggestion(result)
    assert label.startswith("stability, phase margin and mixed sensitivity")
    assert result.admissible.contains(design.shapely_point(kd, kp))
    for _, plant in plants:
        ref = truth(plant, kd, kp, spec)
        assert ref["stable"] and 20.0 <= ref["pm_control"] <= 80.0 and ref["ms_peak"] < 1.0
    # points of the box's grid check the same vertices
    _grid_check("table1-box-d", plants[3][1], spec, (0.0, 30.0, 0.0, 8.0), lambda c: result.plants[3].__dict__[c], n=9)


def test_bad_input():
    with pytest.raises(DesignError, match="pm: need 0 <= min < max"):
        DesignSpec(pm_range_deg=(80.0, 20.0))
    with pytest.raises(DesignError, match="pm: need 0 <= min < max"):
        DesignSpec(pm_range_deg=(30.0, 30.0))
    with pytest.raises(DesignError, match="ws: l must be a positive number"):
        Weight(0.0, 4.0, 5.0)
    with pytest.raises(DesignError, match="wt: w must be a positive number"):
        Weight(0.2, 1.8, -120.0, kind="complementary")
    with pytest.raises(DesignError, match="plant: must be strictly proper"):
        design.check_plant(DiscreteTF.from_coefficients((1.0, 0.5), (1.0, -0.5), DT))
    with pytest.raises(DesignError, match="plant: needs at least one pole"):
        design.check_plant(DiscreteTF.from_coefficients((2.0,), (1.0,), DT))
    with pytest.raises(DesignError, match="grid"):
        design.box_plants(EQ21, PAPER_BOX, DT, grid=1)


@pytest.mark.parametrize("method", ["analog", "tustin", "zoh"])
def test_mixed_sensitivity_boundary_points(method):
    """Every vertex of every per-frequency curve has |W_S S| + |W_T T| = 1 at its frequency."""
    spec = DesignSpec(weight_method=method)
    gn = published_gn_z(DT)
    omega = design.frequency_grid(DT, 120, 0.01)
    forbidden, allowed, infeasible = design.mixed_sensitivity_sets(gn, spec, omega, n_phase=16)
    assert not infeasible and forbidden and allowed
    w_s, w_t = design.weight_magnitudes(spec, omega, DT)
    kinds = {"star": 0, "blob": 0, "allowed": 0}
    rings = iter(forbidden + allowed)
    for i, w in enumerate(omega):
        ring = next(rings)
        kinds["allowed" if w_t[i] > 1 else ("star" if w_s[i] >= 1 else "blob")] += 1
        loop = np.array([design.loop_response(gn, kd, kp, "backward", np.array([w]))[0] for kd, kp in ring])
        value = design.mixed_sensitivity(loop, np.full(loop.shape, w), spec, DT)
        assert_allclose(value, 1.0, rtol=1e-7)
    assert all(count > 0 for count in kinds.values()), kinds
