//! Reading and writing depth maps: float32 TIFF (metres), 16-bit PNG (millimetres), `.npy` (metres).
//!
//! In every format 0 marks an invalid pixel. On reading, NaN, infinities and negative values are kept as they are
//! and count as invalid ([`is_valid_depth`](crate::validity::is_valid_depth)). On writing, invalid pixels are
//! written as 0.

use std::io::Cursor;
use std::path::Path;

use crate::error::{CoreError, Result};
use crate::image::DepthMap;
use crate::io::TiffCompression;
use crate::io::atomic::write_atomic;
use crate::io::npy::{read_npy_2d, write_npy_f32};
use crate::io::rgb::{dims_u32, write_png};
use crate::io::{check_pixels, extension, read_nonempty};
use crate::validity::is_valid_depth;

/// Millimetres per metre, the unit of 16-bit PNG depth.
pub const MM_PER_M: f32 = 1000.0;
/// The largest depth a 16-bit PNG can hold, in millimetres.
pub const PNG16_MAX_MM: u16 = u16::MAX;

/// A depth file format.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DepthFormat {
    /// Single-channel float32 TIFF in metres (FLSea's format), LZW-compressed.
    Tiff,
    /// Single-channel 16-bit PNG in millimetres (KITTI/NYU convention); 0 = invalid.
    Png16,
    /// NumPy `.npy`, float32 (read: float32 or float64), metres.
    Npy,
}

impl DepthFormat {
    /// The format of a path, by extension (`.tif`/`.tiff`, `.png`, `.npy`).
    pub fn from_path(path: &Path) -> Result<Self> {
        match extension(path).as_str() {
            "tif" | "tiff" => Ok(Self::Tiff),
            "png" => Ok(Self::Png16),
            "npy" => Ok(Self::Npy),
            other => Err(CoreError::Unsupported {
                path: path.to_path_buf(),
                what: "depth file extension",
                found: format!("{other:?}"),
                expected: ".tif, .tiff, .png or .npy".into(),
            }),
        }
    }

    /// The file extension written for this format (without the dot).
    pub fn extension(self) -> &'static str {
        match self {
            Self::Tiff => "tif",
            Self::Png16 => "png",
            Self::Npy => "npy",
        }
    }
}

/// Reads a depth map in metres; the format follows the extension.
pub fn read_depth(path: &Path) -> Result<DepthMap> {
    match DepthFormat::from_path(path)? {
        DepthFormat::Tiff => read_depth_tiff(path),
        DepthFormat::Png16 => read_depth_png16(path),
        DepthFormat::Npy => {
            let arr = read_npy_2d(path)?;
            DepthMap::new(arr.cols, arr.rows, arr.data.into_iter().map(|v| v as f32).collect())
        }
    }
}

fn read_depth_tiff(path: &Path) -> Result<DepthMap> {
    let bytes = read_nonempty(path)?;
    let tiff_err = |e: tiff::TiffError| CoreError::decode(path, "TIFF", e);
    let mut decoder = tiff::decoder::Decoder::new(Cursor::new(&bytes)).map_err(tiff_err)?;
    let (width, height) = decoder.dimensions().map_err(tiff_err)?;
    check_pixels(path, "TIFF", width.into(), height.into())?;
    let colour = decoder.colortype().map_err(tiff_err)?;
    if !matches!(colour, tiff::ColorType::Gray(32 | 64)) {
        return Err(CoreError::Unsupported {
            path: path.to_path_buf(),
            what: "depth TIFF colour type",
            found: format!("{colour:?}"),
            expected: "single-channel float32 or float64 (metres)".into(),
        });
    }
    let values: Vec<f32> = match decoder.read_image().map_err(tiff_err)? {
        tiff::decoder::DecodingResult::F32(v) => v,
        tiff::decoder::DecodingResult::F64(v) => v.into_iter().map(|d| d as f32).collect(),
        _ => {
            return Err(CoreError::Unsupported {
                path: path.to_path_buf(),
                what: "depth TIFF sample format",
                found: "integer samples".into(),
                expected: "IEEE float (SampleFormat 3), metres".into(),
            });
        }
    };
    DepthMap::new(width as usize, height as usize, values)
}

fn read_depth_png16(path: &Path) -> Result<DepthMap> {
    let bytes = read_nonempty(path)?;
    let png_err = |e: png::DecodingError| CoreError::decode(path, "PNG", e);
    let decoder = png::Decoder::new(Cursor::new(&bytes));
    let mut reader = decoder.read_info().map_err(png_err)?;
    check_pixels(path, "PNG", reader.info().width.into(), reader.info().height.into())?;
    let (colour, bits) = reader.output_color_type();
    if colour != png::ColorType::Grayscale || bits != png::BitDepth::Sixteen {
        return Err(CoreError::Unsupported {
            path: path.to_path_buf(),
            what: "depth PNG format",
            found: format!("{colour:?} {bits:?}"),
            expected: "16-bit greyscale in millimetres".into(),
        });
    }
    let size = reader.output_buffer_size().ok_or_else(|| CoreError::decode(path, "PNG", "image too large"))?;
    let mut buf = vec![0; size];
    let info = reader.next_frame(&mut buf).map_err(png_err)?;
    let values = buf[..info.buffer_size()]
        .chunks_exact(2)
        .map(|b| f32::from(u16::from_be_bytes([b[0], b[1]])) / MM_PER_M)
        .collect();
    DepthMap::new(info.width as usize, info.height as usize, values)
}

