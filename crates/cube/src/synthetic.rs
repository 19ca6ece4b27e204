//! Synthetic spectral-line cubes made in code, for tests, benchmarks and the demo server.
//!
//! A cube is a Gaussian noise floor plus Gaussian sources (compact, or a rotating disk whose
//! line centre shifts across it), optionally blanked: NaN spaxels (the same pixels in every
//! channel, as real mosaics are blanked), all-NaN channels and ±Inf voxels. Every voxel is a pure
//! function of the spec and its position, so a channel can be made alone and a 0.5 GiB cube can
//! be written without holding it.

use std::path::Path;

use ndarray::Array3;

use crate::fits_writer::{FitsSpec, FitsWriter};
use crate::geometry::Shape3;
use crate::header::HeaderValue;

/// A compact Gaussian source.
#[derive(Clone, Copy, Debug)]
pub struct Source {
    /// Centre, in voxels `[x, y, z]`.
    pub centre: [f64; 3],
    /// Peak brightness.
    pub peak: f64,
    /// Width (σ) on the sky, voxels.
    pub sigma_xy: f64,
    /// Line width (σ), channels.
    pub sigma_z: f64,
}

/// A thin rotating disk: an exponential disk whose line centre moves with the projected
/// rotation velocity, the classic "spider diagram" of HI and CO cubes.
#[derive(Clone, Copy, Debug)]
pub struct RotatingDisk {
    /// Centre `[x, y]` in pixels and systemic channel.
    pub centre: [f64; 3],
    /// Peak brightness.
    pub peak: f64,
    /// Exponential scale length, pixels.
    pub scale_length: f64,
    /// Inclination, degrees (0 = face on).
    pub inclination_deg: f64,
    /// Position angle of the major axis, degrees.
    pub position_angle_deg: f64,
    /// Flat rotation speed, in channels of shift at the major axis.
    pub rotation_channels: f64,
    /// Line width (σ), channels.
    pub sigma_z: f64,
}

/// Everything that defines a synthetic cube.
#[derive(Clone, Debug)]
pub struct CubeSpec {
    /// Shape.
    pub shape: Shape3,
    /// Seed of the noise.
    pub seed: u64,
    /// Noise σ (0 for none).
    pub noise_sigma: f64,
    /// Value everywhere before noise and sources (a constant cube has only this).
    pub offset: f64,
    /// Compact sources.
    pub sources: Vec<Source>,
    /// Rotating disks.
    pub disks: Vec<RotatingDisk>,
    /// Spaxels outside this ellipse (centre and semi-axes, as fractions of the image) are NaN in
    /// every channel.
    pub blank_outside_ellipse: Option<[f64; 4]>,
    /// Channels that are NaN throughout.
    pub nan_channels: Vec<usize>,
    /// Voxels set to +Inf (`true`) or -Inf (`false`).
    pub infinite_voxels: Vec<([usize; 3], bool)>,
}

impl CubeSpec {
    /// A realistic radio cube: noise σ = 1, three sources of 5–30 σ, NaN outside an ellipse.
    pub fn radio(shape: Shape3, seed: u64) -> Self {
        let [sx, sy, sz] = [shape.x as f64, shape.y as f64, shape.z as f64];
        Self {
            shape,
            seed,
            noise_sigma: 1.0,
            offset: 0.0,
            sources: vec![
                Source {
                    centre: [0.5 * sx, 0.45 * sy, 0.5 * sz],
                    peak: 30.0,
                    sigma_xy: 0.06 * sx.max(8.0),
                    sigma_z: 0.08 * sz.max(4.0),
                },
                Source {
                    centre: [0.25 * sx, 0.7 * sy, 0.3 * sz],
                    peak: 10.0,
                    sigma_xy: 2.0,
                    sigma_z: 1.5,
                },
                Source {
                    centre: [0.7 * sx, 0.3 * sy, 0.75 * sz],
                    peak: 5.0,
                    sigma_xy: 3.0,
                    sigma_z: 2.0,
                },
            ],
            disks: Vec::new(),
            blank_outside_ellipse: Some([0.5, 0.5, 0.55, 0.6]),
            nan_channels: Vec::new(),
            infinite_voxels: Vec::new(),
        }
    }

