//! `cvol-bench codec-families`: ZFP's fixed-accuracy mode (what the proxy uses today) against
//! other error-bounded codec families at the same absolute bound τ = a·σ (σ the robust noise),
//! brick by brick (64³, as the proxy travels), on synthetic kinds and real cubes: SZ3 (the
//! library, through the `sz3` crate), uniform quantisation to 2τ steps + zstd, and a 3-D
//! Lorenzo predictor before that quantisation (SZ's idea, written plainly here to see how much
//! of SZ3's gain prediction alone gives). Every family gets the same NaN fill before
//! compression (the codec's own) and is charged the same header and non-finite mask as a ZFP
//! payload, so the bytes compare what a brick would cost on the wire. Bytes, worst and RMS error
//! over finite voxels (in τ), encode and decode MB/s on one thread; CSV and a chart.
//!
//! This is the measurement the issue asks for before a second codec is chosen; it decodes only
//! what it encoded (no outside bytes reach SZ3's decoder here). SZ3 is measured in builds with
//! the `sz3-crate` feature (its C++ build is too slow for every test run); without it the other
//! families are.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result};
use codec::{BrickShape, Decoder, Encoder, Mode, NonFiniteMask};
use plotters::prelude::*;

use crate::chart::{legend, page, Drawn, PALETTE};
use crate::codec_rates::{noise_sigma, synthetic_datasets, Dataset};

/// The families measured.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Family {
    /// ZFP's fixed accuracy with tolerance τ (today's `accuracy_sigma`).
    Zfp,
    /// ZFP's fixed accuracy with the largest tolerance whose worst error is still ≤ τ on this
    /// data (found by bisection): ZFP at its best for the bound.
    ZfpTuned,
    /// SZ3, absolute error bound τ (with the `sz3-crate` feature), with one of its predictors.
    #[cfg(feature = "sz3-crate")]
    Sz3(Sz3Predictor),
    /// The codec's SZ3 kind as it travels: whole payloads (header, mask, SZ3's stream) from
    /// `codec::Encoder`, decoded by our SZ3 decoder. Every build has it.
    Sz3Payload,
    /// Round to multiples of 2τ, zstd level 3 over the integers.
    QuantiseZstd,
    /// A 3-D Lorenzo prediction from already reconstructed neighbours, its residual rounded to
    /// multiples of 2τ, zstd level 3.
    LorenzoZstd,
}

impl Family {
    /// The families this build measures.
    fn all() -> Vec<Family> {
        let mut all = vec![Family::Zfp, Family::ZfpTuned, Family::Sz3Payload];
        #[cfg(feature = "sz3-crate")]
        all.extend(
            [
                Sz3Predictor::Default,
                Sz3Predictor::Interpolation,
                Sz3Predictor::LorenzoRegression,
                Sz3Predictor::None,
            ]
            .map(Family::Sz3),
        );
        all.extend([Family::QuantiseZstd, Family::LorenzoZstd]);
        all
    }

    fn name(self) -> &'static str {
        match self {
            Family::Zfp => "ZFP accuracy τ",
            Family::ZfpTuned => "ZFP accuracy, tuned to τ",
            #[cfg(feature = "sz3-crate")]
            Family::Sz3(Sz3Predictor::Default) => "SZ3 absolute τ",
            #[cfg(feature = "sz3-crate")]
            Family::Sz3(Sz3Predictor::Interpolation) => "SZ3 interpolation only",
            #[cfg(feature = "sz3-crate")]
            Family::Sz3(Sz3Predictor::LorenzoRegression) => "SZ3 Lorenzo/regression only",
            #[cfg(feature = "sz3-crate")]
            Family::Sz3(Sz3Predictor::None) => "SZ3 no prediction",
            Family::Sz3Payload => "SZ3 kind (payload, our decoder)",
            Family::QuantiseZstd => "quantise 2τ + zstd",
            Family::LorenzoZstd => "Lorenzo + quantise 2τ + zstd",
        }
    }
}

