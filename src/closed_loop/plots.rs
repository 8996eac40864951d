//! The pictures of a run (PNG, `plotters`): what a user looks at first.
//!
//! * `errors.png`: true point, rotation and translation errors on a log scale.
//! * `twist.png`: the commanded twist, linear and angular.
//! * `estimates.png`: `|eta^|`, `|phi^|`, and the Lyapunov values `V_w`, `V_v`.
//! * `image.png`: the image-plane paths of the four points from start (circle) to end
//!   (dot), desired positions as crosses, the image border (as in Corke's `plot_p`).
//! * `path.png`: the camera's path in the desired frame `F*`, with the target.

use super::{FrameRecord, Summary};
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use std::path::{Path, PathBuf};

const FONT: &[u8] = include_bytes!("../../assets/fonts/DejaVuSansMono.ttf");
const SIZE: (u32, u32) = (960, 540);

pub(crate) fn register_font() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        // The only font the plots use, embedded: a fresh machine needs no font packages.
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
    });
}

type Result<T> = std::result::Result<T, String>;

/// A named, coloured time series `(t, value)`.
type Series<'a> = (&'a str, RGBColor, Vec<(f64, f64)>);

fn err<E: std::fmt::Display>(path: &Path) -> impl Fn(E) -> String + '_ {
    move |e| format!("{}: {e}", path.display())
}

fn log_range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, 0.0f64);
    for v in values.filter(|v| v.is_finite() && *v > 0.0) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !(lo.is_finite() && hi > 0.0) {
        return (1e-6, 1.0);
    }
    (lo.max(hi * 1e-12) * 0.5, hi * 2.0)
}

fn lin_range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !(lo.is_finite() && hi.is_finite()) {
        return (-1.0, 1.0);
    }
    let pad = ((hi - lo) * 0.05).max(1e-9);
    (lo - pad, hi + pad)
}

/// The series of a panel as lines with a legend (points with `keep(value)` only).
fn draw_lines<'a, Y>(
    chart: &mut ChartContext<'a, BitMapBackend<'a>, Cartesian2d<RangedCoordf64, Y>>,
    series: &[Series],
    keep: impl Fn(f64) -> bool,
) -> std::result::Result<(), String>
where
    Y: Ranged<ValueType = f64>,
{
    for (name, color, points) in series {
        let pts: Vec<(f64, f64)> = points.iter().copied().filter(|p| keep(p.1)).collect();
        let c = *color;
        chart
            .draw_series(LineSeries::new(pts, c.stroke_width(2)))
            .map_err(|e| e.to_string())?
            .label(*name)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(|e| e.to_string())
}

fn panel_builder<'a, 'b>(
    area: &'a DrawingArea<BitMapBackend<'b>, plotters::coord::Shift>,
    title: &str,
) -> ChartBuilder<'a, 'b, BitMapBackend<'b>> {
    let mut builder = ChartBuilder::on(area);
    builder
        .caption(title, ("sans-serif", 18))
        .margin(10)
        .x_label_area_size(30)
        .y_label_area_size(70);
    builder
}

/// One log-scale time series panel.
fn log_panel(
    area: &DrawingArea<BitMapBackend, plotters::coord::Shift>,
    title: &str,
    t_end: f64,
    series: &[Series],
) -> std::result::Result<(), String> {
    let (lo, hi) = log_range(series.iter().flat_map(|s| s.2.iter().map(|p| p.1)));
    let mut chart = panel_builder(area, title)
        .build_cartesian_2d(0.0..t_end.max(1e-6), (lo..hi).log_scale())
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .x_desc("t (s)")
        .y_label_formatter(&|y| format!("{y:.0e}"))
        .draw()
        .map_err(|e| e.to_string())?;
    draw_lines(&mut chart, series, |v| v > 0.0 && v.is_finite())
}

/// One linear time series panel.
fn lin_panel(
    area: &DrawingArea<BitMapBackend, plotters::coord::Shift>,
    title: &str,
    t_end: f64,
    series: &[Series],
) -> std::result::Result<(), String> {
    let (lo, hi) = lin_range(series.iter().flat_map(|s| s.2.iter().map(|p| p.1)));
    let mut chart = panel_builder(area, title)
        .build_cartesian_2d(0.0..t_end.max(1e-6), lo..hi)
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .x_desc("t (s)")
        .draw()
        .map_err(|e| e.to_string())?;
    draw_lines(&mut chart, series, f64::is_finite)
}

pub(crate) const COLORS: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
];

