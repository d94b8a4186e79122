//! Corrupt, truncated, empty and mistyped inputs give errors that name the file, never a panic.
#![allow(clippy::unwrap_used)]

use uwdepth_core::CoreError;
use uwdepth_core::io::depth::read_depth;
use uwdepth_core::io::rgb::{read_rgb, write_rgb_png};
use uwdepth_testkit::{examples_dir, project_root};

fn scratch(name: &str) -> uwdepth_testkit::ScratchFile {
    uwdepth_testkit::ScratchFile::new(name)
}

fn assert_names_file(err: &CoreError, path: &std::path::Path) {
    let name = path.file_name().unwrap().to_string_lossy();
    assert!(err.to_string().contains(&*name), "error does not name {name}: {err}");
}

#[test]
fn truncated_and_corrupt_tiffs() {
    let bytes = std::fs::read(examples_dir().join("rgb/0000.tiff")).unwrap();
    for (name, data) in [
        ("half.tiff", bytes[..bytes.len() / 2].to_vec()),
        ("header_only.tiff", bytes[..16].to_vec()),
        ("garbled.tiff", {
            let mut b = bytes.clone();
            for v in &mut b[8..4096] {
                *v = 0xAB;
            }
            b
        }),
    ] {
        let path = scratch(name);
        std::fs::write(&path, data).unwrap();
        let err = read_rgb(&path).unwrap_err();
        assert_names_file(&err, &path);
        let depth_path = scratch(&name.replace(".tiff", "_depth.tif"));
        std::fs::copy(&path, &depth_path).unwrap();
        assert_names_file(&read_depth(&depth_path).unwrap_err(), &depth_path);
    }
    let depth = std::fs::read(examples_dir().join("depth/0000_depth.tif")).unwrap();
    let path = scratch("cut_depth.tif");
    std::fs::write(&path, &depth[..depth.len() - 1000]).unwrap();
    assert_names_file(&read_depth(&path).unwrap_err(), &path);
}

#[test]
fn wrong_kinds_of_data() {
    // An RGB TIFF is not a depth map; a float depth TIFF is not an RGB image; an 8-bit PNG is not 16-bit depth.
    let rgb_as_depth = scratch("rgb_as_depth.tif");
    std::fs::copy(examples_dir().join("rgb/0000.tiff"), &rgb_as_depth).unwrap();
    assert!(matches!(read_depth(&rgb_as_depth), Err(CoreError::Unsupported { .. })));
    assert!(matches!(read_rgb(&examples_dir().join("depth/0000_depth.tif")), Err(CoreError::Unsupported { .. })));
    let png8 = scratch("depth8.png");
    write_rgb_png(&png8, &read_rgb(&project_root().join("testdata/opencv/small_0000_decoded.png")).unwrap()).unwrap();
    let err = read_depth(&png8).unwrap_err();
    assert!(matches!(err, CoreError::Unsupported { .. }), "{err}");
    let empty = scratch("empty_depth.npy");
    std::fs::write(&empty, b"").unwrap();
    assert!(matches!(read_depth(&empty), Err(CoreError::Empty { .. })));
    let truncated_png = scratch("truncated.png");
    let png = std::fs::read(project_root().join("testdata/opencv/linear_0000.png")).unwrap();
    std::fs::write(&truncated_png, &png[..png.len() / 3]).unwrap();
    assert_names_file(&read_rgb(&truncated_png).unwrap_err(), &truncated_png);
}

#[test]
fn jpeg_decodes_close_to_opencv() {
    let ours = read_rgb(&project_root().join("testdata/opencv/small_0000.jpg")).unwrap();
    let cv = read_rgb(&project_root().join("testdata/opencv/small_0000_decoded.png")).unwrap();
    assert_eq!((ours.width(), ours.height()), (64, 48));
    // JPEG decoders may differ by rounding in the IDCT and colour conversion.
    let mean_abs: f64 = ours.as_raw().iter().zip(cv.as_raw()).map(|(&a, &b)| f64::from(a.abs_diff(b))).sum::<f64>()
        / ours.as_raw().len() as f64;
    assert!(mean_abs < 1.5, "mean |diff| {mean_abs}");
    let bytes = std::fs::read(project_root().join("testdata/opencv/small_0000.jpg")).unwrap();
    let cut = scratch("cut.jpg");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    // A truncated JPEG is either an error naming the file or (decoders pad missing data) a full-size image.
    match read_rgb(&cut) {
        Err(e) => assert_names_file(&e, &cut),
        Ok(img) => assert_eq!((img.width(), img.height()), (64, 48)),
    }
}

#[test]
fn headers_that_claim_huge_images_are_refused_before_allocating() {
    // A few hundred bytes of header claiming 100000x100000 pixels: an error naming the file, not an abort of the
    // process on a 30 GB allocation.
    let huge = 100_000;
    let png = |name: &str, colour: png::ColorType, depth: png::BitDepth| {
        let path = scratch(name);
        let mut encoder = png::Encoder::new(std::fs::File::create(&path).unwrap(), huge, huge);
        encoder.set_color(colour);
        encoder.set_depth(depth);
        let mut writer = encoder.write_header().unwrap();
        // One short image-data chunk (an empty zlib stream), so that the header is read to its end.
        writer.write_chunk(png::chunk::IDAT, &[0x78, 0x9C, 0x03, 0x00, 0x00, 0x00, 0x00, 0x01]).unwrap();
        drop(writer);
        path
    };
    let rgb = png("huge_rgb.png", png::ColorType::Rgb, png::BitDepth::Eight);
    let err = read_rgb(&rgb).unwrap_err();
    assert_names_file(&err, &rgb);
    assert!(err.to_string().contains("declares 100000x100000"), "{err}");
    let depth = png("huge_depth.png", png::ColorType::Grayscale, png::BitDepth::Sixteen);
    let err = read_depth(&depth).unwrap_err();
    assert!(err.to_string().contains("declares 100000x100000"), "{err}");
    // A baseline JPEG whose frame header claims 65000x65000 with three components, and no scan.
    let mut jpeg = vec![0xFF, 0xD8, 0xFF, 0xC0, 0x00, 0x11, 0x08, 0xFD, 0xE8, 0xFD, 0xE8, 0x03];
    jpeg.extend([0x01, 0x11, 0x00, 0x02, 0x11, 0x00, 0x03, 0x11, 0x00, 0xFF, 0xD9]);
    let path = scratch("huge.jpg");
    std::fs::write(&path, &jpeg).unwrap();
    let err = read_rgb(&path).unwrap_err();
    assert_names_file(&err, &path);
    assert!(err.to_string().contains("declares 65000x65000"), "{err}");
}

#[test]
fn npy_shapes_whose_size_overflows_are_refused() {
    // (2^40, 2^40) float32: rows·cols·4 wraps to 0 in 64 bits, which an empty payload would match.
    let header = "{'descr': '<f4', 'fortran_order': False, 'shape': (1099511627776, 1099511627776), }";
    let mut bytes = b"\x93NUMPY\x01\x00".to_vec();
    let padded = format!("{header:<width$}\n", width = (header.len() + 11).div_ceil(64) * 64 - 11);
    bytes.extend((padded.len() as u16).to_le_bytes());
    bytes.extend(padded.as_bytes());
    let path = scratch("overflow_depth.npy");
    std::fs::write(&path, &bytes).unwrap();
    let err = read_depth(&path).unwrap_err();
    assert_names_file(&err, &path);
    assert!(err.to_string().contains("too large"), "{err}");
}
