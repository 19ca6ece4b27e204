//! Frames to JPEG or PNG bytes. JPEG goes through libjpeg-turbo: about 3 ms for a 1024² frame
//! where the `image` crate's encoder takes about 25 (docs/benchmarks.md).

use image::codecs::png::PngEncoder;
use image::ImageEncoder;

use crate::error::{RenderError, Result};
use crate::frame::Frame;
use crate::request::ImageFormat;

/// Encodes `frame` (its alpha is dropped: frames are opaque). JPEG keeps full-resolution
/// colour (4:4:4): thin coloured structure in a rendering is what chroma subsampling blurs.
pub fn encode(frame: &Frame, format: ImageFormat, quality: u8) -> Result<Vec<u8>> {
    let (width, height) = (frame.width as usize, frame.height as usize);
    if frame.rgba.len() != width * height * 4 {
        return Err(RenderError::Encode(format!(
            "a {width}×{height} frame needs {} bytes of RGBA, not {}",
            width * height * 4,
            frame.rgba.len()
        )));
    }
    match format {
        ImageFormat::Jpeg => {
            let image = turbojpeg::Image {
                pixels: frame.rgba.as_slice(),
                width,
                pitch: 4 * width,
                height,
                format: turbojpeg::PixelFormat::RGBX,
            };
            let mut compressor = turbojpeg::Compressor::new()
                .map_err(|error| RenderError::Encode(format!("libjpeg-turbo: {error}")))?;
            compressor.set_quality(i32::from(quality.clamp(1, 100)));
            compressor.set_subsamp(turbojpeg::Subsamp::None);
            compressor
                .compress_to_vec(image)
                .map_err(|error| RenderError::Encode(format!("libjpeg-turbo: {error}")))
        }
        ImageFormat::Png => {
            let rgb: Vec<u8> =
                frame.rgba.chunks_exact(4).flat_map(|p| [p[0], p[1], p[2]]).collect();
            let mut out = Vec::new();
            PngEncoder::new(&mut out)
                .write_image(&rgb, frame.width, frame.height, image::ExtendedColorType::Rgb8)
                .map_err(|error| RenderError::Encode(error.to_string()))?;
            Ok(out)
        }
    }
}

/// Decodes an encoded frame back to RGBA (for tests and tools).
pub fn decode(bytes: &[u8]) -> Result<Frame> {
    let image = image::load_from_memory(bytes)
        .map_err(|error| RenderError::Encode(error.to_string()))?
        .to_rgba8();
    Ok(Frame::new(image.width(), image.height(), image.into_raw()))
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
    Frame::new(a.width, a.height, rgba)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn gradient(width: u32, height: u32) -> Frame {
        let rgba = (0..width * height)
            .flat_map(|i| {
                let (x, y) = (i % width, i / width);
                [(x * 255 / width) as u8, (y * 255 / height) as u8, ((x + y) % 256) as u8, 255]
            })
            .collect();
        Frame::new(width, height, rgba)
    }

    #[test]
    fn jpeg_and_png_decode_to_the_frame_at_odd_sizes() {
        for (width, height) in [(1, 1), (37, 23), (64, 48), (301, 7)] {
            let frame = gradient(width, height);
            let png = decode(&encode(&frame, ImageFormat::Png, 90).unwrap()).unwrap();
            assert_eq!(png, frame, "{width}×{height} PNG is lossless");
            let jpeg = decode(&encode(&frame, ImageFormat::Jpeg, 95).unwrap()).unwrap();
            assert_eq!((jpeg.width, jpeg.height), (width, height));
            let quality = crate::psnr(&jpeg, &frame);
            assert!(quality > 35.0, "{width}×{height} JPEG at quality 95: {quality:.1} dB");
        }
        // Quality trades size: quality 30 is smaller than 95 and still the same picture.
        let frame = gradient(256, 256);
        let small = encode(&frame, ImageFormat::Jpeg, 30).unwrap();
        let large = encode(&frame, ImageFormat::Jpeg, 95).unwrap();
        assert!(small.len() < large.len());
        assert!(crate::psnr(&decode(&small).unwrap(), &frame) > 25.0);
    }

    #[test]
    fn a_frame_whose_bytes_do_not_match_its_size_is_refused() {
        let mut frame = gradient(10, 10);
        frame.rgba.pop();
        for format in [ImageFormat::Jpeg, ImageFormat::Png] {
            let error = encode(&frame, format, 90).unwrap_err().to_string();
            assert!(error.contains("10×10"), "{error}");
        }
    }
}
