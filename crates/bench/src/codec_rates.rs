//! `cvol-bench codec`: bits per voxel, error and speed of every codec mode on synthetic and real
//! bricks, against libzfp called directly on the same bricks in the same run.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result};
use codec::{BrickShape, Decoder, Encoder, Mode};
use rayon::prelude::*;
use serde::Serialize;

/// One set of bricks with the noise σ errors are expressed in.
pub(crate) struct Dataset {
    pub(crate) name: String,
    pub(crate) bricks: Vec<(Vec<f32>, BrickShape)>,
    sigma: f64,
}

impl Dataset {
    /// A data set of `bricks`, its σ measured from them.
    #[cfg(test)]
    pub(crate) fn new(name: String, bricks: Vec<(Vec<f32>, BrickShape)>) -> Dataset {
        let sigma = noise_sigma(bricks.iter().flat_map(|(values, _)| values.iter().copied()));
        Dataset { name, bricks, sigma }
    }

    pub(crate) fn voxels(&self) -> usize {
        self.bricks.iter().map(|(_, shape)| shape.voxel_count()).sum()
    }

    pub(crate) fn megabytes(&self) -> f64 {
        self.voxels() as f64 * 4.0 / 1e6
    }
}

/// Robust noise σ: 1.4826 × the median absolute deviation of the finite values (sources and
/// blanks do not inflate it, as they would a plain standard deviation).
pub(crate) fn noise_sigma(values: impl Iterator<Item = f32>) -> f64 {
    let mut finite: Vec<f32> = values.filter(|v| v.is_finite()).collect();
    if finite.is_empty() {
        return 1.0;
    }
    let middle = finite.len() / 2;
    let median = *finite.select_nth_unstable_by(middle, f32::total_cmp).1;
    let mut deviations: Vec<f32> = finite.iter().map(|v| (v - median).abs()).collect();
    let mad = *deviations.select_nth_unstable_by(middle, f32::total_cmp).1;
    (1.4826 * mad as f64).max(f64::MIN_POSITIVE)
}

pub(crate) fn synthetic_datasets(count: usize) -> Vec<Dataset> {
    let shape = BrickShape::new(64, 64, 64);
    let cube_shape = cube::Shape3::new(64, 64, 64);
    let make = |name: &str, brick: &dyn Fn(u64) -> Vec<f32>| {
        let bricks: Vec<_> = (0..count as u64).map(|seed| (brick(seed), shape)).collect();
        let sigma = noise_sigma(bricks.iter().flat_map(|(values, _)| values.iter().copied()));
        Dataset { name: name.into(), bricks, sigma }
    };
    vec![
        make("smooth", &|seed| {
            let mut spec = cube::synthetic::CubeSpec::radio(cube_shape, seed);
            spec.noise_sigma = 0.0;
            spec.blank_outside_ellipse = None;
            spec.sources[0].sigma_xy = 12.0;
            spec.sources[0].sigma_z = 12.0;
            spec.offset = 1.0;
            spec.to_array().into_raw_vec_and_offset().0
        }),
        make("radio", &|seed| {
            let mut spec = cube::synthetic::CubeSpec::radio(cube_shape, seed);
            spec.blank_outside_ellipse = None;
            spec.to_array().into_raw_vec_and_offset().0
        }),
        make("random", &|seed| {
            let mut state = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
            (0..shape.voxel_count())
                .map(|_| {
                    state ^= state << 13;
                    state ^= state >> 7;
                    state ^= state << 17;
                    (state >> 40) as f32 / (1u64 << 24) as f32 * 2.0 - 1.0
                })
                .collect()
        }),
    ]
}

pub(crate) fn file_dataset(path: &Path, limit: usize) -> Result<Dataset> {
    let cube = cube::Cube::open(path)?;
    let grid = cube.grid(cube::Level::FULL)?;
    let mut bricks = Vec::new();
    for raw in 0..grid.brick_count().min(limit) as u32 {
        let brick = cube.read_brick(cube::Level::FULL, cube::BrickId(raw))?;
        let shape = brick.region.shape();
        bricks.push((
            brick.values.into_raw_vec_and_offset().0,
            BrickShape::new(shape.x, shape.y, shape.z),
        ));
    }
    let sigma = noise_sigma(bricks.iter().flat_map(|(values, _)| values.iter().copied()));
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    Ok(Dataset { name, bricks, sigma })
}

