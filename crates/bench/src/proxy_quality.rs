//! `cvol-bench proxy-quality`: what the user sees of a codec's error. Each cube is sent as the
//! proxy travels — 64³ bricks, ZFP's fixed accuracy or the SZ3 kind, at bounds τ = a·σ — decoded
//! by the codec's own decoders, put back together and drawn by the CPU ray caster in the scenes
//! users make (a noise-threshold transfer function at 3σ, MIP), 512²; each frame's SSIM (and
//! PSNR) against the same scene drawn from the exact voxels. ZFP's bounds reach far looser than
//! SZ3's so that the two curves overlap in bits per voxel: the comparison that matters is SSIM
//! at equal bytes (interpolated on ZFP's curve at each SZ3 point). CSV and chart.

use std::path::{Path, PathBuf};

use anyhow::Result;
use codec::{BrickShape, Codec, Decoder, Encoder, Kind, Mode};
use ndarray::{s, Array3};
use plotters::prelude::*;
use render::{Cancel, Frame, LevelVolume, Renderer, RendererChoice};

use crate::chart::{legend, page, Drawn, PALETTE};
use crate::ray_casters::{scene_of, Dataset, SceneKind, MIP, NOISY};

const SIZE: (u32, u32) = (512, 512);
const ZFP_SIGMAS: [f64; 9] = [0.25, 0.5, 1.0, 2.0, 4.0, 8.0, 16.0, 32.0, 64.0];
const SZ3_SIGMAS: [f64; 5] = [0.25, 0.5, 1.0, 2.0, 4.0];

struct Row {
    cube: String,
    scene: &'static str,
    kind: Kind,
    a: f64,
    bits_per_voxel: f64,
    ssim: f64,
    psnr_db: f64,
}

/// The cube after a trip through the codec, brick by brick, and its payload bytes.
fn through_codec(full: &Array3<f32>, codec: Codec) -> Result<(Array3<f32>, usize)> {
    let (nz, ny, nx) = full.dim();
    let mut out = Array3::<f32>::zeros((nz, ny, nx));
    let (mut encoder, mut decoder, mut bytes) = (Encoder::new(), Decoder::new(), 0);
    for z in (0..nz).step_by(64) {
        for y in (0..ny).step_by(64) {
            for x in (0..nx).step_by(64) {
                let (z1, y1, x1) = ((z + 64).min(nz), (y + 64).min(ny), (x + 64).min(nx));
                let brick = full.slice(s![z..z1, y..y1, x..x1]);
                let values: Vec<f32> = brick.iter().copied().collect();
                let shape = BrickShape::new(x1 - x, y1 - y, z1 - z);
                let payload = encoder.encode(&values, shape, codec)?;
                bytes += payload.len();
                let decoded = decoder.decode(&payload)?.values;
                out.slice_mut(s![z..z1, y..y1, x..x1])
                    .iter_mut()
                    .zip(decoded)
                    .for_each(|(o, v)| *o = v);
            }
        }
    }
    Ok((out, bytes))
}

fn draw(
    renderer: &Renderer,
    data: &Dataset,
    values: &Array3<f32>,
    kind: SceneKind,
) -> Result<Frame> {
    let scene = scene_of(data, kind, SIZE, 0.5)?;
    let volume = LevelVolume { values: values.view(), factors: [1, 1, 1], origin: [0; 3] };
    // No cache key: every decoded cube is a different volume.
    Ok(renderer.render(&scene, &volume, None, &Cancel::new())?.0)
}

fn gray(frame: &Frame) -> image::GrayImage {
    let luminance: Vec<u8> = frame
        .rgba
        .chunks_exact(4)
        .map(|p| (0.299 * p[0] as f64 + 0.587 * p[1] as f64 + 0.114 * p[2] as f64).round() as u8)
        .collect();
    image::GrayImage::from_raw(frame.width, frame.height, luminance).expect("a whole frame")
}

fn ssim(a: &Frame, b: &Frame) -> Result<f64> {
    let score = image_compare::gray_similarity_structure(
        &image_compare::Algorithm::MSSIMSimple,
        &gray(a),
        &gray(b),
    )
    .map_err(|e| anyhow::anyhow!("SSIM: {e:?}"))?
    .score;
    Ok(score)
}

