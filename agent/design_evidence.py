"""The evidence when no PD in the design window stabilises every plant: the smallest closed-loop spectral radius
a PD in the window reaches (:func:`stabilisation_evidence`, :func:`min_spectral_radius`)."""

from __future__ import annotations

import numpy as np

from dobdrive.agent.design_frequency import _kd_scale
from dobdrive.agent.discretize import DiscreteTF


def _radius_batch(plant: DiscreteTF, kd: np.ndarray, kp: np.ndarray, pd_form: str) -> np.ndarray:
    """Closed-loop spectral radius for many (kd, kp): eigenvalues of the companion matrices, in one batch.

    The characteristic polynomial z D(z) + ((kp + kd') z - kd') N(z) is monic (N strictly proper).
    """
    kd_eff = np.asarray(kd, dtype=float) / _kd_scale(pd_form, plant.dt)
    kp = np.asarray(kp, dtype=float)
    den = np.asarray(plant.den)
    num = np.asarray(plant.num)
    base = np.polymul(den, [1.0, 0.0])
    p_kp = np.polymul(num, [1.0, 0.0])  # kp z N(z)
    p_kd = np.polymul(num, [1.0, -1.0])  # kd' (z - 1) N(z)
    width = base.size
    p_kp = np.concatenate([np.zeros(width - p_kp.size), p_kp])
    p_kd = np.concatenate([np.zeros(width - p_kd.size), p_kd])
    poly = base[None, :] + kp[:, None] * p_kp[None, :] + kd_eff[:, None] * p_kd[None, :]
    n = width - 1
    companion = np.zeros((kp.size, n, n))
    companion[:, 0, :] = -poly[:, 1:] / poly[:, :1]
    companion[:, np.arange(1, n), np.arange(n - 1)] = 1.0
    return np.max(np.abs(np.linalg.eigvals(companion)), axis=1)


def min_spectral_radius(plants, pd_form: str, window, n: int = 41, refine: int = 40) -> tuple[float, float, float, str]:
    """(radius, kd, kp, plant): the smallest, over PDs in ``window``, of the largest closed-loop spectral radius
    over ``plants`` (named), and the plant that has it there.

    A ``n`` x ``n`` grid of the window, then a pattern search from its best
    point (steps halved ``refine`` times), kept inside the window.  The result
    is what a PD in the window reaches (an upper bound of the true minimum).
    """
    kd0, kd1, kp0, kp1 = window
    kd_grid, kp_grid = np.meshgrid(np.linspace(kd0, kd1, n), np.linspace(kp0, kp1, n))
    kd_all, kp_all = kd_grid.ravel(), kp_grid.ravel()

    def worst(kd, kp):
        return np.max([_radius_batch(p, kd, kp, pd_form) for _, p in plants], axis=0)

    values = worst(kd_all, kp_all)
    best = int(np.argmin(values))
    kd, kp, radius = float(kd_all[best]), float(kp_all[best]), float(values[best])
    step = np.array([(kd1 - kd0) / (n - 1), (kp1 - kp0) / (n - 1)])
    for _ in range(refine):
        trial = np.array([[kd + s_kd * step[0], kp + s_kp * step[1]] for s_kd, s_kp in
                          ((1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (1, -1), (-1, 1), (-1, -1))])
        trial[:, 0] = np.clip(trial[:, 0], kd0, kd1)
        trial[:, 1] = np.clip(trial[:, 1], kp0, kp1)
        values = worst(trial[:, 0], trial[:, 1])
        k = int(np.argmin(values))
        if values[k] < radius:
            kd, kp, radius = float(trial[k, 0]), float(trial[k, 1]), float(values[k])
        else:
            step = step / 2.0
    radii = [float(_radius_batch(p, np.array([kd]), np.array([kp]), pd_form)[0]) for _, p in plants]
    return radius, kd, kp, plants[int(np.argmax(radii))][0]


def stabilisation_evidence(result) -> list[dict]:
    """Why no PD in the window stabilises every plant.

    For every plant that no PD in the window stabilises on its own: the
    smallest closed-loop spectral radius a PD in the window reaches for it
    (>= 1) and where.  If each plant alone is stabilisable but no PD
    stabilises all, one entry for the whole set: the smallest, over the
    window, of the largest radius over the plants, and which plant has it.
    ``result`` is a :class:`dobdrive.agent.design.DesignResult`.
    """
    window = result.window
    pd_form = result.spec.pd_form
    alone = [r for r in result.plants if r.stable.is_empty or r.stable.area <= 0.0]
    groups = [[(r.name, r.plant)] for r in alone] or [[(r.name, r.plant) for r in result.plants]]
    out = []
    for group in groups:
        radius, kd, kp, plant = min_spectral_radius(group, pd_form, window)
        out.append({"plant": plant, "plants": [name for name, _ in group], "min_spectral_radius": radius,
                    "at": {"kd": kd, "kp": kp}})
    return out
