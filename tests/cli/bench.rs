//! `avs bench`: one seed gives one report, however the study is sharded; the report's
//! figures are those of the runs it claims; bad shards and merges are refused.

use crate::binary::{avs, fails_with, no_panic, seeded_trials, succeeds, temp_dir};
use avs::closed_loop::{self, FrameRecord, RunSpec};
use avs::study::report::TIMING_HEADING;
use avs::study::{ShardResults, StudyParams, Trial};
use std::path::Path;

const STUDY: [&str; 8] = [
    "--trials",
    "12",
    "--controllers",
    "adaptive,ibvs,2.5d",
    "--measure",
    "ideal",
    "--quiet",
    "--out",
];

/// The 12-trial ideal study of `seed`, runs of `duration` seconds.
fn bench(seed: &str, duration: &str, extra: &[&str], out: &Path) {
    succeeds(
        avs()
            .arg("bench")
            .args(STUDY)
            .arg(out)
            .args(["--seed", seed, "--duration", duration])
            .args(extra),
    );
}

/// The seeded part of a report: the Markdown up to the timing section, the JSON without
/// the timing, the trials without their measured times.
fn seeded(dir: &Path) -> (String, serde_json::Value, serde_json::Value) {
    let md = std::fs::read_to_string(dir.join("report.md")).unwrap();
    let (results, timing) = md.split_once(TIMING_HEADING).expect("a timing section");
    // The timing section has a measured, positive time for every controller.
    for name in ["adaptive", "ibvs", "2.5d"] {
        let line = timing.lines().find(|l| l.starts_with(&format!("| {name} |"))).unwrap();
        let ms: f64 = line.split('|').nth(2).unwrap().trim().parse().unwrap();
        assert!(ms > 0.0 && ms.is_finite(), "{line}");
    }
    let mut json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("report.json")).unwrap()).unwrap();
    json.as_object_mut()
        .unwrap()
        .remove("timing")
        .expect("timing in report.json");
    (results.to_string(), json, seeded_trials(dir))
}

#[test]
fn one_seed_gives_one_report_single_or_sharded() {
    let dir = temp_dir("bench-identity");
    let (a, b, c) = (dir.join("a"), dir.join("b"), dir.join("c"));
    bench("11", "15", &[], &a);
    bench("11", "15", &[], &b);
    bench("12", "15", &[], &c);
    let shards: Vec<_> = (1..=3).map(|i| dir.join(format!("shard{i}"))).collect();
    for (i, s) in shards.iter().enumerate() {
        bench("11", "15", &["--shard", &format!("{}/3", i + 1)], s);
        assert!(s.join("trials.json").exists() && !s.join("report.md").exists());
    }
    let merged = dir.join("merged");
    // Out of order on purpose.
    succeeds(
        avs()
            .args(["bench", "merge"])
            .args([&shards[2], &shards[0], &shards[1]])
            .arg("--out")
            .arg(&merged),
    );
    let (md_a, json_a, trials_a) = seeded(&a);
    assert_eq!(
        seeded(&b),
        (md_a.clone(), json_a.clone(), trials_a.clone()),
        "same seed, two runs"
    );
    assert_eq!(
        seeded(&merged),
        (md_a.clone(), json_a.clone(), trials_a.clone()),
        "three shards merged against one run"
    );
    // Another seed draws other trials (the comparison above can fail).
    assert_ne!(seeded(&c).2, trials_a, "seeds 11 and 12");
    assert!(merged.join("report.png").metadata().unwrap().len() > 10_000);

    // The report's figures are those of the runs: each trial re-run here.
    let results: ShardResults = serde_json::from_str(&std::fs::read_to_string(a.join("trials.json")).unwrap()).unwrap();
    assert_eq!(results.trials.len(), 12);
    let params: StudyParams = results.study.clone();
    for (c, row) in json_a["results"].as_array().unwrap().iter().enumerate() {
        let mut converged = 0;
        for t in &results.trials {
            let trial = Trial::draw(&params, t.trial.index).unwrap();
            assert_eq!(trial, t.trial, "the draw is a function of seed and index");
            let spec = RunSpec::new(trial.scenario(&params).unwrap(), params.controllers[c], params.measure);
            let summary = closed_loop::run(&spec, &mut |_: &FrameRecord| Ok(())).unwrap();
            let o = &t.outcomes[c];
            assert_eq!(
                summary.converged, o.converged,
                "trial {} {:?}",
                t.trial.index, o.controller
            );
            assert_eq!(summary.frames_to_converge, o.frames_to_converge);
            assert_eq!(o.failure.is_some(), !o.converged);
            converged += summary.converged as usize;
        }
        assert_eq!(row["converged"].as_u64().unwrap() as usize, converged, "{row}");
        let line = format!("| {} | {converged} of 12 (", params.controllers[c].name());
        assert!(md_a.contains(&line), "{line} in:\n{md_a}");
    }
}

