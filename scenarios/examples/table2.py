"""Table II in ten lines: PD vs PD+DOB at the four corners of the uncertainty box."""

from dobdrive.scenarios import load_scenario, run_case

scenario = load_scenario("paper-ellipse")
for case in scenario.case_scenarios():
    pd = run_case(case, "pd")
    dob = run_case(case, "pd+dob")
    ratio = dob.rms_lateral_m / pd.rms_lateral_m
    print(f"{case.speed_kmh:4.0f} km/h {case.mass_kg:5.0f} kg  PD {pd.rms_lateral_m:.4f} m  "
          f"PD+DOB {dob.rms_lateral_m:.4f} m  ratio {ratio:.2f}")