struct Row {
    dataset: String,
    a: f64,
    family: Family,
    bits_per_voxel: f64,
    worst_tau: f64,
    rms_tau: f64,
    encode_mbs: f64,
    decode_mbs: f64,
    /// Bytes against ZFP accuracy τ's on the same data and bound.
    of_zfp: f64,
}

/// Encoded bricks and how to decode them.
struct Encoded {
    /// Wire bytes per brick (header and mask included).
    bytes: usize,
    decoded: Vec<Vec<f32>>,
    encode_s: f64,
    decode_s: f64,
}

fn median(mut values: Vec<f64>) -> f64 {
    values.sort_by(f64::total_cmp);
    values[values.len() / 2]
}

/// What a payload around a stream of `stream` bytes costs: the fixed header and the mask.
fn wire_bytes(values: &[f32], stream: usize) -> usize {
    codec::HEADER_BYTES + NonFiniteMask::of(values).0.size_bytes() + stream
}

fn zigzag(q: i64) -> u32 {
    (((q << 1) ^ (q >> 63)) & 0xffff_ffff) as u32
}

fn unzigzag(z: u32) -> i64 {
    ((z >> 1) as i64) ^ -((z & 1) as i64)
}

fn quantise(filled: &[f32], tau: f64) -> Result<Vec<u8>> {
    let step = 2.0 * tau;
    let words: Vec<u8> = filled
        .iter()
        .flat_map(|&v| zigzag((v as f64 / step).round() as i64).to_le_bytes())
        .collect();
    Ok(zstd::bulk::compress(&words, 3)?)
}

fn dequantise(stream: &[u8], voxels: usize, tau: f64) -> Result<Vec<f32>> {
    let words = zstd::bulk::decompress(stream, voxels * 4)?;
    let step = 2.0 * tau;
    Ok(words
        .chunks_exact(4)
        .map(|w| (unzigzag(u32::from_le_bytes([w[0], w[1], w[2], w[3]])) as f64 * step) as f32)
        .collect())
}

/// The Lorenzo prediction of voxel (x, y, z) from the reconstructed values before it.
fn lorenzo(r: &[f64], shape: BrickShape, x: usize, y: usize, z: usize) -> f64 {
    let (nx, ny) = (shape.nx, shape.ny);
    let at = |dx: usize, dy: usize, dz: usize| -> f64 {
        if x < dx || y < dy || z < dz {
            0.0
        } else {
            r[((z - dz) * ny + (y - dy)) * nx + (x - dx)]
        }
    };
    at(1, 0, 0) + at(0, 1, 0) + at(0, 0, 1) - at(1, 1, 0) - at(1, 0, 1) - at(0, 1, 1) + at(1, 1, 1)
}

fn lorenzo_encode(filled: &[f32], shape: BrickShape, tau: f64) -> Result<Vec<u8>> {
    let step = 2.0 * tau;
    let mut reconstructed = vec![0f64; filled.len()];
    let mut words = Vec::with_capacity(filled.len() * 4);
    for z in 0..shape.nz {
        for y in 0..shape.ny {
            for x in 0..shape.nx {
                let i = (z * shape.ny + y) * shape.nx + x;
                let predicted = lorenzo(&reconstructed, shape, x, y, z);
                let q = ((filled[i] as f64 - predicted) / step).round() as i64;
                // What the decoder computes, in f32 as it hands values out.
                reconstructed[i] = (predicted + q as f64 * step) as f32 as f64;
                words.extend_from_slice(&zigzag(q).to_le_bytes());
            }
        }
    }
    Ok(zstd::bulk::compress(&words, 3)?)
}

