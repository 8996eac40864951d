//! Faults injected in the closed loop (`[[faults]]`): through `avs simulate`, every fault
//! window is read back from `log.csv` and checked against what the fault must do, then the
//! run must recover and converge.

use crate::binary::{avs, succeeds, temp_dir};

use avs_sim::faults::FaultKind;
use avs_sim::scenario::Scenario;
use std::collections::HashMap;

/// `log.csv` as rows of named fields.
fn read_log(path: &std::path::Path) -> Vec<HashMap<String, String>> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header: Vec<String> = lines.next().unwrap().split(',').map(String::from).collect();
    lines
        .map(|line| {
            // The `reason` field is quoted and may hold commas.
            let fields = crate::binary::fields(line);
            assert_eq!(fields.len(), header.len(), "{line}");
            header.iter().cloned().zip(fields).collect()
        })
        .collect()
}

fn num(row: &HashMap<String, String>, key: &str) -> f64 {
    row[key].parse().unwrap_or_else(|_| panic!("{key} = '{}'", row[key]))
}

fn twist(row: &HashMap<String, String>) -> [f64; 6] {
    ["vx", "vy", "vz", "wx", "wy", "wz"].map(|k| num(row, k))
}

/// Run a built-in fault scenario on pixels; check each window, recovery and convergence.
fn run_and_check(name: &str) {
    let scenario = Scenario::load(name).unwrap();
    assert!(!scenario.faults.is_empty());
    let dir = temp_dir(&format!("faults-{name}"));
    succeeds(
        avs()
            .args(["simulate", "--scenario", name, "--quiet", "--out"])
            .arg(&dir),
    );
    let rows = read_log(&dir.join("log.csv"));
    assert_eq!(rows.len(), scenario.frames());
    let (max_speed, max_rate) = (
        scenario.controller.max_speed_m_s,
        scenario.controller.max_rate_deg_s.to_radians(),
    );
    // Every command finite and saturated, faults or not.
    for r in &rows {
        let tw = twist(r);
        assert!(tw.iter().all(|x| x.is_finite()), "frame {}: {tw:?}", r["frame"]);
        let v = (tw[0].powi(2) + tw[1].powi(2) + tw[2].powi(2)).sqrt();
        let w = (tw[3].powi(2) + tw[4].powi(2) + tw[5].powi(2)).sqrt();
        assert!(
            v <= max_speed * (1.0 + 1e-9) && w <= max_rate * (1.0 + 1e-9),
            "frame {}",
            r["frame"]
        );
    }
    for fault in &scenario.faults {
        let start = (fault.at_s * scenario.fps).round() as usize;
        let end = start + fault.frames as usize;
        let window = &rows[start..end];
        let label = fault.kind.name();
        for r in window {
            assert!(
                r["fault"].split('+').any(|f| f == label),
                "frame {}: fault '{}'",
                r["frame"],
                r["fault"]
            );
        }
        assert!(
            rows[start - 1]["fault"].is_empty() && rows[end]["fault"].is_empty(),
            "{label} window"
        );
        let held = match fault.kind {
            FaultKind::OccludePoint | FaultKind::OccludeTarget | FaultKind::TargetOutOfView => Some("no-target"),
            FaultKind::DropFrames => Some("no-frame"),
            FaultKind::DuplicateFrames => Some("duplicate-frame"),
            _ => None,
        };
        match held {
            // Hold: every frame of the window says why, and the camera gets a zero twist.
            Some(status) => {
                for r in window {
                    assert_eq!(r["status"], status, "{label}, frame {}", r["frame"]);
                    assert_eq!(r["command"], "hold", "{label}, frame {}", r["frame"]);
                    assert!(!r["reason"].is_empty());
                    assert_eq!(twist(r), [0.0; 6], "{label}, frame {}", r["frame"]);
                }
                // Recovery: valid again within 2 frames of the end.
                let back = rows[end..].iter().position(|r| r["status"] == "valid");
                assert!(
                    back.is_some_and(|k| k <= 2),
                    "{label}: valid again after {back:?} frames"
                );
            }
            // Continue on what is still valid.
            None => {
                let valid = window.iter().filter(|r| r["status"] == "valid").count();
                assert!(
                    valid as f64 >= 0.8 * window.len() as f64,
                    "{label}: {valid} of {} frames valid",
                    window.len()
                );
                if fault.kind == FaultKind::OccludeFamily {
                    // The family is really gone: R_bar from the others.
                    for r in window {
                        assert!(num(r, "vp_matched") <= 3.0, "frame {}: {}", r["frame"], r["vp_matched"]);
                    }
                    let back = rows[end..].iter().position(|r| r["vp_matched"] == "4");
                    assert!(back.is_some_and(|k| k <= 10), "family back after {back:?} frames");
                }
                // The faulted frames are not worse than the frame before: the measured
                // e_v stays within 1 px of the truth.
                for r in window.iter().filter(|r| r["status"] == "valid") {
                    for k in ["ev1", "ev2"] {
                        let err = (num(r, k) - num(r, &format!("{k}_true"))).abs();
                        assert!(err < 1.0, "{label}, frame {}: {k} off by {err:.3} px", r["frame"]);
                    }
                }
            }
        }
    }
    // Converged in the end, to the pixel loop's criteria.
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["converged"], true, "{summary}");
    assert!(summary["final_translation_error_m"].as_f64().unwrap() < 0.5e-3);
    assert!(summary["final_rotation_error_deg"].as_f64().unwrap() < 0.05);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn target_faults_hold_then_recover_and_converge() {
    run_and_check("faults-track");
}

