//! `avs live`: a camera (or a video standing in for one) through the chain, with a window
//! that shows what is measured and which way to move, or headless with JSON lines.

use anyhow::{bail, Context};
use avs::bridge::io::{read_gray, VideoFrames};
use avs::control::{self, Command, ControllerKind, ControllerParams};
use avs::overlay::Overlay;
use avs::pipeline::record::json_line;
use avs::pipeline::{self, Pipeline};
use image::GrayImage;
use opencv::highgui;
use std::io::Write;
use std::path::PathBuf;

/// Arguments of `avs live`.
#[derive(Debug, clap::Args)]
pub struct LiveArgs {
    /// A camera index (`0`) or a video file or URL standing in for the camera.
    #[arg(long, default_value = "0")]
    pub camera: String,
    /// The desired view; without it, teach it with space or `d` (headless: the first frame
    /// in which the target is found).
    #[arg(long)]
    pub desired: Option<PathBuf>,
    /// No window: JSON lines on standard output (as `avs process --jsonl`).
    #[arg(long)]
    pub headless: bool,
    /// Stop after this many frames.
    #[arg(long)]
    pub max_frames: Option<usize>,
    /// Save every frame to this folder (and snapshots, key `s`).
    #[arg(long)]
    pub record: Option<PathBuf>,
    /// `adaptive`, `adaptive-frozen`, `ibvs` or `2.5d`.
    #[arg(long, default_value = "adaptive", value_parser = super::simulate::parse_controller)]
    pub controller: ControllerKind,
    /// Which target (default: found in the view taught).
    #[command(flatten)]
    pub choice: super::choice::TargetChoice,
}

const WINDOW: &str = "avs live (space/d: teach, r: reset, s: snapshot, q: quit)";

struct Taught {
    chain: Pipeline,
    controller: Box<dyn control::Controller>,
}

fn teach(
    frame: &GrayImage,
    prior: &avs::target::TargetPrior,
    points: Option<&[avs::geometry::PixelPoint; 4]>,
    kind: ControllerKind,
) -> Result<Taught, String> {
    let (chain, taught) = Pipeline::teach(frame, prior, points, pipeline::Params::default())
        .map_err(|e| format!("{e}{}", super::choice::how_to_choose(&e, true)))?;
    if let Some(why) = taught.vanishing_error {
        eprintln!("avs: taught without a vanishing reference ({why}): no R_bar, no command");
    }
    let controller = control::build(kind, &ControllerParams::default(), frame.width(), frame.height());
    Ok(Taught { chain, controller })
}

/// The guidance arrow: the commanded lateral motion in the image (x right, y down), 0.2 m/s
/// drawn as 100 px.
fn guidance(command: &Command) -> Option<(f64, f64)> {
    let v = command.twist.v;
    let k = 500.0;
    (v[0].hypot(v[1]) > 1e-4).then(|| (v[0] * k, v[1] * k))
}

fn hints(command: &Command) -> String {
    let (v, w) = (command.twist.v, command.twist.w);
    let along = if v[2] > 0.005 {
        "move closer"
    } else if v[2] < -0.005 {
        "move back"
    } else {
        "distance ok"
    };
    let roll = if w[2].to_degrees() > 0.5 {
        "roll clockwise"
    } else if w[2].to_degrees() < -0.5 {
        "roll anticlockwise"
    } else {
        "roll ok"
    };
    format!("move this way (arrow), {along}, {roll}")
}

