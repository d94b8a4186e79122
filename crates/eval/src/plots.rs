//! PNG plots of an evaluation, drawn with plotters: error against ground-truth depth, error against the number
//! of priors, and the density of predicted against true depth.

use std::path::Path;

use plotters::prelude::*;
use uwdepth_viz::{Colormap, quantise};

use crate::EvalError;
use crate::bins::{DENSITY_CELL_M, DensityHistogram};
use crate::canvas::{Canvas, plot_err};
use crate::font::FONT_FAMILY;
use crate::report::{MethodReport, SweepMetrics, SweepPoint};
use crate::uncertainty::UncertaintyReport;

/// Size of one chart, px.
const CHART: (usize, usize) = (600, 450);
/// Series colours, in method order (colour-blind-safe Okabe–Ito palette).
const PALETTE: [RGBColor; 6] = [
    RGBColor(0, 114, 178),
    RGBColor(230, 159, 0),
    RGBColor(0, 158, 115),
    RGBColor(204, 121, 167),
    RGBColor(86, 180, 233),
    RGBColor(213, 94, 0),
];
/// The y axis reaches this multiple of the largest value, so the legend (upper left) does not hide the data.
const LEGEND_HEADROOM: f64 = 1.35;
/// Density plots show true depths up to this quantile of the pixels (a few far pixels would squash the rest).
const DENSITY_QUANTILE: f64 = 0.995;
/// Density cells per axis at most (cells of the histogram are merged to stay below).
const DENSITY_MAX_CELLS: usize = 120;

fn font(size: u32) -> TextStyle<'static> {
    (FONT_FAMILY, size).into_font().color(&BLACK)
}

/// One line of a chart: label, colour and points.
struct Series {
    label: String,
    colour: RGBColor,
    points: Vec<(f64, f64)>,
}

/// A line chart with markers into `area`; `x_labels` (when given) names integer x positions.
fn line_chart(
    area: &DrawingArea<BitMapBackend<'_>, plotters::coord::Shift>,
    title: &str,
    (x_desc, y_desc): (&str, &str),
    series: &[Series],
    x_labels: Option<&[String]>,
) -> Result<(), String> {
    let all = series.iter().flat_map(|s| s.points.iter()).filter(|(x, y)| x.is_finite() && y.is_finite());
    let (mut x_max, mut y_max) = (0.0f64, 0.0f64);
    let mut x_min = f64::INFINITY;
    for &(x, y) in all {
        x_min = x_min.min(x);
        x_max = x_max.max(x);
        y_max = y_max.max(y);
    }
    if !x_min.is_finite() {
        (x_min, x_max) = (0.0, 1.0);
    }
    let x_range =
        if x_labels.is_some() { -0.3..(x_max + 0.3) } else { x_min.min(0.0)..(x_max + 0.25).max(x_min + 1.0) };
    let y_range = 0.0..(y_max * LEGEND_HEADROOM).max(1e-3);
    let mut chart = ChartBuilder::on(area)
        .caption(title, font(20))
        .margin(12)
        .x_label_area_size(44)
        .y_label_area_size(60)
        .build_cartesian_2d(x_range, y_range)
        .map_err(plot_err)?;
    let labels = x_labels.map(<[String]>::to_vec);
    let x_fmt = move |x: &f64| match &labels {
        Some(l) => {
            let i = x.round();
            if (x - i).abs() < 1e-6 && i >= 0.0 {
                l.get(i as usize).cloned().unwrap_or_default()
            } else {
                String::new()
            }
        }
        None => format!("{x:.1}"),
    };
    let mut mesh = chart.configure_mesh();
    mesh.x_desc(x_desc).y_desc(y_desc).label_style(font(14)).axis_desc_style(font(16)).x_label_formatter(&x_fmt);
    if let Some(l) = x_labels {
        mesh.x_labels(l.len().max(2) * 4 + 1);
    }
    mesh.draw().map_err(plot_err)?;
    for s in series {
        let pts: Vec<(f64, f64)> = s.points.iter().copied().filter(|(x, y)| x.is_finite() && y.is_finite()).collect();
        let colour = s.colour;
        chart
            .draw_series(LineSeries::new(pts.clone(), colour.stroke_width(2)))
            .map_err(plot_err)?
            .label(s.label.clone())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2)));
        chart.draw_series(pts.into_iter().map(|p| Circle::new(p, 3, colour.filled()))).map_err(plot_err)?;
    }
    chart
        .configure_series_labels()
        .label_font(font(14))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .position(SeriesLabelPosition::UpperLeft)
        .draw()
        .map_err(plot_err)?;
    Ok(())
}