#[test]
fn merge_refuses_missing_duplicate_and_foreign_shards() {
    let dir = temp_dir("bench-merge");
    let part = |seed: &str, shard: &str| {
        let out = dir.join(format!("s{seed}-{}", shard.replace('/', "of")));
        bench(seed, "1", &["--shard", shard], &out);
        out.display().to_string()
    };
    let (one, two, foreign) = (part("5", "1/2"), part("5", "2/2"), part("6", "2/2"));
    let out = dir.join("m").display().to_string();
    fails_with(
        &["bench", "merge", &one, "--out", &out],
        "6 of 12 trials missing (trials 6, 7,",
    );
    fails_with(
        &["bench", "merge", &one, &one, "--out", &out],
        "appears in more than one shard",
    );
    fails_with(
        &["bench", "merge", &one, &foreign, "--out", &out],
        "shards of different studies",
    );
    fails_with(
        &["bench", "merge", &dir.join("none").display().to_string()],
        "cannot read",
    );
    fails_with(&["bench", "--shard", "4/3"], "expected I/N");
    fails_with(&["bench", "--controllers", "pid"], "unknown controller 'pid'");
    fails_with(&["bench", "--duration", "0", "--out", &out], "--duration 0");
    succeeds(avs().args(["bench", "merge", &one, &two, "--out", &out]));
    assert!(Path::new(&out).join("report.md").exists());
}

#[test]
fn a_pixel_study_runs_the_rendered_loop() {
    let dir = temp_dir("bench-pixels");
    let out = succeeds(avs().args([
        "bench",
        "--measure",
        "pixels",
        "--trials",
        "1",
        "--controllers",
        "adaptive",
        "--duration",
        "2",
        "--quiet",
        "--out",
        &dir.display().to_string(),
    ]));
    assert!(out.contains("| adaptive |"), "{out}");
    let results: ShardResults =
        serde_json::from_str(&std::fs::read_to_string(dir.join("trials.json")).unwrap()).unwrap();
    let o = &results.trials[0].outcomes[0];
    assert!(
        results.trials[0].trial.initial_rotation_deg > 1.0,
        "{:?}",
        results.trials[0].trial
    );
    // Two seconds are too short to converge from a random start: a cause is given, and
    // the chain ran (a measured time per frame beyond the controller's microseconds).
    assert!(!o.converged && o.failure.is_some(), "{o:?}");
    assert!(o.frame_ms.unwrap() > 0.05, "{o:?}");
    // The run's frame times: median <= p99 <= slowest, and the mean within them.
    let (p50, p99, max) = (
        o.frame_ms_p50.unwrap(),
        o.frame_ms_p99.unwrap(),
        o.frame_ms_max.unwrap(),
    );
    assert!(
        0.0 < p50 && p50 <= p99 && p99 <= max && o.frame_ms.unwrap() <= max,
        "{o:?}"
    );
}

#[test]
fn a_killed_study_resumes_from_its_journal_to_the_same_report() {
    let dir = temp_dir("bench-resume");
    let (whole, cut) = (dir.join("whole"), dir.join("cut"));
    bench("21", "10", &[], &whole);
    // Every trial is journaled: the header, then one line per trial.
    let journal = std::fs::read_to_string(whole.join("trials.jsonl")).unwrap();
    let lines: Vec<&str> = journal.lines().collect();
    assert_eq!(lines.len(), 1 + 12, "header and 12 trials");
    // A study killed after five trials, in the middle of writing the sixth.
    std::fs::create_dir_all(&cut).unwrap();
    let mut killed = lines[..6].join("\n");
    killed.push('\n');
    killed.push_str(&lines[6][..lines[6].len() / 2]);
    std::fs::write(cut.join("trials.jsonl"), &killed).unwrap();
    let out = avs()
        .arg("bench")
        .args(STUDY)
        .arg(&cut)
        .args(["--seed", "21", "--duration", "10", "--resume"])
        .output()
        .unwrap();
    no_panic(&out);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(stderr.contains("5 of 12 trials already there"), "{stderr}");
    assert!(stderr.contains("21 runs on"), "7 trials x 3 controllers left: {stderr}");
    assert_eq!(seeded(&cut), seeded(&whole), "resumed against one run");
    // The journal is whole again: the cut line dropped, the seven trials appended.
    let resumed = std::fs::read_to_string(cut.join("trials.jsonl")).unwrap();
    assert_eq!(resumed.lines().count(), 13);
    assert!(resumed
        .lines()
        .all(|l| serde_json::from_str::<serde_json::Value>(l).is_ok()));
    // Resuming a finished study runs nothing and changes nothing.
    succeeds(
        avs()
            .arg("bench")
            .args(STUDY)
            .arg(&cut)
            .args(["--seed", "21", "--duration", "10", "--resume"]),
    );
    assert_eq!(seeded(&cut), seeded(&whole));
    // Another study's journal is refused, not mixed in.
    let resume = |seed: &str| -> Vec<String> {
        let mut args: Vec<String> = ["bench"].iter().chain(&STUDY).map(|s| s.to_string()).collect();
        args.push(cut.display().to_string());
        args.extend(["--seed", seed, "--duration", "10", "--resume"].map(String::from));
        args
    };
    fn as_strs(v: &[String]) -> Vec<&str> {
        v.iter().map(String::as_str).collect()
    }
    fails_with(
        &as_strs(&resume("22")),
        "is the journal of 'avs bench --trials 12 --measure ideal --seed 21",
    );
    // A damaged line before the last is refused with its number.
    let mut damaged: Vec<String> = resumed.lines().map(String::from).collect();
    damaged[3] = "{\"not\": \"a trial\"}".into();
    std::fs::write(cut.join("trials.jsonl"), damaged.join("\n") + "\n").unwrap();
    fails_with(&as_strs(&resume("21")), "trials.jsonl, line 4:");
}