/// One row of results.
struct Row {
    dataset: String,
    mode: Mode,
    bits_per_voxel: f64,
    max_error: f64,
    rms_error: f64,
    psnr_db: f64,
    max_error_sigma: f64,
    encode_mbs: f64,
    decode_mbs: f64,
    encode_parallel_mbs: f64,
    decode_parallel_mbs: f64,
    baseline_encode_mbs: f64,
    baseline_decode_mbs: f64,
    encode_vs_libzfp: f64,
    decode_vs_libzfp: f64,
}

/// The input ZFP alone can take: the same fill the codec does, done outside the timing.
fn filled_for_baseline(values: &[f32], shape: BrickShape) -> Vec<f32> {
    codec::zfp_input(values, shape)
}

fn seconds(run: impl FnOnce()) -> f64 {
    let started = Instant::now();
    run();
    started.elapsed().as_secs_f64()
}

fn measure(
    dataset: &Dataset,
    mode: Mode,
    repeat: usize,
    baseline_inputs: &[Vec<f32>],
) -> Result<Row> {
    let mut encoder = Encoder::new();
    let mut decoder = Decoder::new();
    // libzfp alone, through the codec crate's own wrapper: the baseline.
    let mut zfp = codec::baseline::PlainZfp::new();
    let megabytes = dataset.megabytes();
    let refs: Vec<(&[f32], BrickShape)> =
        dataset.bricks.iter().map(|(v, s)| (v.as_slice(), *s)).collect();
    let payloads: Vec<Vec<u8>> = dataset
        .bricks
        .iter()
        .map(|(v, s)| encoder.encode(v, *s, mode))
        .collect::<Result<_, _>>()?;
    let parsed: Vec<codec::Payload> =
        payloads.iter().map(|p| codec::Payload::parse(p)).collect::<Result<_, _>>()?;
    let mut decoded: Vec<Vec<f32>> =
        dataset.bricks.iter().map(|(v, _)| vec![0f32; v.len()]).collect();
    let mut streams: Vec<Vec<u8>> = baseline_inputs
        .iter()
        .zip(&dataset.bricks)
        .map(|(values, (_, shape))| {
            let length = zfp.compress(values, *shape, mode)?;
            // Padded once here, outside the timing, as the wrapper requires.
            let mut stream = zfp.stream(length).to_vec();
            stream.resize(zfp.padded_size(*shape, mode), 0);
            Ok(stream)
        })
        .collect::<Result<_, codec::CodecError>>()?;
    let mut outputs: Vec<Vec<f32>> = baseline_inputs.iter().map(|v| vec![0f32; v.len()]).collect();

    // The codec and libzfp alone are timed alternately within each repetition, so that the
    // machine's slow and fast moments fall on both alike.
    let mut times: [Vec<f64>; 6] = Default::default();
    let mut output = Vec::new();
    for _ in 0..repeat.max(1) {
        // Like libzfp below, the codec writes into one reused buffer (`encode_into`).
        times[0].push(seconds(|| {
            for (values, shape) in &refs {
                output.clear();
                encoder.encode_into(values, *shape, mode, &mut output).expect("encode");
            }
        }));
        times[1].push(seconds(|| {
            for (values, shape) in baseline_inputs.iter().zip(refs.iter().map(|r| r.1)) {
                zfp.compress(values, shape, mode).expect("libzfp");
            }
        }));
        times[2].push(seconds(|| {
            for (bytes, out) in payloads.iter().zip(decoded.iter_mut()) {
                decoder.decode_binary_into(bytes, out).expect("decode");
            }
        }));
        times[3].push(seconds(|| {
            for ((stream, out), shape) in
                streams.iter_mut().zip(outputs.iter_mut()).zip(refs.iter().map(|r| r.1))
            {
                zfp.decompress(stream, out, shape, mode).expect("libzfp");
            }
        }));
        times[4].push(seconds(|| {
            codec::encode_bricks(&refs, mode).expect("encode");
        }));
        times[5].push(seconds(|| {
            parsed.par_iter().for_each_init(Decoder::new, |decoder, payload| {
                decoder.decode_payload(payload).expect("decode");
            });
        }));
    }
    let fastest = |values: &Vec<f64>| values.iter().copied().fold(f64::INFINITY, f64::min);
    // Throughput relative to libzfp alone, from the fastest repetition of each: the least
    // disturbed measurement of the same CPU-bound work (medians are reported too).
    let encode_vs_libzfp = fastest(&times[1]) / fastest(&times[0]);
    let decode_vs_libzfp = fastest(&times[3]) / fastest(&times[2]);
    let [encode, baseline_encode, decode, baseline_decode, encode_parallel, decode_parallel] =
        times.map(|mut t| crate::median(&mut t));

    let (mut max_error, mut squares, mut count) = (0f64, 0f64, 0usize);
    let (mut lowest, mut highest) = (f64::INFINITY, f64::NEG_INFINITY);
    for ((original, _), got) in dataset.bricks.iter().zip(&decoded) {
        for (&a, &b) in original.iter().zip(got) {
            if !a.is_finite() {
                // NaN payload bits carry no meaning (FITS writers differ); the kind must match.
                let same = if a.is_nan() { b.is_nan() } else { a == b };
                anyhow::ensure!(
                    same,
                    "{}: a non-finite voxel changed ({a} became {b})",
                    dataset.name
                );
                continue;
            }
            let error = (a as f64 - b as f64).abs();
            max_error = max_error.max(error);
            squares += error * error;
            count += 1;
            lowest = lowest.min(a as f64);
            highest = highest.max(a as f64);
        }
    }
    let rms_error = (squares / count.max(1) as f64).sqrt();
    let bytes: usize = payloads.iter().map(Vec::len).sum();
    Ok(Row {
        dataset: dataset.name.clone(),
        mode,
        bits_per_voxel: bytes as f64 * 8.0 / dataset.voxels() as f64,
        max_error,
        rms_error,
        psnr_db: if rms_error > 0.0 {
            20.0 * ((highest - lowest) / rms_error).log10()
        } else {
            f64::INFINITY
        },
        max_error_sigma: max_error / dataset.sigma,
        encode_mbs: megabytes / encode,
        decode_mbs: megabytes / decode,
        encode_parallel_mbs: megabytes / encode_parallel,
        decode_parallel_mbs: megabytes / decode_parallel,
        baseline_encode_mbs: megabytes / baseline_encode,
        baseline_decode_mbs: megabytes / baseline_decode,
        encode_vs_libzfp,
        decode_vs_libzfp,
    })
}

