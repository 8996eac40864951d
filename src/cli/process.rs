//! `avs process`: a recorded sequence (image folder or video) through the chain and the
//! controller, as if the commands were applied; `signals.csv`, optional JSON lines on
//! standard output and annotated frames.

use anyhow::{bail, Context};
use avs_core::control::{self, ControllerKind, ControllerParams};
use avs_vision::bridge::io::{image_files, read_gray, VideoFrames};
use avs_vision::fiducial::TargetPrior;
use avs_vision::overlay::Overlay;
use avs_vision::pipeline::record::{csv_row, csv_unreadable_row, json_line, json_unreadable, SIGNALS_HEADER};
use avs_vision::pipeline::{self, Pipeline};
use image::GrayImage;
use std::io::Write;
use std::path::{Path, PathBuf};

/// Arguments of `avs process`.
#[derive(Debug, clap::Args)]
pub struct ProcessArgs {
    /// The desired (taught) image.
    #[arg(long)]
    pub desired: PathBuf,
    /// A folder of image files (natural order) or a video file.
    #[arg(long)]
    pub frames: PathBuf,
    /// Output folder (default `out/process/`).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// `adaptive`, `adaptive-frozen`, `ibvs` or `2.5d`.
    #[arg(long, default_value = "adaptive", value_parser = super::choice::parse_controller)]
    pub controller: ControllerKind,
    /// Frame rate of the sequence (the controller's `dt`); default: the video's, else 30.
    #[arg(long)]
    pub fps: Option<f64>,
    /// Stream one JSON object per frame on standard output, flushed per frame.
    #[arg(long)]
    pub jsonl: bool,
    /// Write annotated frames to `overlay/` in the output folder.
    #[arg(long)]
    pub overlay: bool,
    /// Which target (default: found in the desired image).
    #[command(flatten)]
    pub choice: super::choice::TargetChoice,
}

/// Where frames come from.
enum Source {
    Files(std::vec::IntoIter<PathBuf>),
    Video(VideoFrames, String),
}

/// One frame: its name and the image, or why it could not be read.
type Frame = (String, Result<GrayImage, String>);

impl Source {
    fn open(path: &Path, desired: &Path) -> anyhow::Result<(Source, Option<f64>)> {
        if path.is_dir() {
            let mut files = image_files(path).with_context(|| format!("{}: cannot list the folder", path.display()))?;
            // The desired image may sit with the frames (as `avs render` writes them).
            let same = |p: &PathBuf| match (p.canonicalize(), desired.canonicalize()) {
                (Ok(a), Ok(b)) => a == b,
                _ => false,
            };
            files.retain(|p| !same(p));
            if files.is_empty() {
                bail!("{}: the folder holds no image files", path.display());
            }
            return Ok((Source::Files(files.into_iter()), None));
        }
        if !path.exists() {
            bail!("{}: no such folder or video file", path.display());
        }
        let name = path.to_string_lossy().into_owned();
        let video = VideoFrames::open_file(&name).map_err(|e| anyhow::anyhow!("{e} (not a folder, not a video)"))?;
        let fps = Some(video.fps()).filter(|f| *f > 0.0 && f.is_finite());
        Ok((Source::Video(video, name), fps))
    }

    fn next(&mut self, index: usize) -> Option<Frame> {
        match self {
            Source::Files(files) => {
                let path = files.next()?;
                let name = path
                    .file_name()
                    .map_or(path.to_string_lossy(), |n| n.to_string_lossy())
                    .into_owned();
                Some((name, read_gray(&path).map_err(|e| e.to_string())))
            }
            Source::Video(video, name) => match video.next_gray() {
                Ok(Some(img)) => Some((format!("{name}#{index}"), Ok(img))),
                Ok(None) => None,
                Err(e) => Some((format!("{name}#{index}"), Err(e.to_string()))),
            },
        }
    }
}

/// The frame rate when neither `--fps` nor the video gives one.
const DEFAULT_FPS: f64 = 30.0;

/// The chain and the controller, as if their commands were applied.
struct Chain {
    pipeline: Pipeline,
    controller: Box<dyn control::Controller>,
    /// The desired image's size: every frame must have it.
    size: (u32, u32),
    dt: f64,
}

/// Where the rows go: `signals.csv` and, if asked, `overlay/`.
struct Outputs {
    csv: std::io::BufWriter<std::fs::File>,
    csv_path: PathBuf,
    overlay_dir: Option<PathBuf>,
}

