//! Requests that the conformance suite and the benchmarks both send, written once: a
//! FileSelect, a Volume of one level, a whole cube's full resolution without loss, and a
//! three-quarter view of a whole cube with a threshold transfer function from its noise σ.

use serde_json::{json, Value};

/// FileSelect of `file`.
pub fn file_select(file: &str, request_id: u64) -> Value {
    json!({"type": "FileSelect", "file": file, "request_id": request_id})
}

/// Volume of every brick of `level` (`{"xy": …, "z": …}`, as BigFileDimensions gives levels),
/// in binary frames or JSON.
pub fn volume_of_level(request_id: u64, level: &Value, binary: bool) -> Value {
    json!({"type": "Volume", "request_id": request_id, "level": level, "binary": binary})
}

/// Volume of the full-resolution level, losslessly, in binary frames: the largest stream a
/// cube makes (what the fault and exit checks keep a host busy with).
pub fn full_resolution_reversible(request_id: u64) -> Value {
    json!({"type": "Volume", "request_id": request_id, "level": {"xy": 1, "z": 1}, "codec": {"mode": "reversible"}, "binary": true})
}

/// Image of the whole cube `description` (a BigFileDimensions reply) seen from three quarters
/// above, turned by `azimuth` degrees about the spectral axis, `size` pixels, as a JPEG in a
/// binary frame, drawn from `threshold_sigma` noise σ up (the noise-threshold scene users make).
pub fn three_quarter_view(
    request_id: u64,
    size: (u32, u32),
    description: &Value,
    azimuth: f64,
    threshold_sigma: f64,
) -> Value {
    let dims: Vec<f64> =
        (0..3).map(|axis| description["dimensions"][axis].as_f64().unwrap_or(1.0)).collect();
    let sigma = description["statistics"]["noise_sigma"].as_f64().unwrap_or(1.0);
    let centre = [dims[0] / 2.0, dims[1] / 2.0, dims[2] / 2.0];
    let radius = 2.2 * dims.iter().copied().fold(0.0, f64::max);
    let angle = (azimuth - 50.0).to_radians();
    let position = [
        centre[0] + radius * angle.cos(),
        centre[1] + radius * angle.sin(),
        centre[2] + 0.6 * radius,
    ];
    let low = threshold_sigma * sigma;
    json!({
        "type": "Image", "request_id": request_id, "width": size.0, "height": size.1,
        "format": "jpeg", "quality": 90, "binary": true,
        "camera": {"position": position, "focal_point": centre, "view_up": [0, 0, 1], "view_angle": 30},
        "transfer_function": {
            "colors": [[low, 0.1, 0.2, 0.8], [12.0 * sigma, 0.9, 0.6, 0.2], [30.0 * sigma, 1, 1, 1]],
            "opacity": [[low, 0.0], [30.0 * sigma, 0.8]]
        },
        "background": [0.0, 0.0, 0.0]
    })
}
