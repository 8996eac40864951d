//! `report.png`: the converged fraction of each controller against the baselines'
//! calibration error and against the initial rotation (one point per bin of the report,
//! each controller's points set a little apart).

use super::report::{Bin, Report};
use crate::closed_loop::plots::{register_font, COLORS};
use plotters::prelude::*;
use std::path::Path;

fn bin_label(b: &Bin) -> String {
    if b.range.1.is_finite() {
        format!("{}-{}", b.range.0, b.range.1)
    } else {
        format!(">{}", b.range.0)
    }
}

fn panel(
    area: &DrawingArea<BitMapBackend, plotters::coord::Shift>,
    title: &str,
    x_desc: &str,
    bins: &[Bin],
    report: &Report,
) -> Result<(), String> {
    let labels: Vec<String> = bins.iter().map(bin_label).collect();
    let mut chart = ChartBuilder::on(area)
        .caption(title, ("sans-serif", 18))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(50)
        .build_cartesian_2d(-0.5f64..bins.len() as f64 - 0.5, 0.0f64..1.05)
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .x_desc(x_desc)
        .y_desc("converged fraction")
        .x_labels(bins.len())
        .x_label_formatter(&|x| {
            let k = x.round();
            if (x - k).abs() < 1e-6 && k >= 0.0 {
                labels.get(k as usize).cloned().unwrap_or_default()
            } else {
                String::new()
            }
        })
        .draw()
        .map_err(|e| e.to_string())?;
    let n = report.study.controllers.len();
    for (c, controller) in report.study.controllers.iter().enumerate() {
        let color = COLORS[c % COLORS.len()];
        // Each controller a little to the side, so equal fractions do not hide each other.
        let dodge = 0.06 * (c as f64 - (n as f64 - 1.0) / 2.0);
        let points: Vec<(f64, f64)> = bins
            .iter()
            .enumerate()
            .filter(|(_, b)| b.trials > 0)
            .map(|(k, b)| (k as f64 + dodge, b.converged[c] as f64 / b.trials as f64))
            .collect();
        chart
            .draw_series(LineSeries::new(points.clone(), color.stroke_width(2)))
            .map_err(|e| e.to_string())?
            .label(controller.name())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2)));
        chart
            .draw_series(points.iter().map(|&p| Circle::new(p, 4, color.filled())))
            .map_err(|e| e.to_string())?;
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::LowerLeft)
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(|e| e.to_string())
}

/// Write `report.png`.
pub fn write(path: &Path, report: &Report) -> Result<(), String> {
    register_font();
    let root = BitMapBackend::new(path, (1280, 520)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let (left, right) = root.split_horizontally(640);
    let title = format!(
        "{} trials, {} measurement, seed {}",
        report.study.trials,
        report.study.measure.name(),
        report.study.seed
    );
    panel(
        &left,
        &format!("by calibration error ({title})"),
        "|A^-1 A_hat - I| of the baselines' nominal A_hat",
        &report.by_calibration,
        report,
    )?;
    panel(
        &right,
        "by initial rotation",
        "initial rotation (deg)",
        &report.by_rotation,
        report,
    )?;
    root.present().map_err(|e| format!("{}: {e}", path.display()))
}
