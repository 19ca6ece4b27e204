//! Frames to JPEG or PNG bytes.

use image::codecs::jpeg::JpegEncoder;
use image::codecs::png::PngEncoder;
use image::ImageEncoder;

use crate::error::{RenderError, Result};
use crate::reference::Frame;
use crate::request::ImageFormat;

/// Encodes `frame` (its alpha is dropped: frames are opaque).
pub fn encode(frame: &Frame, format: ImageFormat, quality: u8) -> Result<Vec<u8>> {
    let rgb: Vec<u8> = frame.rgba.chunks_exact(4).flat_map(|p| [p[0], p[1], p[2]]).collect();
    let mut out = Vec::new();
    let result = match format {
        ImageFormat::Jpeg => JpegEncoder::new_with_quality(&mut out, quality.clamp(1, 100))
            .write_image(&rgb, frame.width, frame.height, image::ExtendedColorType::Rgb8),
        ImageFormat::Png => PngEncoder::new(&mut out).write_image(
            &rgb,
            frame.width,
            frame.height,
            image::ExtendedColorType::Rgb8,
        ),
    };
    result.map_err(|error| RenderError::Encode(error.to_string()))?;
    Ok(out)
}

/// Decodes an encoded frame back to RGBA (for tests and tools).
pub fn decode(bytes: &[u8]) -> Result<Frame> {
    let image = image::load_from_memory(bytes)
        .map_err(|error| RenderError::Encode(error.to_string()))?
        .to_rgba8();
    Ok(Frame { width: image.width(), height: image.height(), rgba: image.into_raw() })
}

/// A difference image: each channel's absolute difference, amplified 8×, for a failing
/// comparison to show where it differs.
pub fn difference(a: &Frame, b: &Frame) -> Frame {
    let rgba = a
        .rgba
        .chunks_exact(4)
        .zip(b.rgba.chunks_exact(4))
        .flat_map(|(p, q)| {
            let d = |i: usize| (p[i].abs_diff(q[i]) as u16 * 8).min(255) as u8;
            [d(0), d(1), d(2), 255]
        })
        .collect();
    Frame { width: a.width, height: a.height, rgba }
}