/// RMSE and AbsRel per 0.5 m of ground-truth depth, one line per method.
pub fn error_vs_depth(methods: &[MethodReport], path: &Path) -> Result<(), EvalError> {
    let mut canvas = Canvas::new(2 * CHART.0, CHART.1);
    let series = |f: fn(&crate::bins::DepthBin) -> f64| -> Vec<Series> {
        methods
            .iter()
            .zip(PALETTE.iter().cycle())
            .map(|(m, &colour)| Series {
                label: m.label.clone(),
                colour,
                points: m.error_vs_depth.iter().map(|b| (0.5 * (b.lower_m + b.upper_m), f(b))).collect(),
            })
            .collect()
    };
    canvas.draw("error vs depth", |root| {
        let halves = root.split_evenly((1, 2));
        let desc = "ground-truth depth [m] (0.5 m bins)";
        line_chart(&halves[0], "RMSE per depth bin", (desc, "RMSE [m]"), &series(|b| b.rmse_m), None)?;
        line_chart(&halves[1], "AbsRel per depth bin", (desc, "AbsRel"), &series(|b| b.abs_rel), None)
    })?;
    canvas.write_png(path)
}

/// RMSE and AbsRel (per-image protocol, GT ≤ 10 m) against the number of priors, for the model and the
/// prior-only baseline.
pub fn error_vs_priors(sweep: &[SweepPoint], path: &Path) -> Result<(), EvalError> {
    let labels: Vec<String> = sweep.iter().map(|p| p.requested.clone()).collect();
    let series = |f: fn(&SweepMetrics) -> Option<f64>| -> Vec<Series> {
        let model = sweep.iter().enumerate().filter_map(|(i, p)| f(&p.model).map(|v| (i as f64, v))).collect();
        let prior = sweep
            .iter()
            .enumerate()
            .filter_map(|(i, p)| p.prior_only.as_ref().and_then(f).map(|v| (i as f64, v)))
            .collect();
        vec![
            Series { label: "model".into(), colour: PALETTE[0], points: model },
            Series { label: "prior only (S1)".into(), colour: PALETTE[2], points: prior },
        ]
    };
    let mut canvas = Canvas::new(2 * CHART.0, CHART.1);
    canvas.draw("error vs priors", |root| {
        let halves = root.split_evenly((1, 2));
        let desc = "priors per frame";
        let rmse = series(|m| m.per_image_10m.map(|v| v.rmse));
        let abs_rel = series(|m| m.per_image_10m.map(|v| v.abs_rel));
        line_chart(&halves[0], "RMSE (GT ≤ 10 m)", (desc, "RMSE [m]"), &rmse, Some(&labels))?;
        line_chart(&halves[1], "AbsRel (GT ≤ 10 m)", (desc, "AbsRel"), &abs_rel, Some(&labels))
    })?;
    canvas.write_png(path)
}

/// Sparsification curves: RMSE (left) and AbsRel (right) of the remaining pixels as the most uncertain are
/// removed, beside the oracle that removes the largest errors, per model method.
pub fn sparsification(reports: &[UncertaintyReport], path: &Path) -> Result<(), EvalError> {
    let series = |curve: fn(&UncertaintyReport) -> &[f64], oracle: fn(&UncertaintyReport) -> &[f64]| {
        let mut out = Vec::new();
        for (i, u) in reports.iter().filter(|u| u.frames > 0).enumerate() {
            let pts = |v: &[f64]| u.fractions.iter().map(|f| 100.0 * f).zip(v.iter().copied()).collect();
            let (colour, oracle_colour) = (PALETTE[(2 * i) % PALETTE.len()], PALETTE[(2 * i + 1) % PALETTE.len()]);
            out.push(Series { label: format!("{} (by σ)", u.name), colour, points: pts(curve(u)) });
            out.push(Series { label: format!("{} (oracle)", u.name), colour: oracle_colour, points: pts(oracle(u)) });
        }
        out
    };
    let mut canvas = Canvas::new(2 * CHART.0, CHART.1);
    canvas.draw("sparsification", |root| {
        let halves = root.split_evenly((1, 2));
        let desc = "pixels removed [%]";
        let rmse = series(|u| &u.rmse_by_sigma_m, |u| &u.rmse_oracle_m);
        let abs_rel = series(|u| &u.abs_rel_by_sigma, |u| &u.abs_rel_oracle);
        line_chart(&halves[0], "RMSE of the remaining pixels", (desc, "RMSE [m]"), &rmse, None)?;
        line_chart(&halves[1], "AbsRel of the remaining pixels", (desc, "AbsRel"), &abs_rel, None)
    })?;
    canvas.write_png(path)
}

