//! Figure panels like the paper's Fig. 4/5: one column per frame, rows RGB / ground truth / S1 / S2 /
//! prediction / |error|, depth rows on one shared colour scale, a colour bar with its unit beside every row.

use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use uwdepth_core::resize::pillow::resize_bicubic_rgb;
use uwdepth_core::validity::is_valid_depth;
use uwdepth_core::{Grid, RgbImage};
use uwdepth_viz::{Colormap, quantise};

use crate::canvas::{Canvas, plot_err};
use crate::font::FONT_FAMILY;
use crate::{EvalError, GroundTruth};

/// Width of the row-label column, px.
const LABEL_W: usize = 120;
/// Height of the header with the frame names, px.
const HEADER_H: usize = 30;
/// Gap between tiles, px.
const GAP: usize = 4;
/// Width of the colour-bar column (bar and tick labels), px.
const BAR_AREA_W: usize = 110;
/// Width of a colour bar, px.
const BAR_W: usize = 16;
/// Vertical margin of a colour bar inside its row, px.
const BAR_MARGIN: usize = 12;
/// Labelled ticks per colour bar.
const BAR_TICKS: usize = 5;
/// Height of the footer with the legend note (two lines, so that a two-frame panel shows all of it), px.
const FOOTER_H: usize = 48;
/// Colour of pixels without a value (no ground truth), distinct from both ends of the colour maps.
pub const NO_DATA: [u8; 3] = [150, 150, 150];
/// The footer note, line by line.
const FOOTER: [&str; 2] = [
    "grey: no ground truth. Depth rows share one scale (1st-99th percentile of the ground truth);",
    "|error| is scaled to its 99th percentile.",
];
/// Distance between the footer's lines, px.
const FOOTER_LINE_PX: usize = 18;
/// Font size of labels, px.
const FONT_PX: u32 = 16;
/// Percentiles of the valid ground truth that set the shared depth scale (robust to a few far pixels).
const DEPTH_SCALE_PERCENTILES: (f64, f64) = (0.01, 0.99);
/// Percentile of the valid |error| that sets the top of the error scale.
const ERROR_SCALE_PERCENTILE: f64 = 0.99;

/// One column of a panel.
pub struct PanelFrame<'a> {
    /// Frame name, printed above the column.
    pub stem: &'a str,
    /// The RGB image (any size; resized to the tile size).
    pub rgb: &'a RgbImage,
    /// Its ground truth.
    pub truth: &'a GroundTruth,
    /// S1 (metres) of the priors the prediction used.
    pub s1_depth_m: &'a Grid<f32>,
    /// S2 (0..1).
    pub s2_proximity: &'a Grid<f32>,
    /// The prediction, metres, at the target's size.
    pub pred_m: &'a Grid<f32>,
}

/// The rows of a panel: label, and how the colour bar of the row reads.
#[derive(Clone, Copy, PartialEq)]
enum Row {
    Rgb,
    Truth,
    S1,
    S2,
    Prediction,
    Error,
}

const ROWS: [Row; 6] = [Row::Rgb, Row::Truth, Row::S1, Row::S2, Row::Prediction, Row::Error];

impl Row {
    fn label(self) -> &'static str {
        match self {
            Self::Rgb => "RGB",
            Self::Truth => "ground truth",
            Self::S1 => "S1 prior",
            Self::S2 => "S2 proximity",
            Self::Prediction => "prediction",
            Self::Error => "|error|",
        }
    }
}

/// A colour scale: map, range, unit.
#[derive(Clone, Copy)]
struct Scale {
    colormap: Colormap,
    low: f32,
    high: f32,
    unit: &'static str,
}

/// The value below which a fraction `q` of `values` lie (nearest rank); `None` for no values.
fn percentile(values: &mut [f32], q: f64) -> Option<f32> {
    if values.is_empty() {
        return None;
    }
    values.sort_unstable_by(f32::total_cmp);
    let i = ((values.len() - 1) as f64 * q).round() as usize;
    Some(values[i])
}

/// `|pred - gt|` where the ground truth is valid, 0 (drawn as "bad") elsewhere, and the valid values.
fn abs_error(frame: &PanelFrame) -> (Grid<f32>, Vec<f32>) {
    let mut err = frame.pred_m.clone();
    let mut valid = Vec::new();
    let truth = frame.truth.target.depth_m.as_slice();
    let mask = frame.truth.target.mask.as_slice();
    for ((e, &t), &m) in err.as_mut_slice().iter_mut().zip(truth).zip(mask) {
        if m {
            *e = (*e - t).abs();
            valid.push(*e);
        } else {
            *e = f32::NAN;
        }
    }
    (err, valid)
}