fn format_parameter(mode: Mode) -> String {
    match mode {
        Mode::Accuracy(tolerance) => format!("{tolerance:.3e}"),
        Mode::Reversible => String::new(),
        other => format!("{}", other.parameter()),
    }
}

fn modes_for(sigma: f64) -> Vec<Mode> {
    let mut modes: Vec<Mode> =
        [6, 8, 9, 10, 11, 12, 14, 16, 20].into_iter().map(Mode::Precision).collect();
    modes.extend([0.03, 0.1, 0.3, 1.0].into_iter().map(|k| Mode::Accuracy(k * sigma)));
    modes.extend([2.0, 4.0, 6.0, 8.0, 12.0, 16.0].into_iter().map(Mode::Rate));
    modes.push(Mode::Reversible);
    modes
}

pub fn run(files: &[PathBuf], out_dir: &Path, repeat: usize, bricks: usize) -> Result<()> {
    std::fs::create_dir_all(out_dir).with_context(|| format!("creating {}", out_dir.display()))?;
    let mut datasets = synthetic_datasets(bricks);
    for file in files {
        datasets
            .push(file_dataset(file, 64).with_context(|| format!("reading {}", file.display()))?);
    }
    let mut rows = Vec::new();
    println!("| data | mode | bits/voxel | max error | RMS error | PSNR dB | max err / σ | encode MB/s (libzfp) | decode MB/s (libzfp) | parallel enc / dec MB/s |");
    println!("|---|---|---|---|---|---|---|---|---|---|");
    for dataset in &datasets {
        let baseline_inputs: Vec<Vec<f32>> =
            dataset.bricks.iter().map(|(v, s)| filled_for_baseline(v, *s)).collect();
        for mode in modes_for(dataset.sigma) {
            let row = measure(dataset, mode, repeat, &baseline_inputs)?;
            println!(
                "| {} | {} {} | {:.2} | {:.3e} | {:.3e} | {:.1} | {:.3} | {:.0} ({:.0}) | {:.0} ({:.0}) | {:.0} / {:.0} |",
                row.dataset,
                mode.name(),
                format_parameter(mode),
                row.bits_per_voxel,
                row.max_error,
                row.rms_error,
                row.psnr_db,
                row.max_error_sigma,
                row.encode_mbs,
                row.baseline_encode_mbs,
                row.decode_mbs,
                row.baseline_decode_mbs,
                row.encode_parallel_mbs,
                row.decode_parallel_mbs
            );
            rows.push(row);
        }
    }
    println!();
    println!("single-thread throughput relative to libzfp alone (fastest of {repeat} runs each), all lossy modes:");
    for dataset in &datasets {
        let mine: Vec<&Row> = rows
            .iter()
            .filter(|r| r.dataset == dataset.name && r.mode != Mode::Reversible)
            .collect();
        let geometric_mean = |pick: fn(&Row) -> f64| {
            (mine.iter().map(|r| pick(r).ln()).sum::<f64>() / mine.len() as f64).exp()
        };
        let worst =
            |pick: fn(&Row) -> f64| mine.iter().map(|r| pick(r)).fold(f64::INFINITY, f64::min);
        let blanks =
            dataset.bricks.iter().flat_map(|(v, _)| v.iter()).filter(|v| !v.is_finite()).count();
        println!(
            "  {:<24} {:>5.1} % non-finite  encode {:.3}× (worst {:.3}×), decode {:.3}× (worst {:.3}×)",
            dataset.name,
            100.0 * blanks as f64 / dataset.voxels() as f64,
            geometric_mean(|r| r.encode_vs_libzfp),
            worst(|r| r.encode_vs_libzfp),
            geometric_mean(|r| r.decode_vs_libzfp),
            worst(|r| r.decode_vs_libzfp)
        );
    }
    special_cases(repeat)?;
    write_csv(&out_dir.join("codec.csv"), &rows)?;
    charts::error_against_bits(&out_dir.join("codec-error.svg"), &rows)?;
    charts::speed_against_precision(&out_dir.join("codec-speed.svg"), &rows)?;
    println!("wrote {}/codec.csv, codec-error.svg, codec-speed.svg", out_dir.display());
    Ok(())
}

