//! Reading RGB images (TIFF with LZW/predictor as FLSea, PNG, JPEG) and writing PNG.

use std::io::Cursor;
use std::path::Path;

use crate::error::{CoreError, Result};
use crate::image::{RGB_CHANNELS, RgbImage};
use crate::io::atomic::write_atomic;
use crate::io::{TiffCompression, check_pixels, read_nonempty};

/// Image container formats recognised by their magic bytes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Format {
    Tiff,
    Png,
    Jpeg,
}

fn sniff(bytes: &[u8]) -> Option<Format> {
    match bytes {
        [b'I', b'I', 42, 0, ..] | [b'M', b'M', 0, 42, ..] | [b'I', b'I', 43, 0, ..] | [b'M', b'M', 0, 43, ..] => {
            Some(Format::Tiff)
        }
        [0x89, b'P', b'N', b'G', ..] => Some(Format::Png),
        [0xFF, 0xD8, 0xFF, ..] => Some(Format::Jpeg),
        _ => None,
    }
}

/// Reads an 8-bit RGB image from a TIFF, PNG or JPEG file (recognised by content, not extension).
///
/// Grey images are expanded to RGB and an alpha channel is dropped; 16-bit images are rejected
/// (FLSea's and the reference's inputs are 8-bit).
pub fn read_rgb(path: &Path) -> Result<RgbImage> {
    decode_rgb(&read_nonempty(path)?, path)
}

/// Decodes an 8-bit RGB image from the bytes of a TIFF, PNG or JPEG file, as [`read_rgb`]; `source` names them
/// in errors (a file, or a message in a bag).
pub fn decode_rgb(bytes: &[u8], source: &Path) -> Result<RgbImage> {
    let path = source;
    if bytes.is_empty() {
        return Err(CoreError::Empty { path: path.to_path_buf() });
    }
    match sniff(bytes) {
        Some(Format::Tiff) => read_tiff(path, bytes),
        Some(Format::Png) => read_png(path, bytes),
        Some(Format::Jpeg) => read_jpeg(path, bytes),
        None => Err(CoreError::Unsupported {
            path: path.to_path_buf(),
            what: "image format",
            found: format!("magic bytes {:02x?}", &bytes[..bytes.len().min(4)]),
            expected: "TIFF, PNG or JPEG".into(),
        }),
    }
}

/// Interleaved 8-bit samples with `channels` per pixel → RGB.
fn to_rgb(path: &Path, width: usize, height: usize, channels: usize, samples: Vec<u8>) -> Result<RgbImage> {
    let pixels = width * height;
    if samples.len() < pixels * channels {
        return Err(CoreError::decode(path, "image", format!("{} samples for {width}x{height}", samples.len())));
    }
    let data = match channels {
        3 => samples,
        1 => samples.iter().flat_map(|&g| [g; RGB_CHANNELS]).collect(),
        2 => samples.chunks_exact(2).flat_map(|ga| [ga[0]; RGB_CHANNELS]).collect(),
        4 => samples.chunks_exact(4).flat_map(|p| [p[0], p[1], p[2]]).collect(),
        n => {
            return Err(CoreError::Unsupported {
                path: path.to_path_buf(),
                what: "channel count",
                found: n.to_string(),
                expected: "1 to 4".into(),
            });
        }
    };
    RgbImage::new(width, height, data)
}

fn read_tiff(path: &Path, bytes: &[u8]) -> Result<RgbImage> {
    let tiff_err = |e: tiff::TiffError| CoreError::decode(path, "TIFF", e);
    let mut decoder = tiff::decoder::Decoder::new(Cursor::new(bytes)).map_err(tiff_err)?;
    let (width, height) = decoder.dimensions().map_err(tiff_err)?;
    check_pixels(path, "TIFF", width.into(), height.into())?;
    let colour = decoder.colortype().map_err(tiff_err)?;
    let channels = match colour {
        tiff::ColorType::Gray(8) => 1,
        tiff::ColorType::GrayA(8) => 2,
        tiff::ColorType::RGB(8) => 3,
        tiff::ColorType::RGBA(8) => 4,
        other => {
            return Err(CoreError::Unsupported {
                path: path.to_path_buf(),
                what: "TIFF colour type",
                found: format!("{other:?}"),
                expected: "8-bit grey, RGB or RGBA".into(),
            });
        }
    };
    match decoder.read_image().map_err(tiff_err)? {
        tiff::decoder::DecodingResult::U8(samples) => to_rgb(path, width as usize, height as usize, channels, samples),
        _ => Err(CoreError::decode(path, "TIFF", "8-bit colour type decoded to non-8-bit samples")),
    }
}

fn read_png(path: &Path, bytes: &[u8]) -> Result<RgbImage> {
    let png_err = |e: png::DecodingError| CoreError::decode(path, "PNG", e);
    let mut decoder = png::Decoder::new(Cursor::new(bytes));
    decoder.set_transformations(png::Transformations::EXPAND);
    let mut reader = decoder.read_info().map_err(png_err)?;
    check_pixels(path, "PNG", reader.info().width.into(), reader.info().height.into())?;
    let (colour, depth) = reader.output_color_type();
    if depth != png::BitDepth::Eight {
        return Err(CoreError::Unsupported {
            path: path.to_path_buf(),
            what: "PNG bit depth",
            found: format!("{depth:?}"),
            expected: "8-bit RGB image (16-bit PNGs are read as depth maps)".into(),
        });
    }
    let size = reader.output_buffer_size().ok_or_else(|| CoreError::decode(path, "PNG", "image too large"))?;
    let mut buf = vec![0; size];
    let info = reader.next_frame(&mut buf).map_err(png_err)?;
    buf.truncate(info.buffer_size());
    to_rgb(path, info.width as usize, info.height as usize, colour.samples(), buf)
}

