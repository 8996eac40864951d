//! Shared by the tests that drive the `avs` binary.

#![allow(dead_code)]

use std::path::PathBuf;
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