/// Writes a depth map in metres atomically in `format`. Invalid pixels become 0.
///
/// For [`DepthFormat::Png16`] depths are rounded to whole millimetres and clamped to 1..=65535 mm, so a valid
/// depth never turns into the invalid value 0 and depths beyond 65.535 m saturate.
pub fn write_depth(path: &Path, depth: &DepthMap, format: DepthFormat) -> Result<()> {
    let clean: Vec<f32> = depth.as_slice().iter().map(|&d| if is_valid_depth(d) { d } else { 0.0 }).collect();
    let (width, height) = (depth.width(), depth.height());
    match format {
        DepthFormat::Tiff => write_float_tiff(path, width, height, &clean, TiffCompression::Lzw),
        DepthFormat::Png16 => {
            let bytes: Vec<u8> = clean
                .iter()
                .flat_map(|&d| {
                    let mm =
                        if d > 0.0 { (d * MM_PER_M).round().clamp(1.0, f32::from(PNG16_MAX_MM)) as u16 } else { 0 };
                    mm.to_be_bytes()
                })
                .collect();
            write_png(path, width, height, png::ColorType::Grayscale, png::BitDepth::Sixteen, &bytes)
        }
        DepthFormat::Npy => write_npy_f32(path, height, width, &clean),
    }
}

/// Writes a depth map in metres atomically as a float32 TIFF with the chosen compression (FLSea's is LZW;
/// [`write_depth`] with [`DepthFormat::Tiff`] writes that). Invalid pixels become 0.
pub fn write_depth_tiff(path: &Path, depth: &DepthMap, compression: TiffCompression) -> Result<()> {
    let clean: Vec<f32> = depth.as_slice().iter().map(|&d| if is_valid_depth(d) { d } else { 0.0 }).collect();
    write_float_tiff(path, depth.width(), depth.height(), &clean, compression)
}

fn write_float_tiff(
    path: &Path,
    width: usize,
    height: usize,
    data: &[f32],
    compression: TiffCompression,
) -> Result<()> {
    let (w, h) = dims_u32(width, height)?;
    write_atomic(path, |out| {
        let enc_err = |e: tiff::TiffError| CoreError::tiff_encode(path, e);
        let mut encoder = tiff::encoder::TiffEncoder::new(out).map_err(enc_err)?.with_compression(compression.into());
        encoder.write_image::<tiff::encoder::colortype::Gray32Float>(w, h, data).map_err(enc_err)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn temp(name: &str) -> uwdepth_testkit::ScratchFile {
        uwdepth_testkit::ScratchFile::new(name)
    }

    fn sample() -> DepthMap {
        DepthMap::new(3, 2, vec![0.0, 1.25, 2.5, f32::NAN, 70.0, 0.0002]).unwrap()
    }

    #[test]
    fn tiff_and_npy_round_trip_exactly_with_invalid_as_zero() {
        for name in ["d.tif", "d.npy"] {
            let path = temp(name);
            write_depth(&path, &sample(), DepthFormat::from_path(&path).unwrap()).unwrap();
            let back = read_depth(&path).unwrap();
            assert_eq!(back.as_slice(), &[0.0, 1.25, 2.5, 0.0, 70.0, 0.0002], "{name}");
        }
    }

    #[test]
    fn every_tiff_compression_round_trips() {
        for (name, compression) in [
            ("lzw.tif", TiffCompression::Lzw),
            ("deflate.tif", TiffCompression::Deflate),
            ("raw.tif", TiffCompression::None),
        ] {
            let path = temp(name);
            write_depth_tiff(&path, &sample(), compression).unwrap();
            assert_eq!(read_depth(&path).unwrap().as_slice(), &[0.0, 1.25, 2.5, 0.0, 70.0, 0.0002], "{name}");
        }
    }

    #[test]
    fn png16_is_millimetres_clamped_to_valid_range() {
        let path = temp("d.png");
        write_depth(&path, &sample(), DepthFormat::Png16).unwrap();
        let back = read_depth(&path).unwrap();
        assert_eq!(back.as_slice(), &[0.0, 1.25, 2.5, 0.0, 65.535, 0.001]);
    }

    #[test]
    fn rgb_tiff_is_rejected_as_depth() {
        let path = temp("rgb.tif");
        let img = crate::image::RgbImage::new(2, 2, vec![1; 12]).unwrap();
        write_atomic(&path, |out| {
            let mut enc = tiff::encoder::TiffEncoder::new(out).unwrap();
            enc.write_image::<tiff::encoder::colortype::RGB8>(2, 2, img.as_raw()).unwrap();
            Ok(())
        })
        .unwrap();
        let err = read_depth(&path).unwrap_err();
        assert!(matches!(err, CoreError::Unsupported { .. }), "{err}");
    }

    #[test]
    fn unknown_extension_is_rejected() {
        assert!(DepthFormat::from_path(Path::new("x.exr")).is_err());
    }
}
