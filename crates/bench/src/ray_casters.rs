//! `cvol-bench render`: frame time against accuracy for the GPU ray caster, knob by knob (step,
//! level of detail, frame size), each frame judged by PSNR against the CPU reference at a fine
//! step; VTK's GPU ray-cast mapper renders the same scenes in the same run as the baseline, each
//! of its timed frames followed by one of ours, so that a goal is also judged between frames
//! seconds apart.

use std::collections::HashMap;
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use ndarray::Array3;
use render::{
    Cancel, Frame, ImageFormat, ImageRequest, LevelVolume, Renderer, RendererChoice, Scene,
};

use crate::codec_rates::noise_sigma;

/// The VTK side of the benchmark, run with `python3`.
const VTK_SCRIPT: &str = include_str!("vtk_render.py");

const SIZES: [(u32, u32); 3] = [(512, 512), (1024, 1024), (1920, 1080)];
const STEPS: [f64; 4] = [0.25, 0.5, 1.0, 2.0];
const LEVELS: [(u32, u32); 3] = [(1, 1), (2, 2), (4, 4)];
/// The request's default step (half a voxel of the level drawn).
const DEFAULT_STEP: f64 = 0.5;

pub(crate) struct Dataset {
    pub(crate) name: String,
    id: u64,
    pub(crate) full: Array3<f32>,
    levels: HashMap<(u32, u32), Array3<f32>>,
    median: f64,
    pub(crate) sigma: f64,
    max: f64,
}

impl Dataset {
    pub(crate) fn new(name: String, id: u64, full: Array3<f32>) -> Dataset {
        let sigma = noise_sigma(full.iter().copied());
        let mut finite: Vec<f32> = full.iter().copied().filter(|v| v.is_finite()).collect();
        let middle = finite.len() / 2;
        let median = if finite.is_empty() {
            0.0
        } else {
            *finite.select_nth_unstable_by(middle, f32::total_cmp).1 as f64
        };
        let max = finite.iter().copied().fold(f32::NEG_INFINITY, f32::max) as f64;
        Dataset { name, id, full, levels: HashMap::new(), median, sigma, max }
    }

    pub(crate) fn dims(&self) -> [usize; 3] {
        let (nz, ny, nx) = self.full.dim();
        [nx, ny, nz]
    }

    /// The whole of `level` as a renderer draws it, and the key it is kept under.
    fn volume(&mut self, level: (u32, u32)) -> (LevelVolume<'_>, render::VolumeKey) {
        let data = self.id;
        let values = self.level(level);
        let (nz, ny, nx) = values.dim();
        let volume = LevelVolume {
            values: values.view(),
            factors: [level.0, level.0, level.1],
            origin: [0; 3],
        };
        let key = render::VolumeKey {
            data,
            xy: level.0,
            z: level.1,
            start: [0; 3],
            extent: [nx, ny, nz],
        };
        (volume, key)
    }

    fn level(&mut self, level: (u32, u32)) -> &Array3<f32> {
        if level == (1, 1) {
            return &self.full;
        }
        let full = &self.full;
        self.levels.entry(level).or_insert_with(|| {
            cube::downsample(full.view(), cube::Level::new(level.0, level.1).expect("power of two"))
        })
    }
}

/// A scene of the benchmark: the transfer function's threshold in noise σ above the median, the
/// mode, and whether the frame brings its depth image (what a viewer with markers asks for).
#[derive(Clone, Copy, PartialEq)]
pub(crate) struct SceneKind {
    pub(crate) name: &'static str,
    threshold_sigmas: f64,
    mip: bool,
    depth: bool,
    /// Isosurfaces: a translucent one at the threshold, an opaque one at 30 % of the way to
    /// the maximum (the transfer function is not drawn).
    iso: bool,
}

const fn scene_kind(name: &'static str, threshold_sigmas: f64, mip: bool) -> SceneKind {
    SceneKind { name, threshold_sigmas, mip, depth: false, iso: false }
}

const THRESHOLD: SceneKind = scene_kind("threshold 5σ", 5.0, false);
pub(crate) const NOISY: SceneKind = scene_kind("threshold 3σ", 3.0, false);
const NOISIER: SceneKind = scene_kind("threshold 2σ", 2.0, false);
pub(crate) const MIP: SceneKind = scene_kind("MIP", 3.0, true);
const NOISY_DEPTH: SceneKind = SceneKind { name: "threshold 3σ + depth", depth: true, ..NOISY };
const MIP_DEPTH: SceneKind = SceneKind { name: "MIP + depth", depth: true, ..MIP };
const ISO: SceneKind = SceneKind { name: "isosurfaces 3σ", iso: true, ..NOISY };
/// Not a scene but a measurement of two (`measure_progressive`): named to be asked for alone.
const PROGRESSIVE: SceneKind = scene_kind("progressive", 3.0, false);