fn read_jpeg(path: &Path, bytes: &[u8]) -> Result<RgbImage> {
    let mut decoder = jpeg_decoder::Decoder::new(Cursor::new(bytes));
    decoder.read_info().map_err(|e| CoreError::decode(path, "JPEG", e))?;
    let header = decoder.info().ok_or_else(|| CoreError::decode(path, "JPEG", "no image header"))?;
    check_pixels(path, "JPEG", header.width.into(), header.height.into())?;
    let samples = decoder.decode().map_err(|e| CoreError::decode(path, "JPEG", e))?;
    let info = decoder.info().ok_or_else(|| CoreError::decode(path, "JPEG", "no image header"))?;
    let channels = match info.pixel_format {
        jpeg_decoder::PixelFormat::L8 => 1,
        jpeg_decoder::PixelFormat::RGB24 => 3,
        other => {
            return Err(CoreError::Unsupported {
                path: path.to_path_buf(),
                what: "JPEG pixel format",
                found: format!("{other:?}"),
                expected: "8-bit grey or RGB".into(),
            });
        }
    };
    to_rgb(path, usize::from(info.width), usize::from(info.height), channels, samples)
}

/// Writes an 8-bit RGB PNG atomically.
pub fn write_rgb_png(path: &Path, image: &RgbImage) -> Result<()> {
    write_png(path, image.width(), image.height(), png::ColorType::Rgb, png::BitDepth::Eight, image.as_raw())
}

/// Writes an 8-bit RGB TIFF atomically: contiguous planes, with the horizontal predictor when compressed.
/// [`TiffCompression::Lzw`] is FLSea's format (spec §2.2).
pub fn write_rgb_tiff(path: &Path, image: &RgbImage, compression: TiffCompression) -> Result<()> {
    let (w, h) = dims_u32(image.width(), image.height())?;
    let predictor = if compression == TiffCompression::None {
        tiff::tags::Predictor::None
    } else {
        tiff::tags::Predictor::Horizontal
    };
    write_atomic(path, |out| {
        let enc_err = |e: tiff::TiffError| CoreError::tiff_encode(path, e);
        let mut encoder = tiff::encoder::TiffEncoder::new(out)
            .map_err(enc_err)?
            .with_compression(compression.into())
            .with_predictor(predictor);
        encoder.write_image::<tiff::encoder::colortype::RGB8>(w, h, image.as_raw()).map_err(enc_err)
    })
}

/// Writes a PNG of raw big-endian samples atomically.
pub(crate) fn write_png(
    path: &Path,
    width: usize,
    height: usize,
    colour: png::ColorType,
    depth: png::BitDepth,
    data: &[u8],
) -> Result<()> {
    let (w, h) = dims_u32(width, height)?;
    write_atomic(path, |out| {
        let png_err = |e: png::EncodingError| CoreError::png_encode(path, e);
        let mut encoder = png::Encoder::new(out, w, h);
        encoder.set_color(colour);
        encoder.set_depth(depth);
        let mut writer = encoder.write_header().map_err(png_err)?;
        writer.write_image_data(data).map_err(png_err)?;
        writer.finish().map_err(png_err)
    })
}

/// Image dimensions as the `u32` that image formats store.
pub(crate) fn dims_u32(width: usize, height: usize) -> Result<(u32, u32)> {
    match (u32::try_from(width), u32::try_from(height)) {
        (Ok(w), Ok(h)) => Ok((w, h)),
        _ => Err(CoreError::InvalidSize { what: "image file", width, height }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn temp(name: &str) -> uwdepth_testkit::ScratchFile {
        uwdepth_testkit::ScratchFile::new(name)
    }

    #[test]
    fn rgb_tiff_round_trips_with_lzw_and_predictor() {
        let path = temp("rgb_written.tiff");
        let data: Vec<u8> = (0..5 * 4 * 3).map(|i| (i * 37 % 256) as u8).collect();
        let img = RgbImage::new(5, 4, data).unwrap();
        write_rgb_tiff(&path, &img, TiffCompression::Lzw).unwrap();
        let deflated = temp("rgb_deflate.tiff");
        write_rgb_tiff(&deflated, &img, TiffCompression::Deflate).unwrap();
        assert_eq!(read_rgb(&deflated).unwrap(), img);
        assert_eq!(read_rgb(&path).unwrap(), img);
        let mut decoder = tiff::decoder::Decoder::new(std::io::Cursor::new(std::fs::read(&path).unwrap())).unwrap();
        let predictor = decoder.get_tag_u32(tiff::tags::Tag::Predictor).unwrap();
        let compression = decoder.get_tag_u32(tiff::tags::Tag::Compression).unwrap();
        assert_eq!((predictor, compression), (2, 5), "horizontal predictor, LZW");
    }

    #[test]
    fn png_round_trip() {
        let img = RgbImage::new(3, 2, (0..18).collect()).unwrap();
        let path = temp("rt.png");
        write_rgb_png(&path, &img).unwrap();
        assert_eq!(read_rgb(&path).unwrap(), img);
    }

    #[test]
    fn unknown_format_names_the_file() {
        let path = temp("junk.tiff");
        std::fs::write(&path, b"hello world").unwrap();
        let err = read_rgb(&path).unwrap_err().to_string();
        assert!(err.contains("junk.tiff") && err.contains("image format"), "{err}");
    }

    #[test]
    fn empty_and_missing_files_are_errors() {
        let path = temp("empty.png");
        std::fs::write(&path, b"").unwrap();
        assert!(matches!(read_rgb(&path), Err(CoreError::Empty { .. })));
        assert!(matches!(read_rgb(&temp("missing.png")), Err(CoreError::Io { .. })));
    }
}
