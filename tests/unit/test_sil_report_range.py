"""The run report on the model's valid range: summary.json keys and one warning line each."""

from __future__ import annotations

from tools.sil.report import CAR_TRAVEL_M, model_range_lines, model_range_summary, model_range_warnings

IN_RANGE = {"vehicle_stops": "stops at 9 cm bump / 9 cm rebound", "bump_travel_m": 0.09, "rebound_travel_m": 0.09,
            "unilateral_tyre": False, "cycles": 10_000, "time_at_stops_s": 0.0, "time_at_stops_share": 0.0,
            "time_at_bump_stop_s": 0.0, "time_at_rebound_stop_s": 0.0, "max_compression_m": 0.041,
            "max_extension_m": 0.032, "max_deflection_m": 0.041, "lift_off_cycles": 0, "lift_off_share": 0.0}


def test_a_run_in_range_has_its_figures_and_no_warning():
    s = model_range_summary({"model_range": IN_RANGE})
    assert s["warnings"] == [] and s["max_deflection_m"] == 0.041
    lines = model_range_lines({"model_range": s})
    assert len(lines) == 1
    assert "stops at 9 cm bump / 9 cm rebound, bilateral tyre" in lines[0]
    assert "time at stops 0.00 s (0.0 %)" in lines[0] and "4.1 cm bump / 3.2 cm rebound" in lines[0]
    assert "lift-off 0.0 %" in lines[0]


def test_each_figure_out_of_range_gives_one_warning_line():
    mr = dict(IN_RANGE, time_at_stops_s=1.5, time_at_stops_share=0.075, time_at_bump_stop_s=1.2,
              time_at_rebound_stop_s=0.3, max_compression_m=0.142, max_deflection_m=0.142, lift_off_cycles=900,
              lift_off_share=0.09)
    w = model_range_warnings(mr)
    assert len(w) == 3
    assert w[0].startswith("the suspension was on its stops for 1.50 s (7.5 % of the run; bump 1.20 s, rebound 0.30 s)")
    assert "calibrated without stop contact" in w[0]
    assert w[1].startswith("largest deflection 14.2 cm, 5.2 cm beyond the 9 cm bump travel")
    assert "calibrated without stop contact" in w[1]
    assert "a wheel left the road in 9.0 % of the cycles" in w[2] and "bilateral tyre" in w[2]
    lines = model_range_lines({"model_range": model_range_summary({"model_range": mr})})
    assert len(lines) == 4 and all(line.startswith("  WARNING: ") for line in lines[1:])
    assert all("\n" not in line for line in lines)


def test_a_vehicle_without_stops_is_held_to_a_cars_travel():
    mr = dict(IN_RANGE, vehicle_stops="no stops", bump_travel_m=None, rebound_travel_m=None,
              max_extension_m=0.31, max_deflection_m=0.31)
    (w,) = model_range_warnings(mr)
    assert w.startswith(f"largest deflection 31.0 cm (rebound), beyond the {100 * CAR_TRAVEL_M:g} cm a passenger car")
    assert "this vehicle has none" in w
    assert model_range_warnings(dict(mr, max_extension_m=0.05, max_deflection_m=0.05)) == []


def test_unilateral_lift_off_and_a_plant_without_figures():
    (w,) = model_range_warnings(dict(IN_RANGE, unilateral_tyre=True, lift_off_cycles=3, lift_off_share=0.0003))
    assert "flew (unilateral tyre)" in w and "in 0.03 % of the cycles" in w
    assert model_range_summary({}) is None and model_range_lines({"model_range": None}) == []
