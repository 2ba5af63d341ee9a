"""Design a robust PD for the ``table1`` car over the box's corners, then sweep the box with it.

Run: ``python scenarios/examples/robust_design_and_sweep.py`` (about 15 s on two cores).
"""

from dobdrive.agent import design
from dobdrive.agent.params import PAPER_BOX, TABLE1
from dobdrive.scenarios.sweep import Axis, SweepSpec, dob_ratio_check, run_sweep, worst_cases


def main() -> None:
    plants = design.box_plants(TABLE1, PAPER_BOX, 0.01)  # G(z) at corners a-d
    result = design.design_region(plants, design.DesignSpec(pd_form="backward", pm_range_deg=(20.0, 80.0)))
    (kd, kp), meets = design.suggestion(result)
    print(f"admissible area {result.admissible.area:.3g}; suggested kd = {kd:.4g}, kp = {kp:.4g} (meets {meets})")

    spec = SweepSpec("paper-ellipse", ("pd", "pd+dob"),
                     grid=(Axis("speed_kmh", 50.0, 90.0, 5), Axis("mass_kg", 1600.0, 3200.0, 5)),
                     overrides=(("kd", kd), ("kp", kp), ("params", "table1")))
    outcome = run_sweep(spec, workers=2, progress=False)
    for name, worst in worst_cases(outcome.rows, spec.controllers).items():
        row = worst["worst"]
        print(f"{name}: worst RMS {row['rms_lateral_m']:.4f} m at {row['speed_kmh']:g} km/h, {row['mass_kg']:g} kg; "
              f"{len(worst['unstable'])} unstable")
    ratio = dob_ratio_check(outcome.rows)
    print(f"PD+DOB / PD: {ratio['min_ratio']:.2f}-{ratio['max_ratio']:.2f}")


if __name__ == "__main__":
    main()