/// The Image request of a scene: a three-quarter view of the whole cube, transparent below the
/// threshold, an opacity ramp to 0.8 at the cube's maximum.
fn request_json(data: &Dataset, kind: SceneKind, size: (u32, u32), step: f64) -> serde_json::Value {
    let [nx, ny, nz] = data.dims().map(|n| n as f64);
    let centre = [(nx - 1.0) / 2.0, (ny - 1.0) / 2.0, (nz - 1.0) / 2.0];
    let diagonal = (nx * nx + ny * ny + nz * nz).sqrt();
    let direction = [0.55, -0.65, 0.52];
    let position: Vec<f64> = (0..3).map(|i| centre[i] + 1.4 * diagonal * direction[i]).collect();
    let low = data.median + kind.threshold_sigmas * data.sigma;
    let high = data.max.max(low + data.sigma);
    let mode = if kind.iso {
        "iso"
    } else if kind.mip {
        "mip"
    } else {
        "composite"
    };
    let iso = kind.iso.then(|| {
        serde_json::json!({"levels": [[low, 0.35, 0.6, 1.0, 0.3], [low + 0.3 * (high - low), 1.0, 0.75, 0.3, 1.0]]})
    });
    serde_json::json!({
        "type": "Image", "width": size.0, "height": size.1, "format": "jpeg", "quality": 90,
        "mode": mode, "iso": iso,
        "camera": {"position": position, "focal_point": centre, "view_up": [0, 0, 1], "view_angle": 30},
        "transfer_function": {
            "colors": [[low, 0.1, 0.2, 0.8], [(low + high) / 2.0, 0.4, 0.8, 1.0], [high, 1.0, 1.0, 1.0]],
            "opacity": [[low, 0.0], [high, 0.8]],
            "unit_distance": 1.0
        },
        "background": [0.0, 0.0, 0.0],
        "step": step,
        "depth": kind.depth
    })
}

fn request(data: &Dataset, kind: SceneKind, size: (u32, u32), step: f64) -> Result<ImageRequest> {
    Ok(serde_json::from_value(request_json(data, kind, size, step))?)
}

struct Row {
    dataset: String,
    scene: &'static str,
    renderer: String,
    knob: &'static str,
    width: u32,
    height: u32,
    level: (u32, u32),
    step: f64,
    upload_ms: f64,
    render_ms: f64,
    readback_ms: f64,
    jpeg_ms: f64,
    psnr_db: f64,
    /// With `--alternate`: the setting, the median render time with it and how its frame
    /// differs from the default's.
    alternate: Option<(String, f64, FrameDifference)>,
}

fn milliseconds(duration: std::time::Duration) -> f64 {
    duration.as_secs_f64() * 1e3
}

/// What a reference frame is kept by: the scene's threshold (its bits) and mode — a depth image
/// changes no pixel —, whether it is isosurfaces, and the frame's size.
type ReferenceKey = ((u64, bool, bool), (u32, u32));

/// The CPU reference frames, one per scene and size: full resolution, a quarter-voxel step.
struct References {
    step: f64,
    /// By the scene's pixels (a depth image changes none) and size.
    frames: HashMap<ReferenceKey, Frame>,
    /// `--quick`: no reference is drawn and PSNR is not measured.
    skip: bool,
}

impl References {
    /// PSNR of `frame` against the reference of its scene and size (NaN under `--quick`).
    fn psnr(
        &mut self,
        frame: &Frame,
        data: &Dataset,
        kind: SceneKind,
        size: (u32, u32),
    ) -> Result<f64> {
        if self.skip {
            return Ok(f64::NAN);
        }
        Ok(render::psnr(frame, self.get(data, kind, size)?))
    }

    fn get(&mut self, data: &Dataset, kind: SceneKind, size: (u32, u32)) -> Result<&Frame> {
        let key = ((kind.threshold_sigmas.to_bits(), kind.mip, kind.iso), size);
        if !self.frames.contains_key(&key) {
            let scene = scene_of(data, kind, size, self.step)?;
            let volume =
                LevelVolume { values: data.full.view(), factors: [1, 1, 1], origin: [0; 3] };
            let started = Instant::now();
            let step = render::geometry::world_step(&scene, &volume);
            let frame = render::reference::render(&scene, &volume, step);
            println!(
                "  reference {} {}×{}: step {} voxel, {:.1} s on the CPU",
                kind.name,
                size.0,
                size.1,
                self.step,
                started.elapsed().as_secs_f64()
            );
            self.frames.insert(key, frame);
        }
        Ok(&self.frames[&key])
    }
}

pub(crate) fn scene_of(
    data: &Dataset,
    kind: SceneKind,
    size: (u32, u32),
    step: f64,
) -> Result<Scene> {
    let [nx, ny, nz] = data.dims();
    Ok(request(data, kind, size, step)?.to_scene([nx as u64, ny as u64, nz as u64])?)
}