/// Write every plot of a run into `dir`; returns the files written.
pub fn write_all(dir: &Path, records: &[FrameRecord], summary: &Summary) -> Result<Vec<PathBuf>> {
    register_font();
    let image_size = (summary.image_size[0], summary.image_size[1]);
    let desired_points = summary.desired_points.map(|p| (p[0], p[1]));
    let true_points: Vec<[(f64, f64); 4]> = records.iter().map(|r| r.true_points.map(|p| (p.u, p.v))).collect();
    let target_corners = &summary.target_in_desired_m;
    let t_end = records.last().map_or(1.0, |r| r.t);
    let series = |f: &dyn Fn(&FrameRecord) -> Option<f64>| -> Vec<(f64, f64)> {
        records.iter().filter_map(|r| f(r).map(|v| (r.t, v))).collect()
    };
    let mut written = Vec::new();

    let path = dir.join("errors.png");
    {
        let root = BitMapBackend::new(&path, SIZE).into_drawing_area();
        root.fill(&WHITE).map_err(err(&path))?;
        log_panel(
            &root,
            "true errors",
            t_end,
            &[
                ("largest point error (px)", COLORS[0], series(&|r| Some(r.point_err_px))),
                ("rotation (deg)", COLORS[1], series(&|r| Some(r.rot_err_deg))),
                ("translation (mm)", COLORS[2], series(&|r| Some(r.trans_err_m * 1e3))),
                ("|e_v3|", COLORS[3], series(&|r| Some(r.ev_true[2].abs()))),
            ],
        )
        .map_err(err(&path))?;
        root.present().map_err(err(&path))?;
    }
    written.push(path);

    let path = dir.join("twist.png");
    {
        let root = BitMapBackend::new(&path, SIZE).into_drawing_area();
        root.fill(&WHITE).map_err(err(&path))?;
        let (top, bottom) = root.split_vertically(SIZE.1 / 2);
        let names = ["vx", "vy", "vz"];
        let lin: Vec<Series> = (0..3)
            .map(|k| (names[k], COLORS[k], series(&|r| Some(r.twist[k]))))
            .collect();
        lin_panel(&top, "linear velocity v_c (m/s)", t_end, &lin).map_err(err(&path))?;
        let names = ["wx", "wy", "wz"];
        let ang: Vec<Series> = (0..3)
            .map(|k| (names[k], COLORS[k + 3], series(&|r| Some(r.twist[3 + k].to_degrees()))))
            .collect();
        lin_panel(&bottom, "angular velocity w_c (deg/s)", t_end, &ang).map_err(err(&path))?;
        root.present().map_err(err(&path))?;
    }
    written.push(path);

    if records.iter().any(|r| r.estimates.is_some()) {
        let path = dir.join("estimates.png");
        {
            let root = BitMapBackend::new(&path, SIZE).into_drawing_area();
            root.fill(&WHITE).map_err(err(&path))?;
            let (top, bottom) = root.split_vertically(SIZE.1 / 2);
            lin_panel(
                &top,
                "adaptive estimates",
                t_end,
                &[
                    ("|eta^|", COLORS[0], series(&|r| r.estimates.map(|e| e.0))),
                    ("|phi^|", COLORS[1], series(&|r| r.estimates.map(|e| e.1))),
                ],
            )
            .map_err(err(&path))?;
            log_panel(
                &bottom,
                "Lyapunov functions (from the truth)",
                t_end,
                &[
                    ("V_w (46)", COLORS[2], series(&|r| r.v_w)),
                    ("V_v (52)", COLORS[3], series(&|r| r.v_v)),
                ],
            )
            .map_err(err(&path))?;
            root.present().map_err(err(&path))?;
        }
        written.push(path);
    }

    let path = dir.join("image.png");
    {
        let (w, h) = (image_size.0 as f64, image_size.1 as f64);
        let scale = 720.0 / w.max(h);
        let size = (((w * scale) as u32 + 90).max(200), ((h * scale) as u32 + 70).max(200));
        let root = BitMapBackend::new(&path, size).into_drawing_area();
        root.fill(&WHITE).map_err(err(&path))?;
        let all = true_points.iter().flat_map(|f| f.iter().copied());
        let (mut u0, mut u1, mut v0, mut v1) = (0.0f64, w, 0.0f64, h);
        for (u, v) in all.filter(|p| p.0.is_finite() && p.1.is_finite()) {
            u0 = u0.min(u);
            u1 = u1.max(u);
            v0 = v0.min(v);
            v1 = v1.max(v);
        }
        let mut chart = ChartBuilder::on(&root)
            .caption("image-plane paths of O_1..O_4 (o start, x desired)", ("sans-serif", 18))
            .margin(10)
            .x_label_area_size(30)
            .y_label_area_size(50)
            // Rows grow downwards, as in the image.
            .build_cartesian_2d(u0 - 10.0..u1 + 10.0, v1 + 10.0..v0 - 10.0)
            .map_err(err(&path))?;
        chart
            .configure_mesh()
            .x_desc("u (px)")
            .y_desc("v (px)")
            .draw()
            .map_err(err(&path))?;
        chart
            .draw_series(std::iter::once(PathElement::new(
                vec![(0.0, 0.0), (w, 0.0), (w, h), (0.0, h), (0.0, 0.0)],
                BLACK.stroke_width(2),
            )))
            .map_err(err(&path))?;
        for k in 0..4 {
            let c = COLORS[k];
            let pts: Vec<(f64, f64)> = true_points.iter().map(|f| f[k]).collect();
            chart
                .draw_series(LineSeries::new(pts.iter().copied(), c.stroke_width(2)))
                .map_err(err(&path))?
                .label(format!("O_{}", k + 1))
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2)));
            if let (Some(first), Some(last)) = (pts.first(), pts.last()) {
                chart
                    .draw_series([
                        Circle::new(*first, 6, c.stroke_width(2)),
                        Circle::new(*last, 3, c.filled()),
                    ])
                    .map_err(err(&path))?;
            }
            let d = desired_points[k];
            chart
                .draw_series(std::iter::once(Cross::new(d, 8, BLACK.stroke_width(2))))
                .map_err(err(&path))?;
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(err(&path))?;
        root.present().map_err(err(&path))?;
    }
    written.push(path);

    let path = dir.join("path.png");
    {
        let root = BitMapBackend::new(&path, (720, 720)).into_drawing_area();
        root.fill(&WHITE).map_err(err(&path))?;
        let cam: Vec<(f64, f64, f64)> = records
            .iter()
            .map(|r| (r.camera_in_desired[0], r.camera_in_desired[1], r.camera_in_desired[2]))
            .collect();
        let pts = cam
            .iter()
            .copied()
            .chain(target_corners.iter().map(|c| (c[0], c[1], c[2])))
            .chain(std::iter::once((0.0, 0.0, 0.0)));
        let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
        for p in pts {
            for (k, x) in [p.0, p.1, p.2].into_iter().enumerate() {
                if x.is_finite() {
                    lo[k] = lo[k].min(x);
                    hi[k] = hi[k].max(x);
                }
            }
        }
        let span = (0..3).map(|k| hi[k] - lo[k]).fold(0.1, f64::max) * 0.55;
        let mid = [0, 1, 2].map(|k| 0.5 * (lo[k] + hi[k]));
        let mut chart = ChartBuilder::on(&root)
            .caption("camera path in F* (x right, y down, z forward; m)", ("sans-serif", 18))
            .margin(20)
            .build_cartesian_3d(
                mid[0] - span..mid[0] + span,
                mid[1] - span..mid[1] + span,
                mid[2] - span..mid[2] + span,
            )
            .map_err(err(&path))?;
        chart.with_projection(|mut p| {
            p.pitch = 0.5;
            p.yaw = 0.7;
            p.scale = 0.8;
            p.into_matrix()
        });
        chart.configure_axes().draw().map_err(err(&path))?;
        chart
            .draw_series(LineSeries::new(cam.iter().copied(), COLORS[0].stroke_width(2)))
            .map_err(err(&path))?
            .label("camera")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], COLORS[0].stroke_width(2)));
        let square: Vec<(f64, f64, f64)> = target_corners
            .iter()
            .chain(std::iter::once(&target_corners[0]))
            .map(|c| (c[0], c[1], c[2]))
            .collect();
        chart
            .draw_series(LineSeries::new(square, COLORS[3].stroke_width(2)))
            .map_err(err(&path))?
            .label("target O_1..O_4")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], COLORS[3].stroke_width(2)));
        if let (Some(first), Some(_)) = (cam.first(), cam.last()) {
            chart
                .draw_series([
                    Circle::new(*first, 6, COLORS[0].stroke_width(2)),
                    Circle::new((0.0, 0.0, 0.0), 4, BLACK.filled()),
                ])
                .map_err(err(&path))?;
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(err(&path))?;
        root.present().map_err(err(&path))?;
    }
    written.push(path);
    Ok(written)
}