/// The targets that need a particular brick: the cost of NaN handling on a 25 % NaN brick, and
/// the parallel speed-up on 64 bricks.
fn special_cases(repeat: usize) -> Result<()> {
    let shape = BrickShape::new(64, 64, 64);
    let mut spec = cube::synthetic::CubeSpec::radio(cube::Shape3::new(64, 64, 64), 3);
    spec.blank_outside_ellipse = None;
    let clean = spec.to_array().into_raw_vec_and_offset().0;
    // 25 % NaN as real cubes are blanked: whole spaxels (a quarter of the x range).
    let mut blanked = clean.clone();
    for (index, value) in blanked.iter_mut().enumerate() {
        if index % 64 < 16 {
            *value = f32::NAN;
        }
    }
    let filled = filled_for_baseline(&blanked, shape);
    let mode = Mode::default();
    let mut encoder = Encoder::new();
    let mut decoder = Decoder::new();
    let mut zfp = codec::baseline::PlainZfp::new();
    let rounds = 20;
    let mut out = vec![0f32; filled.len()];
    let (mut ours, mut plain) = (Vec::new(), Vec::new());
    for _ in 0..repeat.max(1) * 3 {
        ours.push(seconds(|| {
            for _ in 0..rounds {
                let payload = encoder.encode(&blanked, shape, mode).expect("encode");
                decoder.decode(&payload).expect("decode");
            }
        }));
        plain.push(seconds(|| {
            for _ in 0..rounds {
                zfp.round_trip(&filled, &mut out, shape, mode).expect("libzfp");
            }
        }));
    }
    let (ours, plain) = (crate::median(&mut ours), crate::median(&mut plain));
    println!(
        "25 % NaN brick, precision 12, encode + decode: codec {:.2} ms, libzfp alone on the filled brick {:.2} ms: NaN handling costs {:+.1} %",
        ours / rounds as f64 * 1e3,
        plain / rounds as f64 * 1e3,
        (ours / plain - 1.0) * 100.0
    );
    let many: Vec<Vec<f32>> = (0..64u64)
        .map(|seed| {
            let mut spec = cube::synthetic::CubeSpec::radio(cube::Shape3::new(64, 64, 64), seed);
            spec.blank_outside_ellipse = None;
            spec.to_array().into_raw_vec_and_offset().0
        })
        .collect();
    let refs: Vec<(&[f32], BrickShape)> = many.iter().map(|v| (v.as_slice(), shape)).collect();
    let (mut single, mut parallel) = (Vec::new(), Vec::new());
    for _ in 0..repeat.max(1) {
        single.push(seconds(|| {
            for (values, shape) in &refs {
                encoder.encode(values, *shape, mode).expect("encode");
            }
        }));
        parallel.push(seconds(|| {
            codec::encode_bricks(&refs, mode).expect("encode");
        }));
    }
    let (single, parallel) = (crate::median(&mut single), crate::median(&mut parallel));
    println!(
        "64 radio bricks, precision 12: single thread {:.0} ms, {} threads {:.0} ms: speed-up {:.2}×",
        single * 1e3,
        rayon::current_num_threads(),
        parallel * 1e3,
        single / parallel
    );
    Ok(())
}