/// Renders one point `repeat` times after a warm-up and returns the medians.
#[allow(clippy::too_many_arguments)]
fn measure(
    renderer: &Renderer,
    data: &mut Dataset,
    references: &mut References,
    kind: SceneKind,
    knob: &'static str,
    size: (u32, u32),
    level: Option<(u32, u32)>,
    step: f64,
    repeat: usize,
    save: Option<&Path>,
    alternate: Option<&(String, String)>,
) -> Result<Row> {
    let scene = scene_of(data, kind, size, step)?;
    let level = level.unwrap_or_else(|| {
        let [nx, ny, nz] = data.dims();
        let ladder = cube::LevelLadder::for_shape(cube::Shape3::new(nx, ny, nz));
        render::choose_level(&scene, &ladder.xy, &ladder.z)
    });
    let (volume, key) = data.volume(level);
    let key = Some(key);
    let (frame, first) = renderer.render(&scene, &volume, key, &Cancel::new())?;
    let (mut renders, mut readbacks, mut jpegs) = (Vec::new(), Vec::new(), Vec::new());
    let mut jpeg = Vec::new();
    let mut alternated = Vec::new();
    let mut alternate_frame = None;
    for _ in 0..repeat {
        if let Some((variable, value)) = alternate {
            // Read by the renderer when a frame starts, on this thread; put back as it was.
            let before = std::env::var_os(variable);
            std::env::set_var(variable, value);
            let drawn = renderer.render(&scene, &volume, key, &Cancel::new());
            match before {
                Some(before) => std::env::set_var(variable, before),
                None => std::env::remove_var(variable),
            }
            let (drawn, timings) = drawn?;
            alternated.push(milliseconds(timings.render));
            alternate_frame = Some(drawn);
        }
        let (frame, timings) = renderer.render(&scene, &volume, key, &Cancel::new())?;
        renders.push(milliseconds(timings.render));
        readbacks.push(milliseconds(timings.readback));
        let started = Instant::now();
        jpeg = render::encode::encode(&frame, ImageFormat::Jpeg, scene.quality)?;
        jpegs.push(milliseconds(started.elapsed()));
    }
    if let Some(path) = save {
        std::fs::write(path, &jpeg).with_context(|| format!("writing {}", path.display()))?;
    }
    let psnr_db = references.psnr(&frame, data, kind, size)?;
    let alternate_psnr_db = match &alternate_frame {
        Some(other) => references.psnr(other, data, kind, size)?,
        None => f64::NAN,
    };
    Ok(Row {
        dataset: data.name.clone(),
        scene: kind.name,
        renderer: renderer.name(),
        knob,
        width: size.0,
        height: size.1,
        level,
        step,
        upload_ms: milliseconds(first.upload),
        render_ms: crate::median(&mut renders),
        readback_ms: crate::median(&mut readbacks),
        jpeg_ms: crate::median(&mut jpegs),
        psnr_db,
        alternate: alternate.zip(alternate_frame).map(|((variable, value), other)| {
            let difference = FrameDifference::between(&frame, &other, alternate_psnr_db);
            (format!("{variable}={value}"), crate::median(&mut alternated), difference)
        }),
    })
}

/// How a frame drawn with `--alternate`'s setting differs from the default's.
struct FrameDifference {
    /// Pixels whose RGB bytes differ.
    pixels: usize,
    /// The largest difference of one byte.
    largest: u8,
    psnr_db: f64,
    /// The other frame's PSNR to the reference (NaN without one).
    reference_psnr_db: f64,
}

impl FrameDifference {
    fn between(a: &render::Frame, b: &render::Frame, reference_psnr_db: f64) -> FrameDifference {
        let (mut pixels, mut largest) = (0, 0);
        for (pa, pb) in a.rgba.chunks_exact(4).zip(b.rgba.chunks_exact(4)) {
            let worst = (0..3).map(|c| pa[c].abs_diff(pb[c])).max().unwrap_or(0);
            pixels += usize::from(worst > 0);
            largest = largest.max(worst);
        }
        FrameDifference { pixels, largest, psnr_db: render::psnr(a, b), reference_psnr_db }
    }
}