fn lorenzo_decode(stream: &[u8], shape: BrickShape, tau: f64) -> Result<Vec<f32>> {
    let words = zstd::bulk::decompress(stream, shape.voxel_count() * 4)?;
    let step = 2.0 * tau;
    let mut reconstructed = vec![0f64; shape.voxel_count()];
    let mut i = 0;
    for z in 0..shape.nz {
        for y in 0..shape.ny {
            for x in 0..shape.nx {
                let w = &words[4 * i..4 * i + 4];
                let q = unzigzag(u32::from_le_bytes([w[0], w[1], w[2], w[3]]));
                let predicted = lorenzo(&reconstructed, shape, x, y, z);
                reconstructed[i] = (predicted + q as f64 * step) as f32 as f64;
                i += 1;
            }
        }
    }
    Ok(reconstructed.into_iter().map(|v| v as f32).collect())
}

/// SZ3's predictors: its default picks interpolation or Lorenzo/regression per stream by
/// sampling; the others fix one (what a decoder of our own would have to read).
#[cfg(feature = "sz3-crate")]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Sz3Predictor {
    Default,
    Interpolation,
    LorenzoRegression,
    None,
}

#[cfg(feature = "sz3-crate")]
fn sz3_encode(
    filled: &[f32],
    shape: BrickShape,
    tau: f64,
    predictor: Sz3Predictor,
) -> Result<Vec<u8>> {
    // Slowest axis first: the brick is x fastest.
    let data = sz3::DimensionedData::build(&filled)
        .dim(shape.nz)
        .and_then(|b| b.dim(shape.ny))
        .and_then(|b| b.remainder_dim())
        .map_err(|e| anyhow::anyhow!("SZ3 dimensions: {e:?}"))?;
    let algorithm = match predictor {
        Sz3Predictor::Default => sz3::CompressionAlgorithm::interpolation_lorenzo(),
        Sz3Predictor::Interpolation => sz3::CompressionAlgorithm::interpolation(),
        Sz3Predictor::LorenzoRegression => sz3::CompressionAlgorithm::lorenzo_regression(),
        Sz3Predictor::None => sz3::CompressionAlgorithm::no_prediction(),
    };
    let config = sz3::Config::new(sz3::ErrorBound::Absolute(tau)).compression_algorithm(algorithm);
    sz3::compress_with_config(&data, &config).map_err(|e| anyhow::anyhow!("SZ3 compression: {e:?}"))
}

#[cfg(feature = "sz3-crate")]
fn sz3_decode(stream: &[u8]) -> Result<Vec<f32>> {
    let (_, data) = sz3::decompress::<f32, _>(stream)
        .map_err(|e| anyhow::anyhow!("SZ3 decompression: {e:?}"))?;
    Ok(data.data().to_vec())
}

/// The fill the codec does before ZFP, for every family alike.
fn filled(dataset: &Dataset) -> Vec<Vec<f32>> {
    dataset.bricks.iter().map(|(v, s)| codec::zfp_input(v, *s)).collect()
}

