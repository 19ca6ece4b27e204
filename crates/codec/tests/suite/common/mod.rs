//! Synthetic bricks for the codec tests.

#![allow(dead_code)]

use codec::BrickShape;

/// A small deterministic generator (splitmix64), so tests are repeatable without a dependency.
pub struct Random(u64);

impl Random {
    pub fn new(seed: u64) -> Self {
        Self(seed)
    }

    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Standard normal.
    pub fn normal(&mut self) -> f64 {
        let (u1, u2) = (self.uniform().max(1e-300), self.uniform());
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
}

/// A smooth field.
pub fn smooth(shape: BrickShape) -> Vec<f32> {
    let mut values = Vec::with_capacity(shape.voxel_count());
    for z in 0..shape.nz {
        for y in 0..shape.ny {
            for x in 0..shape.nx {
                let (fx, fy, fz) = (x as f32 / 9.0, y as f32 / 7.0, z as f32 / 5.0);
                values.push(10.0 * (fx.sin() * fy.cos() + 0.5 * fz.sin()) + 3.0);
            }
        }
    }
    values
}

/// A radio-like brick: unit Gaussian noise with a bright source.
pub fn radio(shape: BrickShape, seed: u64) -> Vec<f32> {
    let mut random = Random::new(seed);
    let centre = [shape.nx as f64 / 2.0, shape.ny as f64 / 3.0, shape.nz as f64 / 2.0];
    let mut values = Vec::with_capacity(shape.voxel_count());
    for z in 0..shape.nz {
        for y in 0..shape.ny {
            for x in 0..shape.nx {
                let r2 = (x as f64 - centre[0]).powi(2)
                    + (y as f64 - centre[1]).powi(2)
                    + (z as f64 - centre[2]).powi(2);
                values.push((random.normal() + 40.0 * (-r2 / 18.0).exp()) as f32);
            }
        }
    }
    values
}

/// Uniform random values in [-1000, 1000).
pub fn random(shape: BrickShape, seed: u64) -> Vec<f32> {
    let mut random = Random::new(seed);
    (0..shape.voxel_count()).map(|_| (random.uniform() * 2000.0 - 1000.0) as f32).collect()
}

/// The largest finite magnitude in each voxel's 4³ ZFP block.
pub fn block_max_abs(values: &[f32], shape: BrickShape) -> Vec<f32> {
    let BrickShape { nx, ny, nz } = shape;
    let mut out = vec![0f32; values.len()];
    for z0 in (0..nz).step_by(4) {
        for y0 in (0..ny).step_by(4) {
            for x0 in (0..nx).step_by(4) {
                let indices: Vec<usize> = (z0..(z0 + 4).min(nz))
                    .flat_map(|z| {
                        (y0..(y0 + 4).min(ny)).flat_map(move |y| {
                            (x0..(x0 + 4).min(nx)).map(move |x| (z * ny + y) * nx + x)
                        })
                    })
                    .collect();
                let max = indices
                    .iter()
                    .map(|&i| values[i])
                    .filter(|v| v.is_finite())
                    .fold(0f32, |m, v| m.max(v.abs()));
                for i in indices {
                    out[i] = max;
                }
            }
        }
    }
    out
}
