//! The per-frame chain on a folder of images, from Rust.
//!
//! ```text
//! cargo run --release --example folder -- DESIRED.png FOLDER [--controller adaptive]
//! ```
//!
//! Teaches the pipeline from the desired image (the target is found with no prior:
//! `TargetPrior::Auto`), then processes every image of the folder in natural order of
//! name (`frame_2.png` before `frame_10.png`) and prints one line per frame:
//!
//! ```text
//! # file status vx vy vz wx wy wz note
//! frame_00000.png valid -1.2345e-2 ... (m/s, rad/s, in the camera frame)
//! ```
//!
//! The twist is the controller's command as if it had been applied (the images are what
//! they are: nothing moves). It is always finite, and zero when the signals are not
//! valid; `note` then says why. A file that cannot be read, or a frame without the
//! target, is reported on its own line; the run goes on. The exit code is nonzero only
//! when the desired image cannot be taught or the folder cannot be listed.
//!
//! Try it on frames rendered by the simulator:
//!
//! ```text
//! cargo run --release -- render --scenario default --out frames/
//! cargo run --release --example folder -- frames/desired.png frames/
//! ```

use avs_core::control::{self, CommandStatus, ControllerKind, ControllerParams};
use avs_core::geometry::Twist;
use avs_vision::bridge::io::{image_files, read_gray};
use avs_vision::fiducial::TargetPrior;
use avs_vision::pipeline::{Params, Pipeline};
use std::path::PathBuf;
use std::process::ExitCode;

/// Frame rate assumed for the sequence: the controller integrates its estimates over
/// `dt = 1 / FPS` seconds per frame.
const FPS: f64 = 30.0;

/// What the command line asked for.
struct Args {
    desired: PathBuf,
    folder: PathBuf,
    controller: ControllerKind,
}

const USAGE: &str = "usage: folder DESIRED.png FOLDER [--controller adaptive|adaptive-frozen|ibvs|2.5d]";

fn parse_args() -> Result<Args, String> {
    let mut positional = Vec::new();
    let mut controller = ControllerKind::Adaptive;
    let mut args = std::env::args_os().skip(1);
    while let Some(arg) = args.next() {
        if arg == "--controller" {
            let name = args.next().ok_or("--controller needs a name")?;
            let name = name.to_string_lossy();
            controller = ControllerKind::parse(&name).ok_or_else(|| format!("unknown controller '{name}'"))?;
        } else {
            positional.push(PathBuf::from(arg));
        }
    }
    match <[PathBuf; 2]>::try_from(positional) {
        Ok([desired, folder]) => Ok(Args {
            desired,
            folder,
            controller,
        }),
        Err(_) => Err("expected DESIRED.png and FOLDER".into()),
    }
}

/// One output line: `file status vx vy vz wx wy wz note`.
fn print_line(name: &str, status: &str, twist: &Twist, note: &str) {
    let [vx, vy, vz] = [twist.v.x, twist.v.y, twist.v.z];
    let [wx, wy, wz] = [twist.w.x, twist.w.y, twist.w.z];
    println!("{name} {status} {vx:+.4e} {vy:+.4e} {vz:+.4e} {wx:+.4e} {wy:+.4e} {wz:+.4e} {note}");
}

fn run(args: &Args) -> Result<(), String> {
    // Teach once: find and label the target in the desired image, and its line families.
    let desired = read_gray(&args.desired).map_err(|e| format!("desired image {e}"))?;
    // Recorded frames: each answered in full, nothing detected beside or paced (a robot
    // loop keeps `Params::default()`, so that no frame waits for a detection and failing
    // detections of a held camera are paced).
    let params = Params::recorded();
    let (mut pipeline, taught) = Pipeline::teach(&desired, &TargetPrior::Auto, None, params)
        .map_err(|e| format!("{}: {e}", args.desired.display()))?;
    eprintln!("folder: {}: taught {}", args.desired.display(), taught.model.describe());
    if let Some(why) = &taught.vanishing_error {
        eprintln!("folder: no vanishing reference ({why}): every frame will be no-rotation");
    }

    // The controller knows the image size and its gains, nothing about the camera.
    let (width, height) = pipeline.size();
    let mut controller = control::build(args.controller, &ControllerParams::default(), width, height);

    let files = image_files(&args.folder).map_err(|e| format!("{}: {e}", args.folder.display()))?;
    println!("# file status vx vy vz wx wy wz note (twist in the camera frame, m/s and rad/s)");
    for path in &files {
        let name = path.file_name().unwrap_or(path.as_os_str()).to_string_lossy();
        let frame = match read_gray(path) {
            Ok(frame) => frame,
            Err(e) => {
                // Nothing was measured: the robot would hold still.
                print_line(&name, "unreadable", &Twist::zero(), &e.to_string());
                continue;
            }
        };
        let out = pipeline.process(&frame); // fiducial -> vanishing -> signals
        let command = controller.command(&out.signals, 1.0 / FPS);
        let note = match (&command.status, &out.observation) {
            (CommandStatus::Hold(why), Err(target)) => format!("{why} ({target})"),
            (CommandStatus::Hold(why), Ok(_)) => why.clone(),
            (CommandStatus::Saturated(s), _) => format!("saturated x{s:.3}"),
            (CommandStatus::Ok, _) => String::new(),
        };
        print_line(&name, out.signals.status.label(), &command.twist, &note);
    }
    eprintln!("folder: {} frames", files.len());
    Ok(())
}

fn main() -> ExitCode {
    if std::env::args().any(|a| a == "--help" || a == "-h") {
        println!("{USAGE}");
        return ExitCode::SUCCESS;
    }
    let args = match parse_args() {
        Ok(args) => args,
        Err(why) => {
            eprintln!("folder: {why}\n{USAGE}");
            return ExitCode::from(2);
        }
    };
    match run(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(why) => {
            eprintln!("folder: {why}");
            ExitCode::FAILURE
        }
    }
}