/// Prints a progressive request's cost: the whole frame, the preview (its pixels of even column
/// and row) and the rest that finishes it, against the pair drawn before previews shared the
/// frame's rays (the whole frame plus a preview of its own on the half-size grid); medians of
/// `repeat` after a warm-up, all at full resolution.
fn measure_progressive(
    renderer: &Renderer,
    data: &mut Dataset,
    kind: SceneKind,
    size: (u32, u32),
    repeat: usize,
) -> Result<()> {
    let scene = scene_of(data, kind, size, 1.0)?;
    let (volume, key) = data.volume((1, 1));
    let key = Some(key);
    let time = |scene: &Scene| -> Result<(f64, Frame)> {
        let (frame, timings) = renderer.render(scene, &volume, key, &Cancel::new())?;
        Ok((milliseconds(timings.render), frame))
    };
    let preview_scene = Scene { pixels: render::Pixels::Preview, ..scene.clone() };
    let own_preview = scene.with_size(size.0.div_ceil(2), size.1.div_ceil(2));
    let preview = time(&preview_scene)?.1;
    let rest_scene =
        Scene { pixels: render::Pixels::Rest(std::sync::Arc::new(preview)), ..scene.clone() };
    time(&scene)?;
    let mut samples = [Vec::new(), Vec::new(), Vec::new(), Vec::new()];
    for _ in 0..repeat {
        for (index, scene) in
            [&scene, &preview_scene, &rest_scene, &own_preview].into_iter().enumerate()
        {
            samples[index].push(time(scene)?.0);
        }
    }
    let [whole, preview, rest, own] = samples.map(|mut s| crate::median(&mut s));
    println!(
        "  {:<14} progressive {}×{}: whole {whole:.1} ms · preview {preview:.1} + rest {rest:.1} = {:.1} ms ({:.2}× the whole) · before: whole + own preview {own:.1} = {:.1} ms  [{}]",
        kind.name,
        size.0,
        size.1,
        preview + rest,
        (preview + rest) / whole,
        whole + own,
        renderer.name()
    );
    Ok(())
}

/// VTK's GPU ray-cast mapper on the same scene (full resolution, its default one-voxel sample
/// distance), each timed frame followed by one of each of `renderers` (the rows knobbed
/// [`BESIDE_VTK`]): this machine drifts by up to 40 % within minutes, so a ratio to VTK is taken
/// between frames drawn seconds apart. `None` when VTK cannot be imported.
#[allow(clippy::too_many_arguments)]
fn measure_vtk(
    renderers: &[Renderer],
    data: &mut Dataset,
    references: &mut References,
    kind: SceneKind,
    size: (u32, u32),
    repeat: usize,
    work: &Path,
) -> Result<Option<Vec<Row>>> {
    let request = request_json(data, kind, size, 1.0);
    let volume_path = work.join(format!("{}.f32", data.id));
    if !volume_path.exists() {
        // VTK has no NaN rule: blanks become the smallest finite value, which every transfer
        // function here maps to zero opacity.
        let floor = data.full.iter().copied().filter(|v| v.is_finite()).fold(f32::MAX, f32::min);
        let bytes: Vec<u8> = data
            .full
            .iter()
            .flat_map(|&v| (if v.is_finite() { v } else { floor }).to_le_bytes())
            .collect();
        std::fs::write(&volume_path, bytes)?;
    }
    let scene_json = serde_json::json!({
        "dimensions": data.dims(), "spacing": [1.0, 1.0, 1.0], "mode": if kind.mip { "mip" } else { "composite" },
        "sample_distance": 1.0, "width": size.0, "height": size.1, "background": [0.0, 0.0, 0.0],
        "camera": request["camera"],
        "transfer_function": request["transfer_function"],
    });
    let scene_path = work.join("vtk-scene.json");
    std::fs::write(&scene_path, serde_json::to_vec(&scene_json)?)?;
    let script = work.join("vtk_render.py");
    std::fs::write(&script, VTK_SCRIPT)?;
    let image = work.join("vtk.png");
    // To a file, not a pipe: VTK's warnings, unread until it exits, could fill a pipe and stop it.
    let errors = work.join("vtk-stderr.txt");
    let mut child = Command::new("python3")
        .arg(&script)
        .arg(&scene_path)
        .arg(&volume_path)
        .arg(&image)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(std::fs::File::create(&errors)?)
        .spawn()
        .context("running python3 for VTK")?;
    let mut commands = child.stdin.take().context("VTK's stdin")?;
    let mut replies = BufReader::new(child.stdout.take().context("VTK's stdout")?).lines();
    // Each reply is a JSON line; anything else VTK prints is passed over.
    let mut reply = || -> Result<Option<serde_json::Value>> {
        for line in replies.by_ref() {
            let line = line?;
            if line.starts_with('{') {
                return Ok(Some(serde_json::from_str(&line)?));
            }
        }
        Ok(None)
    };
    let failed = |child: &mut std::process::Child| -> Result<Option<Vec<Row>>> {
        child.wait()?;
        let stderr = std::fs::read_to_string(&errors).unwrap_or_default();
        if stderr.contains("No module named 'vtk'") {
            return Ok(None);
        }
        bail!("VTK's render failed: {}", stderr.trim());
    };
    let Some(first) = reply()? else {
        return failed(&mut child);
    };
    let scene = scene_of(data, kind, size, 1.0)?;
    let mut vtk_renders = Vec::new();
    let mut ours: Vec<(Vec<f64>, Vec<f64>, Option<render::Frame>)> =
        renderers.iter().map(|_| (Vec::new(), Vec::new(), None)).collect();
    {
        let (volume, key) = data.volume((1, 1));
        for renderer in renderers {
            renderer.render(&scene, &volume, Some(key), &Cancel::new())?;
        }
        for _ in 0..repeat {
            writeln!(commands, "render")?;
            commands.flush()?;
            let timed = reply()?.context("VTK stopped before its frame")?;
            vtk_renders.push(timed["render_s"].as_f64().context("render_s")? * 1e3);
            for (renderer, (renders, readbacks, last)) in renderers.iter().zip(&mut ours) {
                let (frame, timings) =
                    renderer.render(&scene, &volume, Some(key), &Cancel::new())?;
                renders.push(milliseconds(timings.render));
                readbacks.push(milliseconds(timings.readback));
                *last = Some(frame);
            }
        }
    }
    writeln!(commands, "done")?;
    commands.flush()?;
    let done = reply()?.context("VTK stopped before writing its frame")?;
    if !child.wait()?.success() {
        return failed(&mut child);
    }
    let frame = render::encode::decode(&std::fs::read(&image)?)?;
    let psnr_db = references.psnr(&frame, data, kind, size)?;
    let mut rows = vec![Row {
        dataset: data.name.clone(),
        scene: kind.name,
        renderer: format!("VTK {} GPU ray cast", done["vtk"].as_str().unwrap_or("?")),
        knob: "vtk",
        width: size.0,
        height: size.1,
        level: (1, 1),
        step: 1.0,
        upload_ms: first["first_s"].as_f64().unwrap_or(f64::NAN) * 1e3,
        render_ms: crate::median(&mut vtk_renders),
        readback_ms: 0.0,
        jpeg_ms: 0.0,
        psnr_db,
        alternate: None,
    }];
    for (renderer, (mut renders, mut readbacks, last)) in renderers.iter().zip(ours) {
        let frame = last.context("no frame drawn beside VTK's")?;
        rows.push(Row {
            dataset: data.name.clone(),
            scene: kind.name,
            renderer: renderer.name(),
            knob: BESIDE_VTK,
            width: size.0,
            height: size.1,
            level: (1, 1),
            step: 1.0,
            upload_ms: 0.0,
            render_ms: crate::median(&mut renders),
            readback_ms: crate::median(&mut readbacks),
            jpeg_ms: 0.0,
            psnr_db: references.psnr(&frame, data, kind, size)?,
            alternate: None,
        });
    }
    Ok(Some(rows))
}