    /// The demo galaxy: an inclined rotating disk with noise, blanked outside the mosaic.
    pub fn disk_galaxy(shape: Shape3, seed: u64) -> Self {
        let [sx, sy, sz] = [shape.x as f64, shape.y as f64, shape.z as f64];
        Self {
            disks: vec![RotatingDisk {
                centre: [0.5 * sx, 0.5 * sy, 0.5 * sz],
                peak: 12.0,
                scale_length: 0.12 * sx.min(sy),
                inclination_deg: 60.0,
                position_angle_deg: 35.0,
                rotation_channels: 0.3 * sz,
                sigma_z: 0.03 * sz + 1.0,
            }],
            sources: vec![Source {
                centre: [0.8 * sx, 0.2 * sy, 0.6 * sz],
                peak: 8.0,
                sigma_xy: 2.5,
                sigma_z: 2.0,
            }],
            blank_outside_ellipse: Some([0.5, 0.5, 0.5, 0.5]),
            ..Self::radio(shape, seed)
        }
    }

    fn is_blank_spaxel(&self, x: usize, y: usize) -> bool {
        match self.blank_outside_ellipse {
            None => false,
            Some([cx, cy, ax, ay]) => {
                let u = (x as f64 + 0.5) / self.shape.x as f64 - cx;
                let v = (y as f64 + 0.5) / self.shape.y as f64 - cy;
                (u / ax).powi(2) + (v / ay).powi(2) > 1.0
            }
        }
    }

    fn signal(&self, x: f64, y: f64, z: f64) -> f64 {
        let mut value = self.offset;
        for source in &self.sources {
            let [cx, cy, cz] = source.centre;
            let r2 = ((x - cx).powi(2) + (y - cy).powi(2)) / (2.0 * source.sigma_xy.powi(2));
            let l2 = (z - cz).powi(2) / (2.0 * source.sigma_z.powi(2));
            value += source.peak * (-(r2 + l2)).exp();
        }
        for disk in &self.disks {
            let (sin_pa, cos_pa) = disk.position_angle_deg.to_radians().sin_cos();
            let cos_i = disk.inclination_deg.to_radians().cos();
            let (dx, dy) = (x - disk.centre[0], y - disk.centre[1]);
            let major = dx * cos_pa + dy * sin_pa;
            let minor = (-dx * sin_pa + dy * cos_pa) / cos_i.max(0.05);
            let radius = (major * major + minor * minor).sqrt();
            let surface = (-radius / disk.scale_length).exp();
            // Rising then flat rotation curve; the line-of-sight part is ∝ cos(azimuth).
            let speed = disk.rotation_channels * (radius / disk.scale_length).tanh();
            let shift = if radius > 0.0 { speed * major / radius } else { 0.0 };
            let line = (-(z - disk.centre[2] - shift).powi(2) / (2.0 * disk.sigma_z.powi(2))).exp();
            value += disk.peak * surface * line;
        }
        value
    }

    /// The values of channel `z`, x fastest.
    pub fn channel(&self, z: usize) -> Vec<f32> {
        let Shape3 { x: nx, y: ny, .. } = self.shape;
        let mut plane = vec![0f32; nx * ny];
        if self.nan_channels.contains(&z) {
            plane.fill(f32::NAN);
            return plane;
        }
        for y in 0..ny {
            for x in 0..nx {
                let index = (z * ny + y) * nx + x;
                plane[y * nx + x] = if self.is_blank_spaxel(x, y) {
                    f32::NAN
                } else {
                    let noise = self.noise_sigma * gaussian(self.seed, index as u64);
                    (self.signal(x as f64, y as f64, z as f64) + noise) as f32
                };
            }
        }
        for &([x, y, vz], positive) in &self.infinite_voxels {
            if vz == z && x < nx && y < ny {
                plane[y * nx + x] = if positive { f32::INFINITY } else { f32::NEG_INFINITY };
            }
        }
        plane
    }

    /// The whole cube, `[z][y][x]`.
    pub fn to_array(&self) -> Array3<f32> {
        let Shape3 { x, y, z } = self.shape;
        let values: Vec<f32> = (0..z).flat_map(|channel| self.channel(channel)).collect();
        Array3::from_shape_vec((z, y, x), values).expect("sizes agree")
    }

