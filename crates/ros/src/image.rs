//! `sensor_msgs/Image` and `CompressedImage` to uwdepth's [`RgbImage`], and depth maps to `32FC1` images
//! (REP 118: metres, NaN where there is no depth).

use std::path::Path;

use uwdepth_core::io::MAX_IMAGE_PIXELS;
use uwdepth_core::io::rgb::decode_rgb;
use uwdepth_core::{DepthMap, RgbImage};

use crate::error::{Result, RosError};
use crate::msg::{CompressedImage, Header, Image};

/// The encodings [`decode_image`] reads.
pub const SUPPORTED_ENCODINGS: &str =
    "rgb8, bgr8, rgba8, bgra8, mono8, bayer_rggb8, bayer_bggr8, bayer_gbrg8, bayer_grbg8";

/// REP 118's encoding of a float depth image in metres.
pub const DEPTH_ENCODING: &str = "32FC1";

/// The colour of each position of a 2x2 Bayer cell, row-major.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Cfa {
    Red,
    Green,
    Blue,
}

/// The 2x2 cell of a `bayer_*8` encoding.
fn bayer_pattern(encoding: &str) -> Option<[Cfa; 4]> {
    use Cfa::{Blue as B, Green as G, Red as R};
    Some(match encoding {
        "bayer_rggb8" => [R, G, G, B],
        "bayer_bggr8" => [B, G, G, R],
        "bayer_gbrg8" => [G, B, R, G],
        "bayer_grbg8" => [G, R, B, G],
        _ => return None,
    })
}

/// Decodes an image message to 8-bit RGB; `source` names the message in errors (`bag.mcap: /topic #n`).
///
/// Bayer images are demosaiced by their 2x2 cells: each pixel gets its cell's red, blue and mean green (the
/// image keeps its size; fine detail is halved, which the network's 640x480 input hardly sees).
pub fn decode_image(image: &Image, source: &str) -> Result<RgbImage> {
    let bad = |reason: String| RosError::message(source, reason);
    let (width, height) = (image.width as usize, image.height as usize);
    let pixels = (width as u64).saturating_mul(height as u64);
    if pixels == 0 || pixels > MAX_IMAGE_PIXELS {
        return Err(bad(format!("{width}x{height} pixels (allowed: 1 to {MAX_IMAGE_PIXELS})")));
    }
    let bayer = bayer_pattern(&image.encoding);
    let channels = match image.encoding.as_str() {
        "rgb8" | "bgr8" => 3,
        "rgba8" | "bgra8" => 4,
        "mono8" | "8UC1" => 1,
        _ if bayer.is_some() => 1,
        other => {
            return Err(bad(format!(
                "image encoding {other:?} is not supported (supported: {SUPPORTED_ENCODINGS}; compressed images: \
                 jpeg, png)"
            )));
        }
    };
    let row_bytes = width * channels;
    let step = image.step as usize;
    if step < row_bytes {
        return Err(bad(format!("step {step} is less than {width} pixels x {channels} bytes")));
    }
    let needed = step.saturating_mul(height - 1).saturating_add(row_bytes);
    if image.data.len() < needed {
        return Err(bad(format!(
            "{} data bytes, expected {needed} for {width}x{height} {} with step {step}",
            image.data.len(),
            image.encoding
        )));
    }
    let row = |r: usize| &image.data[r * step..r * step + row_bytes];
    let mut rgb = Vec::with_capacity(width * height * 3);
    if let Some(pattern) = bayer {
        rgb.resize(width * height * 3, 0);
        demosaic_cells(&image.data, step, width, height, pattern, &mut rgb);
    } else {
        for r in 0..height {
            let samples = row(r);
            match image.encoding.as_str() {
                "rgb8" => rgb.extend_from_slice(samples),
                "bgr8" => samples.chunks_exact(3).for_each(|p| rgb.extend([p[2], p[1], p[0]])),
                "rgba8" => samples.chunks_exact(4).for_each(|p| rgb.extend([p[0], p[1], p[2]])),
                "bgra8" => samples.chunks_exact(4).for_each(|p| rgb.extend([p[2], p[1], p[0]])),
                _ => samples.iter().for_each(|&g| rgb.extend([g, g, g])),
            }
        }
    }
    Ok(RgbImage::new(width, height, rgb)?)
}

/// Each pixel gets the red, blue and mean green of its 2x2 cell (cells clipped at an odd last row or column).
fn demosaic_cells(data: &[u8], step: usize, width: usize, height: usize, pattern: [Cfa; 4], rgb: &mut [u8]) {
    for cell_row in (0..height).step_by(2) {
        for cell_col in (0..width).step_by(2) {
            let (mut sum, mut count) = ([0u32; 3], [0u32; 3]);
            for (i, colour) in pattern.iter().enumerate() {
                let (r, c) = (cell_row + i / 2, cell_col + i % 2);
                if r < height && c < width {
                    let channel = *colour as usize;
                    sum[channel] += u32::from(data[r * step + c]);
                    count[channel] += 1;
                }
            }
            // A clipped cell may lack a colour: take its neighbour's in the cell (grey if only green is left).
            let mean = |ch: usize| (sum[ch] + count[ch] / 2).checked_div(count[ch]);
            let g = mean(1).unwrap_or(0);
            let px = [mean(0).unwrap_or(g), g, mean(2).unwrap_or(g)].map(|v| v.min(255) as u8);
            for r in cell_row..(cell_row + 2).min(height) {
                for c in cell_col..(cell_col + 2).min(width) {
                    rgb[(r * width + c) * 3..(r * width + c) * 3 + 3].copy_from_slice(&px);
                }
            }
        }
    }
}

