//! The closed loop on rendered pixels: the default scenario, the hard cases, and short
//! regression scenarios checked against the ideal-measurement loop.

use avs::closed_loop::{self, FrameRecord, Measure, RunSpec, Summary};
use avs_core::control::ControllerKind;
use avs_core::geometry::so3;
use avs_sim::scenario::Scenario;

fn run(s: Scenario, controller: ControllerKind, measure: Measure) -> (Summary, Vec<FrameRecord>) {
    let spec = RunSpec::new(s, controller, measure);
    let mut records = Vec::new();
    let summary = closed_loop::run(&spec, &mut |r: &FrameRecord| {
        records.push(r.clone());
        Ok(())
    })
    .unwrap_or_else(|e| panic!("{e}"));
    (summary, records)
}

/// The convergence bounds: 0.1 px, 0.05 degrees, 0.5 mm per metre of desired distance.
fn assert_final_bounds(s: &Summary, desired_distance: f64) {
    assert!(
        s.final_pixel_error_px <= 0.1,
        "{}: points {} px",
        s.scenario,
        s.final_pixel_error_px
    );
    assert!(
        s.final_rotation_error_deg <= 0.05,
        "{}: rotation {} deg",
        s.scenario,
        s.final_rotation_error_deg
    );
    assert!(
        s.final_translation_error_m <= 5e-4 * desired_distance,
        "{}: translation {} m",
        s.scenario,
        s.final_translation_error_m
    );
}

fn row(s: &Summary) -> String {
    format!(
        "| {} | {} | {} | {} | {:.3} | {:.4} | {:.2} | {} | {:.3} | {:.0} |",
        s.scenario,
        s.controller,
        if s.converged { "yes" } else { "no" },
        s.frames_to_converge.map_or("-".into(), |k| k.to_string()),
        s.final_pixel_error_px,
        s.final_rotation_error_deg,
        s.final_translation_error_m * 1e3,
        s.lost_frames,
        s.path_length_m,
        s.max_outside_px,
    )
}

const HEADER: &str = "| scenario | controller | converged | frames to converge | final points (px) | final rotation (deg) | final translation (mm) | held frames | camera path (m) | largest excursion outside the image (px) |\n|---|---|---|---|---|---|---|---|---|---|";

#[test]
fn the_default_scenario_converges_on_pixels() {
    let s = Scenario::load("default").unwrap();
    let d = s.desired.distance_m;
    let (summary, records) = run(s, ControllerKind::Adaptive, Measure::Pixels);
    println!("{HEADER}\n{}", row(&summary));
    assert!(summary.converged, "{summary:?}");
    assert_final_bounds(&summary, d);
    assert_eq!(summary.lost_frames, 0);
    assert!(records.iter().all(|r| r.twist.iter().all(|x| x.is_finite())));
    // The measured signals were there every frame, and the log knows how R_bar was formed.
    assert!(records
        .iter()
        .all(|r| r.status == "valid" && r.vanishing.is_some_and(|v| !v.0.is_empty())));
}

#[test]
fn every_hard_case_converges_on_pixels_with_the_adaptive_law() {
    println!("{HEADER}");
    for name in ["rot90-z", "rot180-z", "zoom", "visp-2.5d", "calib-50"] {
        let s = Scenario::load(name).unwrap();
        let d = s.desired.distance_m;
        let (summary, _) = run(s, ControllerKind::Adaptive, Measure::Pixels);
        println!("{}", row(&summary));
        assert!(summary.converged, "{name}: {summary:?}");
        assert_final_bounds(&summary, d);
    }
}

