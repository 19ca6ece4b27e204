//! `cvol info`: what a cube is, in text or JSON.

use std::path::Path;

use anyhow::Result;
use serde::Serialize;

#[derive(Serialize)]
struct InfoReport<'a> {
    file: String,
    format: &'static str,
    dimensions: [usize; 3],
    brick_size: usize,
    axes: &'a cube::AxesDescription,
    statistics: StatisticsReport<'a>,
    levels: Vec<cube::LevelInfo>,
    coarsest: cube::Level,
    notes: &'a [String],
}

#[derive(Serialize)]
struct StatisticsReport<'a> {
    min: f64,
    max: f64,
    mean: f64,
    std: f64,
    finite_count: u64,
    nan_count: u64,
    infinite_count: u64,
    histogram: Option<&'a cube::Histogram>,
}

pub fn print(path: &Path, json: bool) -> Result<()> {
    let cube = cube::Cube::open(path)?;
    let stats = cube.statistics()?;
    let report = InfoReport {
        file: path.display().to_string(),
        format: cube.format().name(),
        dimensions: cube.shape().to_array(),
        brick_size: cube::BRICK_SIZE,
        axes: cube.axes(),
        statistics: StatisticsReport {
            min: stats.min,
            max: stats.max,
            mean: stats.mean(),
            std: stats.std_dev(),
            finite_count: stats.finite_count,
            nan_count: stats.nan_count,
            infinite_count: stats.infinite_count,
            histogram: stats.histogram.as_ref(),
        },
        levels: cube.levels(),
        coarsest: cube.ladder().coarsest(),
        notes: cube.notes(),
    };
    if json {
        println!("{}", serde_json::to_string_pretty(&report)?);
        return Ok(());
    }
    println!("{} ({})", report.file, report.format);
    println!("  dimensions  {} (x × y × z)", cube.shape());
    for (index, axis) in report.axes.axes.iter().enumerate() {
        println!(
            "  axis {}      {:<10} {:<8} crval {:<14.8e} cdelt {:<14.6e} crpix {}",
            index + 1,
            axis.ctype,
            axis.cunit,
            axis.crval,
            axis.cdelt,
            axis.crpix
        );
    }
    let axes = &report.axes;
    let identity =
        axes.pc.iter().enumerate().all(|(i, row)| {
            row.iter().enumerate().all(|(j, v)| *v == if i == j { 1.0 } else { 0.0 })
        });
    if identity {
        println!("  pc          identity (header: {})", axes.wcs_form);
    } else {
        println!("  pc          (header: {}, row i = PCi_j)", axes.wcs_form);
        for row in &axes.pc {
            let cells: Vec<String> = row.iter().map(|v| format!("{v:>12.8}")).collect();
            println!("              {}", cells.join(" "));
        }
    }
    if let Some(error) = &axes.wcs_error {
        println!("  wcs         not read by wcslib ({error}); CDELTn as written");
    }
    if let Some(celestial) = &axes.celestial {
        println!(
            "  celestial   pixel {:.4}\" × {:.4}\", rotated {:.3}° (axes {} and {})",
            celestial.pixel_scale[0] * 3600.0,
            celestial.pixel_scale[1] * 3600.0,
            celestial.rotation_deg,
            celestial.axes[0] + 1,
            celestial.axes[1] + 1
        );
    }
    if let Some(spectral) = &axes.spectral {
        let rest = match (spectral.rest_frequency_hz, spectral.rest_wavelength_m) {
            (Some(hz), _) => format!(", rest frequency {hz:.9e} Hz"),
            (None, Some(m)) => format!(", rest wavelength {m:.9e} m"),
            _ => String::new(),
        };
        let frame = spectral.specsys.as_deref().map(|f| format!(", {f}")).unwrap_or_default();
        println!("  spectral    axis {}: {}{rest}{frame}", spectral.axis + 1, spectral.kind);
    }
    println!("  unit        {}", if axes.bunit.is_empty() { "(none)" } else { &axes.bunit });
    let beam_text = |beam: &cube::Beam| {
        format!(
            "{:.3}\" × {:.3}\" at {:.1}°",
            beam.major_deg * 3600.0,
            beam.minor_deg * 3600.0,
            beam.position_angle_deg
        )
    };
    match (&axes.beam, &axes.channel_beams) {
        (Some(beam), Some(channels)) => println!(
            "  beam        {} (the median-area one of {} per-channel beams, {} … {})",
            beam_text(beam),
            channels.channels.len(),
            beam_text(&channels.channels[0]),
            beam_text(&channels.channels[channels.channels.len() - 1])
        ),
        (Some(beam), None) => println!("  beam        {}", beam_text(beam)),
        _ => println!("  beam        (none)"),
    }
    let s = &report.statistics;
    println!(
        "  statistics  min {:.6e}  max {:.6e}  mean {:.6e}  std {:.6e}",
        s.min, s.max, s.mean, s.std
    );
    println!(
        "              {} finite, {} NaN, {} ±Inf; histogram of {} bins",
        s.finite_count,
        s.nan_count,
        s.infinite_count,
        s.histogram.map_or(0, |h| h.counts.len())
    );
    println!("  levels      (xy, z)  dimensions        bricks     stored");
    for level in &report.levels {
        println!(
            "              {:<8} {:<17} {:<10} {}",
            format!("({}, {})", level.level.xy, level.level.z),
            format!("{}×{}×{}", level.dimensions[0], level.dimensions[1], level.dimensions[2]),
            format!("{}×{}×{}", level.bricks[0], level.bricks[1], level.bricks[2]),
            if level.stored { "yes" } else { "on demand" }
        );
    }
    for note in report.notes {
        println!("  note        {note}");
    }
    Ok(())
}
