//! The estimator never sees the true intrinsics: the per-frame pipeline modules must not
//! name the simulator, the true camera or its calibration. (The types enforce it too:
//! `TrueCamera` keeps its intrinsics private; this keeps the modules from reaching in.)

use std::path::Path;

const PIPELINE: &[&str] = &[
    "src/target",
    "src/vanishing",
    "src/signals",
    "src/control",
    "src/pipeline",
];
const FORBIDDEN: &[&str] = &["sim::", "TrueCamera", "true_intrinsics", "oracle", "Truth"];

fn sources(dir: &Path, out: &mut Vec<std::path::PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else { return };
    for e in entries.flatten() {
        let p = e.path();
        if p.is_dir() {
            sources(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

#[test]
fn pipeline_modules_never_name_the_simulator() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut files = Vec::new();
    for dir in PIPELINE {
        sources(&root.join(dir), &mut files);
    }
    assert!(
        files.iter().any(|f| f.starts_with(root.join("src/target"))),
        "the target stage must be scanned"
    );
    for f in &files {
        let text = std::fs::read_to_string(f).unwrap();
        for (n, line) in text.lines().enumerate() {
            let code = line.split("//").next().unwrap_or("");
            for word in FORBIDDEN {
                assert!(
                    !code.contains(word),
                    "{}:{}: pipeline code names `{word}`: {line}",
                    f.display(),
                    n + 1
                );
            }
        }
    }
}

/// The adaptive law takes no calibration at all, not even a nominal one: only the
/// baselines may hold `Intrinsics` (wrapped as `NominalCalibration`).
#[test]
fn the_adaptive_controller_holds_no_calibration() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    for file in ["src/control/adaptive.rs", "src/control/regressors.rs"] {
        let text = std::fs::read_to_string(root.join(file)).unwrap();
        for (n, line) in text.lines().enumerate() {
            let code = line.split("//").next().unwrap_or("");
            for word in ["Intrinsics", "NominalCalibration", "baseline"] {
                assert!(!code.contains(word), "{file}:{}: names `{word}`: {line}", n + 1);
            }
        }
    }
}
