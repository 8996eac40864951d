//! The study's failure causes on runs whose fate is known from the hard cases.

use avs::closed_loop::{self, FrameRecord, Measure, RunSpec};
use avs::control::ControllerKind;
use avs::scenario::Scenario;
use avs::study::{Failure, Outcome};

fn outcome(name: &str, controller: ControllerKind, duration: Option<f64>) -> Outcome {
    let mut scenario = Scenario::load(name).unwrap();
    if let Some(d) = duration {
        scenario.duration_s = d;
    }
    run(scenario, controller)
}

/// The default scenario, edited.
fn outcome_of(edit: impl Fn(&mut Scenario), controller: ControllerKind) -> Outcome {
    let mut scenario = Scenario::load("default").unwrap();
    edit(&mut scenario);
    scenario.check("edited").unwrap();
    run(scenario, controller)
}

fn run(scenario: Scenario, controller: ControllerKind) -> Outcome {
    let spec = RunSpec::new(scenario, controller, Measure::Ideal);
    let mut records = Vec::new();
    let summary = closed_loop::run(&spec, &mut |r: &FrameRecord| {
        records.push(r.clone());
        Ok(())
    })
    .unwrap();
    Outcome::from_run(controller, &summary, &records)
}

#[test]
fn failure_causes_of_known_runs() {
    // IBVS on a half turn about the optical axis retreats along it without turning.
    let ibvs = outcome("rot180-z", ControllerKind::Ibvs, None);
    println!("ibvs rot180-z: {ibvs:?}");
    assert_eq!(ibvs.failure, Some(Failure::Diverged));
    // 2.5D with a wrong A_hat stalls on a quarter turn about the optical axis: its
    // homography has no physical decomposition under A_hat, and it holds.
    let stalled = outcome("rot90-z", ControllerKind::TwoHalfD, None);
    println!("2.5d rot90-z: {stalled:?}");
    assert_eq!(stalled.failure, Some(Failure::ControllerHold));
    // A camera held to a crawl (0.1 mm/s, 0.01 deg/s) has stopped away from the goal.
    let crawl = outcome_of(
        |s| {
            s.controller.max_speed_m_s = 1e-4;
            s.controller.max_rate_deg_s = 0.01;
        },
        ControllerKind::Adaptive,
    );
    assert_eq!(crawl.failure, Some(Failure::SettledOffGoal));
    // One second is not enough from the default start.
    let short = outcome("default", ControllerKind::Adaptive, Some(1.0));
    assert_eq!(short.failure, Some(Failure::StillMoving));
    // And the full run converges, without a cause.
    let full = outcome("default", ControllerKind::Adaptive, None);
    assert!(full.converged && full.failure.is_none(), "{full:?}");
    assert!(full.path_ratio.unwrap() >= 1.0);
}