fn run_family(
    dataset: &Dataset,
    inputs: &[Vec<f32>],
    family: Family,
    tau: f64,
    zfp_tolerance: f64,
    repeat: usize,
) -> Result<Encoded> {
    let (mut encode_times, mut decode_times) = (Vec::new(), Vec::new());
    let mut result = None;
    for _ in 0..repeat.max(1) {
        let started = Instant::now();
        let streams: Vec<Vec<u8>> = match family {
            Family::Zfp | Family::ZfpTuned => {
                let mode = Mode::Accuracy(if family == Family::Zfp { tau } else { zfp_tolerance });
                let mut encoder = Encoder::new();
                dataset
                    .bricks
                    .iter()
                    .map(|(v, s)| encoder.encode(v, *s, mode))
                    .collect::<Result<_, _>>()?
            }
            #[cfg(feature = "sz3-crate")]
            Family::Sz3(predictor) => inputs
                .iter()
                .zip(&dataset.bricks)
                .map(|(f, (_, s))| sz3_encode(f, *s, tau, predictor))
                .collect::<Result<_>>()?,
            Family::Sz3Payload => {
                let mut encoder = Encoder::new();
                let codec = codec::Codec { kind: codec::Kind::Sz3, mode: Mode::Accuracy(tau) };
                dataset
                    .bricks
                    .iter()
                    .map(|(v, s)| encoder.encode(v, *s, codec))
                    .collect::<Result<_, _>>()?
            }
            Family::QuantiseZstd => {
                inputs.iter().map(|f| quantise(f, tau)).collect::<Result<_>>()?
            }
            Family::LorenzoZstd => inputs
                .iter()
                .zip(&dataset.bricks)
                .map(|(f, (_, s))| lorenzo_encode(f, *s, tau))
                .collect::<Result<_>>()?,
        };
        encode_times.push(started.elapsed().as_secs_f64());
        let started = Instant::now();
        let decoded: Vec<Vec<f32>> = match family {
            Family::Zfp | Family::ZfpTuned | Family::Sz3Payload => {
                let mut decoder = Decoder::new();
                streams
                    .iter()
                    .map(|p| decoder.decode(p).map(|d| d.values))
                    .collect::<Result<_, _>>()?
            }
            #[cfg(feature = "sz3-crate")]
            Family::Sz3(_) => streams.iter().map(|s| sz3_decode(s)).collect::<Result<_>>()?,
            Family::QuantiseZstd => streams
                .iter()
                .zip(&dataset.bricks)
                .map(|(s, (_, shape))| dequantise(s, shape.voxel_count(), tau))
                .collect::<Result<_>>()?,
            Family::LorenzoZstd => streams
                .iter()
                .zip(&dataset.bricks)
                .map(|(s, (_, shape))| lorenzo_decode(s, *shape, tau))
                .collect::<Result<_>>()?,
        };
        decode_times.push(started.elapsed().as_secs_f64());
        let bytes = match family {
            // A payload already holds its header and mask.
            Family::Zfp | Family::ZfpTuned | Family::Sz3Payload => {
                streams.iter().map(Vec::len).sum()
            }
            _ => {
                streams.iter().zip(&dataset.bricks).map(|(s, (v, _))| wire_bytes(v, s.len())).sum()
            }
        };
        result = Some((bytes, decoded));
    }
    let (bytes, decoded) = result.expect("at least one run");
    Ok(Encoded { bytes, decoded, encode_s: median(encode_times), decode_s: median(decode_times) })
}

/// Worst and RMS error over the finite voxels.
fn errors(dataset: &Dataset, decoded: &[Vec<f32>]) -> (f64, f64) {
    let (mut worst, mut squares, mut count) = (0f64, 0f64, 0usize);
    for ((original, _), got) in dataset.bricks.iter().zip(decoded) {
        for (&want, &got) in original.iter().zip(got) {
            if want.is_finite() {
                let e = (got as f64 - want as f64).abs();
                worst = worst.max(e);
                squares += e * e;
                count += 1;
            }
        }
    }
    (worst, (squares / count.max(1) as f64).sqrt())
}

/// The largest ZFP tolerance in [τ, 64τ] whose worst error on this data is still ≤ τ.
fn tuned_tolerance(dataset: &Dataset, tau: f64) -> Result<f64> {
    let worst_at = |tolerance: f64| -> Result<f64> {
        let mut encoder = Encoder::new();
        let mut decoder = Decoder::new();
        let decoded: Vec<Vec<f32>> = dataset
            .bricks
            .iter()
            .map(|(v, s)| {
                let payload = encoder.encode(v, *s, Mode::Accuracy(tolerance))?;
                decoder.decode(&payload).map(|d| d.values)
            })
            .collect::<Result<_, _>>()?;
        Ok(errors(dataset, &decoded).0)
    };
    let (mut good, mut bad) = (tau, 64.0 * tau);
    if worst_at(bad)? <= tau {
        return Ok(bad);
    }
    for _ in 0..12 {
        let middle = (good * bad).sqrt();
        if worst_at(middle)? <= tau {
            good = middle;
        } else {
            bad = middle;
        }
    }
    Ok(good)
}