fn print_row(row: &Row) {
    println!(
        "  {:<14} {:<6} {:>4}×{:<4} level ({}, {}) step {:<4} render {:>8.1} ms  readback {:>5.1} ms  JPEG {:>5.1} ms  upload {:>7.1} ms  PSNR {:>5.1} dB  [{}]",
        row.scene, row.knob, row.width, row.height, row.level.0, row.level.1, row.step,
        row.render_ms, row.readback_ms, row.jpeg_ms, row.upload_ms, row.psnr_db, row.renderer
    );
    if let Some((setting, render_ms, difference)) = &row.alternate {
        let mut frames = if difference.pixels == 0 {
            "the same frame".to_string()
        } else {
            format!(
                "{} pixels differ (by up to {}; {:.1} dB)",
                difference.pixels, difference.largest, difference.psnr_db
            )
        };
        if !difference.reference_psnr_db.is_nan() {
            frames += &format!(", PSNR {:.1} dB", difference.reference_psnr_db);
        }
        println!(
            "  {:<14} with {setting}: render {render_ms:.1} ms, {:.2}× the time without; {frames}",
            "",
            render_ms / row.render_ms
        );
    }
}

pub struct Options {
    pub files: Vec<PathBuf>,
    pub out_dir: PathBuf,
    pub repeat: usize,
    pub shape: String,
    pub reference_step: f64,
    pub vtk: bool,
    /// The ray casters measured.
    pub renderers: Vec<RendererChoice>,
    /// Only the 5σ, noise-threshold and MIP scenes at step 1, without references, VTK or
    /// files: a quick look while changing a ray caster, not a figure to record.
    pub quick: bool,
    /// Only the scenes of these names (all when empty).
    pub scenes: Vec<String>,
    /// Frame size of the scenes and of VTK's frames beside them.
    pub frame: (u32, u32),
    /// An environment variable and its value that every timed frame is also drawn with.
    pub alternate: Option<(String, String)>,
}