/// Decodes a compressed image message (JPEG or PNG, recognised by content) to 8-bit RGB.
pub fn decode_compressed(image: &CompressedImage, source: &str) -> Result<RgbImage> {
    decode_rgb(&image.data, Path::new(source)).map_err(|e| RosError::message(source, e))
}

/// A `32FC1` image of `values` (metres; pixels that are not `valid` become NaN, as REP 118 marks no depth).
pub fn float_image(header: &Header, values: &DepthMap, valid: Option<&[bool]>) -> Image {
    let (width, height) = (values.width(), values.height());
    let mut data = Vec::with_capacity(width * height * 4);
    for (i, &v) in values.as_slice().iter().enumerate() {
        let usable = valid.is_none_or(|mask| mask.get(i).copied().unwrap_or(false));
        data.extend_from_slice(&(if usable { v } else { f32::NAN }).to_le_bytes());
    }
    Image {
        header: header.clone(),
        height: height as u32,
        width: width as u32,
        encoding: DEPTH_ENCODING.into(),
        is_bigendian: 0,
        step: (width * 4) as u32,
        data,
    }
}

/// The values of a `32FC1` image (either byte order).
pub fn decode_float_image(image: &Image, source: &str) -> Result<DepthMap> {
    let bad = |reason: String| RosError::message(source, reason);
    if image.encoding != DEPTH_ENCODING {
        return Err(bad(format!("encoding {:?}, expected {DEPTH_ENCODING}", image.encoding)));
    }
    let (width, height) = (image.width as usize, image.height as usize);
    let pixels = (width as u64).saturating_mul(height as u64);
    let step = image.step as usize;
    if pixels == 0 || pixels > MAX_IMAGE_PIXELS || step < width * 4 || image.data.len() < step * height {
        return Err(bad(format!("{width}x{height} with step {step} and {} data bytes", image.data.len())));
    }
    let mut values = Vec::with_capacity(width * height);
    for r in 0..height {
        for b in image.data[r * step..r * step + width * 4].chunks_exact(4) {
            let b = [b[0], b[1], b[2], b[3]];
            values.push(if image.is_bigendian != 0 { f32::from_be_bytes(b) } else { f32::from_le_bytes(b) });
        }
    }
    Ok(DepthMap::new(width, height, values)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn image(encoding: &str, width: u32, height: u32, step: u32, data: Vec<u8>) -> Image {
        Image { encoding: encoding.into(), width, height, step, data, ..Default::default() }
    }

    #[test]
    fn colour_orders_and_row_padding_are_read() {
        let rgb = decode_image(&image("rgb8", 2, 1, 8, vec![1, 2, 3, 4, 5, 6, 0, 0]), "m").unwrap();
        assert_eq!(rgb.as_raw(), &[1, 2, 3, 4, 5, 6]);
        let bgr = decode_image(&image("bgr8", 1, 2, 4, vec![1, 2, 3, 9, 4, 5, 6]), "m").unwrap();
        assert_eq!(bgr.as_raw(), &[3, 2, 1, 6, 5, 4]);
        let mono = decode_image(&image("mono8", 2, 1, 2, vec![7, 8]), "m").unwrap();
        assert_eq!(mono.as_raw(), &[7, 7, 7, 8, 8, 8]);
        let bgra = decode_image(&image("bgra8", 1, 1, 4, vec![1, 2, 3, 255]), "m").unwrap();
        assert_eq!(bgra.as_raw(), &[3, 2, 1]);
    }

    #[test]
    fn a_bayer_cell_gives_its_colours_to_its_four_pixels() {
        // RGGB cell: R 200, G 100 and 50 (mean 75), B 20; a clipped third column has G and B only.
        let data = vec![200, 100, 30, 50, 20, 40];
        let rgb = decode_image(&image("bayer_rggb8", 3, 2, 3, data), "m").unwrap();
        let px = |r: usize, c: usize| rgb.pixel(r, c).unwrap();
        assert_eq!(px(0, 0), [200, 75, 20]);
        assert_eq!(px(1, 1), [200, 75, 20]);
        // Column 2 (a new cell clipped to one column): R at (0,2) = 30, G at (1,2) = 40, no B → green.
        assert_eq!(px(0, 2), [30, 40, 40]);
    }

    #[test]
    fn bad_images_are_errors_naming_the_message() {
        let cases = [
            (image("16UC1", 1, 1, 2, vec![0, 0]), "not supported"),
            (image("rgb8", 2, 2, 6, vec![0; 11]), "11 data bytes"),
            (image("rgb8", 2, 2, 5, vec![0; 12]), "step 5"),
            (image("rgb8", 0, 2, 0, vec![]), "0x2 pixels"),
            (image("mono8", 100_000, 100_000, 100_000, vec![0; 10]), "allowed"),
        ];
        for (msg, expected) in cases {
            let err = decode_image(&msg, "dive.mcap: /cam #3").unwrap_err().to_string();
            assert!(err.contains("dive.mcap: /cam #3") && err.contains(expected), "{err}");
        }
    }

    #[test]
    fn depth_round_trips_as_32fc1_with_nan_where_invalid() {
        let depth = DepthMap::new(2, 1, vec![1.5, 2.5]).unwrap();
        let msg = float_image(&Header::default(), &depth, Some(&[true, false]));
        assert_eq!((msg.encoding.as_str(), msg.step, msg.data.len()), ("32FC1", 8, 8));
        let back = decode_float_image(&msg, "m").unwrap();
        assert_eq!(back.as_slice()[0], 1.5);
        assert!(back.as_slice()[1].is_nan());
    }
}