/// Short scenarios (6 s) for regression: a general start, a roll about the optical axis,
/// and the floor world, each with a camera of its own.
fn short(name: &str, a: [f64; 5], layout: &str, extra: &str) -> Scenario {
    let text = format!(
        "name = \"{name}\"\nfps = 30\nduration_s = 6\nseed = 11\n[camera]\nwidth = 640\nheight = 480\n\
         a = {a:?}\n[world]\nlayout = \"{layout}\"\nvariation = 0.3\n[render]\n\
         noise_sigma = 1.0\nblur_sigma_px = 0.5\n{extra}"
    );
    Scenario::parse(&text, name).unwrap_or_else(|e| panic!("{e}"))
}

#[test]
fn short_scenarios_converge_and_follow_the_ideal_trajectory() {
    let cases = [
        short(
            "short-offset",
            [820.0, 3.0, 800.0, 330.0, 230.0],
            "alcove",
            "[initial]\nposition_m = [0.05, -0.04, -0.15]\nrotation_deg = [3, -5, 15]\n",
        ),
        short(
            "short-roll",
            [700.0, 0.0, 690.0, 300.0, 250.0],
            "alcove",
            "[initial]\nposition_m = [0.0, 0.02, 0.05]\nrotation_deg = [0, 0, -40]\n",
        ),
        short(
            "short-floor",
            [1150.0, -8.0, 1120.0, 345.0, 225.0],
            "floor",
            "[initial]\nposition_m = [-0.06, -0.05, -0.2]\nrotation_deg = [-6, 4, 20]\n",
        ),
    ];
    // Stated bound: the pixel loop's camera stays within 2 mm and 0.1 degrees of the ideal
    // loop's, frame by frame (the pixel loop lags by its measurement noise only). Measured
    // largest: 0.68 mm and 0.037 degrees (short-offset), 0.52 mm and 0.033 degrees
    // (short-floor). A detection that misses an off-plane family the tracker still has no
    // longer replaces the tracked frame with mode (c): on short-floor that had cost 0.120
    // degrees from one frame (theta_bar 0.21 degrees off), and 1.35 degrees once such a
    // mode (c) frame was tracked for ten frames. Nor is a tracked frame left with mode (c)
    // only answered while its detection runs beside: 3.99 mm and 0.364 degrees.
    const MAX_POSITION_GAP_M: f64 = 2e-3;
    const MAX_ROTATION_GAP_DEG: f64 = 0.1;
    println!("{HEADER}");
    for s in cases {
        let d = s.desired.distance_m;
        let (pixels, px) = run(s.clone(), ControllerKind::Adaptive, Measure::Pixels);
        let (_, ideal) = run(s, ControllerKind::Adaptive, Measure::Ideal);
        println!("{}", row(&pixels));
        assert!(pixels.converged, "{}: {pixels:?}", pixels.scenario);
        assert_final_bounds(&pixels, d);
        let (mut gap_p, mut gap_r): (f64, f64) = (0.0, 0.0);
        for (a, b) in px.iter().zip(&ideal) {
            gap_p = gap_p.max((a.camera_in_desired - b.camera_in_desired).norm());
            let rel = a.camera_from_desired.rotation.transpose() * b.camera_from_desired.rotation;
            gap_r = gap_r.max(so3::angle_axis(&rel).theta.to_degrees());
        }
        println!(
            "  {}: largest gap to the ideal trajectory {:.2} mm, {:.3} deg",
            pixels.scenario,
            gap_p * 1e3,
            gap_r
        );
        assert!(
            gap_p <= MAX_POSITION_GAP_M && gap_r <= MAX_ROTATION_GAP_DEG,
            "{}",
            pixels.scenario
        );
    }
}

/// The table of BENCHMARKS.md: every scenario with every controller on pixels (minutes).
#[test]
#[ignore]
fn pixel_table_for_every_controller() {
    println!("{HEADER}");
    for name in ["default", "rot90-z", "rot180-z", "zoom", "visp-2.5d", "calib-50"] {
        for kind in ControllerKind::ALL {
            let (summary, _) = run(Scenario::load(name).unwrap(), kind, Measure::Pixels);
            println!("{}", row(&summary));
        }
    }
}
