//! `avs render`: a scenario's frames, `truth.csv` and `camera.json`.

use anyhow::Context;
use avs_core::geometry::{so3, Pose};
use avs_sim::faults::{Delivery, FaultPlan};
use avs_sim::scenario::Scenario;
use avs_sim::trajectory::{self, TimedPose};
use avs_sim::{render, Truth};
use std::io::Write;
use std::path::PathBuf;

/// Arguments of `avs render`.
#[derive(Debug, clap::Args)]
pub struct RenderArgs {
    /// Built-in scenario name or TOML file.
    #[arg(long, default_value = "default")]
    pub scenario: String,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
    /// Camera poses (`t,x,y,z,rx_deg,ry_deg,rz_deg`, meaning of `[initial]`); default: a
    /// smooth path from the initial to the desired pose over the scenario's duration.
    #[arg(long)]
    pub poses: Option<PathBuf>,
}

/// The header of `truth.csv`.
pub fn truth_header() -> String {
    let mut cols: Vec<String> = vec!["frame".into(), "t".into()];
    for i in 1..=4 {
        cols.push(format!("p{i}u"));
        cols.push(format!("p{i}v"));
    }
    cols.extend((1..=4).map(|i| format!("alpha{i}")));
    cols.push("theta_deg".into());
    for m in ["rbar", "gn"] {
        for r in 0..3 {
            for c in 0..3 {
                cols.push(format!("{m}_{r}{c}"));
            }
        }
    }
    cols.extend(["rx", "ry", "rz", "xf_x", "xf_y", "xf_z", "g33"].map(String::from));
    cols.join(",")
}

/// One row of `truth.csv`.
pub fn truth_row(frame: usize, t: f64, truth: &Truth) -> String {
    let mut v: Vec<f64> = vec![t];
    for p in &truth.points {
        v.extend([p.u, p.v]);
    }
    v.extend(truth.alpha);
    v.push(truth.theta.to_degrees());
    for m in [&truth.r_bar, &truth.g_n] {
        for r in 0..3 {
            for c in 0..3 {
                v.push(m[(r, c)]);
            }
        }
    }
    let rv = so3::log(&truth.camera_from_desired.rotation);
    v.extend(rv.iter());
    v.extend(truth.camera_from_desired.translation.iter());
    v.push(truth.g33);
    let cells: Vec<String> = v.iter().map(|x| format!("{x:.12e}")).collect();
    format!("{frame},{}", cells.join(","))
}

/// Run `avs render`.
pub fn run(args: &RenderArgs) -> anyhow::Result<()> {
    let scenario = Scenario::load(&args.scenario)?;
    let world = scenario.world()?;
    let camera = scenario.true_camera();
    let params = scenario.render_params();
    let poses: Vec<TimedPose> = match &args.poses {
        Some(p) => trajectory::read_poses(p)?,
        None => trajectory::smooth_path(&scenario.initial_desired_from_camera(), scenario.frames(), scenario.fps),
    };
    std::fs::create_dir_all(&args.out).with_context(|| format!("cannot create {}", args.out.display()))?;
    let camera_json = serde_json::json!({
        "width": camera.width,
        "height": camera.height,
        "a": camera.true_intrinsics().a,
        "note": "the TRUE camera, for evaluation only; the pipeline never reads it",
    });
    avs::output::write_text(
        &args.out.join("camera.json"),
        &serde_json::to_string_pretty(&camera_json)?,
    )?;
    let desired = render(&world, &camera, &world.desired_from_world, &params, u64::MAX);
    avs::output::save_png(&desired, &args.out.join("desired.png"))?;
    let truth_path = args.out.join("truth.csv");
    let mut truth_csv = std::io::BufWriter::new(
        std::fs::File::create(&truth_path).with_context(|| format!("cannot write {}", truth_path.display()))?,
    );
    writeln!(truth_csv, "{}", truth_header())?;
    let faults = FaultPlan::new(&scenario.faults, scenario.fps, &world)
        .map_err(|e| anyhow::anyhow!("scenario '{}': {e}", scenario.name))?;
    let mut last: Option<image::GrayImage> = None;
    let mut cache = avs_sim::render::RadianceCache::default();
    let started = std::time::Instant::now();
    for (k, pose) in poses.iter().enumerate() {
        let camera_from_desired: Pose = pose.desired_from_camera.inverse();
        let camera_from_world = camera_from_desired * world.desired_from_world;
        // Injected faults: a dropped frame leaves a gap in the numbering, a repeated one
        // is the previous image again; truth.csv keeps a row for every pose.
        let path = args.out.join(format!("frame_{k:05}.png"));
        match faults.deliver(
            k,
            (&world, &camera),
            &camera_from_world,
            (&params, k as u64),
            &mut cache,
        ) {
            Delivery::Frame(img) => {
                avs::output::save_png(&img, &path)?;
                last = Some(img);
            }
            Delivery::Repeat => {
                if let Some(img) = &last {
                    avs::output::save_png(img, &path)?;
                }
            }
            Delivery::Dropped => {}
        }
        let truth = Truth::new(&camera, &world, &camera_from_desired);
        writeln!(truth_csv, "{}", truth_row(k, pose.t, &truth))?;
        truth_csv.flush()?;
    }
    eprintln!(
        "rendered {} frames of '{}' in {:.1} s: {}",
        poses.len(),
        scenario.name,
        started.elapsed().as_secs_f64(),
        args.out.display()
    );
    Ok(())
}