/// Run `avs live`.
pub fn run(args: &LiveArgs) -> anyhow::Result<()> {
    let prior = args.choice.prior()?;
    let mut source = match args.camera.parse::<i32>() {
        Ok(index) => VideoFrames::open_camera(index).map_err(|e| anyhow::anyhow!("{e} (no such camera?)"))?,
        Err(_) => VideoFrames::open_file(&args.camera).map_err(|e| anyhow::anyhow!("{e}"))?,
    };
    let mut taught = match &args.desired {
        Some(path) => {
            let img = read_gray(path).map_err(|e| anyhow::anyhow!("desired image {e}"))?;
            Some(
                teach(&img, &prior, args.choice.points(), args.controller)
                    .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?,
            )
        }
        None => None,
    };
    if let Some(dir) = &args.record {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    if !args.headless {
        highgui::named_window(WINDOW, highgui::WINDOW_AUTOSIZE)
            .context("cannot open a window (no display? use --headless)")?;
    }
    let mut stdout = std::io::stdout().lock();
    let mut frame_index = 0usize;
    let mut last = std::time::Instant::now();
    let mut fps = 0.0f64;
    let mut snapshots = 0;
    loop {
        if args.max_frames.is_some_and(|n| frame_index >= n) {
            break;
        }
        let Some(frame) = source.next_gray().context("reading the camera")? else {
            break;
        };
        let now = std::time::Instant::now();
        let dt_frame = now.duration_since(last).as_secs_f64();
        last = now;
        if dt_frame > 0.0 {
            fps = if fps == 0.0 {
                1.0 / dt_frame
            } else {
                0.9 * fps + 0.1 / dt_frame
            };
        }
        if let Some(dir) = &args.record {
            let path = dir.join(format!("frame_{frame_index:05}.png"));
            super::render::save_png(&frame, &path)?;
        }
        // Headless without a desired image: teach from the first frame with the target.
        if taught.is_none() && args.headless {
            taught = teach(&frame, &prior, args.choice.points(), args.controller).ok();
        }
        let overlay = match &mut taught {
            Some(t) if (frame.width(), frame.height()) != t.chain.size() => {
                bail!(
                    "camera frames are {}x{}, the desired view {}x{}",
                    frame.width(),
                    frame.height(),
                    t.chain.size().0,
                    t.chain.size().1
                );
            }
            Some(t) => {
                let out = t.chain.process(&frame);
                let dt = if dt_frame > 0.0 && dt_frame < 1.0 {
                    dt_frame
                } else {
                    1.0 / 30.0
                };
                let command = t.controller.command(&out.signals, dt);
                if args.headless
                    && writeln!(
                        stdout,
                        "{}",
                        json_line(frame_index, &args.camera, &out.signals, &command)
                    )
                    .and_then(|_| stdout.flush())
                    .is_err()
                {
                    break;
                }
                let conditioning = t.chain.vanishing_reference().map(|r| r.conditioning);
                let mut o = Overlay::from_frame(&out, t.chain.desired_points(), conditioning.as_ref(), &command);
                o.guidance = guidance(&command);
                o.text.push(hints(&command));
                o.text.push(format!("{fps:.1} frames/s"));
                o
            }
            None => {
                if args.headless {
                    let line = serde_json::json!({"frame": frame_index, "status": "not-taught", "command": "hold",
                        "twist": [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]});
                    if writeln!(stdout, "{line}").and_then(|_| stdout.flush()).is_err() {
                        break;
                    }
                }
                Overlay {
                    text: vec![
                        "point the camera at the desired view and press space (or d) to teach it".into(),
                        format!("{fps:.1} frames/s"),
                    ],
                    ..Default::default()
                }
            }
        };
        if !args.headless {
            let annotated = avs::bridge::draw::annotate(&frame, &overlay)?;
            highgui::imshow(WINDOW, &annotated).context("cannot draw the window")?;
            let key = highgui::wait_key(1).context("reading the keyboard")?;
            match key {
                k if k == 'q' as i32 || k == 27 => break,
                k if k == ' ' as i32 || k == 'd' as i32 => {
                    match teach(&frame, &prior, args.choice.points(), args.controller) {
                        Ok(t) => {
                            taught = Some(t);
                            eprintln!("avs: desired view taught at frame {frame_index}");
                        }
                        Err(e) => eprintln!("avs: cannot teach this view: {e}"),
                    }
                }
                k if k == 'r' as i32 => {
                    if let Some(t) = &mut taught {
                        t.chain.reset();
                        t.controller.reset();
                        eprintln!("avs: estimates and tracks reset");
                    }
                }
                k if k == 's' as i32 => {
                    let dir = args.record.clone().unwrap_or_else(|| PathBuf::from("."));
                    let path = dir.join(format!("snapshot_{snapshots:03}.png"));
                    super::process::write_image_atomic(&path, &annotated)?;
                    eprintln!("avs: snapshot {}", path.display());
                    snapshots += 1;
                }
                _ => {}
            }
        }
        frame_index += 1;
    }
    if !args.headless {
        let _ = highgui::destroy_all_windows();
    }
    eprintln!("avs: {frame_index} frames");
    Ok(())
}