/// Training curves: the objective of every step (left) and, per epoch, the training mean and the validation
/// objective (right). Points are `(x, value)`: step number, or epoch number.
pub fn training_curves(
    steps: &[(f64, f64)],
    epoch_train: &[(f64, f64)],
    epoch_val: &[(f64, f64)],
    path: &Path,
) -> Result<(), EvalError> {
    let mut canvas = Canvas::new(2 * CHART.0, CHART.1);
    let step_series = [Series { label: "training objective".into(), colour: PALETTE[0], points: steps.to_vec() }];
    let epoch_series = [
        Series { label: "training (mean over the epoch)".into(), colour: PALETTE[0], points: epoch_train.to_vec() },
        Series { label: "validation".into(), colour: PALETTE[1], points: epoch_val.to_vec() },
    ];
    canvas.draw("training curves", |root| {
        let halves = root.split_evenly((1, 2));
        line_chart(&halves[0], "objective per step", ("step", "objective"), &step_series, None)?;
        line_chart(&halves[1], "objective per epoch", ("epoch", "objective"), &epoch_series, None)
    })?;
    canvas.write_png(path)
}

/// Density of predicted against true depth (log-scaled counts, `inferno`), one chart per method, with the
/// identity line.
pub fn predicted_vs_true(hists: &[(&str, &DensityHistogram)], path: &Path) -> Result<(), EvalError> {
    let n = hists.len().max(1);
    let mut canvas = Canvas::new(n * CHART.1, CHART.1);
    canvas.draw("predicted vs true depth", |root| {
        let areas = root.split_evenly((1, n));
        for ((label, hist), area) in hists.iter().zip(&areas) {
            density_chart(area, label, hist)?;
        }
        Ok(())
    })?;
    canvas.write_png(path)
}

fn density_chart(
    area: &DrawingArea<BitMapBackend<'_>, plotters::coord::Shift>,
    label: &str,
    hist: &DensityHistogram,
) -> Result<(), String> {
    let top_m = hist.true_depth_quantile_m(DENSITY_QUANTILE).ceil().max(1.0);
    let cells = (top_m / DENSITY_CELL_M).round() as usize;
    let merge = cells.div_ceil(DENSITY_MAX_CELLS).max(1);
    let groups = cells.div_ceil(merge);
    let mut counts = vec![0u64; groups * groups];
    for ct in 0..cells {
        for cp in 0..cells {
            counts[(cp / merge) * groups + ct / merge] += hist.count(ct, cp);
        }
    }
    let max_log = counts.iter().map(|&c| (c as f64).ln_1p()).fold(0.0, f64::max).max(1e-9);
    let mut chart = ChartBuilder::on(area)
        .caption(label, font(18))
        .margin(12)
        .x_label_area_size(44)
        .y_label_area_size(52)
        .build_cartesian_2d(0.0..top_m, 0.0..top_m)
        .map_err(plot_err)?;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc("ground truth [m]")
        .y_desc("prediction [m]")
        .label_style(font(14))
        .axis_desc_style(font(16))
        .draw()
        .map_err(plot_err)?;
    let cell_m = merge as f64 * DENSITY_CELL_M;
    let rects = (0..groups * groups).filter(|&i| counts[i] > 0).map(|i| {
        let (gp, gt) = (i / groups, i % groups);
        let x = (counts[i] as f64).ln_1p() / max_log;
        let [r, g, b] = Colormap::Inferno.lookup(0.15 + 0.85 * x as f32).map_or([0; 3], |c| c.map(quantise));
        let (x0, y0) = (gt as f64 * cell_m, gp as f64 * cell_m);
        Rectangle::new([(x0, y0), (x0 + cell_m, y0 + cell_m)], RGBColor(r, g, b).filled())
    });
    chart.draw_series(rects).map_err(plot_err)?;
    chart
        .draw_series(LineSeries::new(vec![(0.0, 0.0), (top_m, top_m)], RGBColor(0, 158, 115).stroke_width(2)))
        .map_err(plot_err)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn density_plot_is_written() {
        let mut h = DensityHistogram::default();
        h.add(&[1.0, 2.0, 3.0], &[1.1, 2.1, 2.9], &[true; 3]);
        let dir = uwdepth_testkit::ScratchDir::new("eval-plot");
        let path = dir.join("density.png");
        predicted_vs_true(&[("m", &h)], &path).unwrap();
        let img = uwdepth_core::io::rgb::read_rgb(&path).unwrap();
        assert_eq!((img.width(), img.height()), (CHART.1, CHART.1));
        assert!(img.as_raw().iter().any(|&v| v < 100));
    }
}