/// A row of `codec.csv`.
#[derive(Serialize)]
struct CodecCsv<'a> {
    dataset: &'a str,
    mode: &'static str,
    #[serde(serialize_with = "crate::table::shown")]
    parameter: f64,
    #[serde(serialize_with = "crate::table::fixed::<4, _>")]
    bits_per_voxel: f64,
    #[serde(serialize_with = "crate::table::scientific::<6, _>")]
    max_error: f64,
    #[serde(serialize_with = "crate::table::scientific::<6, _>")]
    rms_error: f64,
    #[serde(serialize_with = "crate::table::fixed::<3, _>")]
    psnr_db: f64,
    #[serde(serialize_with = "crate::table::fixed::<5, _>")]
    max_error_sigma: f64,
    #[serde(serialize_with = "crate::table::fixed::<1, _>")]
    encode_mbs: f64,
    #[serde(serialize_with = "crate::table::fixed::<1, _>")]
    decode_mbs: f64,
    #[serde(serialize_with = "crate::table::fixed::<1, _>")]
    encode_parallel_mbs: f64,
    #[serde(serialize_with = "crate::table::fixed::<1, _>")]
    decode_parallel_mbs: f64,
    #[serde(serialize_with = "crate::table::fixed::<1, _>")]
    libzfp_encode_mbs: f64,
    #[serde(serialize_with = "crate::table::fixed::<1, _>")]
    libzfp_decode_mbs: f64,
    #[serde(serialize_with = "crate::table::fixed::<3, _>")]
    encode_vs_libzfp: f64,
    #[serde(serialize_with = "crate::table::fixed::<3, _>")]
    decode_vs_libzfp: f64,
}

fn write_csv(path: &Path, rows: &[Row]) -> Result<()> {
    crate::table::write(
        path,
        rows.iter().map(|row| CodecCsv {
            dataset: &row.dataset,
            mode: row.mode.name(),
            parameter: row.mode.parameter(),
            bits_per_voxel: row.bits_per_voxel,
            max_error: row.max_error,
            rms_error: row.rms_error,
            psnr_db: row.psnr_db,
            max_error_sigma: row.max_error_sigma,
            encode_mbs: row.encode_mbs,
            decode_mbs: row.decode_mbs,
            encode_parallel_mbs: row.encode_parallel_mbs,
            decode_parallel_mbs: row.decode_parallel_mbs,
            libzfp_encode_mbs: row.baseline_encode_mbs,
            libzfp_decode_mbs: row.baseline_decode_mbs,
            encode_vs_libzfp: row.encode_vs_libzfp,
            decode_vs_libzfp: row.decode_vs_libzfp,
        }),
    )
}

mod charts {
    use std::path::Path;

    use anyhow::Result;
    use plotters::prelude::*;

    use super::Row;

    use crate::chart::{Drawn, PALETTE};

    fn datasets(rows: &[Row]) -> Vec<String> {
        let mut names: Vec<String> = Vec::new();
        for row in rows {
            if !names.contains(&row.dataset) {
                names.push(row.dataset.clone());
            }
        }
        names
    }