/// Runs the comparison on the synthetic kinds (`bricks` 64³ bricks each) and every
/// full-resolution brick of `files`, at τ = a·σ for each of `sigmas`.
pub fn run(
    files: &[PathBuf],
    out_dir: &Path,
    repeat: usize,
    bricks: usize,
    sigmas: &[f64],
) -> Result<()> {
    std::fs::create_dir_all(out_dir).with_context(|| format!("creating {}", out_dir.display()))?;
    let mut datasets = synthetic_datasets(bricks);
    for file in files {
        datasets.push(
            crate::codec_rates::file_dataset(file, usize::MAX)
                .with_context(|| format!("reading {}", file.display()))?,
        );
    }
    println!("every brick 64³ (edge bricks smaller), τ = a·σ with σ the robust noise; bytes with header and mask;");
    println!("errors over finite voxels in τ; MB/s of float32 on one thread, median of {repeat}");
    println!();
    println!("| data | a | codec | bits/voxel | × ZFP τ's bytes | worst / τ | RMS / τ | encode MB/s | decode MB/s |");
    println!("|---|---|---|---|---|---|---|---|---|");
    let mut rows = Vec::new();
    for dataset in &datasets {
        let inputs = filled(dataset);
        let voxels = dataset.voxels() as f64;
        let megabytes = dataset.megabytes();
        let sigma = noise_sigma(dataset.bricks.iter().flat_map(|(v, _)| v.iter().copied()));
        for &a in sigmas {
            let tau = a * sigma;
            let tuned = tuned_tolerance(dataset, tau)?;
            let mut zfp_bytes = f64::NAN;
            for family in Family::all() {
                let encoded = run_family(dataset, &inputs, family, tau, tuned, repeat)?;
                let (worst, rms) = errors(dataset, &encoded.decoded);
                if family == Family::Zfp {
                    zfp_bytes = encoded.bytes as f64;
                }
                let row = Row {
                    dataset: dataset.name.clone(),
                    a,
                    family,
                    bits_per_voxel: encoded.bytes as f64 * 8.0 / voxels,
                    worst_tau: worst / tau,
                    rms_tau: rms / tau,
                    encode_mbs: megabytes / encoded.encode_s,
                    decode_mbs: megabytes / encoded.decode_s,
                    of_zfp: encoded.bytes as f64 / zfp_bytes,
                };
                println!(
                    "| {} | {} | {} | {:.2} | {:.2} | {:.3} | {:.3} | {:.0} | {:.0} |",
                    row.dataset,
                    row.a,
                    if family == Family::ZfpTuned {
                        format!("{} ({:.2}τ)", family.name(), tuned / tau)
                    } else {
                        family.name().to_string()
                    },
                    row.bits_per_voxel,
                    row.of_zfp,
                    row.worst_tau,
                    row.rms_tau,
                    row.encode_mbs,
                    row.decode_mbs
                );
                rows.push(row);
            }
        }
    }
    write_csv(&out_dir.join("codec_families.csv"), &rows)?;
    chart(&out_dir.join("codec_families.svg"), &rows)?;
    println!("\nCSV and chart: {}", out_dir.join("codec_families.{csv,svg}").display());
    Ok(())
}