/// Renders a panel of `frames` (at least one, all with the same target size).
pub fn render_panel(frames: &[PanelFrame]) -> Result<RgbImage, EvalError> {
    let Some(first) = frames.first() else {
        return Err(EvalError::BadOption { option: "panel frames", reason: "no frame to draw".into() });
    };
    let (tile_w, tile_h) = (first.truth.target.depth_m.width(), first.truth.target.depth_m.height());
    let mut gt_values: Vec<f32> = Vec::new();
    let mut err_values: Vec<f32> = Vec::new();
    let mut errors = Vec::new();
    for f in frames {
        if (f.pred_m.width(), f.pred_m.height()) != (tile_w, tile_h) {
            return Err(EvalError::PredictionSize {
                stem: f.stem.to_string(),
                found: (f.pred_m.width(), f.pred_m.height()),
                expected: (tile_w, tile_h),
            });
        }
        let t = &f.truth.target;
        gt_values.extend(t.depth_m.as_slice().iter().zip(t.mask.as_slice()).filter(|(_, m)| **m).map(|(d, _)| *d));
        let (err, valid) = abs_error(f);
        err_values.extend(valid);
        errors.push(err);
    }
    let near_m = percentile(&mut gt_values, DEPTH_SCALE_PERCENTILES.0).unwrap_or(0.0);
    let far_m = percentile(&mut gt_values, DEPTH_SCALE_PERCENTILES.1).unwrap_or(1.0).max(near_m + 0.1);
    let err_top = percentile(&mut err_values, ERROR_SCALE_PERCENTILE).unwrap_or(1.0).max(0.05);
    let depth_scale = Scale { colormap: Colormap::InfernoR, low: near_m, high: far_m, unit: "m" };
    let scale_of = |row: Row| match row {
        Row::Rgb => None,
        Row::Truth | Row::S1 | Row::Prediction => Some(depth_scale),
        Row::S2 => Some(Scale { colormap: Colormap::Inferno, low: 0.0, high: 1.0, unit: "" }),
        Row::Error => Some(Scale { colormap: Colormap::Inferno, low: 0.0, high: err_top, unit: "m" }),
    };

    let width = LABEL_W + frames.len() * (tile_w + GAP) + BAR_AREA_W;
    let height = HEADER_H + ROWS.len() * (tile_h + GAP) + FOOTER_H;
    let mut canvas = Canvas::new(width, height);
    for (col, (f, err)) in frames.iter().zip(&errors).enumerate() {
        let x0 = LABEL_W + col * (tile_w + GAP);
        for (r, &row) in ROWS.iter().enumerate() {
            let y0 = HEADER_H + r * (tile_h + GAP);
            let tile = match (row, scale_of(row)) {
                (Row::Rgb, _) | (_, None) => resize_bicubic_rgb(f.rgb, tile_w, tile_h)?,
                (_, Some(scale)) => {
                    let grid = match row {
                        Row::Truth => f.truth.target_with_invalid_zero(),
                        Row::S1 => f.s1_depth_m.clone(),
                        Row::S2 => f.s2_proximity.clone(),
                        Row::Error => err.clone(),
                        _ => f.pred_m.clone(),
                    };
                    draw_scaled(&grid, scale, row == Row::S2 || row == Row::Error)?
                }
            };
            canvas.blit(&tile, x0, y0);
        }
    }
    let bar_x = LABEL_W + frames.len() * (tile_w + GAP) + GAP;
    for (r, &row) in ROWS.iter().enumerate() {
        if let Some(scale) = scale_of(row) {
            let y0 = HEADER_H + r * (tile_h + GAP) + BAR_MARGIN;
            let bar_h = tile_h.saturating_sub(2 * BAR_MARGIN).max(2);
            for y in 0..bar_h {
                let x = 1.0 - y as f32 / (bar_h - 1).max(1) as f32;
                let rgb = scale.colormap.lookup(x).map_or([0; 3], |c| c.map(quantise));
                for dx in 0..BAR_W {
                    canvas.put(bar_x + dx, y0 + y, rgb);
                }
            }
        }
    }
    canvas.draw("figure panel", |root| {
        let text = (FONT_FAMILY, FONT_PX).into_font().color(&BLACK);
        for (col, f) in frames.iter().enumerate() {
            let x = LABEL_W + col * (tile_w + GAP) + tile_w / 2;
            let style = text.clone().pos(Pos::new(HPos::Center, VPos::Center));
            root.draw_text(f.stem, &style, (x as i32, (HEADER_H / 2) as i32)).map_err(plot_err)?;
        }
        let footer_top = HEADER_H + ROWS.len() * (tile_h + GAP) + (FOOTER_H - FOOTER_LINE_PX * FOOTER.len()) / 2;
        let footer_style = (FONT_FAMILY, FONT_PX - 2).into_font().color(&BLACK).pos(Pos::new(HPos::Left, VPos::Top));
        for (i, line) in FOOTER.iter().enumerate() {
            let y = (footer_top + i * FOOTER_LINE_PX) as i32;
            root.draw_text(line, &footer_style, (LABEL_W as i32, y)).map_err(plot_err)?;
        }
        for (r, &row) in ROWS.iter().enumerate() {
            let y = HEADER_H + r * (tile_h + GAP) + tile_h / 2;
            let style = text.clone().pos(Pos::new(HPos::Right, VPos::Center));
            root.draw_text(row.label(), &style, ((LABEL_W - 8) as i32, y as i32)).map_err(plot_err)?;
            let Some(scale) = scale_of(row) else { continue };
            let y0 = HEADER_H + r * (tile_h + GAP) + BAR_MARGIN;
            let bar_h = tile_h.saturating_sub(2 * BAR_MARGIN).max(2);
            let tick_style = text.clone().pos(Pos::new(HPos::Left, VPos::Center));
            for k in 0..BAR_TICKS {
                let frac = k as f32 / (BAR_TICKS - 1) as f32;
                let value = scale.low + frac * (scale.high - scale.low);
                let ty = (y0 + bar_h - 1) as i32 - (frac * (bar_h - 1) as f32).round() as i32;
                let tx = (bar_x + BAR_W) as i32;
                root.draw(&PathElement::new(vec![(tx, ty), (tx + 4, ty)], BLACK)).map_err(plot_err)?;
                let label =
                    if scale.unit.is_empty() { format!("{value:.2}") } else { format!("{value:.1} {}", scale.unit) };
                root.draw_text(&label, &tick_style, (tx + 7, ty)).map_err(plot_err)?;
            }
        }
        Ok(())
    })?;
    canvas.into_image()
}