    /// RMS error in units of the data's noise σ against bits per voxel: one panel per data
    /// set, one curve per lossy mode.
    pub fn error_against_bits(path: &Path, rows: &[Row]) -> Result<()> {
        let names = datasets(rows);
        let root = crate::chart::page(
            path,
            (480 * names.len().min(3) as u32, 380 * names.len().div_ceil(3) as u32),
        )?;
        let panels = root.split_evenly((names.len().div_ceil(3), names.len().min(3)));
        for (panel, name) in panels.iter().zip(&names) {
            let mine: Vec<&Row> =
                rows.iter().filter(|r| &r.dataset == name && r.rms_error > 0.0).collect();
            let sigma_of =
                |r: &Row| r.rms_error / (r.max_error / r.max_error_sigma.max(f64::MIN_POSITIVE));
            let max_bits = mine.iter().map(|r| r.bits_per_voxel).fold(1.0, f64::max) * 1.05;
            let (low, high) = mine
                .iter()
                .map(|r| sigma_of(r))
                .fold((f64::INFINITY, 0f64), |(l, h), v| (l.min(v), h.max(v)));
            let mut chart = ChartBuilder::on(panel)
                .caption(format!("{name}: RMS error vs size"), ("sans-serif", 16))
                .margin(8)
                .x_label_area_size(36)
                .y_label_area_size(56)
                .build_cartesian_2d(
                    0f64..max_bits,
                    (low.max(1e-9) / 2.0..high.max(1e-8) * 2.0).log_scale(),
                )
                .drawn()?;
            chart
                .configure_mesh()
                .x_desc("bits per voxel (payload)")
                .y_desc("RMS error / noise σ")
                .draw()
                .drawn()?;
            for (index, mode) in ["precision", "accuracy", "rate"].iter().enumerate() {
                let mut points: Vec<(f64, f64)> = mine
                    .iter()
                    .filter(|r| r.mode.name() == *mode)
                    .map(|r| (r.bits_per_voxel, sigma_of(r)))
                    .collect();
                points.sort_by(|a, b| a.0.total_cmp(&b.0));
                let colour = PALETTE[index];
                chart
                    .draw_series(LineSeries::new(points.clone(), colour.stroke_width(2)))
                    .drawn()?
                    .label(*mode)
                    .legend(crate::chart::line_key(colour));
                chart
                    .draw_series(points.iter().map(|&p| Circle::new(p, 3, colour.filled())))
                    .drawn()?;
            }
            crate::chart::legend(&mut chart, SeriesLabelPosition::MiddleRight)?;
        }
        root.present().drawn()?;
        Ok(())
    }

    /// Single-thread encode and decode MB/s against the precision parameter, with libzfp alone
    /// as the dashed baseline.
    pub fn speed_against_precision(path: &Path, rows: &[Row]) -> Result<()> {
        let root = crate::chart::page(path, (900, 420))?;
        let precision: Vec<&Row> = rows.iter().filter(|r| r.mode.name() == "precision").collect();
        let top =
            precision.iter().map(|r| r.decode_mbs.max(r.baseline_decode_mbs)).fold(1.0, f64::max)
                * 1.1;
        let panels = root.split_evenly((1, 2));
        for (panel, (title, pick_ours, pick_zfp)) in panels.iter().zip([
            (
                "encode",
                (|r: &Row| r.encode_mbs) as fn(&Row) -> f64,
                (|r: &Row| r.baseline_encode_mbs) as fn(&Row) -> f64,
            ),
            ("decode", |r: &Row| r.decode_mbs, |r: &Row| r.baseline_decode_mbs),
        ]) {
            let mut chart = ChartBuilder::on(panel)
                .caption(
                    format!("{title} speed, one thread (dashed: libzfp alone)"),
                    ("sans-serif", 15),
                )
                .margin(8)
                .x_label_area_size(36)
                .y_label_area_size(52)
                .build_cartesian_2d(5f64..21f64, 0f64..top)
                .drawn()?;
            chart
                .configure_mesh()
                .x_desc("ZFP precision (bits)")
                .y_desc("MB/s of float32")
                .draw()
                .drawn()?;
            for (index, name) in datasets(rows).iter().enumerate() {
                let colour = PALETTE[index % PALETTE.len()];
                let mine: Vec<&&Row> = precision.iter().filter(|r| &r.dataset == name).collect();
                let ours: Vec<(f64, f64)> =
                    mine.iter().map(|r| (r.mode.parameter(), pick_ours(r))).collect();
                let zfp: Vec<(f64, f64)> =
                    mine.iter().map(|r| (r.mode.parameter(), pick_zfp(r))).collect();
                chart
                    .draw_series(LineSeries::new(ours, colour.stroke_width(2)))
                    .drawn()?
                    .label(name.as_str())
                    .legend(crate::chart::line_key(colour));
                chart
                    .draw_series(DashedLineSeries::new(zfp, 6, 4, colour.stroke_width(1)))
                    .drawn()?;
            }
            crate::chart::legend(&mut chart, SeriesLabelPosition::MiddleRight)?;
        }
        root.present().drawn()?;
        Ok(())
    }
}