pub fn run(options: Options) -> Result<()> {
    std::fs::create_dir_all(&options.out_dir)?;
    let work = tempfile::tempdir()?;
    let shape = crate::parse_shape(&options.shape)?;
    let mut datasets = vec![Dataset::new(
        format!("radio {}×{}×{}", shape.x, shape.y, shape.z),
        1,
        cube::synthetic::CubeSpec::radio(shape, 7).to_array(),
    )];
    for (index, path) in options.files.iter().enumerate() {
        let cube = cube::Cube::open(path)?;
        let level = cube::Level::new(1, 1).expect("level (1, 1)");
        let values = {
            let full = cube.shape();
            cube.read_region(level, &cube::Region { start: [0; 3], end: [full.x, full.y, full.z] })?
        };
        let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        datasets.push(Dataset::new(name, 2 + index as u64, values));
    }
    // Frames are measured warm: the renderers keep every data set's full resolution (the
    // host's default budget, 1 GiB, would have a 512³ cube prepared again for every frame, or
    // drawn at a coarser level by `cvol serve`).
    let budget = datasets
        .iter()
        .filter_map(|data| render::CpuRenderer::bytes_for(data.dims()))
        .max()
        .unwrap_or(0)
        .saturating_mul(2)
        .max(1 << 30);
    let renderers: Vec<Renderer> = options
        .renderers
        .iter()
        .map(|&choice| Renderer::shared(choice, budget))
        .collect::<Result<_, _>>()?;
    println!(
        "renderers: {} · {} timed frames per point after one warm-up, medians · reference: CPU, f64, step {} voxel · budget {} MiB",
        renderers.iter().map(Renderer::name).collect::<Vec<_>>().join(", "),
        options.repeat,
        options.reference_step,
        budget >> 20
    );

    let wanted = |kind: SceneKind| {
        options.scenes.is_empty() || options.scenes.iter().any(|s| s == kind.name)
    };
    let mut rows = Vec::new();
    let mut vtk_missing = false;
    for data in &mut datasets {
        let [nx, ny, nz] = data.dims();
        println!(
            "\n{} ({nx}×{ny}×{nz}, median {:.3}, noise σ {:.3}, max {:.3})",
            data.name, data.median, data.sigma, data.max
        );
        let mut references = References {
            step: options.reference_step,
            frames: HashMap::new(),
            skip: options.quick,
        };
        let r = options.repeat;
        let mut add = |row: Row| {
            print_row(&row);
            rows.push(row);
        };
        let stem: String =
            data.name.chars().map(|c| if c.is_ascii_alphanumeric() { c } else { '-' }).collect();
        let frame_path = options.out_dir.join(format!("render-{stem}.jpg"));
        let big = options.frame;
        for (index, renderer) in renderers.iter().enumerate() {
            let first_renderer = index == 0;
            let (steps, scene_steps): (&[f64], &[f64]) =
                if options.quick { (&[1.0], &[1.0]) } else { (&STEPS, &[DEFAULT_STEP, 1.0]) };
            for &step in steps.iter().filter(|_| wanted(THRESHOLD)) {
                let save = (step == DEFAULT_STEP && first_renderer && !options.quick)
                    .then_some(frame_path.as_path());
                let row = measure(
                    renderer,
                    data,
                    &mut references,
                    THRESHOLD,
                    "step",
                    big,
                    Some((1, 1)),
                    step,
                    r,
                    save,
                    options.alternate.as_ref(),
                )?;
                add(row);
            }
            for level in LEVELS.into_iter().filter(|_| !options.quick && wanted(THRESHOLD)) {
                let row = measure(
                    renderer,
                    data,
                    &mut references,
                    THRESHOLD,
                    "level",
                    big,
                    Some(level),
                    DEFAULT_STEP,
                    r,
                    None,
                    options.alternate.as_ref(),
                )?;
                add(row);
            }
            for size in SIZES.into_iter().filter(|_| !options.quick && wanted(THRESHOLD)) {
                let row = measure(
                    renderer,
                    data,
                    &mut references,
                    THRESHOLD,
                    "size",
                    size,
                    None,
                    DEFAULT_STEP,
                    r,
                    None,
                    options.alternate.as_ref(),
                )?;
                add(row);
            }
            let kinds = [NOISY, NOISIER, MIP, NOISY_DEPTH, MIP_DEPTH, ISO];
            for kind in kinds.into_iter().filter(|&kind| wanted(kind)) {
                for &step in scene_steps {
                    let row = measure(
                        renderer,
                        data,
                        &mut references,
                        kind,
                        "scene",
                        big,
                        Some((1, 1)),
                        step,
                        r,
                        None,
                        options.alternate.as_ref(),
                    )?;
                    add(row);
                }
            }
        }
        if wanted(PROGRESSIVE) {
            for kind in [NOISY, MIP] {
                measure_progressive(&renderers[0], data, kind, big, r)?;
            }
        }
        if options.vtk && !vtk_missing && !options.quick {
            for (kind, size) in [
                (THRESHOLD, (512, 512)),
                (THRESHOLD, big),
                (THRESHOLD, (1920, 1080)),
                (NOISY, big),
                (NOISIER, big),
                (MIP, big),
            ]
            .into_iter()
            .filter(|&(kind, _)| wanted(kind))
            {
                match measure_vtk(&renderers, data, &mut references, kind, size, r, work.path())? {
                    Some(rows) => rows.into_iter().for_each(&mut add),
                    None => {
                        println!(
                            "  VTK is not installed (python3 -m pip install vtk): no baseline"
                        );
                        vtk_missing = true;
                        break;
                    }
                }
            }
        }
    }

    println!("\nVTK against this renderer, same scene and size, render time medians (ours: render + readback):");
    let (mut met, mut short) = (Vec::new(), Vec::new());
    for vtk in rows.iter().filter(|r| r.knob == "vtk") {
        // Per renderer, its ratios at one sample per voxel: back to back and between VTK's.
        let mut judged: std::collections::BTreeMap<&str, Vec<f64>> = Default::default();
        for ours in rows.iter().filter(|r| {
            r.knob != "vtk"
                && r.dataset == vtk.dataset
                && r.scene == vtk.scene
                && (r.width, r.height) == (vtk.width, vtk.height)
                && r.level == (1, 1)
                && (r.step == DEFAULT_STEP || r.step == 1.0)
                && (r.knob != "step" || r.step == 1.0)
        }) {
            let ratio = vtk.render_ms / (ours.render_ms + ours.readback_ms);
            let when = if ours.knob == BESIDE_VTK { ", between VTK's" } else { "" };
            println!(
                "  {:<14} {:<14} {:>4}×{:<4} step {:<4}: VTK {:>7.0} ms ({:.1} dB), {:<5} {:>6.0} ms ({:.1} dB{when}): {:>5.1}× faster",
                vtk.dataset,
                vtk.scene,
                vtk.width,
                vtk.height,
                ours.step,
                vtk.render_ms,
                vtk.psnr_db,
                ours.renderer.split(' ').next().unwrap_or(""),
                ours.render_ms + ours.readback_ms,
                ours.psnr_db,
                ratio
            );
            if ours.step == 1.0 {
                judged.entry(ours.renderer.as_str()).or_default().push(ratio);
            }
        }
        // A goal is met when both of a renderer's measurements meet it: its frames drawn back
        // to back earlier in the run, and those drawn between VTK's (0.6 to 1.3 times the
        // others' time in session 30's runs, in no steady direction: docs/benchmarks.md).
        let Some(goal) = goal_of(vtk.scene, (vtk.width, vtk.height)) else { continue };
        for ratios in judged.values() {
            let worst = ratios.iter().copied().fold(f64::INFINITY, f64::min);
            let all: Vec<String> = ratios.iter().map(|ratio| format!("{ratio:.1}×")).collect();
            let scene = format!("{} {} ({} of {goal}×)", vtk.dataset, vtk.scene, all.join(" and "));
            if worst >= goal {
                met.push(scene)
            } else {
                short.push(scene)
            }
        }
    }
    if !met.is_empty() || !short.is_empty() {
        println!(
            "\nGoals (1024², one sample per voxel: composite 10× VTK, MIP 8×)\n  met: {}\n  not met: {}",
            if met.is_empty() { "none".to_string() } else { met.join(", ") },
            if short.is_empty() { "none".to_string() } else { short.join(", ") },
        );
    }
    if options.quick {
        return Ok(());
    }
    let csv = options.out_dir.join("render.csv");
    write_csv(&csv, &rows)?;
    let chart = options.out_dir.join("render.svg");
    charts::time_against_psnr(&chart, &rows)?;
    println!("\nwrote {}, {}", csv.display(), chart.display());
    Ok(())
}