/// A grid drawn on a fixed scale, values clamped to it. Depth rows treat invalid depths (0, negative, NaN) as
/// "no data", drawn [`NO_DATA`] grey; the S2 and error rows only NaN, as 0 is a real value there.
fn draw_scaled(grid: &Grid<f32>, scale: Scale, zero_is_value: bool) -> Result<RgbImage, EvalError> {
    let span = scale.high - scale.low;
    let data = grid
        .as_slice()
        .iter()
        .flat_map(|&v| {
            let no_data = if zero_is_value { v.is_nan() } else { !is_valid_depth(v) };
            if no_data {
                return NO_DATA;
            }
            let x = ((v - scale.low) / span).clamp(0.0, 1.0);
            scale.colormap.lookup(x).map_or(NO_DATA, |c| c.map(quantise))
        })
        .collect();
    Ok(RgbImage::new(grid.width(), grid.height(), data)?)
}

#[cfg(test)]
mod tests {
    use uwdepth_core::validity::replace_invalid_with_max;

    use super::*;

    #[test]
    fn panel_has_the_layout_size_and_colours_the_error_row() {
        let depth = Grid::new(4, 3, vec![1.0, 2.0, 3.0, 0.0, 1.5, 2.5, 3.5, 4.0, 1.0, 1.0, 2.0, 2.0]).unwrap();
        let truth = GroundTruth::new(replace_invalid_with_max(&depth, "t").unwrap(), depth.clone(), "t").unwrap();
        let rgb = RgbImage::new(8, 6, vec![90; 8 * 6 * 3]).unwrap();
        let pred = depth.map(|d| d + 0.5);
        let s2 = depth.map(|_| 0.5);
        let frame =
            PanelFrame { stem: "0000", rgb: &rgb, truth: &truth, s1_depth_m: &depth, s2_proximity: &s2, pred_m: &pred };
        let img = render_panel(&[frame]).unwrap();
        assert_eq!(img.width(), LABEL_W + 4 + GAP + BAR_AREA_W);
        assert_eq!(img.height(), HEADER_H + 6 * (3 + GAP) + FOOTER_H);
        // The invalid ground-truth pixel (row 0, col 3) is "no data" in the GT and error rows, not in the prediction.
        let row_y = |r: usize| HEADER_H + r * (3 + GAP);
        assert_eq!(img.pixel(row_y(1), LABEL_W + 3), Some(NO_DATA));
        assert_eq!(img.pixel(row_y(5), LABEL_W + 3), Some(NO_DATA));
        assert_ne!(img.pixel(row_y(4), LABEL_W + 3), Some(NO_DATA));
    }
}
