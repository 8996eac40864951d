//! `avs target`: a printable target with its true dimensions written on it.

use anyhow::{bail, Context};
use avs::target::MarkerDictionary;
use image::{GrayImage, Luma};
use std::path::PathBuf;

/// Arguments of `avs target`.
#[derive(Debug, clap::Args)]
pub struct TargetArgs {
    /// Output PNG file.
    #[arg(long)]
    pub out: PathBuf,
    /// `disks` (four disks and the labelling mark) or `marker` (AprilTag 36h11, id 0).
    #[arg(long, default_value = "disks")]
    pub kind: String,
    /// Print resolution.
    #[arg(long, default_value_t = 300)]
    pub dpi: u32,
    /// `a4` or `letter`.
    #[arg(long, default_value = "a4")]
    pub paper: String,
}

/// Run `avs target`.
pub fn run(args: &TargetArgs) -> anyhow::Result<()> {
    let (paper_w, paper_h) = match args.paper.as_str() {
        "a4" => (210.0, 297.0),
        "letter" => (215.9, 279.4),
        other => bail!("unknown paper '{other}' (a4 or letter)"),
    };
    if !(72..=1200).contains(&args.dpi) {
        bail!("--dpi {} is out of range (72 to 1200)", args.dpi);
    }
    let px_per_mm = args.dpi as f64 / 25.4;
    let (w, h) = (
        (paper_w * px_per_mm).round() as u32,
        (paper_h * px_per_mm).round() as u32,
    );
    // The square O_1..O_4: 60% of the paper's width, in whole 5 mm.
    let side = (0.6 * paper_w / 5.0).floor() * 5.0;
    let (cx, cy) = (paper_w / 2.0, paper_h * 0.42);
    let mut img = GrayImage::from_pixel(w, h, Luma([255]));
    let text: Vec<String> = match args.kind.as_str() {
        "disks" => {
            let r = 0.1 * side;
            let h2 = side / 2.0;
            let corners = [(-h2, -h2), (h2, -h2), (h2, h2), (-h2, h2)];
            let mark = (-h2 + 0.35 * side, -h2, 0.4 * r);
            let inside = |x: f64, y: f64| {
                corners
                    .iter()
                    .any(|(dx, dy)| (x - dx).powi(2) + (y - dy).powi(2) <= r * r)
                    || (x - mark.0).powi(2) + (y - mark.1).powi(2) <= mark.2 * mark.2
            };
            paint(&mut img, px_per_mm, cx, cy, inside);
            vec![
                format!("avs target: disks. Centres O1..O4 form a square of side {side:.1} mm."),
                format!("Disk radius {r:.1} mm (radius/side 0.1); the small dot marks the side O1->O2."),
                "Print at 100% (no scaling) and check the side with a ruler.".into(),
            ]
        }
        "marker" => {
            let bits = avs::bridge::aruco::marker_bits(MarkerDictionary::AprilTag36h11, 0)?;
            let n = bits.cells;
            let h2 = side / 2.0;
            paint(&mut img, px_per_mm, cx, cy, |x, y| {
                if x.abs() > h2 || y.abs() > h2 {
                    return false;
                }
                let cell = side / n as f64;
                let c = (((x + h2) / cell) as usize).min(n - 1);
                let r = (((y + h2) / cell) as usize).min(n - 1);
                bits.black[r * n + c]
            });
            vec![
                format!("avs target: AprilTag 36h11 id 0, outer side {side:.1} mm (its corners are O1..O4)."),
                "Print at 100% (no scaling) and check the side with a ruler.".into(),
            ]
        }
        other => bail!("unknown kind '{other}' (disks or marker)"),
    };
    let lines: Vec<&str> = text.iter().map(String::as_str).collect();
    let y0 = ((cy + side / 2.0 + 25.0) * px_per_mm) as i32;
    // Drawn next to its place and renamed, so a half-written page never has the final name.
    if let Some(parent) = args.out.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).with_context(|| format!("cannot create {}", parent.display()))?;
    }
    let ext = args.out.extension().and_then(|e| e.to_str()).unwrap_or("png");
    let tmp = args.out.with_extension(format!("tmp.{ext}"));
    avs::bridge::draw::write_gray_with_text(&tmp, &img, &lines, y0, args.dpi as f64 / 300.0)
        .with_context(|| format!("cannot write {}", args.out.display()))?;
    std::fs::rename(&tmp, &args.out)
        .inspect_err(|_| {
            let _ = std::fs::remove_file(&tmp);
        })
        .with_context(|| format!("cannot write {}", args.out.display()))?;
    println!(
        "wrote {} ({w}x{h} px at {} dpi, {} paper)",
        args.out.display(),
        args.dpi,
        args.paper
    );
    Ok(())
}

/// Paint black where `inside(x_mm, y_mm)` (relative to the centre `(cx, cy)` mm), with 4x4
/// supersampling on the edges.
fn paint(img: &mut GrayImage, px_per_mm: f64, cx: f64, cy: f64, inside: impl Fn(f64, f64) -> bool) {
    let (w, h) = (img.width(), img.height());
    for row in 0..h {
        for col in 0..w {
            let mut dark = 0;
            for k in 0..16 {
                let (sx, sy) = ((k % 4) as f64 + 0.5, (k / 4) as f64 + 0.5);
                let x = (col as f64 + sx / 4.0) / px_per_mm - cx;
                let y = (row as f64 + sy / 4.0) / px_per_mm - cy;
                dark += inside(x, y) as u32;
            }
            if dark > 0 {
                img.put_pixel(col, row, Luma([(255 - dark * 255 / 16) as u8]));
            }
        }
    }
}