/// Run `avs process`.
pub fn run(args: &ProcessArgs) -> anyhow::Result<()> {
    let prior = args.choice.prior()?;
    let desired = read_gray(&args.desired).map_err(|e| anyhow::anyhow!("desired image {e}"))?;
    let (mut source, video_fps) = Source::open(&args.frames, &args.desired)?;
    let fps = args.fps.or(video_fps).unwrap_or(DEFAULT_FPS);
    if !(fps > 0.0 && fps.is_finite()) {
        bail!("--fps must be positive");
    }
    // The output folder first: a folder that cannot be written is the one error message,
    // before any warning about the desired image.
    let out = args.out.clone().unwrap_or_else(|| PathBuf::from("out/process"));
    std::fs::create_dir_all(&out).with_context(|| format!("cannot create {}", out.display()))?;
    let mut chain = Chain::teach(args, &desired, &prior, fps)?;
    let mut outputs = Outputs::create(args, &out)?;
    let mut stdout = std::io::stdout().lock();
    let mut index = 0;
    let mut counts = std::collections::BTreeMap::<String, usize>::new();
    while let Some((name, image)) = source.next(index) {
        let (row, line) = chain.row(args, index, &name, image, &outputs)?;
        let status = row.split(',').nth(2).unwrap_or("").to_string();
        *counts.entry(status).or_default() += 1;
        outputs.write(&row)?;
        if args.jsonl && writeln!(stdout, "{line}").and_then(|_| stdout.flush()).is_err() {
            // The reader went away: the CSV is complete up to here.
            break;
        }
        index += 1;
    }
    let summary: Vec<String> = counts.iter().map(|(k, v)| format!("{k} {v}")).collect();
    eprintln!(
        "avs: {index} frames ({}); wrote {}",
        summary.join(", "),
        outputs.csv_path.display()
    );
    if let Some(d) = &outputs.overlay_dir {
        eprintln!("avs: annotated frames in {}", d.display());
    }
    Ok(())
}

impl Chain {
    /// Teach the pipeline the desired image (saying what it found) and build the
    /// controller for frames at `fps`.
    fn teach(args: &ProcessArgs, desired: &GrayImage, prior: &TargetPrior, fps: f64) -> anyhow::Result<Chain> {
        // Recorded frames: each is answered in full, as no control path waits on them.
        let params = pipeline::Params::recorded();
        let (pipeline, taught) = Pipeline::teach(desired, prior, args.choice.points(), params).map_err(|e| {
            let hint = super::choice::how_to_choose(&e, false);
            anyhow::anyhow!("{}: {e}{hint}", args.desired.display())
        })?;
        eprintln!("avs: {}: taught {}", args.desired.display(), taught.model.describe());
        if let Some(why) = &taught.vanishing_error {
            eprintln!(
                "avs: {}: no vanishing reference ({why}); frames will have no R_bar",
                args.desired.display()
            );
        }
        let (w, h) = (desired.width(), desired.height());
        Ok(Chain {
            pipeline,
            controller: control::build(args.controller, &ControllerParams::default(), w, h),
            size: (w, h),
            dt: 1.0 / fps,
        })
    }

    /// Frame `index`'s `signals.csv` row and JSON line (its annotated frame written if
    /// asked); a frame of another size than the desired image is an error.
    fn row(
        &mut self,
        args: &ProcessArgs,
        index: usize,
        name: &str,
        image: Result<GrayImage, String>,
        outputs: &Outputs,
    ) -> anyhow::Result<(String, String)> {
        let t0 = std::time::Instant::now();
        let img = match image {
            Err(why) => {
                return Ok((
                    csv_unreadable_row(index, name, &why),
                    json_unreadable(index, name, &why),
                ))
            }
            Ok(img) => img,
        };
        let (w, h) = self.size;
        if (img.width(), img.height()) != (w, h) {
            bail!(
                "{name}: frame is {}x{}, the desired image {} is {w}x{h}",
                img.width(),
                img.height(),
                args.desired.display()
            );
        }
        let frame_out = self.pipeline.process(&img);
        let command = self.controller.command(&frame_out.signals, self.dt);
        let ms = t0.elapsed().as_secs_f64() * 1e3;
        if let Some(dir) = &outputs.overlay_dir {
            let conditioning = self.pipeline.vanishing_reference().map(|r| r.conditioning);
            let overlay = Overlay::from_frame(
                &frame_out,
                self.pipeline.desired_points(),
                conditioning.as_ref(),
                &command,
            );
            let annotated = avs_vision::bridge::draw::annotate(&img, &overlay)?;
            avs::output::write_image(&dir.join(format!("frame_{index:05}.png")), &annotated)?;
        }
        let s = &frame_out.signals;
        Ok((
            csv_row(index, name, s, &command, ms),
            json_line(index, name, s, &command),
        ))
    }
}

impl Outputs {
    /// `overlay/` in `out` if asked, and `signals.csv` with its header.
    fn create(args: &ProcessArgs, out: &Path) -> anyhow::Result<Outputs> {
        let overlay_dir = if args.overlay {
            let d = out.join("overlay");
            std::fs::create_dir_all(&d).with_context(|| format!("cannot create {}", d.display()))?;
            Some(d)
        } else {
            None
        };
        let csv_path = out.join("signals.csv");
        let file = std::fs::File::create(&csv_path).with_context(|| format!("cannot write {}", csv_path.display()))?;
        let mut csv = std::io::BufWriter::new(file);
        writeln!(csv, "{SIGNALS_HEADER}").with_context(|| format!("cannot write {}", csv_path.display()))?;
        Ok(Outputs {
            csv,
            csv_path,
            overlay_dir,
        })
    }

    /// A row of `signals.csv`, flushed (a reader may follow the file).
    fn write(&mut self, row: &str) -> anyhow::Result<()> {
        writeln!(self.csv, "{row}")
            .and_then(|_| self.csv.flush())
            .with_context(|| format!("cannot write {}", self.csv_path.display()))
    }
}