#[test]
fn image_faults_continue_on_what_is_valid_and_converge() {
    run_and_check("faults-image");
}

#[test]
fn faults_in_a_scenario_file_are_checked_and_named() {
    let dir = temp_dir("faults-bad");
    let base = "[camera]\nwidth = 640\nheight = 480\na = [800, 0, 800, 320, 240]\n";
    for (extra, expected) in [
        (
            "[[faults]]\nkind = \"occlude-point\"\nat_s = 1\nframes = 5\n",
            "faults[0].point",
        ),
        (
            "[[faults]]\nkind = \"noise\"\nat_s = 1\nframes = 5\nnoise_sigma = 2\n[[faults]]\nkind = \"smoke\"\nat_s = 1\nframes = 5\n",
            "smoke",
        ),
        (
            "[[faults]]\nkind = \"brightness\"\nat_s = 1\nframes = 5\ngain = nan\n",
            "faults[0].gain",
        ),
        (
            "[[faults]]\nkind = \"occlude-family\"\nat_s = 1\nframes = 5\nfamily = \"roof\"\n",
            "faults[0].family",
        ),
    ] {
        let path = dir.join("bad.toml");
        std::fs::write(&path, format!("{base}{extra}")).unwrap();
        let out = avs()
            .args(["simulate", "--quiet", "--scenario"])
            .arg(&path)
            .arg("--out")
            .arg(dir.join("out"))
            .output()
            .unwrap();
        crate::binary::no_panic(&out);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{extra}");
        assert!(err.contains(expected), "expected '{expected}' in: {err}");
        assert_eq!(err.trim().lines().count(), 1, "one line: {err}");
    }
    // Faults are injected in rendered frames: ideal measurement refuses them clearly.
    let out = avs()
        .args([
            "simulate",
            "--quiet",
            "--measure",
            "ideal",
            "--scenario",
            "faults-track",
            "--out",
        ])
        .arg(dir.join("out"))
        .output()
        .unwrap();
    crate::binary::no_panic(&out);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--measure pixels"));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_repeated_frame_is_a_duplicate_and_keeps_a_hold_reason() {
    use avs_core::signals::Status;
    use avs_vision::pipeline::{Params, Pipeline};
    let scenario = Scenario::load("default").unwrap();
    let world = scenario.world().unwrap();
    let camera = scenario.true_camera();
    let params = scenario.render_params();
    let desired = avs_sim::render(&world, &camera, &world.desired_from_world, &params, 0);
    let (mut pipeline, _) = Pipeline::teach(&desired, &scenario.target_prior(), None, Params::default()).unwrap();
    let camera_from_world = scenario.initial_desired_from_camera().inverse() * world.desired_from_world;
    let frame = avs_sim::render(&world, &camera, &camera_from_world, &params, 1);
    assert_eq!(pipeline.process(&frame).signals.status, Status::Valid);
    assert_eq!(pipeline.process(&frame).signals.status, Status::Duplicate);
    // Another noise realization of the same view is a new frame.
    let again = avs_sim::render(&world, &camera, &camera_from_world, &params, 2);
    assert_eq!(pipeline.process(&again).signals.status, Status::Valid);
    // A blank frame gives no target; repeating it keeps that reason.
    let blank = image::GrayImage::from_pixel(640, 480, image::Luma([128]));
    assert_eq!(pipeline.process(&blank).signals.status, Status::NoTarget);
    assert_eq!(pipeline.process(&blank).signals.status, Status::NoTarget);
    // With duplicates accepted, a repeat is processed like any frame.
    let stages = Params {
        accept_duplicates: true,
        ..Params::default()
    };
    let (mut accepting, _) = Pipeline::teach(&desired, &scenario.target_prior(), None, stages).unwrap();
    assert_eq!(accepting.process(&frame).signals.status, Status::Valid);
    assert_eq!(accepting.process(&frame).signals.status, Status::Valid);
}

#[test]
fn render_writes_faulted_frames_with_gaps_and_repeats() {
    let dir = temp_dir("faults-render");
    let path = dir.join("s.toml");
    std::fs::write(
        &path,
        "duration_s = 0.3\n[camera]\nwidth = 320\nheight = 240\na = [400, 0, 400, 160, 120]\n\
         [render]\nnoise_sigma = 2\n\
         [[faults]]\nkind = \"drop-frames\"\nat_s = 0.1\nframes = 2\n\
         [[faults]]\nkind = \"duplicate-frames\"\nat_s = 0.2\nframes = 1\n",
    )
    .unwrap();
    succeeds(avs().args(["render", "--scenario"]).arg(&path).arg("--out").arg(&dir));
    let exists = |k: usize| dir.join(format!("frame_{k:05}.png")).exists();
    let present: Vec<usize> = (0..9).filter(|&k| exists(k)).collect();
    assert_eq!(present, [0, 1, 2, 5, 6, 7, 8], "frames 3 and 4 dropped");
    let read = |k: usize| std::fs::read(dir.join(format!("frame_{k:05}.png"))).unwrap();
    assert_eq!(read(6), read(5), "frame 6 repeats frame 5");
    assert_ne!(read(7), read(6));
    let truth = std::fs::read_to_string(dir.join("truth.csv")).unwrap();
    assert_eq!(truth.lines().count(), 1 + 9, "a truth row for every pose");
    let _ = std::fs::remove_dir_all(&dir);
}