    /// Header cards of a plausible radio cube (RA/Dec SIN, frequency, Jy/beam, a beam).
    pub fn header_cards(&self) -> Vec<(String, HeaderValue)> {
        let text = |s: &str| HeaderValue::String(s.to_string());
        let float = HeaderValue::Float;
        vec![
            ("BUNIT".into(), text("Jy/beam")),
            ("BMAJ".into(), float(1.5e-3)),
            ("BMIN".into(), float(1.0e-3)),
            ("BPA".into(), float(30.0)),
            ("CTYPE1".into(), text("RA---SIN")),
            ("CRVAL1".into(), float(180.0)),
            ("CDELT1".into(), float(-5.0e-4)),
            ("CRPIX1".into(), float(self.shape.x as f64 / 2.0 + 1.0)),
            ("CUNIT1".into(), text("deg")),
            ("CTYPE2".into(), text("DEC--SIN")),
            ("CRVAL2".into(), float(-30.0)),
            ("CDELT2".into(), float(5.0e-4)),
            ("CRPIX2".into(), float(self.shape.y as f64 / 2.0 + 1.0)),
            ("CUNIT2".into(), text("deg")),
            ("CTYPE3".into(), text("FREQ")),
            ("CRVAL3".into(), float(1.4204e9)),
            ("CDELT3".into(), float(-2.0e4)),
            ("CRPIX3".into(), float(1.0)),
            ("CUNIT3".into(), text("Hz")),
            // HI's rest frequency: the spectral axis reads as velocity, as real HI cubes do.
            ("RESTFRQ".into(), float(1.420405752e9)),
            ("SPECSYS".into(), text("LSRK")),
            ("OBJECT".into(), text("SYNTHETIC")),
            ("EQUINOX".into(), float(2000.0)),
        ]
    }

    /// Writes the cube as FITS, one channel at a time. `spec.naxes` is set from the shape
    /// (with a trailing size-1 Stokes axis when `spec.naxes` had four entries).
    pub fn write_fits(&self, path: &Path, mut spec: FitsSpec) -> std::io::Result<()> {
        let Shape3 { x, y, z } = self.shape;
        spec.naxes = if spec.naxes.len() == 4 { vec![x, y, z, 1] } else { vec![x, y, z] };
        if spec.cards.is_empty() {
            spec.cards = self.header_cards();
        }
        let mut writer = FitsWriter::create(path, spec)?;
        for channel in 0..z {
            writer.write_values(&self.channel(channel))?;
        }
        writer.finish()
    }
}

impl CubeSpec {
    /// A source finder's mask of the compact sources, `[z][y][x]`: a voxel carries `labels[i]`
    /// where source `i`'s noise-free brightness is at least `level` (the brightest source's
    /// label where several are), 0 elsewhere — what SoFiA-2 would write for a threshold at
    /// `level`, without its misses.
    pub fn source_labels(&self, labels: &[i64], level: f64) -> Array3<i64> {
        let Shape3 { x: nx, y: ny, z: nz } = self.shape;
        Array3::from_shape_fn((nz, ny, nx), |(z, y, x)| {
            let mut best = (level, 0);
            for (source, &label) in self.sources.iter().zip(labels) {
                let d = [
                    x as f64 - source.centre[0],
                    y as f64 - source.centre[1],
                    z as f64 - source.centre[2],
                ];
                let value = source.peak
                    * (-(d[0] * d[0] + d[1] * d[1]) / (2.0 * source.sigma_xy.powi(2))
                        - d[2] * d[2] / (2.0 * source.sigma_z.powi(2)))
                    .exp();
                if value >= best.0 {
                    best = (value, label);
                }
            }
            best.1
        })
    }

    /// Writes `labels` (`[z][y][x]`) as a FITS mask of integer BITPIX `bitpix` (8, 16, 32 or
    /// 64), or float BITPIX -32/-64, with this cube's header cards (SoFiA-2 copies the input's
    /// WCS into its mask).
    pub fn write_mask_fits(
        &self,
        path: &Path,
        labels: &Array3<i64>,
        bitpix: i32,
    ) -> std::io::Result<()> {
        let (nz, ny, nx) = labels.dim();
        let mut spec = FitsSpec::float32(vec![nx, ny, nz]);
        spec.bitpix = bitpix;
        spec.cards = self.header_cards();
        spec.cards.retain(|(key, _)| !["BUNIT", "BMAJ", "BMIN", "BPA"].contains(&key.as_str()));
        let mut writer = FitsWriter::create(path, spec)?;
        let standard = labels.as_standard_layout();
        let values = standard.as_slice().expect("standard layout");
        if bitpix > 0 {
            writer.write_integers(values)?;
        } else {
            writer.write_values(&values.iter().map(|&v| v as f32).collect::<Vec<_>>())?;
        }
        writer.finish()
    }
}

/// A standard normal deviate that depends only on `(seed, index)`.
fn gaussian(seed: u64, index: u64) -> f64 {
    let a = splitmix64(seed ^ index.wrapping_mul(0x9E37_79B9_7F4A_7C15));
    let b = splitmix64(a);
    let u1 = ((a >> 11) as f64 + 0.5) / (1u64 << 53) as f64;
    let u2 = (b >> 11) as f64 / (1u64 << 53) as f64;
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

fn splitmix64(mut state: u64) -> u64 {
    state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = state;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}
