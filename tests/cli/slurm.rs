//! A study on a real Slurm cluster: `scripts/slurm/local-cluster.sh` brings up a
//! single-node cluster (munged, slurmctld, slurmd; no systemd), `submit-study.sh` runs a
//! small pixel study as a job array with a merge job after it, one array task is killed
//! mid-run and requeued and goes on from its journal, and the merged report equals a
//! one-machine run of the same seed.

use crate::binary::{avs, seeded_trials, succeeds, temp_dir};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

/// The study: six pixel trials of 4 s, three per shard.
const STUDY: [&str; 10] = [
    "--trials",
    "6",
    "--measure",
    "pixels",
    "--controllers",
    "adaptive",
    "--duration",
    "4",
    "--seed",
    "3",
];
/// How long the cluster may take to run the study (it takes about a minute).
const STUDY_TIMEOUT: Duration = Duration::from_secs(600);

fn script(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/slurm").join(name)
}

/// The cluster, stopped when dropped (also when the test fails).
struct Cluster {
    dir: PathBuf,
    conf: String,
}

impl Cluster {
    fn start(dir: &Path) -> Cluster {
        let out = Command::new(script("local-cluster.sh"))
            .arg("start")
            .arg(dir)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "the cluster did not come up: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let stdout = String::from_utf8_lossy(&out.stdout);
        let conf = stdout
            .trim()
            .strip_prefix("export SLURM_CONF=")
            .expect("local-cluster.sh prints SLURM_CONF")
            .to_string();
        Cluster {
            dir: dir.to_path_buf(),
            conf,
        }
    }

    /// A Slurm client command against this cluster; its stdout.
    fn run(&self, program: &str, args: &[&str]) -> String {
        let out = Command::new(program)
            .args(args)
            .env("SLURM_CONF", &self.conf)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{program} {args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        String::from_utf8_lossy(&out.stdout).into_owned()
    }

    /// The daemons' PIDs, from their PID files.
    fn pids(&self) -> Vec<u32> {
        ["slurmctld", "slurmd"]
            .iter()
            .filter_map(|n| std::fs::read_to_string(self.dir.join(format!("{n}.pid"))).ok())
            .filter_map(|s| s.trim().parse().ok())
            .collect()
    }

    fn stop(&self) {
        let _ = Command::new(script("local-cluster.sh"))
            .arg("stop")
            .arg(&self.dir)
            .output();
    }
}

impl Drop for Cluster {
    fn drop(&mut self) {
        self.stop();
    }
}

fn alive(pid: u32) -> bool {
    Path::new(&format!("/proc/{pid}")).exists()
}

/// Poll `done` every 0.2 s until it holds; panics with `what` after `timeout`.
fn wait_for(what: &str, timeout: Duration, mut done: impl FnMut() -> bool) {
    let start = Instant::now();
    while !done() {
        assert!(start.elapsed() < timeout, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(200));
    }
}

fn lines(path: &Path) -> usize {
    std::fs::read_to_string(path).map_or(0, |s| s.lines().count())
}

/// The seeded part of a study's output: the report up to its timing section, and the
/// trials without their measured times.
fn seeded(dir: &Path) -> (String, serde_json::Value) {
    let md = std::fs::read_to_string(dir.join("report.md")).unwrap_or_else(|e| panic!("{}: {e}", dir.display()));
    let (results, _timing) = md
        .split_once(avs::study::report::TIMING_HEADING)
        .expect("a timing section");
    (results.to_string(), seeded_trials(dir))
}

#[test]
fn a_study_runs_as_a_slurm_job_array_and_a_killed_task_resumes() {
    let dir = temp_dir("slurm");
    let cluster = Cluster::start(&dir.join("cluster"));
    let nodes = cluster.run("sinfo", &["-h", "-o", "%T"]);
    assert!(nodes.trim() == "idle", "one idle node: {nodes}");

    // The same study on this machine alone.
    let one = dir.join("one");
    succeeds(avs().arg("bench").args(STUDY).arg("--quiet").arg("--out").arg(&one));

    // Two shards, one CPU each (both run at once), then the merge.
    let out = dir.join("study");
    let submitted = Command::new(script("submit-study.sh"))
        .env("SLURM_CONF", &cluster.conf)
        .arg("--out")
        .arg(&out)
        .args([
            "--shards",
            "2",
            "--cpus",
            "1",
            "--time",
            "00:20:00",
            "--avs",
            env!("CARGO_BIN_EXE_avs"),
            "--",
        ])
        .args(STUDY)
        .output()
        .unwrap();
    let said = String::from_utf8_lossy(&submitted.stdout).into_owned();
    assert!(
        submitted.status.success(),
        "{said}{}",
        String::from_utf8_lossy(&submitted.stderr)
    );
    let array = said
        .strip_prefix("array job ")
        .and_then(|s| s.split_whitespace().next())
        .unwrap_or_else(|| panic!("no job id in: {said}"))
        .to_string();

    // Kill task 1 once it has journaled its first trial and before its last: requeued, it
    // starts again once its old credential has expired (10 s on this cluster).
    let journal = out.join("shard-1/trials.jsonl");
    wait_for("task 1's first trial", STUDY_TIMEOUT, || lines(&journal) >= 2);
    let done_when_killed = lines(&journal) - 1;
    let task = format!("{array}_1");
    cluster.run("scontrol", &["requeue", &task]);
    assert!(done_when_killed < 3, "task 1 ended before it was killed");
    wait_for("the array and the merge", STUDY_TIMEOUT, || {
        cluster.run("squeue", &["-h", "-o", "%i %T"]).trim().is_empty()
    });

    let log = std::fs::read_to_string(out.join("logs/shard-1.log")).unwrap();
    let merge_log = std::fs::read_to_string(out.join("logs/merge.log")).unwrap_or_default();
    assert!(log.contains("restart 1"), "task 1 ran again: {log}");
    // What each run found in the journal: "resuming PATH: K of 3 trials already there".
    let resumed: Vec<&str> = log
        .lines()
        .filter(|l| l.starts_with("resuming"))
        .filter_map(|l| l.split_once(": ").map(|x| x.1))
        .collect();
    // Its first run found an empty journal; its second, the trials finished before the kill.
    assert!(
        resumed.iter().any(|r| r.starts_with("0 of 3 trials")),
        "first run: {log}"
    );
    let kept: usize = resumed
        .iter()
        .filter_map(|r| r.split(' ').next()?.parse().ok())
        .max()
        .unwrap();
    assert!(
        kept >= done_when_killed && kept >= 1,
        "the requeued task resumed {kept} trials: {log}"
    );
    assert_eq!(lines(&journal), 1 + 3, "task 1's journal holds its three trials once");
    assert_eq!(
        seeded(&out.join("report")),
        seeded(&one),
        "the cluster's merged report against one machine's; merge log: {merge_log}"
    );

    let pids = cluster.pids();
    assert_eq!(pids.len(), 2, "slurmctld and slurmd PID files");
    cluster.stop();
    wait_for("the daemons to stop", Duration::from_secs(10), || {
        pids.iter().all(|&p| !alive(p))
    });
}