/// The knob of our frames drawn between VTK's frames of the same scene.
const BESIDE_VTK: &str = "beside VTK";

/// The speed-up over VTK asked of a scene at one sample per voxel (issue 42): at 1024², the
/// noise thresholds 10×, MIP 8×; none for the other scenes and sizes.
fn goal_of(scene: &str, size: (u32, u32)) -> Option<f64> {
    if size != (1024, 1024) {
        return None;
    }
    match scene {
        s if s == NOISY.name || s == NOISIER.name => Some(10.0),
        s if s == MIP.name => Some(8.0),
        _ => None,
    }
}

/// A row of `render.csv`.
#[derive(serde::Serialize)]
struct RenderCsv<'a> {
    dataset: &'a str,
    scene: &'a str,
    renderer: &'a str,
    knob: &'a str,
    width: u32,
    height: u32,
    level_xy: u32,
    level_z: u32,
    #[serde(serialize_with = "crate::table::shown")]
    step_voxels: f64,
    #[serde(serialize_with = "crate::table::fixed::<2, _>")]
    upload_ms: f64,
    #[serde(serialize_with = "crate::table::fixed::<2, _>")]
    render_ms: f64,
    #[serde(serialize_with = "crate::table::fixed::<2, _>")]
    readback_ms: f64,
    #[serde(serialize_with = "crate::table::fixed::<2, _>")]
    jpeg_ms: f64,
    #[serde(serialize_with = "crate::table::fixed::<2, _>")]
    psnr_db: f64,
}

fn write_csv(path: &Path, rows: &[Row]) -> Result<()> {
    crate::table::write(
        path,
        rows.iter().map(|r| RenderCsv {
            dataset: &r.dataset,
            scene: r.scene,
            renderer: &r.renderer,
            knob: r.knob,
            width: r.width,
            height: r.height,
            level_xy: r.level.0,
            level_z: r.level.1,
            step_voxels: r.step,
            upload_ms: r.upload_ms,
            render_ms: r.render_ms,
            readback_ms: r.readback_ms,
            jpeg_ms: r.jpeg_ms,
            psnr_db: r.psnr_db,
        }),
    )
}