fn write_csv(path: &Path, rows: &[Row]) -> Result<()> {
    /// One CSV row: the figures with the digits the file has always had.
    #[derive(serde::Serialize)]
    struct FamilyCsv<'a> {
        dataset: &'a str,
        a: f64,
        codec: &'a str,
        #[serde(serialize_with = "crate::table::fixed::<4, _>")]
        bits_per_voxel: f64,
        #[serde(serialize_with = "crate::table::fixed::<4, _>")]
        bytes_of_zfp: f64,
        #[serde(serialize_with = "crate::table::fixed::<4, _>")]
        worst_over_tau: f64,
        #[serde(serialize_with = "crate::table::fixed::<4, _>")]
        rms_over_tau: f64,
        #[serde(serialize_with = "crate::table::fixed::<1, _>")]
        encode_mb_s: f64,
        #[serde(serialize_with = "crate::table::fixed::<1, _>")]
        decode_mb_s: f64,
    }
    crate::table::write(
        path,
        rows.iter().map(|r| FamilyCsv {
            dataset: &r.dataset,
            a: r.a,
            codec: r.family.name(),
            bits_per_voxel: r.bits_per_voxel,
            bytes_of_zfp: r.of_zfp,
            worst_over_tau: r.worst_tau,
            rms_over_tau: r.rms_tau,
            encode_mb_s: r.encode_mbs,
            decode_mb_s: r.decode_mbs,
        }),
    )
}

/// Bits per voxel against the worst error (in τ): one mark per data set and bound, a colour
/// per codec; the bound is the line at 1.
fn chart(path: &Path, rows: &[Row]) -> Result<()> {
    let root = page(path, (900, 600))?;
    let top = rows.iter().map(|r| r.bits_per_voxel).fold(1.0, f64::max) * 1.1;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            "Error-bounded codecs at τ = a·σ: bits per voxel against worst error",
            ("sans-serif", 20),
        )
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(50)
        .build_cartesian_2d(0f64..1.2, 0f64..top)
        .drawn()?;
    chart
        .configure_mesh()
        .x_desc("worst error over finite voxels / τ")
        .y_desc("bits per voxel (header and mask included)")
        .draw()
        .drawn()?;
    chart.draw_series(LineSeries::new([(1.0, 0.0), (1.0, top)], BLACK.mix(0.4))).drawn()?;
    for (family, colour) in Family::all().into_iter().zip(PALETTE) {
        let points: Vec<(f64, f64)> = rows
            .iter()
            .filter(|r| r.family == family)
            .map(|r| (r.worst_tau.min(1.19), r.bits_per_voxel))
            .collect();
        chart
            .draw_series(points.iter().map(|&p| Circle::new(p, 4, colour.filled())))
            .drawn()?
            .label(family.name())
            .legend(move |(x, y)| Circle::new((x + 8, y), 4, colour.filled()));
    }
    legend(&mut chart, SeriesLabelPosition::UpperLeft)?;
    root.present().drawn()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Each family this benchmark compares keeps its promise on a radio brick with blanks and
    /// an edge brick's odd shape: every finite voxel within τ (the quantisers' own arithmetic
    /// included), so the table compares codecs that meet the same contract.
    #[test]
    fn every_family_meets_the_bound() {
        let shape = BrickShape::new(37, 29, 23);
        let mut spec = cube::synthetic::CubeSpec::radio(cube::Shape3::new(37, 29, 23), 3);
        spec.nan_channels = vec![4];
        let values = spec.to_array().into_raw_vec_and_offset().0;
        let dataset = Dataset::new("radio".into(), vec![(values, shape)]);
        let inputs = filled(&dataset);
        for tau in [1.0, 0.25] {
            let tuned = tuned_tolerance(&dataset, tau).unwrap();
            assert!(tuned >= tau, "{tuned}");
            for family in Family::all() {
                let encoded = run_family(&dataset, &inputs, family, tau, tuned, 1).unwrap();
                let (worst, rms) = errors(&dataset, &encoded.decoded);
                assert!(
                    worst <= tau * (1.0 + 1e-6),
                    "{} at τ = {tau}: worst {worst}",
                    family.name()
                );
                assert!(rms > 0.0, "{}: lossless, the bound is not exercised", family.name());
                assert!(encoded.bytes > codec::HEADER_BYTES, "{}", family.name());
            }
        }
    }

    #[test]
    fn zigzag_round_trips() {
        for q in [0i64, 1, -1, 2, -2, 123_456, -123_456, i32::MAX as i64, i32::MIN as i64] {
            assert_eq!(unzigzag(zigzag(q)), q);
        }
    }
}