/// ZFP's SSIM at `bits` bits per voxel, linearly between its two points around it (in log bits),
/// or None outside its curve.
fn zfp_ssim_at(rows: &[&Row], bits: f64) -> Option<f64> {
    let mut zfp: Vec<&&Row> = rows.iter().filter(|r| r.kind == Kind::Zfp).collect();
    zfp.sort_by(|a, b| a.bits_per_voxel.total_cmp(&b.bits_per_voxel));
    zfp.windows(2).find_map(|w| {
        let (lo, hi) = (w[0], w[1]);
        (lo.bits_per_voxel <= bits && bits <= hi.bits_per_voxel).then(|| {
            let span = (hi.bits_per_voxel.ln() - lo.bits_per_voxel.ln()).max(1e-12);
            let t = (bits.ln() - lo.bits_per_voxel.ln()) / span;
            lo.ssim + t * (hi.ssim - lo.ssim)
        })
    })
}

/// Runs the benchmark on the cubes (and a synthetic radio cube), prints the table, writes the
/// CSV and chart.
pub fn run(files: &[PathBuf], out_dir: &Path) -> Result<()> {
    std::fs::create_dir_all(out_dir)?;
    let renderer = Renderer::shared(RendererChoice::Cpu, 1 << 30)?;
    let mut datasets = vec![Dataset::new(
        "radio 200×180×120".into(),
        1,
        cube::synthetic::CubeSpec::radio(cube::Shape3::new(200, 180, 120), 7).to_array(),
    )];
    for (index, path) in files.iter().enumerate() {
        let cube = cube::Cube::open(path)?;
        let full = cube.shape();
        let values = cube.read_region(
            cube::Level::FULL,
            &cube::Region { start: [0; 3], end: [full.x, full.y, full.z] },
        )?;
        let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        datasets.push(Dataset::new(name, 2 + index as u64, values));
    }
    println!("CPU ray caster, {}×{}, step 0.5; SSIM (MSSIM, luminance) and PSNR against the exact voxels' frame", SIZE.0, SIZE.1);
    println!("| cube | scene | codec | a (σ) | bits/voxel | SSIM | PSNR dB | ZFP's SSIM at these bytes |");
    println!("|---|---|---|---|---|---|---|---|");
    let mut rows = Vec::new();
    for data in &datasets {
        let voxels = data.full.len() as f64;
        let exact: Vec<Frame> = [NOISY, MIP]
            .iter()
            .map(|&k| draw(&renderer, data, &data.full, k))
            .collect::<Result<_>>()?;
        let mut cube_rows = Vec::new();
        for (kind, sigmas) in [(Kind::Zfp, &ZFP_SIGMAS[..]), (Kind::Sz3, &SZ3_SIGMAS[..])] {
            for &a in sigmas {
                let codec = Codec { kind, mode: Mode::Accuracy(a * data.sigma) };
                let (decoded, bytes) = through_codec(&data.full, codec)?;
                for (scene, reference) in [NOISY, MIP].into_iter().zip(&exact) {
                    let frame = draw(&renderer, data, &decoded, scene)?;
                    cube_rows.push(Row {
                        cube: data.name.clone(),
                        scene: scene.name,
                        kind,
                        a,
                        bits_per_voxel: bytes as f64 * 8.0 / voxels,
                        ssim: ssim(&frame, reference)?,
                        psnr_db: render::psnr(&frame, reference),
                    });
                }
            }
        }
        for row in &cube_rows {
            let same_scene: Vec<&Row> = cube_rows.iter().filter(|r| r.scene == row.scene).collect();
            let at = if row.kind == Kind::Sz3 {
                zfp_ssim_at(&same_scene, row.bits_per_voxel).map_or_else(
                    || {
                        // Fewer bytes than ZFP's loosest bound gives: ZFP's smallest beside it.
                        let smallest = same_scene
                            .iter()
                            .filter(|r| r.kind == Kind::Zfp)
                            .min_by(|a, b| a.bits_per_voxel.total_cmp(&b.bits_per_voxel));
                        smallest.map_or(String::new(), |z| {
                            format!(
                                "below ZFP's smallest ({:.2} b/voxel at {}σ: {:.4})",
                                z.bits_per_voxel, z.a, z.ssim
                            )
                        })
                    },
                    |s| format!("{s:.4}"),
                )
            } else {
                String::new()
            };
            println!(
                "| {} | {} | {} | {} | {:.2} | {:.4} | {:.1} | {at} |",
                row.cube,
                row.scene,
                row.kind.name(),
                row.a,
                row.bits_per_voxel,
                row.ssim,
                row.psnr_db
            );
        }
        rows.extend(cube_rows);
    }
    write_csv(&out_dir.join("proxy_quality.csv"), &rows)?;
    chart(&out_dir.join("proxy_quality.svg"), &rows)?;
    println!("\nCSV and chart: {}/proxy_quality.{{csv,svg}}", out_dir.display());
    Ok(())
}