mod charts {
    use std::path::Path;

    use anyhow::Result;
    use plotters::prelude::*;

    use super::Row;
    use crate::chart::{Drawn, PALETTE};

    fn label(row: &Row) -> String {
        match row.knob {
            "step" => format!("{}", row.step),
            "level" => format!("({},{})", row.level.0, row.level.1),
            "size" => format!("{}×{}", row.width, row.height),
            _ => format!("{} {}×{}", row.scene, row.width, row.height),
        }
    }

    /// Frame time (log) against PSNR: one panel per data set, one curve per knob, VTK as
    /// crosses.
    pub fn time_against_psnr(path: &Path, rows: &[Row]) -> Result<()> {
        let mut names: Vec<&str> = Vec::new();
        for row in rows {
            if !names.contains(&row.dataset.as_str()) {
                names.push(&row.dataset);
            }
        }
        let columns = names.len().min(2);
        let root =
            crate::chart::page(path, (620 * columns as u32, 460 * names.len().div_ceil(2) as u32))?;
        let panels = root.split_evenly((names.len().div_ceil(2), columns));
        for (panel, name) in panels.iter().zip(&names) {
            let mine: Vec<&Row> =
                rows.iter().filter(|r| r.dataset == *name && r.psnr_db.is_finite()).collect();
            let (t_low, t_high) = mine
                .iter()
                .map(|r| r.render_ms + r.readback_ms)
                .fold((f64::INFINITY, 0f64), |(l, h), v| (l.min(v), h.max(v)));
            let (p_low, p_high) = mine
                .iter()
                .map(|r| r.psnr_db)
                .fold((f64::INFINITY, 0f64), |(l, h), v| (l.min(v), h.max(v)));
            let mut chart = ChartBuilder::on(panel)
                .caption(format!("{name}: frame time vs accuracy"), ("sans-serif", 16))
                .margin(10)
                .x_label_area_size(40)
                .y_label_area_size(50)
                .build_cartesian_2d(
                    (t_low.max(0.1) / 1.5..t_high * 1.5).log_scale(),
                    (p_low - 3.0).floor()..(p_high + 3.0).ceil(),
                )
                .drawn()?;
            chart
                .configure_mesh()
                .x_desc("render + readback, ms (median)")
                .y_desc("PSNR vs CPU reference, dB")
                .draw()
                .drawn()?;
            let mut drawers: Vec<&str> = Vec::new();
            for row in &mine {
                if row.knob != "vtk" && !drawers.contains(&row.renderer.as_str()) {
                    drawers.push(&row.renderer);
                }
            }
            let knobs: [(&str, &str); 4] = [
                ("step", "step (voxels), 1024², 5σ"),
                ("level", "level, 1024², 5σ"),
                ("size", "frame size, 5σ"),
                ("scene", "2σ, 3σ, MIP, 1024², step 0.5 / 1"),
            ];
            // One curve per ray caster and knob, then VTK.
            let mut curves: Vec<(&str, Option<&str>, String)> = Vec::new();
            for drawer in &drawers {
                let short = drawer.split(" (").next().unwrap_or(drawer);
                for (knob, caption) in knobs {
                    curves.push((knob, Some(drawer), format!("{short}: {caption}")));
                }
            }
            curves.push(("vtk", None, "VTK GPU ray cast, 1 voxel".into()));
            for (index, (knob, drawer, caption)) in curves.iter().enumerate() {
                let points: Vec<&&Row> = mine
                    .iter()
                    .filter(|r| r.knob == *knob && drawer.is_none_or(|d| r.renderer == d))
                    .collect();
                if points.is_empty() {
                    continue;
                }
                let colour = PALETTE[index % PALETTE.len()];
                let caption = caption.clone();
                let xy: Vec<(f64, f64)> =
                    points.iter().map(|r| (r.render_ms + r.readback_ms, r.psnr_db)).collect();
                if matches!(*knob, "step" | "level" | "size") {
                    chart
                        .draw_series(LineSeries::new(xy.clone(), colour.stroke_width(2)))
                        .drawn()?
                        .label(caption)
                        .legend(crate::chart::line_key(colour));
                } else {
                    chart
                        .draw_series(xy.iter().map(|&p| Cross::new(p, 5, colour.stroke_width(2))))
                        .drawn()?
                        .label(caption)
                        .legend(move |(x, y)| Cross::new((x + 8, y), 5, colour.stroke_width(2)));
                }
                chart
                    .draw_series(points.iter().zip(&xy).map(|(r, &p)| {
                        EmptyElement::at(p)
                            + Circle::new((0, 0), 3, colour.filled())
                            + Text::new(label(r), (5, -12), ("sans-serif", 11))
                    }))
                    .drawn()?;
            }
            crate::chart::legend(&mut chart, SeriesLabelPosition::LowerRight)?;
        }
        root.present().drawn()?;
        Ok(())
    }
}
