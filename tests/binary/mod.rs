//! Shared by the tests that drive the `avs` binary.

#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The binary under test.
pub fn avs() -> Command {
    Command::new(env!("CARGO_BIN_EXE_avs"))
}

/// A fresh temporary folder for one test.
pub fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("avs-test-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// No test may see a panic on standard error.
pub fn no_panic(out: &Output) {
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!stderr.contains("panicked"), "panic on stderr: {stderr}");
}

/// Run `avs args...`: it must fail, without a panic, with `expected` in its message.
pub fn fails_with(args: &[&str], expected: &str) {
    let out = avs().args(args).output().unwrap();
    no_panic(&out);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "avs {args:?} succeeded");
    assert!(
        stderr.contains(expected),
        "avs {args:?}: expected '{expected}' in: {stderr}"
    );
}

/// Run a prepared `avs` command: it must succeed without a panic; returns its stdout.
pub fn succeeds(cmd: &mut Command) -> String {
    let out = cmd.output().unwrap();
    no_panic(&out);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// A study's `trials.json` in `dir` without what is measured rather than seeded: the
/// shard it came from and each outcome's frame times.
pub fn seeded_trials(dir: &Path) -> serde_json::Value {
    let mut trials: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("trials.json")).unwrap()).unwrap();
    trials.as_object_mut().unwrap().remove("shard");
    for t in trials["trials"].as_array_mut().unwrap() {
        for o in t["outcomes"].as_array_mut().unwrap() {
            o.as_object_mut().unwrap().retain(|k, _| !k.starts_with("frame_ms"));
        }
    }
    trials
}

/// Split a CSV line, honouring quoted fields.
pub fn fields(line: &str) -> Vec<String> {
    let (mut out, mut cur, mut quoted) = (Vec::new(), String::new(), false);
    for ch in line.chars() {
        match ch {
            '"' => quoted = !quoted,
            ',' if !quoted => out.push(std::mem::take(&mut cur)),
            _ => cur.push(ch),
        }
    }
    out.push(cur);
    out
}

/// A short sequence of `duration_s` seconds written by `avs render` into `dir/seq` (640x480,
/// a start 0.2 m and 25 degrees from the goal; sensor noise `noise` gray levels; `extra`:
/// more scenario tables, e.g. a `[target]`); returns the folder.
pub fn render_with(dir: &Path, noise: f64, duration_s: f64, extra: &str) -> PathBuf {
    let scenario = dir.join("short.toml");
    std::fs::write(
        &scenario,
        format!(
            "name = \"short\"\nduration_s = {duration_s}\n[camera]\nwidth = 640\nheight = 480\na = [900.0, 0.0, 880.0, 330.0, 235.0]\n\
             [initial]\nposition_m = [0.05, -0.04, -0.2]\nrotation_deg = [3, -6, 25]\n[render]\nnoise_sigma = {noise}\n{extra}"
        ),
    )
    .unwrap();
    let seq = dir.join("seq");
    let out = avs()
        .args(["render", "--scenario"])
        .arg(&scenario)
        .arg("--out")
        .arg(&seq)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    seq
}