fn write_csv(path: &Path, rows: &[Row]) -> Result<()> {
    /// One CSV row: the figures with the digits the file has always had.
    #[derive(serde::Serialize)]
    struct QualityCsv<'a> {
        cube: &'a str,
        scene: &'a str,
        codec: &'a str,
        a_sigma: f64,
        #[serde(serialize_with = "crate::table::fixed::<4, _>")]
        bits_per_voxel: f64,
        #[serde(serialize_with = "crate::table::fixed::<5, _>")]
        ssim: f64,
        #[serde(serialize_with = "crate::table::fixed::<2, _>")]
        psnr_db: f64,
    }
    crate::table::write(
        path,
        rows.iter().map(|r| QualityCsv {
            cube: &r.cube,
            scene: r.scene,
            codec: r.kind.name(),
            a_sigma: r.a,
            bits_per_voxel: r.bits_per_voxel,
            ssim: r.ssim,
            psnr_db: r.psnr_db,
        }),
    )
}

/// SSIM against bits per voxel, one panel per cube, a line per codec and scene.
fn chart(path: &Path, rows: &[Row]) -> Result<()> {
    let mut cubes: Vec<&str> = rows.iter().map(|r| r.cube.as_str()).collect();
    cubes.dedup();
    let root = page(path, ((520 * cubes.len() as u32).max(520), 420))?;
    let panels = root.split_evenly((1, cubes.len().max(1)));
    for (panel, cube) in panels.iter().zip(&cubes) {
        let mine: Vec<&Row> = rows.iter().filter(|r| r.cube == *cube).collect();
        let max_bits = mine.iter().map(|r| r.bits_per_voxel).fold(1.0, f64::max);
        let min_ssim = mine.iter().map(|r| r.ssim).fold(1.0, f64::min).min(0.99);
        let mut chart = ChartBuilder::on(panel)
            .caption(format!("{cube}: proxy SSIM"), ("sans-serif", 16))
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(50)
            .build_cartesian_2d((0.05f64..max_bits * 1.2).log_scale(), min_ssim..1.0f64)?;
        chart.configure_mesh().x_desc("bits per voxel (payload)").y_desc("SSIM").draw().drawn()?;
        let mut colour = 0;
        for kind in [Kind::Zfp, Kind::Sz3] {
            for scene in [NOISY.name, MIP.name] {
                let mut points: Vec<(f64, f64)> = mine
                    .iter()
                    .filter(|r| r.kind == kind && r.scene == scene)
                    .map(|r| (r.bits_per_voxel, r.ssim))
                    .collect();
                points.sort_by(|a, b| a.0.total_cmp(&b.0));
                let style = PALETTE[colour % PALETTE.len()];
                colour += 1;
                chart
                    .draw_series(LineSeries::new(points.clone(), style.stroke_width(2)))
                    .drawn()?
                    .label(format!("{} {scene}", kind.name()))
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], style));
                chart
                    .draw_series(points.into_iter().map(|p| Circle::new(p, 3, style.filled())))
                    .drawn()?;
            }
        }
        legend(&mut chart, SeriesLabelPosition::LowerRight)?;
    }
    root.present().drawn()?;
    Ok(())
}
